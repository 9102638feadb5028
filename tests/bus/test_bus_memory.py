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


NESTED = b"\x81\xa1a" * 10000 + b"\xc0"  # 30 KB of maps in maps: a RecursionError once


class Fragile(Service):
    """A subscription, a query and a tick that each fail in their own way."""

    name = "fragile"

    def setup(self):
        self.got: list = []
        self.subscribe(keys.features(ROBOT, "*"), m.Features, self.on_features)
        self.serve(keys.plan(ROBOT), m.PlanQuery, m.PlanReply, self.on_plan)
        self.ticks = 0

    def on_features(self, msg, key):
        if msg.modality == "h":
            raise ZeroDivisionError("a handler bug")
        self.got.append(msg.modality)

    def on_plan(self, q):
        return m.PlanReply(header=self.header(), action="look", remaining=m.Gain(0.1, 0.0))

    def tick(self):
        self.ticks += 1
        if self.ticks == 1:
            raise KeyError("a tick bug")


def test_no_payload_or_handler_bug_ends_the_loop_and_each_fault_is_counted(caplog):
    bus = MemoryBus()
    svc = Fragile(_cfg(max_payload_kb={"features": 1}), bus)
    svc.setup()
    good = samples()["Features"]
    other_robot = samples()["Features"]
    other_robot.header.robot = "elsewhere"
    h = samples()["Features"]
    h.modality = "h"
    for payload in (NESTED, b"\xc1", b"\xdd\xff\xff\xff\xff", bytes(2048), encode(other_robot),
                    encode(h), encode(good)):
        bus.publish(keys.features(ROBOT, "v"), payload)
    with caplog.at_level("WARNING", "saguri.service"):
        svc.drain()
        svc._tick()
        svc._tick()
    assert svc.got == ["v"] and svc.ticks == 2  # the valid message still went through
    c = svc.counters
    assert (c["rejected"], c["rejected.too_large"], c["rejected.bad_request"],
            c["rejected.wrong_robot"]) == (5, 2, 2, 1)
    assert c["handler_errors.ZeroDivisionError"] == 1 and c["tick_errors.KeyError"] == 1
    replies: list = []
    asking = threading.Thread(target=lambda: replies.extend(
        bus.query(keys.plan(ROBOT), payload, 5)[0]
        for payload in (NESTED, encode(samples()["PlanQuery"]))))
    asking.start()
    while asking.is_alive():
        svc.process(0.01)
    assert decode(replies[0], m.PlanReply).error.code == "too_large"
    assert decode(replies[1], m.PlanReply).action == "look"


def test_the_same_fault_is_logged_once_per_interval(caplog):
    bus = MemoryBus()
    svc = Fragile(_cfg(), bus)
    svc.setup()
    with caplog.at_level("WARNING", "saguri.service"):
        for _ in range(50):
            bus.publish(keys.features(ROBOT, "v"), NESTED)
            bus.publish(keys.features(ROBOT, "as"), b"\xc1")
        svc.drain()
    assert svc.counters["rejected"] == 100
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 2, lines  # one per (key, reason)
    assert "nests deeper than 16" in lines[0] and keys.features(ROBOT, "v") in lines[0]
    assert "Traceback" not in caplog.text


def test_a_reply_naming_another_robot_is_refused():
    bus = MemoryBus()

    def answer(q):
        r = samples()["PlanReply"]
        r.header.robot = "elsewhere"
        q.reply(encode(r))
        q.drop()

    bus.serve(keys.plan(ROBOT), answer)
    with pytest.raises(QueryError, match="wrong_robot|names robot 'elsewhere'") as info:
        request(bus, keys.plan(ROBOT), samples()["PlanQuery"], m.PlanReply, 1)
    assert info.value.code == "bad_reply" and info.value.field == "header.robot"


def test_an_unknown_payload_limit_kind_is_a_config_error():
    from shared.config import ConfigError

    with pytest.raises(ConfigError, match="bus.max_payload_kb.rwa"):
        Fragile(_cfg(max_payload_kb={"rwa": 10}), MemoryBus())
    with pytest.raises(ConfigError, match="bus.max_payload_kb.raw: must be a positive"):
        Fragile(_cfg(max_payload_kb={"raw": 0}), MemoryBus())
