"""`saguri router`: run the bus's zenoh router (listen endpoint configurable)."""

from __future__ import annotations

from shared.bus.args import add_bus_arguments


def register(sub) -> None:
    p = sub.add_parser("router", help="run the zenoh router every service connects to",
                       description="A zenoh session in router mode. Default listen endpoint "
                       "tcp/127.0.0.1:7447; multicast scouting is always off.")
    add_bus_arguments(p)
    p.set_defaults(func=_run)


def _run(args) -> int:
    from services.nodes.router import main

    return main(args=args)
