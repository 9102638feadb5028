"""Offline and closed-loop re-evaluation of a recorded run, with the pure step functions of
``shared.model.planner`` (the ones the inference and planner services call).

- offline: each step of each episode is re-decided from the recorded bags observed so far
  (the recorded history is followed even where a decision differs), so every differing
  belief or decision is reported at its own step;
- closed loop: the agent runs free against ``RecordedWorld``; its decisions are compared to
  the recording while its trajectory follows the recorded one; an action the recording
  cannot answer ends the episode as a divergence.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from services.replay.world import Divergence, RecordedWorld
from shared.agentconfig import planner_limits
from shared.contract.actions import action_map, durations_by_modality, initial_modalities
from shared.model.planner import EpisodePlanner, recognize_step, remaining_step

BELIEF_ATOL = 1e-12


@dataclass
class Report:
    mode: str
    model: str = ""
    episodes: int = 0
    decisions: int = 0  # decisions compared
    same: int = 0
    differences: list[dict] = field(default_factory=list)
    divergences: list[dict] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.differences and not self.divergences

    def to_json(self) -> dict:
        return {**self.__dict__, "ok": self.ok}

    def lines(self) -> list[str]:
        out = [f"{self.mode}: {self.episodes} episode(s), {self.decisions} decision(s) "
               f"compared, {self.same} identical; model {self.model}"]
        out += [f"  DIFFERS episode {d['episode']} step {d['step']}: {d['what']}: recorded "
                f"{d['recorded']}, replayed {d['replayed']}" for d in self.differences]
        out += [f"  DIVERGES episode {d['episode']} step {d['step']}: {d['what']}"
                for d in self.divergences]
        out += [f"  note: {n}" for n in self.notes]
        return out


class _Agent:
    """The agent's per-episode computation (inference + planner) for one recorded episode."""

    def __init__(self, params, cfg, ep):
        self.params, self.cfg, self.ep = params, cfg, ep
        self.am = action_map(params.modalities, ep.start.action_modality)
        self.ma = {mod: a for a, mod in self.am.items()}
        pc = cfg.planner
        self.seed = ep.start.seed
        self.initial = list(initial_modalities(self.am, ep.start.initial))
        budget, stop_threshold, time_budget = planner_limits(pc)
        durations = durations_by_modality(self.am, ep.start.action_duration,
                                          pc.policy == "cost_aware" or time_budget is not None)
        self.planner = EpisodePlanner(params, self.initial, pc.policy, self.seed, budget,
                                      stop_threshold, durations, time_budget)
        self.kwargs = {"n_burnin": cfg.inference.n_burnin}

    def belief(self, observation, step):
        return recognize_step(self.params, observation, self.seed, step,
                              self.cfg.inference.n_samples, recognize_kwargs=self.kwargs)

    def decide(self, belief, step):
        rem = remaining_step(self.params, belief, self.seed, step, self.planner.observed)
        d = self.planner.decide(belief, rem)
        return (None if d.modality is None else self.ma[d.modality]), d.stopped, d, rem


def _compare(report: Report, agent: _Agent, step: int, recorded, action, reason, d,
             rem) -> bool:
    """Compare one decision with the recorded one; True if identical."""
    ep = agent.ep
    if recorded is None:
        report.differences.append(dict(episode=ep.episode, step=step, what="decision",
                                       recorded="(none)", replayed=action or f"stop {reason}"))
        return False
    report.decisions += 1
    diffs = []
    rec_action = recorded.action
    if rec_action != action:
        diffs.append(("action", rec_action, action))
    gains = {a: g.value for a, g in recorded.gains.items()}
    mine = {agent.ma[mod]: float(g.value) for mod, g in d.gains.items()}
    if gains != mine:
        diffs.append(("gains", gains, mine))
    if recorded.remaining.value != float(rem.value):
        diffs.append(("remaining divergence", recorded.remaining.value, float(rem.value)))
    if action is None and recorded.action is None and recorded.reason != reason:
        diffs.append(("stop reason", recorded.reason, reason))
    for what, a, b in diffs:
        report.differences.append(dict(episode=ep.episode, step=step, what=what,
                                       recorded=a, replayed=b))
    report.same += not diffs
    return not diffs


def _check_belief(report: Report, ep, step: int, belief) -> None:
    rec = ep.beliefs.get(step)
    if rec is None:
        return
    diff = float(np.max(np.abs(rec.belief.posterior - belief.posterior)))
    if diff > BELIEF_ATOL:
        report.differences.append(dict(episode=ep.episode, step=step, what="belief posterior",
                                       recorded=f"MAP {int(np.argmax(rec.belief.posterior))}",
                                       replayed=f"MAP {int(np.argmax(belief.posterior))} "
                                       f"(max |diff| {diff:.3g})"))


def offline(episodes, params, cfg, model_name: str = "") -> Report:
    report = Report("offline", model_name, len(episodes))
    for ep in episodes.values():
        agent = _Agent(params, cfg, ep)
        bags = {mod: f.counts for mod, f in ep.features.get(0, {}).items()}
        missing = [mod for mod in agent.initial if mod not in bags]
        if missing:
            report.divergences.append(dict(episode=ep.episode, step=0, what=f"no recorded "
                                           f"bag for the initial modality {missing}"))
            continue
        step = 0
        while True:
            belief = agent.belief(bags, step)
            _check_belief(report, ep, step, belief)
            action, reason, d, rem = agent.decide(belief, step)
            _compare(report, agent, step + 1, ep.decisions.get(step + 1), action, reason, d, rem)
            rec = ep.decisions.get(step + 1)
            if rec is None or rec.action is None:
                break
            nxt = ep.features.get(step + 1, {})
            mod = agent.am.get(rec.action)
            if mod not in nxt or mod in agent.planner.observed:
                break  # the recording ends here (episode cut, or the cap of the sim driver)
            agent.planner.record(mod)
            bags[mod] = nxt[mod].counts
            step += 1
    return report


def closed_loop(episodes, params, cfg, model_name: str = "") -> Report:
    report = Report("closed-loop", model_name, len(episodes))
    world = RecordedWorld(episodes)
    for ep in episodes.values():
        agent = _Agent(params, cfg, ep)
        world.prefer_episode = ep.episode
        step, on_track = 0, True
        try:
            bags = {agent.am[a]: world.bag(ep.object_id, a) for a in ep.start.initial}
            while True:
                belief = agent.belief(bags, step)
                if on_track:
                    _check_belief(report, ep, step, belief)
                action, reason, d, rem = agent.decide(belief, step)
                if on_track:
                    on_track = _compare(report, agent, step + 1,
                                        ep.decisions.get(step + 1), action, reason, d, rem)
                cap = cfg.episode.max_actions
                if action is None or (cap and agent.planner.n_steps >= cap):
                    break
                bags[agent.am[action]] = world.bag(ep.object_id, action)
                agent.planner.record(agent.am[action])
                step += 1
        except Divergence as e:
            report.divergences.append(dict(episode=ep.episode, step=step + 1, what=str(e)))
    report.notes += [f"borrowed {b}" for b in dict.fromkeys(world.borrowed)]
    return report


def evaluate_run(reader, mode: str, config_file: str | None, sets: list[str],
                 model_arg: str | None) -> Report:
    """Offline (``mode="offline"``) or closed-loop re-evaluation of the run `reader` reads,
    with the run's configuration < `config_file` < `sets` and the model ``load_model`` picks."""
    from services.replay.run import load_episodes, load_model, replay_config

    if mode not in ("offline", "closed-loop"):
        raise ValueError(f"mode: offline or closed-loop, got {mode!r}")
    records = reader.read_all()
    cfg = replay_config(reader.meta, config_file, sets)
    episodes, bad = load_episodes(records)
    recorded_ids = {r.decode().model_id for r in records
                    if r.message_type == "Decision"} - {""}
    params, source = load_model(cfg, reader.models, model_arg, recorded_ids)
    fn = offline if mode == "offline" else closed_loop
    report = fn(episodes, params, cfg, f"{params.model_id} ({source})")
    if bad:
        report.notes.append(f"{bad} recorded message(s) did not decode and were ignored")
    if reader.truncated:
        report.notes.append(reader.truncated)
    return report
