"""The agent's services on the in-memory bus (no zenoh): the whole loop in one process gives
run_episode's decisions; each service's queries and its handling of bad input."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from agent_fixtures import N_SAMPLES, agent_sets, reference_decisions

from services.nodes.features.service import FeatureService
from services.nodes.inference.service import InferenceService
from services.nodes.planner.service import PlannerService
from services.nodes.simdriver.service import SimDriver
from shared.agentconfig import AgentConfig
from shared.bus.base import QueryError
from shared.bus.memory import MemoryBus
from shared.bus.service import request
from shared.config import load_config
from shared.contract import decode, encode, keys
from shared.contract import messages as m

ROBOT = "mem_bot"


def _cfg(sets) -> AgentConfig:
    return load_config(AgentConfig, None, [f"bus.robot={ROBOT}", "bus.heartbeat_s=5", *sets])


class Running:
    def __init__(self, bus, services):
        self.bus, self.services = bus, services
        self.threads = [threading.Thread(target=s.run, daemon=True) for s in services]

    def __enter__(self):
        for t in self.threads:
            t.start()
        return self

    def __exit__(self, *exc):
        for s in self.services:
            s.stop()
        for t in self.threads:
            t.join(10)


def _decisions(bus) -> list[m.Decision]:
    return [decode(p, m.Decision) for k, p in bus.published if k == keys.decision(ROBOT)]


def _wait(pred, timeout=60.0):
    deadline = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


@pytest.fixture(scope="module")
def loop(model_dir, exp1_dir):
    objects = ("object03", "object12")
    bus = MemoryBus()
    cfg = _cfg(agent_sets(model_dir, exp1_dir, objects, seed=11))
    services = [FeatureService(cfg, bus), InferenceService(cfg, bus), PlannerService(cfg, bus),
                SimDriver(cfg, bus)]
    with Running(bus, services):
        ends = lambda: [p for k, p in bus.published if k == keys.episode(ROBOT)  # noqa: E731
                        and decode(p, m.EpisodeEvent).event == "end"]
        _wait(lambda: len(ends()) == len(objects))
        yield bus, objects, services
    bus.close()


def test_loop_equals_run_episode(loop, model_dir, exp1_dir):
    bus, objects, _ = loop
    ref = reference_decisions(model_dir, exp1_dir, objects, seed=11)
    got = _decisions(bus)
    for i, r in enumerate(ref, start=1):
        ds = [d for d in got if d.header.episode == i]
        assert [d.action for d in ds] == r["actions"] + [None]
        for d, g in zip(ds, r["gains"], strict=False):
            assert {a: x.value for a, x in d.gains.items()} == pytest.approx(g, abs=0)
        assert ds[-1].reason == r["stopped"]
        assert [d.header.step for d in ds] == list(range(1, len(ds) + 1))


def test_posterior_and_model_queries(loop):
    bus, _, services = loop
    inference = services[1]
    h = m.header(ROBOT, "test/t")
    reply = request(bus, keys.model(ROBOT), m.ModelQuery(header=h), m.ModelReply, 5)
    assert reply.model_id == inference.model_id and reply.modalities == ["v", "as", "ah", "h"]
    bag = np.zeros(25, np.int64)
    bag[3] = 40
    q = m.PosteriorQuery(header=h, observation={"v": bag}, seed=3, n_samples=50)
    post = request(bus, keys.posterior(ROBOT), q, m.PosteriorReply, 5)
    assert post.belief.particles.shape == (50, inference.params.n_categories + 1)
    assert post.belief.observed == ["v"]
    with pytest.raises(QueryError, match="model_mismatch"):
        request(bus, keys.model(ROBOT), m.ModelQuery(header=h, model_id="nope"),
                m.ModelReply, 5)


def test_plan_query_reproduces_a_live_decision(loop, exp1_dir):
    """A plan query with the episode's bags, seed and step gets the live decision."""
    bus, objects, _ = loop
    ev = [decode(p, m.EpisodeEvent) for k, p in bus.published if k == keys.episode(ROBOT)]
    start = next(e for e in ev if e.event == "start" and e.header.episode == 1)
    feats = [decode(p, m.Features) for k, p in bus.published
             if keys.parse(k).kind == "features" and decode(p, m.Features).header.episode == 1]
    live = [d for d in _decisions(bus) if d.header.episode == 1]
    obs = {f.modality: f.counts for f in feats if f.header.step < 2}
    q = m.PlanQuery(header=m.header(ROBOT, "test/t", 1, 2), observation=obs, seed=start.seed,
                    n_samples=N_SAMPLES)
    reply = request(bus, keys.plan(ROBOT), q, m.PlanReply, 10)
    assert reply.action == live[1].action
    assert {a: g.value for a, g in reply.gains.items()} == {
        a: g.value for a, g in live[1].gains.items()}
    assert reply.remaining.value == live[1].remaining.value


@pytest.mark.parametrize("mutate, field, code", [
    (lambda d: d.update(policy="smartest"), "policy", "unknown_name"),
    (lambda d: d.update(candidates=["fly"]), "candidates[0]", "unknown_name"),
    (lambda d: d.update(candidates=["look"]), "candidates[0]", "bad_request"),
    (lambda d: d.update(n_samples=10**9), "n_samples", "too_large"),
    (lambda d: d.update(seed="x"), "seed", "bad_request"),
])
def test_plan_query_errors_name_the_field(loop, mutate, field, code):
    import msgspec

    bus = loop[0]
    bag = np.ones(25, np.int64)
    q = m.PlanQuery(header=m.header(ROBOT, "test/t"), observation={"v": bag})
    raw = msgspec.msgpack.decode(encode(q))
    mutate(raw)
    payload = msgspec.msgpack.encode(raw)
    reply = decode(bus.query(keys.plan(ROBOT), payload, 5)[0], m.PlanReply)
    assert reply.error is not None and reply.error.field == field and reply.error.code == code
