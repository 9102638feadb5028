"""``saguri run simdriver``: the sim driver (world, episodes, seeds)."""

from __future__ import annotations

from shared.bus.entry import service_main


def main(argv: list[str] | None = None) -> int:
    from services.nodes.simdriver.service import SimDriver

    return service_main(SimDriver, argv)
