"""The agent of one episode: the one place that turns what an episode announces (its seed, the
world's actions and durations, the initial actions) and the planner settings into an
``EpisodePlanner``, and drives it step by step.

The planner service (live decisions and remote plan queries), offline and closed-loop replay
and ``run_episode`` all create an ``EpisodeAgent`` and call ``recognize`` / ``decide`` /
``record``; so the same seeded episode gets the same decisions on every path.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

from shared.model.infogain import DEFAULT_TARGET, GainEstimate
from shared.model.planner import EpisodePlanner, recognize_step, remaining_step


@dataclass(frozen=True)
class PlannerSettings:
    """How an agent decides (policy, limits; None = no limit) and recognises (posterior samples
    K and the keyword arguments of ``recognize``)."""

    policy: str | tuple[str, ...] = "greedy"
    budget: int | None = None
    stop_threshold: float | None = None
    time_budget: float | None = None
    n_samples: int = 1000
    recognize_kwargs: Mapping = field(default_factory=dict)
    ig_target: str = DEFAULT_TARGET

    @classmethod
    def from_config(cls, cfg, recognition=None) -> PlannerSettings:
        """From an ``AgentConfig``: decisions from ``[planner]``; recognition (``n_samples``,
        ``n_burnin``) from the section `recognition` (default ``[planner]``, what the planner
        recognises for plan queries; ``cfg.inference`` for the beliefs of a live episode)."""
        from shared.agentconfig import planner_limits

        rec = cfg.planner if recognition is None else recognition
        budget, stop_threshold, time_budget = planner_limits(cfg.planner)
        return cls(cfg.planner.policy, budget, stop_threshold, time_budget, rec.n_samples,
                   {"n_burnin": rec.n_burnin}, cfg.planner.ig_target)

    @property
    def needs_durations(self) -> bool:
        return self.policy == "cost_aware" or self.time_budget is not None


@dataclass(frozen=True)
class AgentDecision:
    """The decision after the belief of step ``step - 1``: observe ``modality`` (by ``action``)
    at step ``step``, or stop (``modality`` None, ``stopped`` says why)."""

    step: int
    action: str | None
    modality: str | None
    gains: dict[str, GainEstimate]  # by modality, in evaluation order
    remaining: GainEstimate | None  # remaining divergence of the belief decided on
    n_ig_evaluations: int
    stopped: str  # "" unless it stops (EpisodeTrace.stopped)
    action_gains: dict[str, GainEstimate]  # the same gains by action


class EpisodeAgent:
    """The decisions of one episode seeded `seed` that has observed `initial` (modalities).

    `durations` are seconds per modality (needed by "cost_aware" and a time budget);
    `action_modality` names the action of each modality (default: the modality's own name).
    For a plan query: `steps_done` decisions were taken before (seeds derive from the step),
    and `excluded` modalities are no candidates although unobserved.
    """

    def __init__(self, params, settings: PlannerSettings, *, seed: int,
                 initial: Sequence[str], durations: Mapping[str, float] | None = None,
                 action_modality: Mapping[str, str] | None = None,
                 excluded: Sequence[str] = (), steps_done: int = 0,
                 recognize: Callable | None = None, track_remaining: bool = True) -> None:
        self.params, self.settings, self.seed = params, settings, int(seed)
        self.action_modality = dict(action_modality or {m: m for m in params.modalities})
        self.modality_action = {mod: a for a, mod in self.action_modality.items()}
        self.observed: list[str] = list(initial)
        self._recognize = recognize
        self.track_remaining = track_remaining or settings.stop_threshold is not None
        self.planner = EpisodePlanner(
            params, (*initial, *excluded), policy=settings.policy, seed=seed,
            budget=settings.budget, stop_threshold=settings.stop_threshold,
            durations=durations, time_budget=settings.time_budget, steps_done=steps_done,
            ig_target=settings.ig_target)

    @classmethod
    def for_episode(cls, params, settings: PlannerSettings, *, seed: int,
                    initial_actions: Sequence[str],
                    action_modality: Mapping[str, str] | None = None,
                    action_duration: Mapping[str, float] | None = None,
                    **kwargs) -> EpisodeAgent:
        """An agent for an episode as a world announces it (``EpisodeEvent``): the world's
        action -> modality map (``action_map``), its initial actions and action durations
        (``durations_by_modality``; ContractError naming what is missing or unknown)."""
        from shared.contract.actions import action_map, durations_by_modality, initial_modalities

        am = action_map(params.modalities, dict(action_modality or {}))
        durations = durations_by_modality(am, dict(action_duration or {}),
                                          settings.needs_durations)
        return cls(params, settings, seed=seed, initial=initial_modalities(am, initial_actions),
                   durations=durations, action_modality=am, **kwargs)

    @classmethod
    def of_event(cls, params, settings: PlannerSettings, event, **kwargs) -> EpisodeAgent:
        """``for_episode`` with what an ``EpisodeEvent`` (start) announces."""
        return cls.for_episode(params, settings, seed=event.seed, initial_actions=event.initial,
                               action_modality=event.action_modality,
                               action_duration=event.action_duration, **kwargs)

    @property
    def initial(self) -> tuple[str, ...]:
        return self.planner.initial

    @property
    def steps_done(self) -> int:
        """Actions observed after the initial ones; the next decision is for step + 1."""
        return self.planner.n_steps

    @property
    def elapsed(self) -> float:
        return self.planner.elapsed

    def recognize(self, observation: Mapping, step: int | None = None):
        """The belief of `observation` after step `step` (default: the current step)."""
        s = self.steps_done if step is None else step
        return recognize_step(self.params, observation, self.seed, s, self.settings.n_samples,
                              recognize=self._recognize,
                              recognize_kwargs=self.settings.recognize_kwargs)

    def decide(self, belief) -> AgentDecision:
        """The next step's decision given the belief after the current step (not recorded:
        call ``record`` with the modality actually observed)."""
        rem = (remaining_step(self.params, belief, self.seed, self.steps_done, self.observed,
                              self.settings.ig_target)
               if self.track_remaining else None)
        d = self.planner.decide(belief, rem)
        ma = self.modality_action
        return AgentDecision(d.step, None if d.modality is None else ma[d.modality], d.modality,
                             d.gains, rem, d.n_ig_evaluations, d.stopped,
                             {ma[mod]: g for mod, g in d.gains.items()})

    def record(self, modality: str) -> None:
        """`modality` was observed at step ``steps_done + 1``."""
        self.planner.record(modality)
        self.observed.append(modality)

