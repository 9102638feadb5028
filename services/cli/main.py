"""The `saguri` command line.

Each sub-command lives in its own module under `services.cli` and exposes
`register(subparsers)`; the module adds its parser and sets `func` (called with the parsed
arguments, returns an exit code). Modules are imported here, so adding a command is one line.
A ``SaguriError`` from a command is one ``saguri: error:`` line and exit code 2; exit code 1
means the command ran and its outcome is negative; anything else is a bug (traceback).
"""

from __future__ import annotations

import importlib
import os
import sys

from shared.errors import EXIT_ERROR, EXIT_OK, ArgumentParser, run_reporting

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
    "services.cli.view",
    "services.cli.models",
]


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(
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
        parser.print_help(sys.stderr)
        return EXIT_ERROR
    try:
        return run_reporting(lambda: args.func(args))
    except BrokenPipeError:  # e.g. `saguri echo belief | head -1`: the reader has had enough
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
