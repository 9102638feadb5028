"""Queries against live messages in the service skeleton, on the in-memory bus: live messages
first, a full queue refused busy at once, an expired query never computed, a query that cannot
finish in time busy, one beyond bus.max_query_s too large, a client that asks again."""

from __future__ import annotations

import threading

import pytest
from contract_samples import samples

from shared.bus.base import QueryError
from shared.bus.memory import MemoryBus
from shared.bus.service import Service, request
from shared.config import BusConfig, ServiceConfig
from shared.contract import Known, decode, encode, keys
from shared.contract import messages as m

ROBOT = "test_bot"


class Recorder(Service):
    """Logs what its handlers saw, in order."""

    name = "ordered"

    def setup(self):
        self.seen: list[str] = []
        self.subscribe(keys.features(ROBOT, "v"), m.Features, self.on_features,
                       Known(modalities={"v"}))
        self.serve(keys.plan(ROBOT), m.PlanQuery, m.PlanReply, self.on_plan,
                   cost=lambda q: (float(q.seed), "seed"))

    def on_features(self, msg, key):
        self.seen.append(f"features {msg.header.step}")

    def on_plan(self, q):
        self.seen.append(f"plan {q.seed}")
        return m.PlanReply(header=self.header(), action="look", remaining=m.Gain(0.1, 0.0))


def _service(**bus):
    svc = Recorder(ServiceConfig(bus=BusConfig(robot=ROBOT, instance="o0", **bus)), MemoryBus())
    svc.setup()
    return svc


def _plan(seed: int, timeout_s: float | None = None) -> bytes:
    q = samples()["PlanQuery"]
    q.seed, q.timeout_s = seed, timeout_s
    return encode(q)


def _ask(svc, payload: bytes, timeout: float = 5.0) -> tuple[threading.Thread, list]:
    """Query from a thread (the in-memory bus blocks its caller until the reply)."""
    out: list = []

    def ask():
        try:
            out.extend(svc.bus.query(keys.plan(ROBOT), payload, timeout))
        except QueryError as e:
            out.append(e)

    t = threading.Thread(target=ask)
    t.start()
    return t, out


def _wait_queued(svc, n: int) -> None:
    while len(svc.queries) < n:
        threading.Event().wait(0.001)


def _features(step: int) -> bytes:
    f = samples()["Features"]
    f.header.step = step
    return encode(f)


def test_live_messages_are_handled_before_queued_queries():
    svc = _service()
    askers = []
    for seed in (1, 2):
        askers.append(_ask(svc, _plan(seed)))
        _wait_queued(svc, seed)
    for step in (1, 2):
        svc.bus.publish(keys.features(ROBOT, "v"), _features(step))
    while any(t.is_alive() for t, _ in askers):
        svc.process(0.01)
    assert svc.seen == ["features 1", "features 2", "plan 1", "plan 2"]
    assert all(decode(out[0], m.PlanReply).action == "look" for _, out in askers)


def test_a_full_queue_answers_busy_at_once_without_computing():
    svc = _service(query_queue=1)
    first, _ = _ask(svc, _plan(1))
    _wait_queued(svc, 1)
    second, out = _ask(svc, _plan(2))
    second.join(5)  # answered on the bus's thread: nothing processed the queue
    assert not second.is_alive()
    err = decode(out[0], m.PlanReply).error
    assert err.code == "busy" and "1 queries are already waiting" in err.message
    assert "ordered/o0" in err.message
    while first.is_alive():
        svc.process(0.01)
    assert svc.seen == ["plan 1"]
    assert svc.queries.snapshot()["queries_busy"] == 1


def test_an_expired_query_is_dropped_uncomputed():
    svc = _service()
    asker, out = _ask(svc, _plan(1, timeout_s=0.2), timeout=0.2)
    asker.join(5)  # the client gave up while the loop did nothing
    assert isinstance(out[0], QueryError) and out[0].code == "timeout"
    svc.drain()
    assert svc.seen == []
    assert svc.queries.snapshot()["queries_expired"] == 1
    assert svc.counters["queries_ok"] == 0


def test_a_query_that_cannot_finish_in_time_is_busy_and_one_too_costly_too_large():
    svc = _service(max_query_s=2.0)
    svc.queries.finished(keys.plan(ROBOT), 1.0, 0.5)  # measured: 0.5 s per unit (seed)
    replies = []
    for seed, timeout_s in ((3, 1.0), (5, 10.0), (1, 5.0)):  # 1.5 s > 1 s; 2.5 s > 2 s; ok
        asker, out = _ask(svc, _plan(seed, timeout_s), timeout=timeout_s)
        while asker.is_alive():
            svc.process(0.01)
        replies.append(decode(out[0], m.PlanReply))
    busy, costly, ok = replies
    assert busy.error.code == "busy" and "of its 1 s timeout" in busy.error.message
    assert costly.error.code == "too_large" and costly.error.field == "seed"
    assert "2.50 s" in costly.error.message and "bus.max_query_s" in costly.error.message
    assert ok.error is None and svc.seen == ["plan 1"]


class Slow(Recorder):
    """Its plan handler holds the loop until released."""

    def setup(self):
        super().setup()
        self.started, self.release = threading.Event(), threading.Event()

    def on_plan(self, q):
        self.started.set()
        self.release.wait(5)
        return super().on_plan(q)


def test_a_stopping_service_refuses_what_is_still_queued():
    svc = Slow(ServiceConfig(bus=BusConfig(robot=ROBOT, instance="o0")), MemoryBus())
    loop = threading.Thread(target=svc.run)
    loop.start()
    while not svc.bus.alive(keys.alive(ROBOT, "ordered", "o0")):
        threading.Event().wait(0.01)
    first, first_out = _ask(svc, _plan(1))
    svc.started.wait(5)  # the loop is computing the first query
    second, second_out = _ask(svc, _plan(2))
    _wait_queued(svc, 1)
    svc.stop()
    svc.release.set()
    for t in (loop, first, second):
        t.join(5)
        assert not t.is_alive()
    assert decode(first_out[0], m.PlanReply).action == "look"
    err = decode(second_out[0], m.PlanReply).error
    assert err.code == "busy" and "stopping" in err.message
    assert svc.seen == ["plan 1"]


class CountingBus:
    """A bus whose first ``fail`` queries find nobody serving the key."""

    def __init__(self, bus, fail: int):
        self.bus, self.fail, self.tries = bus, fail, 0

    def query(self, key, payload, timeout):
        self.tries += 1
        if self.tries <= self.fail:
            raise QueryError(f"{key}: no queryable answered", "unavailable")
        self.timeout_s = decode(payload, m.PlanQuery).timeout_s
        return self.bus.query(key, payload, timeout)


def test_a_client_asks_again_while_nobody_answers_within_its_timeout():
    svc = _service()
    flaky = CountingBus(svc.bus, fail=3)
    done = threading.Event()
    worker = threading.Thread(target=lambda: [svc.process(0.01) for _ in iter(done.is_set,
                                                                             True)])
    worker.start()
    try:
        reply = request(flaky, keys.plan(ROBOT), samples()["PlanQuery"], m.PlanReply, 5.0,
                        retry=True)
    finally:
        done.set()
        worker.join()
    assert reply.action == "look" and flaky.tries == 4
    assert 3.0 < flaky.timeout_s < 5.0  # the time left after three tries, not the whole 5 s
    never = CountingBus(svc.bus, fail=10**6)
    with pytest.raises(QueryError, match=r"no queryable answered \(\d+ tries in 0.5 s\)"):
        request(never, keys.plan(ROBOT), samples()["PlanQuery"], m.PlanReply, 0.5, retry=True)
    assert never.tries >= 3
    once = CountingBus(svc.bus, fail=10**6)
    with pytest.raises(QueryError, match="no queryable answered$"):
        request(once, keys.plan(ROBOT), samples()["PlanQuery"], m.PlanReply, 5.0)
    assert once.tries == 1  # without retry: the answer at once


class BusyFirst:
    """A bus whose first ``busy`` queries are answered busy by their server."""

    def __init__(self, bus, busy: int):
        self.bus, self.busy, self.tries = bus, busy, 0

    def query(self, key, payload, timeout):
        self.tries += 1
        if self.tries <= self.busy:
            return [encode(m.PlanReply(header=m.header(ROBOT, "planner/p0"), error=m.ErrorInfo(
                code="busy", message="planner/p0 is busy: about 0.9 s of queued work ahead")))]
        return self.bus.query(key, payload, timeout)


def test_a_client_asks_a_busy_server_again_only_with_retry():
    svc = _service()
    done = threading.Event()
    worker = threading.Thread(target=lambda: [svc.process(0.01) for _ in iter(done.is_set,
                                                                             True)])
    worker.start()
    try:
        busy = BusyFirst(svc.bus, busy=2)
        reply = request(busy, keys.plan(ROBOT), samples()["PlanQuery"], m.PlanReply, 5.0,
                        retry=True)
        once = BusyFirst(svc.bus, busy=1)
        with pytest.raises(QueryError, match="busy: planner/p0 is busy") as info:
            request(once, keys.plan(ROBOT), samples()["PlanQuery"], m.PlanReply, 5.0)
    finally:
        done.set()
        worker.join()
    assert reply.action == "look" and busy.tries == 3
    assert info.value.code == "busy" and once.tries == 1
