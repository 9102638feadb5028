"""The benchmarks' helpers: CPU burners that stop, the power-law fit, argument checks, what
a recorder kill lost against the open chunk."""

import os

import numpy as np
import pytest

from services.bench.fleet import parse_robots
from services.bench.load import check_load, cpu_load
from services.bench.model import _docs
from services.bench.scale import fit_exponent
from services.bench.scale_gibbs import _scale_corpus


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


@pytest.mark.parametrize("n", [17, 50])
def test_gibbs_scale_corpus_gives_tomotopy_the_same_tokens(n):
    X, types = _scale_corpus(n)
    docs = _docs(X)
    assert len(docs) == n == types.size
    for j in (0, n - 1):
        ours = sorted(f"{m}_{v}" for m in X for v in np.repeat(np.arange(25), X[m][j]))
        assert sorted(docs[j]) == ours and len(ours) == 4 * 50


def test_robot_counts():
    assert parse_robots("1,2,4,8") == [1, 2, 4, 8]
    for bad in ("", "0", "1,x", "65", "-2"):
        with pytest.raises(ValueError, match="--robots"):
            parse_robots(bad)


def _stream(n=20, every_s=0.01, size=1000, keys=(0,)):
    """(time published, seq, bytes, key) of a stream of n messages."""
    return [(i * every_s, i, size, keys[i % len(keys)]) for i in range(n)]


def test_recorder_kill_losses_are_checked_against_the_open_chunk():
    from services.bench.fault_recorder import losses

    sent, t_kill = _stream(), 0.195
    kept = {i: 0.002 for i in range(15)}
    x = losses(sent, 0.0, t_kill, kept, 8192, 0.2)  # 15..19: 5 KB opened 45 ms before
    assert (x["lost"], x["open_chunk"], x["in_flight"], x["holes"]) == (5, 5, 0, 0)
    assert x["open_chunk_bytes"] == 5000 and x["open_chunk_age_s"] == 0.045
    assert x["within_open_chunk"] and x["latency_ms"]["max"] == 2.0
    slow = kept | {3: 0.02}  # one message took 20 ms: the last two may still be on the way
    y = losses(sent, 0.0, t_kill, slow, 8192, 0.2)
    assert (y["open_chunk"], y["in_flight"], y["open_chunk_bytes"]) == (3, 2, 3000)
    assert x["all_lost_within_open_chunk"] and y["all_lost_within_open_chunk"]
    tight = losses(sent, 0.0, t_kill, slow, 4096, 0.2)  # 3 KB fit, all 5 KB do not
    assert tight["within_open_chunk"] and not tight["all_lost_within_open_chunk"]
    hole = {k: v for k, v in kept.items() if k != 7}
    assert losses(sent, 0.0, t_kill, hole, 8192, 0.2)["holes"] == 1
    assert not losses(sent, 0.0, t_kill, hole, 8192, 0.2)["within_open_chunk"]
    backlog = {i: 0.002 for i in range(5)}  # 15 messages behind: more than a chunk holds
    assert not losses(sent, 0.0, t_kill, backlog, 8192, 0.2)["within_open_chunk"]
    old = losses(sent, 0.0, t_kill, backlog, 65536, 0.05)  # fits, but older than flush_s
    assert old["open_chunk_age_s"] == 0.145 and not old["within_open_chunk"]
    none = losses(sent, 0.0, t_kill, {}, 65536, 0.1)  # all since it came up, none kept
    assert none["lost"] == 20 and not none["within_open_chunk"]


def test_a_loss_on_one_key_is_no_hole_when_another_key_overtook_it():
    from services.bench.fault_recorder import losses

    sent = _stream(keys=(0, 1))  # zenoh orders per key only
    kept = {i: 0.002 for i in [*range(13), 14]}
    x = losses(sent, 0.0, 0.195, kept, 8192, 0.2)
    assert (x["lost"], x["holes"], x["open_chunk"]) == (6, 0, 6) and x["within_open_chunk"]
    kept = {i: 0.002 for i in [*range(13), 14, 15]}  # 13 lost but 15 on its key kept
    assert losses(sent, 0.0, 0.195, kept, 8192, 0.2)["holes"] == 1


def test_service_kills_counts_holes_in_each_publishers_sequence():
    from services.bench.service_kills import missing_publications
    from shared.contract import encode, keys
    from shared.contract import messages as m
    from shared.recording.reader import Record

    def rec(key, source, seq, t):
        msg = m.Status(header=m.header("b", source), service="x", instance="y")
        if "/decision" in key:
            msg = m.Decision(header=m.header("b", source, 1, 1), action=None, policy="greedy",
                             gains={}, remaining=m.Gain(0.0, 0.0), n_evals=0, compute_ms=0.0)
        msg.header.seq = seq
        return Record(key, encode(msg), t, 0, seq, type(msg).__name__)

    d = keys.decision("b")
    records = [rec(d, "planner/a", 0, 1), rec(d, "planner/a", 1, 2), rec(d, "planner/b", 0, 3),
               rec(d, "planner/a", 4, 4),  # 2 and 3 lost
               rec(d, "planner/a", 0, 5), rec(d, "planner/a", 1, 6),  # restarted: no hole
               rec(keys.status("b", "x"), "x/y", 0, 7), rec(keys.status("b", "x"), "x/y", 9, 8)]
    assert missing_publications(records) == [(d, "planner/a", 4, 2)]


def test_only_the_latency_just_before_the_kill_excuses_a_loss_as_on_its_way():
    from services.bench.fault_recorder import RECENT_S, losses

    sent, t_kill = _stream(n=200), 1.995  # 10 ms apart; the last kept one is 194
    kept = {i: 0.002 for i in range(195)} | {10: 0.1}  # slow, but long before the kill
    assert sent[10][0] < t_kill - RECENT_S
    x = losses(sent, 0.0, t_kill, kept, 8192, 0.2)
    assert (x["in_flight"], x["open_chunk"]) == (0, 5)
    assert x["latency_ms"] == {"median": 2.0, "max": 100.0, "at_kill": 2.0}
    near = kept | {190: 0.1}
    assert losses(sent, 0.0, t_kill, near, 8192, 0.2)["in_flight"] == 5
