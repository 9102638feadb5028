"""``saguri run viewer``: the live loop in rerun (saved to runs/<run-id>.rrd by default).

This package is the only code that imports rerun. Its analytics are turned off here, before
rerun is imported (and for any viewer it spawns), unless RERUN_TELEMETRY is set already.
"""

from __future__ import annotations

import os

os.environ.setdefault("RERUN_TELEMETRY", "false")


def main(argv: list[str] | None = None) -> int:
    from services.nodes.viewer.service import ViewerService
    from shared.bus.entry import service_main

    return service_main(ViewerService, argv)
