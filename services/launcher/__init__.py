"""``saguri launch``: start, supervise and stop the processes of a launch spec."""

from __future__ import annotations

import signal
import threading
from dataclasses import replace

from services.launcher.spec import LaunchSpec, ProcessSpec, load_spec
from services.launcher.supervisor import Launcher, LaunchError, say

__all__ = ["LaunchError", "LaunchSpec", "Launcher", "ProcessSpec", "launch", "load_spec"]


def launch(spec_path: str, only: list[str] = (), sets: list[str] = (),
           ready_timeout: float | None = None, connect: str | None = None,
           verbose: bool = False, args: dict[str, str] | None = None) -> int:
    """Run a launch spec until Ctrl-C/SIGTERM (exit 0). A bad spec (``ConfigError``) or a
    process that does not start (``LaunchError``) raises, after every started process stopped."""
    spec = load_spec(spec_path, sets, only, connect, args)
    if ready_timeout is not None:
        spec = replace(spec, ready_timeout_s=ready_timeout)
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT,
                                                                      signal.SIGTERM)}
    launcher = Launcher(spec, verbose=verbose)
    try:
        launcher.start(stop)
        if not stop.is_set():
            say("launch", f"all {len(spec.processes)} processes ready (run {launcher.run_id}); "
                "Ctrl-C stops them")
        launcher.supervise(stop)
        return 0
    finally:
        launcher.stop()
        for s, h in previous.items():
            signal.signal(s, h)
