"""`saguri run <service> [options]`: run one service (``services.nodes.<service>.main(argv)``)."""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import re
import sys

from services import nodes
from shared.errors import UsageError, run_reporting


def available() -> list[str]:
    return sorted(m.name for m in pkgutil.iter_modules(nodes.__path__)
                  if m.ispkg and not m.name.startswith("_"))


def register(sub) -> None:
    p = sub.add_parser("run", help="run one service (simdriver, features, inference, planner, ...)",
                       description="Run one service; its options follow its name "
                       "(`saguri run planner --help`).", add_help=True)
    p.add_argument("service", help=f"one of: {', '.join(available()) or '(none installed)'}")
    p.add_argument("argv", nargs=argparse.REMAINDER, help="the service's own options")
    p.set_defaults(func=_run)


def load(name: str):
    """The ``main`` of service ``name``; a ``UsageError`` naming it if there is none."""
    if not re.fullmatch(r"[a-z][a-z0-9_]*", name):
        raise UsageError(f"run: {name!r} is not a service (available: {', '.join(available())})")
    try:
        module = importlib.import_module(f"services.nodes.{name}")
    except ModuleNotFoundError as e:
        if e.name == f"services.nodes.{name}":
            raise UsageError(f"run: unknown service {name!r} "
                             f"(available: {', '.join(available())})") from None
        raise
    main = getattr(module, "main", None)
    if main is None:
        raise UsageError(f"run: services.nodes.{name} has no main(argv)")
    return main


def _run(args) -> int:
    main = load(args.service)
    return int(main(list(args.argv)) or 0)


if __name__ == "__main__":
    sys.exit(run_reporting(lambda: _run(argparse.Namespace(service=sys.argv[1],
                                                           argv=sys.argv[2:]))))
