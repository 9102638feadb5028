"""The decision state of one episode and its seeded per-step functions (paper Algorithm 1 and
its variants).

Every random number of an episode derives from (seed, step, purpose) via ``derive_seed``, so a
distributed agent reproduces the in-process episode decision for decision:

    derive_seed(seed, s, "recognize")   recognition after step s (s = 0: the initial modalities)
    derive_seed(seed, s, "gains")       information gains for the decision of step s (s >= 1)
    derive_seed(seed, s, "remaining")   remaining divergence of the belief after step s
    derive_seed(seed, s, "random")      the random policy's choice at step s

Policies: "greedy" (argmax IG_m), "lazy_greedy" (same, stale gains as bounds),
"random", "cost_aware" (max gain per second under ``time_budget``, re-planned each step) or a
sequence of modalities (fixed order). An episode stops when nothing is left to observe, after
``budget`` actions, when no action fits the remaining ``time_budget``, or when the remaining
divergence I(z; X^rest | X^O) falls below ``stop_threshold``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from shared.limits import POLICIES
from shared.model.errors import ModelError
from shared.model.infogain import (
    DEFAULT_TARGET,
    GainEstimate,
    check_target,
    information_gains,
    remaining_divergence,
    set_information_gain,
)
from shared.model.seeds import derive_seed
from shared.model.selection import LazyGreedy, cost_aware_plan, greedy_choice, should_stop


def _check_policy(policy, modalities: tuple[str, ...], initial: Sequence[str]):
    if isinstance(policy, str):
        if policy not in POLICIES:
            raise ModelError(f"policy must be one of {POLICIES} or a sequence of modalities, "
                             f"got {policy!r}")
        return policy
    order = tuple(policy)
    bad = [m for m in order if m not in modalities or m in initial]
    if bad or len(set(order)) != len(order):
        raise ModelError(f"policy: a fixed order needs distinct modalities of the model that "
                         f"are not initial; offending {bad or order}")
    return order


def recognize_step(params, observation: Mapping[str, np.ndarray], seed: int, step: int,
                   n_samples: int = 1000, *, recognize: Callable | None = None,
                   recognize_kwargs: Mapping | None = None):
    """The belief after step `step` (0: the initial modalities) of the episode seeded `seed`."""
    if recognize is None:
        from shared.model.recognition import recognize
    return recognize(params, observation, n_samples=n_samples,
                     seed=derive_seed(seed, step, "recognize"), **dict(recognize_kwargs or {}))


def remaining_step(params, belief, seed: int, step: int,
                   observed: Sequence[str] | None = None,
                   target: str = DEFAULT_TARGET) -> GainEstimate:
    """Remaining divergence of the belief after step `step` of the episode seeded `seed`."""
    return remaining_divergence(belief, params, derive_seed(seed, step, "remaining"),
                                observed=observed, target=target)


@dataclass(frozen=True)
class StepDecision:
    step: int                          # the step this decision is for (1, 2, ...)
    modality: str | None               # None: stop (see `stopped`)
    gains: dict[str, GainEstimate]
    n_ig_evaluations: int
    stopped: str = ""                  # why it stopped (EpisodeTrace.stopped), "" otherwise


class EpisodePlanner:
    """The decision state of one episode: what is observed, lazy-greedy bounds, elapsed time.

    ``decide(belief, remaining)`` returns the decision of the next step; ``record(m)`` notes
    that m was observed. ``run_episode`` is a loop over these; a planner service calls the
    same methods, so both take identical decisions for the same seed.
    """

    def __init__(self, params, initial: Sequence[str], *,
                 policy: str | Sequence[str] = "greedy", seed: int = 0,
                 budget: int | None = None, stop_threshold: float | None = None,
                 durations: Mapping[str, float] | None = None,
                 time_budget: float | None = None, steps_done: int = 0,
                 ig_target: str = DEFAULT_TARGET) -> None:
        mods = tuple(params.modalities)
        initial = tuple(initial)
        unknown = [m for m in initial if m not in mods]
        if unknown or len(set(initial)) != len(initial):
            raise ModelError(f"initial: distinct modalities of the model needed, offending "
                             f"{unknown or initial}")
        policy = _check_policy(policy, mods, initial)
        if budget is not None and (not isinstance(budget, int) or budget < 0):
            raise ModelError(f"budget must be an int >= 0, got {budget!r}")
        if (policy == "cost_aware" or time_budget is not None) and durations is None:
            raise ModelError("durations are required for policy 'cost_aware' and for time_budget")
        if time_budget is not None and not (math.isfinite(time_budget) and time_budget >= 0):
            raise ModelError(f"time_budget must be a finite number >= 0, got {time_budget}")
        if durations is not None:
            for m in mods:
                d = durations.get(m)
                if m not in initial and (d is None or not math.isfinite(d) or d <= 0):
                    raise ModelError(f"durations[{m!r}] must be a positive number of seconds")
        self.params, self.modalities, self.initial = params, mods, initial
        self.policy, self.seed, self.budget = policy, int(seed), budget
        self.stop_threshold, self.durations, self.time_budget = stop_threshold, durations, \
            time_budget
        if isinstance(steps_done, bool) or not isinstance(steps_done, int) or steps_done < 0:
            raise ModelError(f"steps_done must be an int >= 0, got {steps_done!r}")
        self.ig_target = check_target(ig_target)
        self.observed: list[str] = list(initial)
        self.n_steps = steps_done  # decisions taken before; seeds derive from the step
        self.elapsed = 0.0
        self.lazy = LazyGreedy()

    @property
    def step(self) -> int:
        """The step the next decision is for."""
        return self.n_steps + 1

    def _stop(self, reason: str) -> StepDecision:
        return StepDecision(self.step, None, {}, 0, stopped=reason)

    def decide(self, belief, remaining: GainEstimate | None) -> StepDecision:
        """The next step's choice given the current belief and its remaining divergence."""
        params, policy, seed, step = self.params, self.policy, self.seed, self.step
        observed, durations, time_budget = self.observed, self.durations, self.time_budget
        cands = [m for m in self.modalities if m not in observed]
        if isinstance(policy, tuple):
            cands = [m for m in policy if m not in observed][:1]
        if not cands:
            return self._stop("all_observed" if len(observed) == len(self.modalities)
                              else "budget")
        if self.budget is not None and self.n_steps >= self.budget:
            return self._stop("budget")
        if self.stop_threshold is not None and should_stop(remaining, self.stop_threshold):
            return self._stop("threshold")
        left = math.inf if time_budget is None else time_budget - self.elapsed
        if time_budget is not None:
            cands = [m for m in cands if durations[m] <= left + 1e-9]
            if not cands:
                return self._stop("time_budget")
        gseed = derive_seed(seed, step, "gains")
        gains: dict[str, GainEstimate] = {}
        n_evals = 0
        if policy == "greedy":
            gains = information_gains(belief, params, cands, gseed, target=self.ig_target)
            chosen, n_evals = greedy_choice(gains), len(cands)
        elif policy == "lazy_greedy":
            choice = self.lazy.step(cands, lambda m, b=belief, s=gseed, t=self.ig_target:
                                    information_gains(b, params, [m], s, target=t)[m])
            chosen, gains, n_evals = choice.modality, choice.gains, choice.n_evaluations
        elif policy == "random":
            rng = np.random.default_rng(derive_seed(seed, step, "random"))
            chosen = cands[int(rng.integers(len(cands)))]
        elif policy == "cost_aware":
            memo: dict[tuple[str, ...], GainEstimate] = {}

            def f(seq, b=belief, s=gseed, memo=memo, t=self.ig_target):
                if seq not in memo:
                    memo[seq] = set_information_gain(b, params, seq, s, target=t)
                return memo[seq].value

            plan_budget = left if time_budget is not None else sum(durations[m] for m in cands)
            plan = cost_aware_plan(f, cands, durations, plan_budget)
            gains = {seq[0]: g for seq, g in memo.items() if len(seq) == 1}
            n_evals = len(memo)
            if not plan.order:
                return StepDecision(step, None, gains, n_evals, stopped="no_gain")
            chosen = plan.order[0]
        else:
            chosen = cands[0]
        return StepDecision(step, chosen, gains, n_evals)

    def record(self, modality: str) -> None:
        """Modality `modality` was observed at step ``self.step``."""
        if modality not in self.modalities or modality in self.observed:
            raise ModelError(f"record: {modality!r} is not an unobserved modality of the model")
        self.observed.append(modality)
        self.n_steps += 1
        if self.durations is not None:
            self.elapsed += float(self.durations[modality])
