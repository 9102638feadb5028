"""The `saguri` command line.

Each sub-command lives in its own module under `services.cli` and exposes
`register(subparsers)`; the module adds its parser and sets `func` (called with the parsed
arguments, returns an exit code). Modules are imported here, so adding a command is one line.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

COMMAND_MODULES = [
    "services.cli.bench",
    "services.cli.sim",
    "services.cli.router",
    "services.cli.run",
    "services.cli.launch",
    "services.cli.train",
    "services.cli.plan",
    "services.cli.experiment",
    "services.cli.demo",
    "services.cli.replay",
    "services.cli.introspect",
    "services.cli.info",
    "services.cli.query",
    "services.cli.export",
    "services.cli.recover",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="saguri",
        description="Saguri: a robot agent that recognises objects by choosing which sensing "
        "action to perform next (MHDP categorisation + information-gain action selection).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130
    except ValueError as e:  # the project's bad-input errors (ConfigError, DatasetError, ...)
        if os.environ.get("SAGURI_LOG", "").upper() == "DEBUG":
            raise
        print(f"saguri: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
