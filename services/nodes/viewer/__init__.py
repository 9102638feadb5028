"""``saguri run viewer``: the live loop in rerun (saved to runs/<run-id>.rrd by default).

This package is the only code that imports rerun. rerun's usage analytics are turned off
here, before rerun is imported, for this process and every viewer it starts (``rerun_env``).
"""

from __future__ import annotations

from services.nodes.viewer.rerun_env import analytics_off

analytics_off()


def main(argv: list[str] | None = None) -> int:
    from services.nodes.viewer.service import ViewerService
    from shared.bus.entry import service_main

    return service_main(ViewerService, argv)
