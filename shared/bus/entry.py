"""``service_main``: the ``main(argv)`` of every service (``saguri run <service> ...``)."""

from __future__ import annotations

import argparse
import logging
import os
import sys

from shared.bus.args import add_bus_arguments, config_from_args
from shared.errors import ArgumentParser, run_reporting


def setup_logging() -> None:
    level = os.environ.get("SAGURI_LOG", "INFO").upper()
    logging.basicConfig(level=level, stream=sys.stderr,
                        format="%(asctime)s.%(msecs)03d %(levelname)s %(name)s: %(message)s",
                        datefmt="%H:%M:%S")
    import zenoh

    zenoh.try_init_log_from_env()  # RUST_LOG=... shows zenoh's own logs (e.g. ACL denials)


def service_main(cls, argv: list[str] | None = None, args: argparse.Namespace | None = None,
                 configure=None) -> int:
    """Parse the common flags (plus ``cls.add_arguments(parser)`` if defined), layer the
    configuration, run the service. ``configure(cfg, args)`` may adjust the config. A
    ``SaguriError`` (bad configuration, no router, ...) is one line ``saguri: error:
    <service>: ...`` and exit code 2."""
    if args is None:
        parser = ArgumentParser(prog=f"saguri run {cls.name}", description=cls.__doc__)
        add_bus_arguments(parser)
        if hasattr(cls, "add_arguments"):
            cls.add_arguments(parser)
        args = parser.parse_args(argv)
    setup_logging()

    def run() -> int:
        cfg = config_from_args(args, cls.config_class)
        if configure is not None:
            configure(cfg, args)
        cls.check_config(cfg)
        service = cls.from_args(cfg, args) if hasattr(cls, "from_args") else cls(cfg)
        return service.run()

    return run_reporting(run, cls.name)
