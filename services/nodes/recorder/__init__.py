"""``saguri run recorder``: every bus publication -> one MCAP run file (runs/<run-id>.mcap)."""

from __future__ import annotations

from shared.bus.entry import service_main


def main(argv: list[str] | None = None) -> int:
    from services.nodes.recorder.service import Recorder

    return service_main(Recorder, argv)
