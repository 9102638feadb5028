"""Each agent service alone on the in-memory bus: driven message by message (``process``)."""

from __future__ import annotations

import numpy as np
import pytest
from agent_fixtures import agent_sets, decide, drain, memory_service, sent

from services.nodes.features.service import FeatureService
from services.nodes.inference.service import InferenceService
from services.nodes.simdriver.service import SimDriver
from shared.bus.memory import MemoryBus
from shared.contract import encode, keys
from shared.contract import messages as m

ROBOT = "unit_bot"


def _service(cls, sets, bus):
    return memory_service(cls, ROBOT, sets, bus)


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
    drain(s)
    (f,) = sent(bus, "features", m.Features)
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
    drain(s)
    assert not sent(bus, "belief", m.BeliefMsg)
    ev = m.EpisodeEvent(header=m.header(ROBOT, "test/t", 1, 0), event="start", object_id="o",
                        seed=9, world="w", action_modality={"look": "v", "grasp": "h"},
                        initial=["look"])
    bus.publish(keys.episode(ROBOT), encode(ev))
    bus.publish(keys.features(ROBOT, "v"), encode(feat))  # a duplicate
    drain(s)
    (b,) = sent(bus, "belief", m.BeliefMsg)
    assert (b.header.episode, b.header.step, b.belief.observed) == (1, 0, ["v"])
    assert b.model_id == s.model_id


def test_inference_recognises_features_overtaken_by_later_episode_events(model_dir, exp1_dir):
    """On a replayed or congested bus the end of episode 1 and the start of episode 2 can
    arrive before episode 1's last features: those still give episode 1's belief."""
    from services.nodes.inference.service import KEEP_EPISODES

    bus = MemoryBus()
    s = _service(InferenceService, agent_sets(model_dir, exp1_dir), bus)
    am = {"look": "v", "grasp": "h"}

    def event(episode, what):
        return m.EpisodeEvent(header=m.header(ROBOT, "test/t", episode, 0), event=what,
                              object_id="o", seed=episode, world="w", action_modality=am,
                              initial=["look"])

    def features(episode, step, modality, counts):
        return m.Features(header=m.header(ROBOT, "test/t", episode, step), object_id="o",
                          action={"v": "look", "h": "grasp"}[modality], modality=modality,
                          counts=np.array(counts, np.int64))

    look = [0] * 25
    look[4] = 50
    for msg, key in ((event(1, "start"), keys.episode(ROBOT)),
                     (features(1, 0, "v", look), keys.features(ROBOT, "v")),
                     (event(1, "end"), keys.episode(ROBOT)),
                     (event(2, "start"), keys.episode(ROBOT)),
                     (features(1, 1, "h", [100, 0, 0, 0, 0]), keys.features(ROBOT, "h"))):
        bus.publish(key, encode(msg))
    drain(s)
    got = [(b.header.episode, b.header.step, b.belief.observed)
           for b in sent(bus, "belief", m.BeliefMsg)]
    assert got == [(1, 0, ["v"]), (1, 1, ["v", "h"])]
    # Beyond the kept window a late bag is counted and logged, not silently lost.
    for e in range(3, 3 + KEEP_EPISODES):
        bus.publish(keys.episode(ROBOT), encode(event(e, "start")))
    bus.publish(keys.features(ROBOT, "h"), encode(features(1, 2, "h", [100, 0, 0, 0, 0])))
    drain(s)
    assert s.counters["stale_features"] == 1
    assert len(sent(bus, "belief", m.BeliefMsg)) == 2


@pytest.fixture
def driver(model_dir, exp1_dir):
    bus = MemoryBus()
    sets = agent_sets(model_dir, exp1_dir, ("object01", "object02"))
    s = _service(SimDriver, [*sets, "episode.wait_for=[]", "episode.decision_timeout_s=0.01"],
                 bus)
    s.tick()
    return bus, s


def test_simdriver_performs_decisions_and_ends_episodes(driver):
    bus, s = driver
    raws = sent(bus, "raw", m.RawSensing)
    assert [(r.action, r.header.step) for r in raws] == [("look", 0)]
    decide(bus, s, 1, 5, "grasp")  # wrong step: stale, ignored
    decide(bus, s, 1, 1, "grasp")
    decide(bus, s, 1, 1, "grasp")  # duplicate from a second planner: ignored
    assert [(r.action, r.header.step) for r in sent(bus, "raw", m.RawSensing)][1:] == [
        ("grasp", 1)]
    assert s.counters["stale_decisions"] == 2
    decide(bus, s, 1, 2, "fly")  # not an action of the world
    ev = sent(bus, "episode", m.EpisodeEvent)
    assert [(e.event, e.header.episode, e.reason) for e in ev] == [
        ("start", 1, ""), ("end", 1, "bad_decision"), ("start", 2, "")]
    assert ev[0].label == 1 and ev[0].initial == ["look"] and ev[0].seed != ev[2].seed
    s.current.deadline = 0.0  # the decision's deadline has passed
    s.tick()  # no decision in time
    assert sent(bus, "episode", m.EpisodeEvent)[-1].reason == "timeout"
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
    drain(s)
    # Refused as bad input naming the field (no traceback), not counted as a service bug.
    assert s.counters["rejected.unknown_name"] == 1 and s.counters["handler_errors"] == 0
    assert list(s.episodes) == [1] and s.episodes[1].initial == ("v",)


def test_planner_refuses_a_one_sample_belief_and_decides_on_two(model_dir, exp1_dir):
    """A belief of one sample has no standard error: the contract refuses it before the
    planner's handler runs (counted, never raised); two samples give a decision."""
    import msgspec

    from services.nodes.planner.service import PlannerService

    bus = MemoryBus()
    s = _service(PlannerService, agent_sets(model_dir, exp1_dir), bus)
    ev = m.EpisodeEvent(header=m.header(ROBOT, "test/t", 1, 0), event="start", object_id="o",
                        seed=9, world="w", initial=["look"])
    bus.publish(keys.episode(ROBOT), encode(ev))
    width = s.params.n_categories + 1
    two = m.BeliefMsg(header=m.header(ROBOT, "test/t", 1, 0), model_id=s.model_id,
                      belief=m.BeliefState(observed=["v"], posterior=np.full(width, 1 / width),
                                           particles=np.full((2, width), 1 / width)))
    one = msgspec.msgpack.decode(encode(two))
    particles = one["belief"]["particles"]
    particles["shape"], particles["data"] = [1, width], particles["data"][:width * 8]
    bus.publish(keys.belief(ROBOT), msgspec.msgpack.encode(one))
    drain(s)
    assert s.counters["rejected"] == 1 and s.counters["handler_errors"] == 0
    assert not sent(bus, "decision", m.Decision)
    bus.publish(keys.belief(ROBOT), encode(two))
    drain(s)
    (d,) = sent(bus, "decision", m.Decision)
    assert d.header.episode == 1 and d.action in {"grasp", "hit", "shake"}
    assert all(g.stderr >= 0 for g in d.gains.values()) and s.counters["handler_errors"] == 0
