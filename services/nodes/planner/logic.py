"""The planner's pure logic: live decisions (one ``EpisodePlanner`` per episode) and answers to
remote plan queries. Both call ``shared.model.planner``'s step functions with the episode seed
and the step, so a decision over the bus equals ``run_episode``'s.

A plan query is answered as the decision of step ``s = max(1, header.step)`` of an episode
seeded ``query.seed`` whose observed modalities are those of the query: bags are recognised
with ``recognize_step(..., seed, s - 1)``, the remaining divergence uses ``remaining_step(...,
s - 1)`` and the gains ``derive_seed(seed, s, "gains")``. So a query carrying the bags of a live
episode, its seed and step gets the live decision (for the same policy and sample count).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from shared.contract import ContractError
from shared.contract import messages as m
from shared.contract.actions import action_map, durations_by_modality, initial_modalities
from shared.contract.convert import to_belief
from shared.model.infogain import GainEstimate
from shared.model.planner import POLICIES, EpisodePlanner, recognize_step, remaining_step

MAX_SAMPLES = 20_000  # IG costs O(K^2 V): bound what a query may ask for
MAX_PARTICLES = 20_000


@dataclass
class Settings:
    policy: str = "greedy"
    budget: int | None = None
    stop_threshold: float | None = None
    time_budget: float | None = None
    n_samples: int = 1000
    recognize_kwargs: dict | None = None


def gains_msg(gains: dict[str, GainEstimate], modality_action: dict[str, str]):
    return {modality_action[mod]: m.Gain(float(g.value), _finite(g.stderr))
            for mod, g in gains.items()}


def _finite(x: float) -> float:
    if not math.isfinite(x):
        raise ContractError("n_samples", "a standard error needs at least 2 posterior samples")
    return float(x)


def _gain(g: GainEstimate | None) -> m.Gain:
    return m.Gain(0.0, 0.0) if g is None else m.Gain(float(g.value), _finite(g.stderr))


class LiveEpisode:
    """Decisions of one episode on the bus (state: the EpisodePlanner)."""

    def __init__(self, params, event: m.EpisodeEvent, settings: Settings):
        self.action_modality = action_map(params.modalities, event.action_modality)
        self.modality_action = {mod: a for a, mod in self.action_modality.items()}
        self.seed = event.seed
        initial = initial_modalities(self.action_modality, event.initial)
        self.params = params
        self.planner = EpisodePlanner(
            params, initial, settings.policy, event.seed, settings.budget,
            settings.stop_threshold,
            durations_by_modality(self.action_modality, event.action_duration,
                                  settings.policy == "cost_aware"
                                  or settings.time_budget is not None),
            settings.time_budget)

    def decide(self, belief, step: int):
        """The decision after the belief of `step` (i.e. for step + 1), or None if that
        belief is not the one this episode waits for (stale or duplicate)."""
        p = self.planner
        if step != p.n_steps:
            return None
        t0 = time.perf_counter()
        rem = remaining_step(self.params, belief, self.seed, step, p.observed)
        d = p.decide(belief, rem)
        if d.modality is not None:
            p.record(d.modality)
        ms = (time.perf_counter() - t0) * 1e3
        action = None if d.modality is None else self.modality_action[d.modality]
        return d, action, gains_msg(d.gains, self.modality_action), _gain(rem), ms


def answer(params, q: m.PlanQuery, settings: Settings, action_modality: dict[str, str],
           durations: dict[str, float] | None) -> m.PlanReply:
    """The reply to one plan query (ContractError naming the field for a bad one)."""
    t0 = time.perf_counter()
    if q.policy not in POLICIES:
        raise ContractError("policy", f"unknown policy {q.policy!r} (known: "
                            f"{', '.join(POLICIES)})", "unknown_name")
    step = max(1, q.header.step)
    n = q.n_samples or settings.n_samples
    if n > MAX_SAMPLES:
        raise ContractError("n_samples", f"{n} exceeds {MAX_SAMPLES}", "too_large")
    if n < 2:
        raise ContractError("n_samples", "must be >= 2 (a standard error needs 2 samples)")
    if q.observation is not None:
        observed = [mod for mod in params.modalities if mod in q.observation]
        belief = recognize_step(params, q.observation, q.seed, step - 1, n,
                                recognize_kwargs=settings.recognize_kwargs)
    else:
        if q.belief.particles.shape[0] > MAX_PARTICLES:
            raise ContractError("belief.particles", f"{q.belief.particles.shape[0]} particles "
                                f"exceed {MAX_PARTICLES}", "too_large")
        observed = [mod for mod in params.modalities if mod in q.belief.observed]
        belief = to_belief(q.belief)
    if q.policy == "cost_aware" and durations is None:
        raise ContractError("policy", "cost_aware needs every action's duration; this planner "
                            "knows them only once an episode announces them", "missing")
    modality_action = {mod: a for a, mod in action_modality.items()}
    fixed = list(observed)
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
        fixed += [mod for mod in params.modalities if mod not in observed and mod not in cands]
    planner = EpisodePlanner(params, fixed, q.policy, q.seed, None, settings.stop_threshold,
                             durations, None)
    planner.n_steps = step - 1  # gains of step s use derive_seed(seed, s, "gains")
    rem = remaining_step(params, belief, q.seed, step - 1, observed)
    d = planner.decide(belief, rem)
    return m.PlanReply(header=q.header, action=None if d.modality is None
                       else modality_action[d.modality], policy=q.policy,
                       gains=gains_msg(d.gains, modality_action), remaining=_gain(rem),
                       n_evals=d.n_ig_evaluations,
                       compute_ms=(time.perf_counter() - t0) * 1e3, model_id=params.model_id)
