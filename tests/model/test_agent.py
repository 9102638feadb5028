"""EpisodeAgent: the one per-episode agent every decision path drives (planner service, plan
queries, replay, run_episode). Fake exact-Bayes recogniser, no bus."""

from __future__ import annotations

import pytest
from test_episode import _observer, _world, fake_recognize

from shared.contract import ContractError
from shared.model.agent import EpisodeAgent, PlannerSettings
from shared.model.episode import run_episode

SETTINGS = PlannerSettings(n_samples=400)


def _trace(params, observe, seed=3):
    return run_episode(params, observe, ["u"], seed=seed, n_samples=400,
                       recognize=fake_recognize)


def test_an_agent_started_at_a_step_decides_as_the_episode_that_got_there():
    """A plan query is an agent that starts after `steps_done` actions: its decision must be
    the one the running episode took at that step (same seeds by construction)."""
    params = _world()
    observe = _observer(params, 1)
    tr = _trace(params, observe)
    assert len(tr.steps) >= 3
    for k in (1, 2):
        seen = ["u", *tr.order[:k]]
        agent = EpisodeAgent(params, SETTINGS, seed=3, initial=seen, steps_done=k,
                             recognize=fake_recognize)
        d = agent.decide(agent.recognize({m: observe(m) for m in seen}))
        assert d.step == k + 1
        assert d.modality == tr.order[k]
        assert {m: g.value for m, g in d.gains.items()} == \
            {m: g.value for m, g in tr.steps[k].gains.items()}
        assert d.remaining == tr.steps[k - 1].remaining_divergence


def test_excluded_modalities_are_no_candidates_but_stay_unobserved():
    params = _world()
    observe = _observer(params, 2)
    belief = fake_recognize(params, {"u": observe("u")}, n_samples=400, seed=9)
    free = EpisodeAgent(params, SETTINGS, seed=5, initial=["u"]).decide(belief)
    only = EpisodeAgent(params, SETTINGS, seed=5, initial=["u"],
                        excluded=["s", "p", "q"]).decide(belief)
    assert set(free.gains) == {"w", "s", "p", "q"} and free.modality == "s"
    assert set(only.gains) == {"w"} and only.modality == "w"
    assert only.gains["w"].value == free.gains["w"].value
    assert only.remaining == free.remaining  # of what is really unobserved, exclusions or not


def test_for_episode_names_actions_and_refuses_what_the_episode_cannot_give():
    params = _world()
    am = {"listen": "u", "feel": "w", "look": "s", "poke": "p", "tap": "q"}
    agent = EpisodeAgent.for_episode(params, SETTINGS, seed=0, initial_actions=["listen"],
                                     action_modality=am)
    assert agent.initial == ("u",)
    d = agent.decide(fake_recognize(params, {"u": _observer(params, 0)("u")}, seed=1))
    assert d.action == {m: a for a, m in am.items()}[d.modality]
    assert set(d.action_gains) == {"feel", "look", "poke", "tap"}
    with pytest.raises(ContractError) as e:
        EpisodeAgent.for_episode(params, SETTINGS, seed=0, initial_actions=["sniff"],
                                 action_modality=am)
    assert e.value.field == "initial[0]"
    with pytest.raises(ContractError) as e:
        EpisodeAgent.for_episode(params, PlannerSettings(policy="cost_aware"), seed=0,
                                 initial_actions=["listen"], action_modality=am)
    assert (e.value.field, e.value.code) == ("action_duration", "missing")
