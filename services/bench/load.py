"""CPU-burning processes beside a benchmark (``--load N``), and the machine's load with it.

``cpu_load(n)`` starts n processes that spin on one core each and stops them when the block
exits (even on an exception or Ctrl-C): the measurement inside sees a host whose other work
holds n cores, as a robot host's drivers, features and viewer do.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys

from shared.errors import UsageError

_SPIN = "while True: pass"


def add_load_argument(p) -> None:
    p.add_argument("--load", type=int, default=0, metavar="N",
                   help="run N CPU-burning processes of its own beside the measurement "
                        "(stopped after; the JSON records N)")


def check_load(n) -> int:
    if isinstance(n, bool) or not isinstance(n, int) or n < 0 or n > 256:
        raise UsageError(f"--load must be an integer in 0..256, got {n!r}")
    return n


@contextlib.contextmanager
def cpu_load(n: int):
    """n spinning processes for the duration of the block."""
    procs = []
    try:
        for _ in range(check_load(n)):
            procs.append(subprocess.Popen([sys.executable, "-c", _SPIN],
                                          stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL, start_new_session=True))
        yield procs
    finally:
        for p in procs:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
        for p in procs:
            p.wait()


def load_average() -> list[float]:
    """The 1, 5 and 15 minute load averages (as ``uptime`` prints them)."""
    return [round(x, 2) for x in os.getloadavg()]
