"""``saguri run inference``: the trained MHDP; beliefs per episode; posterior/model queries."""

from __future__ import annotations

from shared.bus.entry import service_main


def main(argv: list[str] | None = None) -> int:
    from services.nodes.inference.service import InferenceService

    return service_main(InferenceService, argv)
