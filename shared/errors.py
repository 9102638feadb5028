"""The base of every error Saguri raises for a mistake it can name, and the exit codes.

A ``SaguriError`` is bad input, configuration or environment (a wrong key, a missing file, a
message that breaks the contract, no router at the endpoint): the command line prints it as one
line ``saguri: error: <message>`` on stderr and exits ``EXIT_ERROR``. Any other exception is a
bug and keeps its traceback. Each subclass also derives from the builtin it refines
(``ValueError``, ``RuntimeError``), so ``except ValueError`` still catches it.
"""

from __future__ import annotations

import argparse
import os
import sys

EXIT_OK = 0
EXIT_FAILED = 1  # the command ran, its outcome is negative (a replay differs, an episode failed)
EXIT_ERROR = 2  # a SaguriError: the command could not do its job
EXIT_INTERRUPTED = 130  # Ctrl-C


class SaguriError(Exception):
    """A mistake the project names: printed as one line, exit code ``EXIT_ERROR``."""


class UsageError(SaguriError, ValueError):
    """A command-line argument is malformed or out of range."""


def error_line(error: BaseException | str, where: str = "") -> str:
    """The one-line form of an error: ``saguri: error: [where: ]message``."""
    text = " ".join(str(error).split()) or type(error).__name__
    return f"saguri: error: {where}: {text}" if where else f"saguri: error: {text}"


def run_reporting(fn, where: str = "") -> int:
    """``fn()``'s exit code; a ``SaguriError`` becomes its one line on stderr and
    ``EXIT_ERROR`` (with ``SAGURI_LOG=DEBUG`` it keeps its traceback), Ctrl-C
    ``EXIT_INTERRUPTED``. Every other exception propagates: a bug shows its traceback."""
    try:
        return int(fn() or EXIT_OK)
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    except SaguriError as e:
        if os.environ.get("SAGURI_LOG", "").upper() == "DEBUG":
            raise
        print(error_line(e, where), file=sys.stderr, flush=True)
        return EXIT_ERROR


class ArgumentParser(argparse.ArgumentParser):
    """argparse whose usage mistakes are one ``saguri: error:`` line and ``EXIT_ERROR``
    (argparse itself prints the whole usage first); sub-parsers inherit the class."""

    def error(self, message: str):
        command = self.prog.removeprefix("saguri").strip()
        print(error_line(f"{message} (see `{self.prog} --help`)", command), file=sys.stderr,
              flush=True)
        sys.exit(EXIT_ERROR)
