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
    if level != "DEBUG":  # other libraries' start-up chatter (PyOpenGL's missing accelerator)
        logging.getLogger("OpenGL").setLevel(logging.WARNING)
    import zenoh

    zenoh.try_init_log_from_env()  # RUST_LOG=... shows zenoh's own logs (e.g. ACL denials)


def checked_config(cls, args: argparse.Namespace, configure=None):
    """The layered configuration of service ``cls``, refused (``ConfigError`` naming the key)
    if the service could not start with it: its own ``check_config`` and the zenoh session's
    (peer mode, multicast, listeners). Nothing connects."""
    from shared.bus.zconfig import zenoh_config

    cfg = config_from_args(args, cls.config_class)
    if configure is not None:
        configure(cfg, args)
    cls.check_config(cfg)
    zenoh_config(cfg.bus)
    return cfg


def service_main(cls, argv: list[str] | None = None, args: argparse.Namespace | None = None,
                 configure=None) -> int:
    """Parse the common flags (plus ``cls.add_arguments(parser)`` if defined), layer the
    configuration, run the service (``--check``: only check the configuration, exit 0 if the
    service would start). ``configure(cfg, args)`` may adjust the config. A ``SaguriError``
    (bad configuration, no router, ...) is one line ``saguri: error: <service>: ...`` and exit
    code 2."""
    if args is None:
        parser = ArgumentParser(prog=f"saguri run {cls.name}", description=cls.__doc__)
        add_bus_arguments(parser)
        parser.add_argument("--check", action="store_true",
                            help="check the configuration and exit (0: the service would "
                            "start with it); nothing connects")
        if hasattr(cls, "add_arguments"):
            cls.add_arguments(parser)
        args = parser.parse_args(argv)
    if getattr(args, "check", False):
        def check() -> int:
            checked_config(cls, args, configure)
            return 0

        return run_reporting(check, cls.name)
    setup_logging()

    def run() -> int:
        cfg = checked_config(cls, args, configure)
        service = cls.from_args(cfg, args) if hasattr(cls, "from_args") else cls(cfg)
        return service.run()

    return run_reporting(run, cls.name)
