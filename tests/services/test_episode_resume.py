"""Episodes that survive a service's restart, service by service on the in-memory bus: the sim
driver notices a service leave and come back (liveliness) and re-sends the episode; inference
and the planner take the re-sent messages idempotently and resume where the episode was; an
episode no decision ended is marked abnormal."""

from __future__ import annotations

import numpy as np
import pytest
from agent_fixtures import agent_sets, decide, decision, drain, memory_service, sent

from services.nodes.inference.service import InferenceService
from services.nodes.planner.service import PlannerService
from services.nodes.simdriver.service import SimDriver
from services.nodes.simdriver.watch import ServiceWatch
from shared.bus.memory import MemoryBus
from shared.contract import ContractError, encode, keys
from shared.contract import messages as m

ROBOT = "resume_bot"
AM = {"look": "v", "grasp": "h", "hit": "ah", "shake": "as"}


def _service(cls, sets, bus):
    return memory_service(cls, ROBOT, sets, bus)


def test_watch_reports_a_service_that_left_and_came_back():
    w = ServiceWatch(["features", "inference", "observer"])
    inf = keys.alive(ROBOT, "inference", "i1")
    for k in (keys.alive(ROBOT, "features", "f1"), inf, keys.alive(ROBOT, "observer", "o")):
        w.on_alive(k, True)
    assert w.update() == {"features", "inference"} and w.ready()
    w.synced()
    assert w.update() == set()
    w.on_alive(inf, False)
    assert w.update() == set() and not w.ready() and w.missing() == ["inference"]
    w.on_alive(inf, True)  # the same instance name again: a restart
    assert w.update() == {"inference"} and w.ready()
    w.synced()
    w.on_alive(keys.alive(ROBOT, "inference", "i2"), True)  # a second instance joins
    w.on_alive(keys.alive(ROBOT, "observer", "o2"), True)  # not a service with state
    assert w.update() == {"inference"}


@pytest.fixture
def driver(model_dir, exp1_dir):
    bus = MemoryBus()
    sets = agent_sets(model_dir, exp1_dir, ("object01", "object02"))
    s = _service(SimDriver, [*sets, 'episode.wait_for=["features","inference","planner"]'],
                 bus)
    tokens = {name: bus.token(keys.alive(ROBOT, name, name))
              for name in ("features", "inference", "planner")}
    s.tick()
    return bus, s, tokens


def test_driver_resends_the_episode_to_a_service_that_came_back(driver):
    bus, s, tokens = driver
    decide(bus, s, 1, 1, "grasp")
    n_raw = len(sent(bus, "raw", m.RawSensing))
    tokens["inference"].undeclare()
    s.tick()
    assert len(sent(bus, "episode", m.EpisodeEvent)) == 1  # only the start: it waits
    tokens["inference"] = bus.token(keys.alive(ROBOT, "inference", "inference"))
    s.tick()
    events = sent(bus, "episode", m.EpisodeEvent)
    assert [(e.event, e.header.episode, e.header.step) for e in events] == [
        ("start", 1, 0), ("resume", 1, 1)]
    resume = events[1]
    assert resume.performed == ["grasp"] and resume.seed == events[0].seed
    assert resume.initial == ["look"] and resume.action_modality == events[0].action_modality
    again = [(r.action, r.header.step, r.header.episode)
             for r in sent(bus, "raw", m.RawSensing)[n_raw:]]
    assert again == [("look", 0, 1), ("grasp", 1, 1)]
    first = sent(bus, "raw", m.RawSensing)[:n_raw]
    assert all(np.array_equal(a.data["counts"], b.data["counts"])
               for a, b in zip(first, sent(bus, "raw", m.RawSensing)[n_raw:], strict=True))
    s.tick()  # nothing new: no second resume
    assert len(sent(bus, "episode", m.EpisodeEvent)) == 2
    s.current.retry_at = 0.0  # no decision followed the resume in its time: again
    s.tick()
    assert [e.event for e in sent(bus, "episode", m.EpisodeEvent)] == ["start", "resume",
                                                                         "resume"]
    assert len(sent(bus, "raw", m.RawSensing)) == n_raw + 4
    decide(bus, s, 1, 2, "hit")  # a decision: no more resumes
    assert s.current.retry_at is None and s.current.performed == {"look", "grasp", "hit"}
    n_raw = len(sent(bus, "raw", m.RawSensing))
    # The planner alone back: the episode state, no observations re-sent.
    tokens["planner"].undeclare()
    s.tick()
    tokens["planner"] = bus.token(keys.alive(ROBOT, "planner", "planner"))
    s.tick()
    resume = sent(bus, "episode", m.EpisodeEvent)[-1]
    assert (resume.event, resume.header.step, resume.performed) == ("resume", 2,
                                                                     ["grasp", "hit"])
    assert len(sent(bus, "raw", m.RawSensing)) == n_raw
    decide(bus, s, 1, 3, None)  # the resumed episode ends by its decision: normal
    end = [e for e in sent(bus, "episode", m.EpisodeEvent) if e.event == "end"][0]
    assert (end.reason, end.abnormal, end.unobserved) == ("stop", "", [])
    assert s.counters["resumes"] == 3 and s.counters["abnormal_episodes"] == 0


def test_driver_marks_an_episode_that_timed_out_as_abnormal(driver):
    bus, s, _ = driver
    decide(bus, s, 1, 1, "grasp")
    s.current.deadline = 0.0  # no decision in time
    s.tick()
    end = [e for e in sent(bus, "episode", m.EpisodeEvent) if e.event == "end"][0]
    assert (end.reason, end.abnormal, end.unobserved, end.header.step) == (
        "timeout", "timeout", ["grasp"], 1)
    decide(bus, s, 2, 1, "fly")  # not an action of the world
    end2 = [e for e in sent(bus, "episode", m.EpisodeEvent) if e.event == "end"][1]
    assert (end2.header.episode, end2.abnormal, end2.unobserved) == (2, "bad_decision", [])
    assert s.counters["abnormal_episodes"] == 2


def test_driver_stopped_inside_an_episode_ends_it_interrupted(driver):
    bus, s, _ = driver
    s.teardown()
    end = sent(bus, "episode", m.EpisodeEvent)[-1]
    assert (end.event, end.abnormal, end.unobserved) == ("end", "interrupted", ["look"])
    assert [e.event for e in sent(bus, "episode", m.EpisodeEvent)] == ["start", "end"]


def _event(what, step=0, performed=()):
    return m.EpisodeEvent(header=m.header(ROBOT, "simdriver/x", 1, step), event=what,
                          object_id="o", seed=9, world="w", action_modality=AM,
                          initial=["look"], performed=list(performed))


def _features(step, action, counts):
    return m.Features(header=m.header(ROBOT, "features/x", 1, step), object_id="o",
                      action=action, modality=AM[action], counts=np.array(counts, np.int64))


def _bags(params):
    rng = np.random.default_rng(3)
    return {a: rng.integers(0, 4, params.phi[params.modalities.index(mod)].shape[1])
            for a, mod in AM.items()}


def test_inference_resumes_once_without_double_counting(model_dir, exp1_dir):
    """A restarted inference joins at the resume of step 2 and gets every bag again (twice
    for one): one belief, for step 2, equal to the uninterrupted inference's."""
    ref_bus, bus = MemoryBus(), MemoryBus()
    ref = _service(InferenceService, agent_sets(model_dir, exp1_dir), ref_bus)
    bags = _bags(ref.params)
    steps = [(0, "look"), (1, "grasp"), (2, "hit")]
    ref_bus.publish(keys.episode(ROBOT), encode(_event("start")))
    for step, a in steps:
        ref_bus.publish(keys.features(ROBOT, AM[a]), encode(_features(step, a, bags[a])))
    drain(ref)
    expected = sent(ref_bus, "belief", m.BeliefMsg)
    assert [b.header.step for b in expected] == [0, 1, 2]

    new = _service(InferenceService, agent_sets(model_dir, exp1_dir), bus)
    bus.publish(keys.episode(ROBOT), encode(_event("resume", 2, ["grasp", "hit"])))
    for i, (step, a) in enumerate([*steps, (1, "grasp")]):
        bus.publish(keys.features(ROBOT, AM[a]), encode(_features(step, a, bags[a])))
        drain(new)
        if i < 2:
            assert not sent(bus, "belief", m.BeliefMsg)  # catching up: steps 0, 1 not alone
    (b,) = sent(bus, "belief", m.BeliefMsg)
    assert b.header.step == 2 and b.belief.observed == expected[2].belief.observed
    assert np.array_equal(b.belief.posterior, expected[2].belief.posterior)
    assert new.episodes[1].observation.keys() == {"v", "h", "ah"}

    # A resume for a service that is not inference: the kept belief again, the bags stay.
    ref_bus.publish(keys.episode(ROBOT), encode(_event("resume", 2, ["grasp", "hit"])))
    ref_bus.publish(keys.episode(ROBOT), encode(_event("start")))  # a repeated start
    drain(ref)
    again = sent(ref_bus, "belief", m.BeliefMsg)[3:]
    assert [x.header.step for x in again] == [2]
    assert np.array_equal(again[0].belief.posterior, expected[2].belief.posterior)
    assert ref.episodes[1].recognised == 2 and len(ref.episodes[1].observation) == 3


def test_planner_joining_at_a_resume_decides_as_the_uninterrupted_one(model_dir, exp1_dir):
    """A restarted planner gets the resume of step 1 (grasp performed) and the belief of step
    1: its decision for step 2 equals the one of a planner that saw the whole episode."""
    inf_bus = MemoryBus()
    inf = _service(InferenceService, agent_sets(model_dir, exp1_dir), inf_bus)
    bags = _bags(inf.params)
    inf_bus.publish(keys.episode(ROBOT), encode(_event("start")))
    for step, a in [(0, "look"), (1, "grasp")]:
        inf_bus.publish(keys.features(ROBOT, AM[a]), encode(_features(step, a, bags[a])))
    drain(inf)
    b0, b1 = sent(inf_bus, "belief", m.BeliefMsg)

    ref_bus, bus = MemoryBus(), MemoryBus()
    ref = _service(PlannerService, agent_sets(model_dir, exp1_dir), ref_bus)
    for msg, key in ((_event("start"), keys.episode(ROBOT)), (b0, keys.belief(ROBOT))):
        ref_bus.publish(key, encode(msg))
    drain(ref)
    (d1,) = sent(ref_bus, "decision", m.Decision)
    assert d1.action == "grasp", "the test's bags make grasp the first choice"
    # A resume still at step 0: the sim driver never got d1, which is sent again.
    ref_bus.publish(keys.episode(ROBOT), encode(_event("resume", 0)))
    drain(ref)
    (_, d1_again) = sent(ref_bus, "decision", m.Decision)
    assert (d1_again.header.step, d1_again.action) == (1, "grasp")
    assert d1_again.gains == d1.gains and ref.counters["decisions_resent"] == 1
    ref_bus.publish(keys.belief(ROBOT), encode(b1))
    drain(ref)
    d2 = sent(ref_bus, "decision", m.Decision)[2]

    new = _service(PlannerService, agent_sets(model_dir, exp1_dir), bus)
    for msg, key in ((_event("resume", 1, ["grasp"]), keys.episode(ROBOT)),
                     (b0, keys.belief(ROBOT)), (b1, keys.belief(ROBOT)),
                     (_event("resume", 1, ["grasp"]), keys.episode(ROBOT)),
                     (b1, keys.belief(ROBOT))):
        bus.publish(key, encode(msg))
    drain(new)
    # b0 is stale, b1 decided once; the repeated resume (still step 1) gets it again
    got, again = sent(bus, "decision", m.Decision)
    assert (got.header.step, got.action) == (2, d2.action) and new.counters["decisions"] == 1
    assert (again.header.step, again.action, again.gains) == (2, got.action, got.gains)
    assert {a: g.value for a, g in got.gains.items()} == {a: g.value for a, g in d2.gains.items()}


@pytest.mark.parametrize("fields, field", [
    ({"event": "start", "abnormal": "timeout"}, "abnormal"),
    ({"event": "end", "abnormal": "tired"}, "abnormal"),
    ({"event": "start", "performed": ["grasp"]}, "performed"),
    ({"event": "resume", "performed": []}, "performed"),  # header step 1: one action needed
    ({"event": "resume", "performed": ["fly"]}, "performed[0]"),
    ({"event": "end", "unobserved": ["Not A Name"]}, "unobserved[0]"),
])
def test_episode_event_refuses_inconsistent_marks(fields, field):
    with pytest.raises(ContractError) as e:
        m.EpisodeEvent(header=m.header(ROBOT, "simdriver/x", 1, 1), object_id="o", seed=1,
                       world="w", action_modality=AM, **fields)
    assert e.value.field == field


def test_demo_table_lists_an_abnormal_episode_without_a_belief(capsys):
    """An episode whose inference never answered has no belief: the demo still lists it, as
    abnormal, with the action no decision used; a normal one beside it is scored."""
    from services.demo.view import Collector, print_report, rows

    bus = MemoryBus()
    demo = Collector(bus, ROBOT)
    meta = {"model_id": "m", "world": "w", "n_categories": 2, "training_ari": 1.0,
            "category_groups": {"0": 1, "1": 2}, "group_names": {"1": "cups", "2": "balls"}}

    def ev(e, what, **kw):
        return m.EpisodeEvent(header=m.header(ROBOT, "simdriver/x", e, kw.pop("step", 0)),
                              event=what, object_id=f"o{e}", seed=e, world="w", label=1,
                              initial=["look"], **kw)

    belief = m.BeliefMsg(header=m.header(ROBOT, "inference/x", 1, 0), model_id="m",
                         belief=m.BeliefState(observed=["v"], posterior=np.array([.7, .2, .1]),
                                              particles=np.full((2, 3), 1 / 3)))
    stop = decision(ROBOT, 1, 1, None, compute_ms=2.0, reason="threshold")
    for key, msg in ((keys.episode(ROBOT), ev(1, "start")), (keys.belief(ROBOT), belief),
                     (keys.decision(ROBOT), stop), (keys.decision(ROBOT), stop),
                     (keys.episode(ROBOT), ev(1, "end", step=1, reason="threshold")),
                     (keys.episode(ROBOT), ev(2, "start")),
                     (keys.episode(ROBOT), ev(2, "end", reason="timeout", abnormal="timeout",
                                              unobserved=["look"]))):
        bus.publish(key, encode(msg))
    demo.wait(0)
    assert demo.abnormal() == [(2, "timeout")]
    table = rows(demo, meta)
    assert [(r["object"], r["abnormal"], r["correct"], r["top2"] != []) for r in table] == [
        ("o1", "", True, True), ("o2", "timeout", False, False)]
    assert table[0]["decision_ms"] == [2.0]  # the duplicated stop decision counted once
    print_report(demo, meta, {})
    out = capsys.readouterr().out
    assert "ABN: episode 2 (o2) ended abnormally: timeout; no decision used the observation " \
           "of look" in out
    assert "accuracy 0.50 (1/2)" in out
