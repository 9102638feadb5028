"""The bus through a real zenoh router on loopback: pub/sub of every message, queries and
their failures, heartbeat, liveliness, clean exit."""

from __future__ import annotations

import queue
import signal
import sys
import threading
import time

import pytest
from bus_fixtures import ROBOT, bus_config
from contract_samples import equal, samples

from shared.bus.base import QueryError
from shared.bus.service import Service, request
from shared.bus.zbus import ZenohBus
from shared.config import ServiceConfig
from shared.contract import decode, encode, keys
from shared.contract import messages as m

pytestmark = pytest.mark.integration

PUB_KEYS = {
    "RawSensing": keys.raw(ROBOT, "look"), "Features": keys.features(ROBOT, "v"),
    "BeliefMsg": keys.belief(ROBOT), "Decision": keys.decision(ROBOT),
    "EpisodeEvent": keys.episode(ROBOT), "Status": keys.status(ROBOT, "planner"),
}
QUERIES = {  # key -> (query type, reply type)
    keys.plan(ROBOT): ("PlanQuery", "PlanReply"),
    keys.posterior(ROBOT): ("PosteriorQuery", "PosteriorReply"),
    keys.model(ROBOT): ("ModelQuery", "ModelReply"),
}


class Replier(Service):
    """Serves plan/posterior/model with the sample replies; policy 'explode' raises."""

    name = "replier"

    def setup(self):
        s = samples()
        for key, (qn, rn) in QUERIES.items():
            def handler(q, rn=rn, qn=qn):
                if getattr(q, "policy", "") == "explode":
                    raise RuntimeError("boom")
                assert equal(q.header, s[qn].header) or q.header.source == "tests/p0"
                return s[rn]
            self.serve(key, m.MESSAGE_TYPES[qn], m.MESSAGE_TYPES[rn], handler)


@pytest.fixture
def replier(router):
    cfg = ServiceConfig(bus=bus_config(router, instance="replier_0", heartbeat_s=0.2))
    svc = Replier(cfg)
    thread = threading.Thread(target=svc.run, daemon=True)
    thread.start()
    with ZenohBus.open(bus_config(router)) as bus:
        deadline = time.monotonic() + 10
        while not bus.alive(keys.alive(ROBOT, "replier", "replier_0")):
            assert time.monotonic() < deadline, "replier never became ready"
            time.sleep(0.02)
        yield bus
    svc.stop()
    thread.join(10)
    assert not thread.is_alive()


def test_pubsub_every_message_type(router):
    got: queue.Queue = queue.Queue()
    with ZenohBus.open(bus_config(router)) as sub, ZenohBus.open(bus_config(router)) as pub:
        wanted = set(PUB_KEYS.values())
        sub.subscribe(keys.robot_all(ROBOT),
                      lambda k, p: got.put((k, p)) if k in wanted else None)
        assert pub.wait_matching(list(PUB_KEYS.values()), 10) == set()
        s = samples()
        for name, key in PUB_KEYS.items():
            pub.publish(key, encode(s[name]))
        received = dict(got.get(timeout=5) for _ in PUB_KEYS)
    assert set(received) == set(PUB_KEYS.values())
    for name, key in PUB_KEYS.items():
        assert equal(decode(received[key], m.MESSAGE_TYPES[name]), s[name])


def test_query_every_query_type(replier):
    s = samples()
    for key, (qn, rn) in QUERIES.items():
        reply = request(replier, key, s[qn], m.MESSAGE_TYPES[rn], timeout=5)
        assert equal(reply.model_id, s[rn].model_id) and reply.ok
        assert reply.header.source == "replier/replier_0"
        if rn == "ModelReply":
            assert equal(reply.phi, s[rn].phi)


def test_bad_queries_get_error_replies_and_service_keeps_serving(replier):
    s = samples()
    key = keys.plan(ROBOT)
    bad = [b"\xc1garbage", encode(s["PosteriorQuery"])]
    replies = [decode(replier.query(key, payload, 5)[0], m.PlanReply) for payload in bad]
    assert replies[0].error.code == "bad_request" and "msgpack" in replies[0].error.message
    assert replies[1].error.field == "type"
    q = s["PlanQuery"]
    q.policy = "explode"
    with pytest.raises(QueryError) as info:
        request(replier, key, q, m.PlanReply, timeout=5)
    assert info.value.code == "internal" and "boom" in str(info.value)
    q.policy = "greedy"
    assert request(replier, key, q, m.PlanReply, timeout=5).action == "grasp"


def test_query_with_no_queryable_fails_fast(router):
    with ZenohBus.open(bus_config(router)) as bus:
        t0 = time.monotonic()
        with pytest.raises(QueryError, match="no queryable answered") as info:
            request(bus, keys.plan("nobody_home"), samples()["PlanQuery"], m.PlanReply, 20.0)
        assert time.monotonic() - t0 < 5.0  # does not wait for the 20 s timeout
        assert info.value.code == "unavailable"
        with pytest.raises(ValueError, match="timeout"):
            bus.query(keys.plan(ROBOT), b"", 0)


def test_service_process_heartbeat_liveliness_and_clean_sigterm(router, start_process):
    events: queue.Queue = queue.Queue()
    status: queue.Queue = queue.Queue()
    with ZenohBus.open(bus_config(router)) as bus:
        bus.watch_alive(keys.alive(ROBOT, "echo"), lambda k, alive: events.put((k, alive)))
        bus.subscribe(keys.status(ROBOT, "echo"), lambda k, p: status.put(p))
        decisions: queue.Queue = queue.Queue()
        bus.subscribe(keys.decision(ROBOT), lambda k, p: decisions.put(p))
        proc = start_process([sys.executable, "-m", "tests.echo_service", "--connect", router,
                              "--set", f"bus.robot={ROBOT}", "--set", "bus.heartbeat_s=0.2",
                              "--instance", "echo_1"], "echo")
        assert events.get(timeout=15) == (keys.alive(ROBOT, "echo", "echo_1"), True)
        beat = decode(status.get(timeout=5), m.Status)
        assert (beat.service, beat.instance, beat.state) == ("echo", "echo_1", "running")
        assert beat.versions["zenoh"] == "1.10.2"
        assert bus.wait_matching([keys.features(ROBOT, "h"), keys.features(ROBOT, "v")],
                                 10) == set()
        bus.publish(keys.features(ROBOT, "h"), encode(samples()["Features"]))
        bus.publish(keys.features(ROBOT, "v"), encode(samples()["Features"]).replace(
            b"look", b"lick"))  # unknown action: rejected, counted
        d = decode(decisions.get(timeout=5), m.Decision)
        assert d.action == "look" and d.header.episode == 3 and d.header.seq == 0
        deadline = time.monotonic() + 5
        while True:
            beat = decode(status.get(timeout=5), m.Status)
            if beat.counters.get("rejected") == 1 or time.monotonic() > deadline:
                break
        assert beat.counters["rejected"] == 1 and beat.counters["sent.decision"] == 1
        proc.popen.send_signal(signal.SIGTERM)
        assert proc.popen.wait(10) == 0
        assert events.get(timeout=5) == (keys.alive(ROBOT, "echo", "echo_1"), False)
    assert "echo says hello" in proc.output() and "stopped" in proc.output()
