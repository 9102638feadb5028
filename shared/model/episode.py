"""One sequential active-perception episode, in process: ``run_episode`` observes the initial
modalities, then decides, observes and re-recognises with the functions of
``shared.model.planner`` (the seed scheme is described there) until a stopping condition.

This is the reference a distributed agent must reproduce decision for decision; the per-step
pieces (``recognize_step``, ``remaining_step``, ``EpisodePlanner.decide`` / ``record``) are
what the agent's services call.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from shared.model.infogain import GainEstimate
from shared.model.planner import (
    POLICIES,
    EpisodePlanner,
    StepDecision,
    recognize_step,
    remaining_step,
)

__all__ = ["POLICIES", "EpisodePlanner", "EpisodeStep", "EpisodeTrace", "StepDecision",
           "recognize_step", "remaining_step", "run_episode"]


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
    planner = EpisodePlanner(params, initial, policy, seed, budget, stop_threshold, durations,
                             time_budget)
    initial = planner.initial
    track = track_remaining or stop_threshold is not None

    def recog(obs, step):
        return recognize_step(params, obs, seed, step, n_samples, recognize, recognize_kwargs)

    def remaining(belief, observed, step):
        return remaining_step(params, belief, seed, step, observed) if track else None

    observation = {m: observe(m) for m in initial}
    belief = recog(observation, 0)
    initial_posterior = belief.posterior
    rem = initial_rem = remaining(belief, planner.observed, 0)
    steps: list[EpisodeStep] = []
    while True:
        decision = planner.decide(belief, rem)
        if decision.modality is None:
            stopped = decision.stopped
            break
        step, chosen = decision.step, decision.modality
        observation[chosen] = observe(chosen)
        planner.record(chosen)
        belief = recog(observation, step)
        rem = remaining(belief, planner.observed, step)
        steps.append(EpisodeStep(step, chosen, decision.gains, belief.posterior,
                                 decision.n_ig_evaluations, rem, planner.elapsed))
    policy = planner.policy
    return EpisodeTrace(policy if isinstance(policy, str) else "fixed", int(seed), initial,
                        initial_posterior, initial_rem, tuple(steps), belief, stopped)
