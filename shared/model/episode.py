"""One sequential active-perception episode, in process: ``run_episode`` observes the initial
modalities, then decides, observes and re-recognises with the functions of
``shared.model.planner`` (the seed scheme is described there) until a stopping condition.

This is the reference a distributed agent must reproduce decision for decision; the per-step
loop is ``shared.model.agent.EpisodeAgent``'s, the one the planner service and replay drive.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from shared.model.agent import EpisodeAgent, PlannerSettings
from shared.model.infogain import DEFAULT_TARGET, GainEstimate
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


def run_episode(params, observe: Callable[[str], np.ndarray], initial: Sequence[str], *,
                policy: str | Sequence[str] = "greedy", seed: int = 0, n_samples: int = 1000,
                budget: int | None = None, stop_threshold: float | None = None,
                durations: Mapping[str, float] | None = None, time_budget: float | None = None,
                recognize: Callable | None = None, recognize_kwargs: Mapping | None = None,
                track_remaining: bool = True, ig_target: str = DEFAULT_TARGET) -> EpisodeTrace:
    """Observe `initial`, then choose, observe and re-recognise until a stopping condition.

    `observe(m)` returns modality m's bag (counts, (V_m,)). `budget`: at most this many actions
    after the initial ones (the paper's L). `durations` (seconds per modality) is needed by
    "cost_aware" and by `time_budget`. `recognize(params, observation, n_samples=, seed=, ...)`
    defaults to ``shared.model.recognition.recognize``.
    """
    settings = PlannerSettings(policy, budget, stop_threshold, time_budget, n_samples,
                               dict(recognize_kwargs or {}), ig_target)
    agent = EpisodeAgent(params, settings, seed=seed, initial=tuple(initial),
                         durations=durations, recognize=recognize,
                         track_remaining=track_remaining)
    initial = agent.initial
    observation = {m: observe(m) for m in initial}
    belief = agent.recognize(observation)
    initial_posterior = belief.posterior
    steps: list[EpisodeStep] = []
    taken = None  # the last step taken, until the next decision gives its remaining divergence
    while True:
        decision = agent.decide(belief)
        if taken is None:
            initial_rem = decision.remaining
        else:
            steps.append(dataclasses.replace(taken, remaining_divergence=decision.remaining))
        if decision.modality is None:
            break
        chosen = decision.modality
        observation[chosen] = observe(chosen)
        agent.record(chosen)
        belief = agent.recognize(observation)
        taken = EpisodeStep(decision.step, chosen, decision.gains, belief.posterior,
                            decision.n_ig_evaluations, None, agent.elapsed)
    policy = agent.planner.policy
    return EpisodeTrace(policy if isinstance(policy, str) else "fixed", int(seed), initial,
                        initial_posterior, initial_rem, tuple(steps), belief, decision.stopped)
