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


class Tap(Service):
    """Uses the public hooks: a raw subscription and an owned declaration."""

    name = "tap"

    def setup(self):
        self.seen: list[tuple[str, bytes, int]] = []
        self.subscribe_raw(keys.robot_all(ROBOT), lambda k, p, t: self.seen.append((k, p, t)))
        self.alive: list[tuple[str, bool]] = []
        self.own(self.bus.watch_alive(keys.alive(ROBOT, "**"),
                                      lambda k, a: self.alive.append((k, a))))


def test_raw_subscription_gets_bytes_in_receive_order_and_owned_handles_are_released():
    bus = MemoryBus()
    svc = Tap(_cfg(), bus, inbox_size=3)
    svc.setup()
    sent = [(keys.features(ROBOT, "v"), b"\xc1 not msgpack"), (keys.episode(ROBOT), b"x"),
            (keys.belief(ROBOT), b"y"), (keys.decision(ROBOT), b"z")]
    for key, payload in sent:
        bus.publish(key, payload)
    assert svc.seen == [] and svc.counters["inbox_overflow"] == 1  # queued, not handled
    assert svc.drain() == 3
    assert [(k, p) for k, p, _ in svc.seen] == sent[:3]  # undecoded, in order
    stamps = [t for _, _, t in svc.seen]
    assert stamps == sorted(stamps) and stamps[0] > 0
    bus.token(keys.alive(ROBOT, "x", "y"))
    assert svc.alive == [(keys.alive(ROBOT, "x", "y"), True)]


def test_owned_declarations_are_released_when_the_service_stops():
    bus = MemoryBus()
    svc = Tap(_cfg(), bus)
    t = threading.Thread(target=svc.run)
    t.start()
    try:
        while not bus.alive(keys.alive(ROBOT, "tap", "d0")):
            threading.Event().wait(0.01)
    finally:
        svc.stop()
        t.join(5)
    n, queued = len(svc.alive), svc.inbox.qsize()
    bus.token(keys.alive(ROBOT, "x", "y"))
    bus.publish(keys.episode(ROBOT), b"late")
    assert len(svc.alive) == n and svc.inbox.qsize() == queued
    assert (bus._subs, bus._watchers) == ([], [])


def test_early_messages_are_held_until_their_episode_starts_and_stay_bounded():
    from shared.bus.early import EarlyMessages

    early = EarlyMessages(max_episodes=2, max_per_episode=2)
    started = {3: "episode 3"}
    assert not early.is_early(2, started) and early.is_early(4, started)
    assert early.is_early(1, {})
    assert early.hold(4, "a") and early.hold(4, "b") and not early.hold(4, "c")
    assert early.hold(6, "x")
    assert not early.hold(9, "far")  # full: the farthest episode is refused
    assert early.hold(5, "n")  # a nearer one evicts the farthest held (6)
    assert len(early) == 3
    assert early.release(5) == ["n"]  # and drops what is older (4)
    assert len(early) == 0 and early.release(4) == []
