"""The kernel-thread policy: free cores from the machine's busy time minus this process's own,
one thread for small work, the caller's numba thread count as the cap."""

import numba
import pytest

from shared.model import cores


class Clocks:
    def __init__(self):
        self.wall, self.busy, self.own = 0.0, 0.0, 0.0

    def advance(self, dt, busy_cores, own_cores):
        self.wall += dt
        self.busy += dt * busy_cores
        self.own += dt * own_cores


def _monitor(clocks, n_cpus=4):
    return cores.FreeCores(0.1, n_cpus, lambda: clocks.busy, lambda: clocks.own,
                           lambda: clocks.wall)


@pytest.mark.parametrize("busy, own, free", [(0.0, 0.0, 4.0), (3.0, 1.0, 2.0), (4.0, 2.0, 2.0),
                                             (4.0, 0.0, 0.0), (2.5, 0.5, 2.0)])
def test_free_cores_are_the_cores_other_processes_leave(busy, own, free):
    c = Clocks()
    mon = _monitor(c)
    c.advance(0.2, busy, own)
    assert mon.estimate() == pytest.approx(free)


def test_the_estimate_is_kept_within_a_window_then_renewed():
    c = Clocks()
    mon = _monitor(c)
    c.advance(0.2, 4.0, 0.0)
    assert mon.estimate() == pytest.approx(0.0)
    c.advance(0.05, 0.0, 0.0)  # inside the window: the last estimate stands
    assert mon.estimate() == pytest.approx(0.0)
    c.advance(0.2, 1.0, 0.0)
    assert mon.estimate() == pytest.approx(4 - (0.05 * 0 + 0.2 * 1.0) / 0.25)


def test_no_proc_stat_means_all_cores():
    mon = cores.FreeCores(0.1, 3, lambda: None)
    assert mon.estimate() == 3.0


@pytest.mark.parametrize("value, parsed", [("auto", "auto"), (" ALL ", "all"), ("3", 3), (2, 2)])
def test_policy_values(value, parsed):
    assert cores.parse_policy(value) == parsed


@pytest.mark.parametrize("value", ["", "0", "-1", "many", 0, 1.5, True, None])
def test_bad_policy_values_are_refused_by_name(value):
    with pytest.raises(ValueError, match="kernel thread policy"):
        cores.parse_policy(value)


def test_small_work_runs_on_one_thread_and_the_cap_holds(monkeypatch):
    before_policy, before_threads = cores.policy(), numba.get_num_threads()
    monkeypatch.setattr(cores, "_free", cores.FreeCores(0.1, 64, lambda: None))  # all free
    try:
        cores.set_policy("auto")
        assert cores.threads_for(cores.MIN_PARALLEL_WORK / 2) == 1
        assert cores.threads_for(cores.MIN_PARALLEL_WORK * 2) == before_threads
        numba.set_num_threads(1)
        assert cores.threads_for(cores.MIN_PARALLEL_WORK * 2) == 1
        cores.set_policy("all")
        assert cores.threads_for(1) == 1
        numba.set_num_threads(before_threads)
        assert cores.threads_for(1) == before_threads
    finally:
        numba.set_num_threads(before_threads)
        cores.set_policy(before_policy)


def test_busy_cores_are_left_alone(monkeypatch):
    c = Clocks()
    monkeypatch.setattr(cores, "_free", _monitor(c, numba.config.NUMBA_NUM_THREADS))
    before = cores.set_policy("auto")
    try:
        c.advance(0.2, numba.config.NUMBA_NUM_THREADS, 0.0)  # other processes hold every core
        with cores.kernel_threads(cores.MIN_PARALLEL_WORK * 10) as n:
            assert n == 1 and numba.get_num_threads() == 1
        assert numba.get_num_threads() == numba.config.NUMBA_NUM_THREADS
    finally:
        cores.set_policy(before)


@pytest.mark.parametrize("others, threads", [(0.0, 2), (0.3, 2), (0.45, 2), (0.6, 1), (1.0, 1),
                                             (2.0, 1)])
def test_a_core_others_use_less_than_half_of_counts_as_free(monkeypatch, others, threads):
    c = Clocks()
    monkeypatch.setattr(cores, "_free", _monitor(c, 2))
    before_policy, before_threads = cores.set_policy("auto"), numba.get_num_threads()
    try:
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        c.advance(0.2, others + 0.5, 0.5)  # this process's own half core is not "others"
        assert cores.threads_for(cores.MIN_PARALLEL_WORK * 10) == min(
            threads, numba.get_num_threads())
    finally:
        numba.set_num_threads(before_threads)
        cores.set_policy(before_policy)
