"""The planner's pure logic: live decisions (one ``EpisodeAgent`` per episode) and answers to
remote plan queries (a one-step ``EpisodeAgent``), so a decision over the bus equals
``run_episode``'s.

A plan query is answered as the decision of step ``s = max(1, header.step)`` of an episode
seeded ``query.seed`` whose observed modalities are those of the query: bags are recognised
after step ``s - 1``, the remaining divergence is that of step ``s - 1`` and the gains are
those of step ``s``. So a query carrying the bags of a live episode, its seed and step gets the
live decision (for the same policy and sample count).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from shared.contract import ContractError
from shared.contract import messages as m
from shared.contract.convert import to_belief
from shared.limits import POLICIES
from shared.model.agent import AgentDecision, EpisodeAgent, PlannerSettings
from shared.model.infogain import MAX_PARTICLES as MAX_IG_PARTICLES
from shared.model.infogain import GainEstimate


# The standard errors below are finite: the contract and the configuration admit beliefs and
# sample counts of at least two samples only (shared.limits.N_SAMPLES).
def gain(g: GainEstimate | None) -> m.Gain:
    return m.Gain(0.0, 0.0) if g is None else m.Gain(float(g.value), float(g.stderr))


def gains_by_action(d: AgentDecision) -> dict[str, m.Gain]:
    return {a: m.Gain(float(g.value), float(g.stderr)) for a, g in d.action_gains.items()}


def plan_cost(q: m.PlanQuery, settings: PlannerSettings) -> tuple[float, str]:
    """A plan query's work in units (about one K = 1000 belief query each), and the field
    setting it. Information gain costs O(K^2 V) in the K particles it averages over (the
    belief's, or the K posterior samples recognised from the bags), at most
    ``infogain.MAX_PARTICLES`` of them; recognising bags costs O(K) sweeps, a belief's
    subsample O(K); plus a fixed part. (The weights fit the times measured at K = 100 to
    20,000.) The skeleton learns the seconds per unit from the queries it answers."""
    if q.belief is not None:
        k, field, per_k = q.belief.particles.shape[0], "belief.particles", 0.02
    else:
        k, field, per_k = q.n_samples or settings.n_samples, "n_samples", 0.2
    return 0.2 + (min(k, MAX_IG_PARTICLES) / 1000) ** 2 + per_k * k / 1000, field


def calibration_query(params, settings: PlannerSettings, header: m.Header) -> m.PlanQuery:
    """A query of the planner's own size (K particles, nothing observed) to time at start."""
    k = settings.n_samples
    return m.PlanQuery(header=header, belief=m.BeliefState(
        observed=[], posterior=params.beta, particles=np.tile(params.beta, (k, 1))))


class LiveEpisode:
    """Decisions of one episode on the bus."""

    def __init__(self, params, event: m.EpisodeEvent, settings: PlannerSettings):
        self.agent = EpisodeAgent.of_event(params, settings, event)
        self.last: m.Decision | None = None  # the last decision published (sent again if a
        # resume shows the sim driver never got it)

    def replay(self, performed: list[str]) -> None:
        """The actions of steps 1..n were performed (an episode joined at a resume). Greedy,
        cost-aware and random decisions depend only on what is observed and the step; lazy
        greedy's bounds start afresh."""
        for action in performed:
            self.agent.record(self.agent.action_modality[action])

    def decide(self, belief, step: int):
        """(decision, compute ms) after the belief of `step` (i.e. for step + 1), or None if
        that belief is not the one this episode waits for (stale or duplicate)."""
        if step != self.agent.steps_done:
            return None
        t0 = time.perf_counter()
        d = self.agent.decide(belief)
        if d.modality is not None:
            self.agent.record(d.modality)
        return d, (time.perf_counter() - t0) * 1e3


def answer(params, q: m.PlanQuery, settings: PlannerSettings, action_modality: dict[str, str],
           action_duration: dict[str, float] | None,
           categories: list[str] | None = None) -> m.PlanReply:
    """The reply to one plan query (ContractError naming the field for a bad one)."""
    t0 = time.perf_counter()
    if q.policy not in POLICIES:
        raise ContractError("policy", f"unknown policy {q.policy!r} (known: "
                            f"{', '.join(POLICIES)})", "unknown_name")
    step = max(1, q.header.step)
    n = q.n_samples or settings.n_samples  # both within shared.limits.N_SAMPLES
    if q.observation is not None:
        observed = [mod for mod in params.modalities if mod in q.observation]
    else:
        observed = [mod for mod in params.modalities if mod in q.belief.observed]
    excluded = []
    if q.candidates is not None:
        cands = []
        for i, a in enumerate(q.candidates):
            mod = action_modality[a]
            if mod in observed:
                raise ContractError(f"candidates[{i}]", f"action {a!r} senses {mod!r}, "
                                    "which is already observed")
            cands.append(mod)
        if len(set(cands)) != len(cands):
            raise ContractError("candidates", "lists an action twice")
        excluded = [mod for mod in params.modalities if mod not in observed and mod not in cands]
    one_step = dataclasses.replace(settings, policy=q.policy, budget=None, time_budget=None,
                                   n_samples=n)
    modality_action = {mod: a for a, mod in action_modality.items()}
    try:
        agent = EpisodeAgent.for_episode(
            params, one_step, seed=q.seed, initial_actions=[modality_action[mod]
                                                            for mod in observed],
            action_modality=action_modality, action_duration=action_duration,
            excluded=excluded, steps_done=step - 1)
    except ContractError as e:
        if e.field != "action_duration":
            raise
        raise ContractError("policy", "cost_aware needs every action's duration; this planner "
                            "knows them only once an episode announces them", "missing") from None
    belief = (agent.recognize(q.observation) if q.observation is not None
              else to_belief(q.belief))
    d = agent.decide(belief)
    names = list(categories or [])
    return m.PlanReply(header=q.header, action=d.action, policy=q.policy,
                       gains=gains_by_action(d), remaining=gain(d.remaining),
                       n_evals=d.n_ig_evaluations,
                       compute_ms=(time.perf_counter() - t0) * 1e3, model_id=params.model_id,
                       posterior=belief.posterior, categories=names,
                       category=names[int(belief.posterior.argmax())] if names else "")
