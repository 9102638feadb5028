"""``saguri run planner``: information-gain action selection; remote plan queries."""

from __future__ import annotations

from shared.bus.entry import service_main


def main(argv: list[str] | None = None) -> int:
    from services.nodes.planner.service import PlannerService

    return service_main(PlannerService, argv)
