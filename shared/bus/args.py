"""Argument helpers for every process that opens a bus session (services and the CLI).

``add_bus_arguments`` adds ``--config FILE``, ``--set section.key=value`` and zenoh's usual
flags (``--mode``, ``--connect``, ``--listen``, ``--cfg KEY:VALUE``) plus ``--instance``;
``config_from_args`` layers them: defaults < TOML < --set < zenoh flags.
"""

from __future__ import annotations

import argparse

from shared.config import ConfigError, ServiceConfig, load_config


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("configuration and zenoh")
    g.add_argument("--config", "-c", metavar="FILE", help="TOML configuration file")
    g.add_argument("--set", dest="sets", action="append", default=[], metavar="SECTION.KEY=VAL",
                   help="override one configuration value (repeatable)")
    g.add_argument("--mode", "-m", choices=("client", "router"),
                   help="zenoh session mode (default: client; never peer, which would listen "
                   "on every interface around the router's TLS and access control)")
    g.add_argument("--connect", "-e", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    g.add_argument("--listen", "-l", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh endpoint to listen on (repeatable)")
    g.add_argument("--cfg", action="append", default=[], metavar="KEY:VALUE",
                   help="zenoh config insert, VALUE in JSON5, e.g. 'transport/link/tx/lease:5000'")
    g.add_argument("--instance", help="instance name of this process (liveliness token)")


def config_from_args(args: argparse.Namespace, cls: type = ServiceConfig):
    """The layered configuration of ``cls`` from parsed arguments."""
    cfg = load_config(cls, getattr(args, "config", None), getattr(args, "sets", []))
    bus = cfg.bus
    if getattr(args, "mode", None):
        bus.mode = args.mode
    if getattr(args, "connect", None):
        bus.connect = list(args.connect)
    if getattr(args, "listen", None):
        bus.listen = list(args.listen)
    for item in getattr(args, "cfg", None) or []:
        if ":" not in item:
            raise ConfigError(f"--cfg {item!r}: expected KEY:VALUE")
        bus.cfg.append(item)
    if getattr(args, "instance", None):
        bus.instance = args.instance
    return cfg
