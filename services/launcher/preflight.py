"""Check every ``saguri run`` process of a launch spec before starting any: a configuration
mistake (an unknown key, a value out of its limit, a missing model, a listener the bus refuses)
stops the launch at once, naming the process and the key, with nothing started."""

from __future__ import annotations

import contextlib
import importlib
import io

from services.launcher.spec import LaunchSpec
from services.launcher.supervisor import LaunchError

_RUN = ("-m", "services.cli", "run")


def preflight(spec: LaunchSpec) -> None:
    """``saguri run <service> ... --check`` of each process, in this process (nothing
    connects); a ``LaunchError`` with the first refusal."""
    for p in spec.processes:
        argv = list(p.argv)
        if tuple(argv[1:4]) != _RUN or len(argv) < 5:
            continue  # a command of its own: it checks itself when it starts
        try:
            main = importlib.import_module(f"services.nodes.{argv[4]}").main
        except ModuleNotFoundError as e:
            if e.name != f"services.nodes.{argv[4]}":
                raise
            raise LaunchError(f"{p.name}: unknown service {argv[4]!r}") from None
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            try:
                code = main([*argv[5:], "--check"])
            except SystemExit as e:  # argparse refused an argument
                code = e.code
        if code:
            lines = [x for x in err.getvalue().splitlines() if x.strip()]
            said = lines[-1] if lines else f"exit code {code}"
            said = said.removeprefix("saguri: error: ").removeprefix(f"{argv[4]}: ")
            raise LaunchError(f"{p.name}: {said}")
