"""How many threads a parallel kernel call gets: the cores that are free now, not all of them.

A parallel region of numba's kernels ends when its slowest thread ends. On a host whose other
processes keep cores busy, a thread on a taken core gets a fraction of it (or waits a whole
time slice to start), and the region waits for it: two threads on two cores of which one is
taken are no faster than one, and often much slower. So every call of a parallel kernel asks
``kernel_threads(work)``: one thread for small work (waking a thread costs more than it
saves), else the number of cores that the other processes left free in the last ~0.1 s
(from ``/proc/stat``: busy time of the whole machine minus this process's own; a core that
others use less than half of counts as free), at most
numba's thread count of the calling thread (``numba.set_num_threads``; default all cores).

The policy is ``auto`` (the above, the default), ``all`` (always numba's thread count: the
plain numba behaviour) or a fixed number; set by ``set_policy`` or ``SAGURI_KERNEL_THREADS``.
The kernels' results are bit-identical for any thread count, so the policy changes only time.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time

import numba

from shared.model.errors import ModelError

WINDOW_S = 0.1  # the free cores are re-estimated at most this often
MIN_PARALLEL_WORK = 4e6  # below this many inner-loop operations a call runs on one thread
# A core counts as free when others use less than half of it. Beside a process taking 30 % / 50 %
# of one of 2 cores (busy 3 / 5 ms of every 10), IG at K = 1000 took 2.54 / 3.04 ms on 2 threads
# against 3.69 / 3.56 ms on one (medians of 60; p90 3.75 / 3.71 against 3.93 / 3.80); at 70 %
# still 2.64 against 3.66 (the scheduler favours the thread that slept). A core busy all the time
# is shared half and half and stalls the region, so a busier core is left alone.
PARTLY_FREE = 0.5

_lock = threading.Lock()
_policy: str | int = "auto"


def parse_policy(value: str | int) -> str | int:
    """'auto', 'all' or a thread count >= 1 (ValueError naming the value otherwise)."""
    if isinstance(value, int) and not isinstance(value, bool):
        if value >= 1:
            return value
    elif isinstance(value, str):
        v = value.strip().lower()
        if v in ("auto", "all"):
            return v
        if v.isdigit() and int(v) >= 1:
            return int(v)
    raise ModelError(f"kernel thread policy must be 'auto', 'all' or an integer >= 1, "
                     f"got {value!r}")


def set_policy(value: str | int) -> str | int:
    """Set the process-wide policy; returns the previous one."""
    global _policy
    new = parse_policy(value)
    with _lock:
        old, _policy = _policy, new
    return old


def policy() -> str | int:
    return _policy


def _cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _machine_busy_s() -> float | None:
    """Seconds of busy CPU time of the whole machine since boot (None if unknown)."""
    try:
        with open("/proc/stat", "rb") as fh:
            fields = fh.readline().split()
    except OSError:
        return None
    if len(fields) < 5 or fields[0] != b"cpu":
        return None
    ticks = [int(x) for x in fields[1:9]]
    busy = sum(ticks) - ticks[3] - (ticks[4] if len(ticks) > 4 else 0)  # minus idle, iowait
    return busy / os.sysconf("SC_CLK_TCK")


class FreeCores:
    """Cores left free by the other processes, averaged over the last window. The clocks are
    parameters (machine busy seconds, this process's CPU seconds, wall seconds) for tests."""

    def __init__(self, window_s: float = WINDOW_S, n_cpus: int | None = None,
                 machine_busy=_machine_busy_s, own_cpu=time.process_time, wall=time.monotonic):
        self.window_s = window_s
        self.n_cpus = n_cpus or _cpu_count()
        self._clocks = machine_busy, own_cpu, wall
        busy = machine_busy()
        # (wall, machine busy, own cpu) at the start of the window
        self._last = None if busy is None else (wall(), busy, own_cpu())
        self.free = float(self.n_cpus)  # until a first window is seen

    def estimate(self) -> float:
        machine_busy, own_cpu, wall = self._clocks
        now = wall()
        last = self._last
        if last is not None and now - last[0] < self.window_s:
            return self.free
        busy = machine_busy()
        if busy is None:
            return self.free  # no /proc/stat: all cores, as plain numba would
        self._last = (now, busy, own_cpu())
        if last is not None:
            others = max(0.0, (busy - last[1]) - (self._last[2] - last[2])) / (now - last[0])
            self.free = min(float(self.n_cpus), max(0.0, self.n_cpus - others))
        return self.free


_free = FreeCores()


def threads_for(work: float) -> int:
    """The thread count for a kernel call of `work` inner-loop operations."""
    cap = numba.get_num_threads()
    pol = _policy
    if pol == "all" or cap == 1:
        return cap
    if isinstance(pol, int):
        return min(cap, pol)
    if work < MIN_PARALLEL_WORK:
        return 1
    with _lock:
        free = _free.estimate()
    return max(1, min(cap, int(free + PARTLY_FREE)))


@contextlib.contextmanager
def kernel_threads(work: float):
    """Run the block's parallel kernels on ``threads_for(work)`` threads (restored after)."""
    cap = numba.get_num_threads()
    n = threads_for(work)
    if n == cap:
        yield n
        return
    numba.set_num_threads(n)
    try:
        yield n
    finally:
        numba.set_num_threads(cap)


if "SAGURI_KERNEL_THREADS" in os.environ:
    set_policy(os.environ["SAGURI_KERNEL_THREADS"])
