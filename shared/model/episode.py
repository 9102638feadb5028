"""One sequential active-perception episode, in process (paper Algorithm 1 and its variants).

This is the reference a distributed agent must reproduce decision for decision, so every
random number derives from (seed, step, purpose) via ``derive_seed``:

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

from shared.model.infogain import (
    GainEstimate,
    information_gains,
    remaining_divergence,
    set_information_gain,
)
from shared.model.seeds import derive_seed
from shared.model.selection import LazyGreedy, cost_aware_plan, greedy_choice, should_stop

POLICIES = ("greedy", "lazy_greedy", "random", "cost_aware")


@dataclass(frozen=True)
class EpisodeStep:
    step: int                          # 1, 2, ...
    modality: str                      # the modality observed at this step
    gains: dict[str, GainEstimate]     # gains evaluated for this decision (empty for random/fixed)
    posterior: np.ndarray              # (C+1,) after observing `modality`
    n_ig_evaluations: int
    remaining_divergence: GainEstimate | None  # of the belief after this step (None: untracked)
    elapsed_s: float                   # total duration of the actions so far (0 without durations)


@dataclass(frozen=True)
class EpisodeTrace:
    policy: str
    seed: int
    initial: tuple[str, ...]
    initial_posterior: np.ndarray
    initial_remaining: GainEstimate | None
    steps: tuple[EpisodeStep, ...]
    final_belief: object               # the last Belief (its particles are the final state)
    stopped: str                       # all_observed | budget | time_budget | threshold | no_gain

    @property
    def order(self) -> tuple[str, ...]:
        return tuple(s.modality for s in self.steps)

    @property
    def n_ig_evaluations(self) -> int:
        return sum(s.n_ig_evaluations for s in self.steps)

    @property
    def posteriors(self) -> np.ndarray:
        """(n_steps + 1, C+1): the initial posterior, then the posterior after each step."""
        return np.stack([self.initial_posterior, *(s.posterior for s in self.steps)])


def _check_policy(policy, modalities: tuple[str, ...], initial: Sequence[str]):
    if isinstance(policy, str):
        if policy not in POLICIES:
            raise ValueError(f"policy must be one of {POLICIES} or a sequence of modalities, "
                             f"got {policy!r}")
        return policy
    order = tuple(policy)
    bad = [m for m in order if m not in modalities or m in initial]
    if bad or len(set(order)) != len(order):
        raise ValueError(f"policy: a fixed order needs distinct modalities of the model that "
                         f"are not initial; offending {bad or order}")
    return order


def run_episode(params, observe: Callable[[str], np.ndarray], initial: Sequence[str],
                policy: str | Sequence[str] = "greedy", seed: int = 0, n_samples: int = 1000,
                budget: int | None = None, stop_threshold: float | None = None,
                durations: Mapping[str, float] | None = None, time_budget: float | None = None,
                recognize: Callable | None = None, recognize_kwargs: Mapping | None = None,
                track_remaining: bool = True) -> EpisodeTrace:
    """Observe `initial`, then choose, observe and re-recognise until a stopping condition.

    `observe(m)` returns modality m's bag (counts, (V_m,)). `budget`: at most this many actions
    after the initial ones (the paper's L). `durations` (seconds per modality) is needed by
    "cost_aware" and by `time_budget`. `recognize(params, observation, n_samples=, seed=, ...)`
    defaults to ``shared.model.recognition.recognize``.
    """
    if recognize is None:
        from shared.model.recognition import recognize
    mods = tuple(params.modalities)
    initial = tuple(initial)
    unknown = [m for m in initial if m not in mods]
    if unknown or len(set(initial)) != len(initial):
        raise ValueError(f"initial: distinct modalities of the model needed, offending "
                         f"{unknown or initial}")
    policy = _check_policy(policy, mods, initial)
    if budget is not None and (not isinstance(budget, int) or budget < 0):
        raise ValueError(f"budget must be an int >= 0, got {budget!r}")
    if (policy == "cost_aware" or time_budget is not None) and durations is None:
        raise ValueError("durations are required for policy 'cost_aware' and for time_budget")
    if time_budget is not None and not (math.isfinite(time_budget) and time_budget >= 0):
        raise ValueError(f"time_budget must be a finite number >= 0, got {time_budget}")
    if durations is not None:
        for m in mods:
            d = durations.get(m)
            if m not in initial and (d is None or not math.isfinite(d) or d <= 0):
                raise ValueError(f"durations[{m!r}] must be a positive number of seconds")
    track = track_remaining or stop_threshold is not None
    kwargs = dict(recognize_kwargs or {})

    def recog(obs, step):
        return recognize(params, obs, n_samples=n_samples,
                         seed=derive_seed(seed, step, "recognize"), **kwargs)

    def remaining(belief, observed, step):
        if not track:
            return None
        return remaining_divergence(belief, params, derive_seed(seed, step, "remaining"),
                                    observed=observed)

    observation = {m: observe(m) for m in initial}
    observed = list(initial)
    belief = recog(observation, 0)
    initial_posterior = belief.posterior
    rem = initial_rem = remaining(belief, observed, 0)
    lazy = LazyGreedy()
    steps: list[EpisodeStep] = []
    elapsed = 0.0
    stopped = "all_observed"
    while True:
        step = len(steps) + 1
        cands = [m for m in mods if m not in observed]
        if isinstance(policy, tuple):
            cands = [m for m in policy if m not in observed][:1]
        if not cands:
            stopped = "all_observed" if len(observed) == len(mods) else "budget"
            break
        if budget is not None and len(steps) >= budget:
            stopped = "budget"
            break
        if stop_threshold is not None and should_stop(rem, stop_threshold):
            stopped = "threshold"
            break
        left = math.inf if time_budget is None else time_budget - elapsed
        if time_budget is not None:
            cands = [m for m in cands if durations[m] <= left + 1e-9]
            if not cands:
                stopped = "time_budget"
                break
        gseed = derive_seed(seed, step, "gains")
        gains: dict[str, GainEstimate] = {}
        n_evals = 0
        if policy == "greedy":
            gains = information_gains(belief, params, cands, gseed)
            chosen, n_evals = greedy_choice(gains), len(cands)
        elif policy == "lazy_greedy":
            choice = lazy.step(cands, lambda m, b=belief, s=gseed:
                               information_gains(b, params, [m], s)[m])
            chosen, gains, n_evals = choice.modality, choice.gains, choice.n_evaluations
        elif policy == "random":
            rng = np.random.default_rng(derive_seed(seed, step, "random"))
            chosen = cands[int(rng.integers(len(cands)))]
        elif policy == "cost_aware":
            memo: dict[tuple[str, ...], GainEstimate] = {}

            def f(seq, b=belief, s=gseed, memo=memo):
                if seq not in memo:
                    memo[seq] = set_information_gain(b, params, seq, s)
                return memo[seq].value

            plan_budget = left if time_budget is not None else sum(durations[m] for m in cands)
            plan = cost_aware_plan(f, cands, durations, plan_budget)
            gains = {seq[0]: g for seq, g in memo.items() if len(seq) == 1}
            n_evals = len(memo)
            if not plan.order:
                stopped = "no_gain"
                break
            chosen = plan.order[0]
        else:
            chosen = cands[0]
        observation[chosen] = observe(chosen)
        observed.append(chosen)
        if durations is not None:
            elapsed += float(durations[chosen])
        belief = recog(observation, step)
        rem = remaining(belief, observed, step)
        steps.append(EpisodeStep(step, chosen, gains, belief.posterior, n_evals, rem, elapsed))
    return EpisodeTrace(policy if isinstance(policy, str) else "fixed", int(seed), initial,
                        initial_posterior, initial_rem, tuple(steps), belief, stopped)
