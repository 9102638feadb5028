"""``saguri router``: a complete zenoh router in one Python process (no separate binary).

It listens on ``bus.listen`` (default ``tcp/127.0.0.1:7447``), never scouts by multicast,
connects to nothing unless ``--connect`` is given (router-to-router), and like every service
declares ``alive/router/<instance>`` when ready and publishes its heartbeat.
"""

from __future__ import annotations

from shared.bus.entry import service_main
from shared.bus.service import Service

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


class Router(Service):
    """A zenoh router for the Saguri bus."""

    name = "router"
    tick_s = 0.2


def configure(cfg, args) -> None:
    cfg.bus.mode = "router"
    if not cfg.bus.listen:
        cfg.bus.listen = [DEFAULT_LISTEN]
    if not getattr(args, "connect", None):
        cfg.bus.connect = []


def main(argv: list[str] | None = None, args=None) -> int:
    return service_main(Router, argv, args=args, configure=configure)
