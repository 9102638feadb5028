"""The benchmarks' helpers: CPU burners that stop, the power-law fit, argument checks."""

import os

import numpy as np
import pytest

from services.bench.fleet import parse_robots
from services.bench.load import check_load, cpu_load
from services.bench.scale import fit_exponent


def _alive(pid):
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def test_cpu_load_runs_n_burners_and_stops_them():
    with cpu_load(2) as procs:
        pids = [p.pid for p in procs]
        assert len(pids) == 2 and all(_alive(pid) for pid in pids)
        assert all(p.poll() is None for p in procs)
    assert not any(_alive(pid) for pid in pids)
    assert all(p.returncode is not None for p in procs)


def test_cpu_load_stops_its_burners_when_the_block_fails():
    with pytest.raises(RuntimeError), cpu_load(1) as procs:
        raise RuntimeError("measurement failed")
    assert procs[0].returncode is not None and not _alive(procs[0].pid)


@pytest.mark.parametrize("n", [-1, 257, 1.5, "2", True])
def test_bad_load_is_refused(n):
    with pytest.raises(ValueError, match="--load"):
        check_load(n)


def test_zero_load_starts_nothing():
    with cpu_load(0) as procs:
        assert procs == [] and os.getpid()


@pytest.mark.parametrize("b", [0.0, 1.0, 2.0, 0.5])
def test_fit_exponent_recovers_a_power_law(b):
    x = np.array([100, 200, 500, 1000, 5000])
    assert fit_exponent(x, 3.0 * x ** b) == pytest.approx(b, abs=1e-9)


def test_robot_counts():
    assert parse_robots("1,2,4,8") == [1, 2, 4, 8]
    for bad in ("", "0", "1,x", "65", "-2"):
        with pytest.raises(ValueError, match="--robots"):
            parse_robots(bad)
