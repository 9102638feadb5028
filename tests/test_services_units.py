"""Each agent service alone on the in-memory bus: driven message by message (``process``)."""

from __future__ import annotations

import numpy as np
import pytest
from agent_fixtures import agent_sets

from services.features.service import FeatureService
from services.inference.service import InferenceService
from services.simdriver.service import SimDriver
from shared.agentconfig import AgentConfig
from shared.bus.memory import MemoryBus
from shared.config import load_config
from shared.contract import decode, encode, keys
from shared.contract import messages as m

ROBOT = "unit_bot"


def _service(cls, sets, bus):
    cfg = load_config(AgentConfig, None, [f"bus.robot={ROBOT}", *sets])
    s = cls(cfg, bus)
    s.setup()
    return s


def _drain(s) -> None:
    while s.process():
        pass


def _sent(bus, kind: str, cls):
    return [decode(p, cls) for k, p in bus.published if keys.parse(k).kind == kind]


def test_features_pass_counts_and_reject_unextractable(model_dir, exp1_dir):
    bus = MemoryBus()
    s = _service(FeatureService, agent_sets(model_dir, exp1_dir), bus)
    h = m.header(ROBOT, "test/t", 3, 1)
    good = m.RawSensing(header=h, object_id="o", action="grasp", modality="h", duration_s=1.0,
                        data={"counts": np.array([1, 0, 2, 0, 5])})
    bad = m.RawSensing(header=h, object_id="o", action="look", modality="v", duration_s=1.0,
                       data={"images": np.zeros((1, 8, 8, 3), np.uint8)})
    for raw in (good, bad):
        bus.publish(keys.raw(ROBOT, raw.action), encode(raw))
    _drain(s)
    (f,) = _sent(bus, "features", m.Features)
    assert (f.header.episode, f.header.step, f.modality) == (3, 1, "h")
    assert f.counts.tolist() == [1, 0, 2, 0, 5]
    assert s.counters["extract_errors"] == 1


def test_inference_waits_for_start_and_ignores_duplicates(model_dir, exp1_dir):
    bus = MemoryBus()
    s = _service(InferenceService, agent_sets(model_dir, exp1_dir), bus)
    bag = np.zeros(25, np.int64)
    bag[4] = 50
    feat = m.Features(header=m.header(ROBOT, "test/t", 1, 0), object_id="o", action="look",
                      modality="v", counts=bag)
    bus.publish(keys.features(ROBOT, "v"), encode(feat))  # before its episode's start
    _drain(s)
    assert not _sent(bus, "belief", m.BeliefMsg)
    ev = m.EpisodeEvent(header=m.header(ROBOT, "test/t", 1, 0), event="start", object_id="o",
                        seed=9, world="w", action_modality={"look": "v", "grasp": "h"},
                        initial=["look"])
    bus.publish(keys.episode(ROBOT), encode(ev))
    bus.publish(keys.features(ROBOT, "v"), encode(feat))  # a duplicate
    _drain(s)
    (b,) = _sent(bus, "belief", m.BeliefMsg)
    assert (b.header.episode, b.header.step, b.belief.observed) == (1, 0, ["v"])
    assert b.model_id == s.model_id


@pytest.fixture
def driver(model_dir, exp1_dir):
    bus = MemoryBus()
    sets = agent_sets(model_dir, exp1_dir, ("object01", "object02"))
    s = _service(SimDriver, [*sets, "episode.wait_for=[]", "episode.decision_timeout_s=0.01"],
                 bus)
    s.tick()
    return bus, s


def _decide(bus, s, episode, step, action):
    bus.publish(keys.decision(ROBOT), encode(m.Decision(
        header=m.header(ROBOT, "planner/x", episode, step), action=action, policy="greedy",
        gains={}, remaining=m.Gain(0.0, 0.0), n_evals=0, compute_ms=0.0)))
    _drain(s)


def test_simdriver_performs_decisions_and_ends_episodes(driver):
    bus, s = driver
    raws = _sent(bus, "raw", m.RawSensing)
    assert [(r.action, r.header.step) for r in raws] == [("look", 0)]
    _decide(bus, s, 1, 5, "grasp")  # wrong step: stale, ignored
    _decide(bus, s, 1, 1, "grasp")
    _decide(bus, s, 1, 1, "grasp")  # duplicate from a second planner: ignored
    assert [(r.action, r.header.step) for r in _sent(bus, "raw", m.RawSensing)][1:] == [
        ("grasp", 1)]
    assert s.counters["stale_decisions"] == 2
    _decide(bus, s, 1, 2, "fly")  # not an action of the world
    ev = _sent(bus, "episode", m.EpisodeEvent)
    assert [(e.event, e.header.episode, e.reason) for e in ev] == [
        ("start", 1, ""), ("end", 1, "bad_decision"), ("start", 2, "")]
    assert ev[0].label == 1 and ev[0].initial == ["look"] and ev[0].seed != ev[2].seed
    import time

    time.sleep(0.02)
    s.tick()  # no decision in time
    assert _sent(bus, "episode", m.EpisodeEvent)[-1].reason == "timeout"
    assert s.done


def test_inference_rejects_an_unknown_initial_action_and_keeps_its_episode(model_dir,
                                                                          exp1_dir):
    bus = MemoryBus()
    s = _service(InferenceService, agent_sets(model_dir, exp1_dir), bus)
    ev = m.EpisodeEvent(header=m.header(ROBOT, "test/t", 1, 0), event="start", object_id="o",
                        seed=9, world="w", initial=["look"])
    bad = m.EpisodeEvent(header=m.header(ROBOT, "test/t", 2, 0), event="start", object_id="o",
                         seed=9, world="w", initial=["sniff"])
    bus.publish(keys.episode(ROBOT), encode(ev))
    bus.publish(keys.episode(ROBOT), encode(bad))
    _drain(s)
    assert s.counters["handler_errors"] == 1
    assert list(s.episodes) == [1] and s.episodes[1].initial == ("v",)
