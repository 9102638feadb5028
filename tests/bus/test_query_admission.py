"""The query queue's admission, deadlines and estimates (shared/bus/admission.py), on a clock
the test moves."""

import pytest

from shared.bus.admission import REPLY_MARGIN_S, Busy, QueryQueue, Waiting


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def _queue(max_queued=3, max_backlog_s=1.0):
    clock = Clock()
    return QueryQueue(max_queued, max_backlog_s, 2.0, clock=clock), clock


def test_a_full_queue_refuses_at_once_and_serves_in_arrival_order():
    q, clock = _queue(max_queued=2)
    assert q.offer(Waiting("a", None, clock.t)) is None
    assert q.offer(Waiting("b", None, clock.t)) is None
    why = q.offer(Waiting("c", None, clock.t))
    assert why is not None and "2 queries are already waiting" in why
    assert [q.take().query, q.take().query, q.take()] == ["a", "b", None]
    assert q.snapshot() == {"queries_busy": 1, "queries_waiting": 0}


def test_the_queue_refuses_beyond_its_seconds_of_work():
    q, clock = _queue(max_queued=100, max_backlog_s=1.0)
    q.finished("plan", 1.0, 0.3)  # one query measured: 0.3 s each
    for i in range(4):  # 0, 0.3, 0.6, 0.9 s ahead: admitted
        assert q.offer(Waiting(i, None, clock.t)) is None
    assert q.backlog_s() == pytest.approx(1.2)
    why = q.offer(Waiting(4, None, clock.t))
    assert why is not None and "1.20 s of queued work" in why
    assert len(q) == 4


def test_a_query_being_computed_counts_in_the_backlog():
    q, clock = _queue(max_queued=100, max_backlog_s=1.0)
    q.finished("plan", 10.0, 0.1)  # 0.01 s per unit, 0.1 s per query
    assert q.verdict("plan", 90.0, clock.t, 5.0) == "compute"  # 0.9 s estimated
    assert q.backlog_s() == pytest.approx(0.9)
    clock.t += 0.5
    assert q.backlog_s() == pytest.approx(0.4)
    q.finished("plan", 90.0, 0.9)
    assert q.backlog_s() == 0.0


def test_an_expired_query_is_dropped_and_one_that_cannot_finish_is_busy():
    q, clock = _queue()
    received = clock.t
    clock.t += 2.0 - REPLY_MARGIN_S  # its 2 s timeout is up (less the reply's margin)
    assert q.verdict("plan", 1.0, received, 2.0) == "expired"
    q.finished("plan", 1.0, 0.5)  # 0.5 s per unit
    clock.t = received + 1.0
    with pytest.raises(Busy, match=r"about 1.00 s .* 0.98 s are left of its 2 s timeout"):
        q.verdict("plan", 2.0, received, 2.0)
    assert q.verdict("plan", 1.0, received, 2.0) == "compute"
    assert q.snapshot() == {"queries_expired": 1, "queries_busy": 1, "queries_waiting": 0}


def test_estimates_follow_the_measurements_per_key():
    q, _ = _queue()
    assert q.estimate_s("plan", 5.0) is None  # nothing measured: no refusal on a guess
    q.finished("plan", 2.0, 1.0)
    q.finished("posterior", 1.0, 0.01)
    assert q.estimate_s("plan", 5.0) == pytest.approx(2.5)
    assert q.estimate_s("posterior", 5.0) == pytest.approx(0.05)
    for _ in range(50):  # the machine got twice as fast: the estimate follows
        q.finished("plan", 2.0, 0.5)
    assert q.estimate_s("plan", 5.0) == pytest.approx(1.25, rel=1e-3)


def test_a_queue_must_hold_something():
    with pytest.raises(ValueError):
        QueryQueue(0, 1.0, 1.0)
    with pytest.raises(ValueError):
        QueryQueue(4, 0.0, 1.0)


def test_a_query_its_handler_refused_ends_the_computation_but_measures_nothing():
    q, clock = _queue()
    q.finished("plan", 1.0, 0.2)
    assert q.verdict("plan", 1.0, clock.t, 5.0) == "compute"
    assert q.backlog_s() == pytest.approx(0.2)
    q.finished("plan", 1.0, None)  # refused at once: not a measure of its cost
    assert q.backlog_s() == 0.0 and q.estimate_s("plan", 1.0) == pytest.approx(0.2)


def test_while_live_messages_flow_a_pause_follows_each_query():
    q = QueryQueue(100, 10.0, 10.0, live_delay=0.1, clock=Clock())
    clock = q.clock
    for _ in range(5):  # a live message every 30 ms
        q.live()
        clock.t += 0.03
    for i in range(3):
        q.offer(Waiting(i, None, clock.t))
    assert q.take().query == 0
    q.finished("plan", 1.0, 0.03)  # 30 ms: share 2 * 0.1 * 0.03 / 0.03 = 0.2 -> 120 ms pause
    assert q.wait_s() == pytest.approx(0.12)
    assert q.take() is None
    clock.t += 0.12
    assert q.take().query == 1
    clock.t += 2.0  # no live message for 2 s: queries get the whole loop
    q.finished("plan", 1.0, 0.03)
    assert q.wait_s() == 0.0 and q.take().query == 2


def test_the_backlog_counts_the_pauses_live_messages_impose():
    q = QueryQueue(100, 10.0, 10.0, live_delay=0.1, clock=Clock())
    clock = q.clock
    q.finished("plan", 1.0, 0.03)  # 30 ms per query, no live messages yet
    for i in range(4):
        q.offer(Waiting(i, None, clock.t))
    assert q.backlog_s() == pytest.approx(4 * 0.03)
    for _ in range(5):  # a live message every 30 ms: queries may take 20 % of the time
        q.live()
        clock.t += 0.03
    assert q.backlog_s() == pytest.approx(4 * 0.03 / 0.2)
