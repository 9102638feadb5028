"""``saguri run features``: raw sensing -> bags of features (codebooks loaded from a file)."""

from __future__ import annotations

from shared.bus.entry import service_main


def main(argv: list[str] | None = None) -> int:
    from services.nodes.features.service import FeatureService

    return service_main(FeatureService, argv)
