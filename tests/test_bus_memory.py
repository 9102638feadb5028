"""The service skeleton on the in-memory bus (fast unit tests of services' wiring)."""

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


class Doubler(Service):
    name = "doubler"

    def setup(self):
        self.subscribe(keys.features(ROBOT, "v"), m.Features, self.on_features,
                       Known(modalities={"v"}))
        self.serve(keys.plan(ROBOT), m.PlanQuery, m.PlanReply, self.on_plan)

    def on_features(self, msg, key):
        msg.counts = msg.counts * 2
        self.publish(keys.features(ROBOT, "doubled"), msg)

    def on_plan(self, q):
        if q.policy == "explode":
            raise RuntimeError("boom")
        return m.PlanReply(header=self.header(), action="look", remaining=m.Gain(0.1, 0.0))


def _cfg(**kw):
    return ServiceConfig(bus=BusConfig(robot=ROBOT, instance="d0", **kw))


def test_messages_are_handled_on_the_loop_not_in_the_callback():
    bus = MemoryBus()
    svc = Doubler(_cfg(), bus)
    svc.setup()
    f = samples()["Features"]
    bus.publish(keys.features(ROBOT, "v"), encode(f))
    assert len(bus.published) == 1  # only enqueued so far
    assert svc.process() is True
    key, payload = bus.published[-1]
    assert key == keys.features(ROBOT, "doubled")
    assert decode(payload, m.Features).counts.tolist() == [0, 6, 2, 0]
    assert decode(payload, m.Features).header.seq == 0
    f.modality = "h"  # unknown to this service
    bus.publish(keys.features(ROBOT, "v"), encode(f))
    svc.process()
    assert svc.counters["rejected"] == 1 and svc.counters["sent.features"] == 1


def test_bounded_inbox_counts_overflow_instead_of_blocking():
    bus = MemoryBus()
    svc = Doubler(_cfg(queue_size=2), bus)
    svc.setup()
    for _ in range(5):
        bus.publish(keys.features(ROBOT, "v"), encode(samples()["Features"]))
    assert svc.counters["inbox_overflow"] == 3 and svc.inbox.qsize() == 2


def test_run_loop_queries_token_and_stop():
    bus = MemoryBus()
    svc = Doubler(_cfg(heartbeat_s=0.05), bus)
    t = threading.Thread(target=svc.run)
    t.start()
    try:
        deadline = threading.Event()
        while not bus.alive(keys.alive(ROBOT, "doubler", "d0")):
            deadline.wait(0.01)
        q = samples()["PlanQuery"]
        assert request(bus, keys.plan(ROBOT), q, m.PlanReply, 2).action == "look"
        q.policy = "explode"
        with pytest.raises(QueryError, match="internal"):
            request(bus, keys.plan(ROBOT), q, m.PlanReply, 2)
        with pytest.raises(QueryError, match="no queryable"):
            request(bus, keys.posterior(ROBOT), samples()["PosteriorQuery"], m.PosteriorReply, 2)
    finally:
        svc.stop()
        t.join(5)
    assert not t.is_alive()
    assert bus.alive(keys.alive(ROBOT, "**")) == []
    beats = [decode(p, m.Status) for k, p in bus.published if k == keys.status(ROBOT, "doubler")]
    assert beats[-1].state == "stopping" and beats[-1].counters["queries_ok"] == 1
    assert [b.header.seq for b in beats] == list(range(len(beats)))
