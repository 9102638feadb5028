"""Offline and closed-loop re-evaluation of a recorded run, with the ``EpisodeAgent`` the
planner service drives (recognising with the inference service's settings).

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
from shared.model.agent import AgentDecision, EpisodeAgent, PlannerSettings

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
    abnormal: list[dict] = field(default_factory=list)  # episodes no decision ended (recorded)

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
        out += [f"  ABNORMAL episode {a['episode']} ({a['object_id']}): ended {a['abnormal']} "
                f"at step {a['step']}" + (f"; no decision used {', '.join(a['unobserved'])}"
                                          if a["unobserved"] else "") for a in self.abnormal]
        out += [f"  note: {n}" for n in self.notes]
        return out


def _compare(report: Report, ep, d: AgentDecision, recorded) -> bool:
    """Compare one decision with the recorded one; True if identical."""
    if recorded is None and (ep.end is None or ep.gap or ep.end.abnormal):
        why = ("a recorder restart fell inside the episode" if ep.gap else
               "the recording ends inside the episode" if ep.end is None else
               f"the episode ended abnormally: {ep.end.abnormal}")
        report.notes.append(f"episode {ep.episode}: no recorded decision for step {d.step} "
                            f"({why}): compared up to step {d.step - 1}")
        return False
    if recorded is None:
        report.differences.append(dict(episode=ep.episode, step=d.step, what="decision",
                                       recorded="(none)",
                                       replayed=d.action or f"stop {d.stopped}"))
        return False
    report.decisions += 1
    diffs = []
    if recorded.action != d.action:
        diffs.append(("action", recorded.action, d.action))
    gains = {a: g.value for a, g in recorded.gains.items()}
    mine = {a: float(g.value) for a, g in d.action_gains.items()}
    if gains != mine:
        diffs.append(("gains", gains, mine))
    if recorded.remaining.value != float(d.remaining.value):
        diffs.append(("remaining divergence", recorded.remaining.value, float(d.remaining.value)))
    if d.action is None and recorded.action is None and recorded.reason != d.stopped:
        diffs.append(("stop reason", recorded.reason, d.stopped))
    for what, a, b in diffs:
        report.differences.append(dict(episode=ep.episode, step=d.step, what=what,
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


def _agent(params, cfg, ep) -> EpisodeAgent:
    """The agent of a recorded episode, recognising as the inference service does."""
    return EpisodeAgent.of_event(params, PlannerSettings.from_config(cfg, cfg.inference),
                                 ep.start)


def offline(episodes, params, cfg, model_name: str = "") -> Report:
    report = Report("offline", model_name, len(episodes))
    for ep in episodes.values():
        agent = _agent(params, cfg, ep)
        bags = {mod: f.counts for mod, f in ep.features.get(0, {}).items()}
        missing = [mod for mod in agent.initial if mod not in bags]
        if missing and (ep.gap or ep.end is None):
            report.notes.append(f"episode {ep.episode}: no recorded bag for the initial "
                                f"modality {missing} (the recording has a gap or ends there)")
            continue
        if missing:
            report.divergences.append(dict(episode=ep.episode, step=0, what=f"no recorded "
                                           f"bag for the initial modality {missing}"))
            continue
        while True:
            belief = agent.recognize(bags)
            _check_belief(report, ep, agent.steps_done, belief)
            d = agent.decide(belief)
            rec = ep.decisions.get(d.step)
            _compare(report, ep, d, rec)
            if rec is None or rec.action is None:
                break
            nxt = ep.features.get(d.step, {})
            mod = agent.action_modality.get(rec.action)
            if mod not in nxt or mod in agent.observed:
                break  # the recording ends here (episode cut, or the cap of the sim driver)
            agent.record(mod)  # the recorded history is followed, even where d differs
            bags[mod] = nxt[mod].counts
    return report


def closed_loop(episodes, params, cfg, model_name: str = "") -> Report:
    report = Report("closed-loop", model_name, len(episodes))
    world = RecordedWorld(episodes)
    cap = cfg.episode.max_actions
    for ep in episodes.values():
        agent = _agent(params, cfg, ep)
        world.prefer_episode = ep.episode
        on_track = True
        try:
            bags = {agent.action_modality[a]: world.bag(ep.object_id, a)
                    for a in ep.start.initial}
            while True:
                belief = agent.recognize(bags)
                if on_track:
                    _check_belief(report, ep, agent.steps_done, belief)
                d = agent.decide(belief)
                if on_track:
                    on_track = _compare(report, ep, d, ep.decisions.get(d.step))
                    cut = ep.end is None or ep.gap or ep.end.abnormal
                    if cut and ep.decisions.get(d.step) is None:
                        break  # the recording has no more of it (noted)
                if d.action is None or (cap and agent.steps_done >= cap):
                    break
                bags[d.modality] = world.bag(ep.object_id, d.action)
                agent.record(d.modality)
        except Divergence as e:
            report.divergences.append(dict(episode=ep.episode, step=agent.steps_done + 1,
                                           what=str(e)))
    report.notes += [f"borrowed {b}" for b in dict.fromkeys(world.borrowed)]
    return report

def abnormal_episodes(episodes) -> list[dict]:
    """The recorded episodes that ended abnormally (``EpisodeEvent.abnormal``)."""
    return [dict(episode=ep.episode, object_id=ep.object_id, abnormal=ep.end.abnormal,
                 step=ep.end.header.step, unobserved=list(ep.end.unobserved))
            for ep in episodes.values() if ep.end is not None and ep.end.abnormal]


def evaluate_run(reader, mode: str, config_file: str | None, sets: list[str],
                 model_arg: str | None) -> Report:
    """Offline (``mode="offline"``) or closed-loop re-evaluation of the run `reader` reads,
    with the run's configuration < `config_file` < `sets` and the model ``load_model`` picks."""
    from services.replay.run import load_episodes, load_model, replay_config

    if mode not in ("offline", "closed-loop"):
        raise ValueError(f"mode: offline or closed-loop, got {mode!r}")
    records = reader.read_all()
    cfg = replay_config(reader.meta, config_file, sets)
    episodes, bad = load_episodes(records, reader.gaps)
    recorded_ids = {r.decode().model_id for r in records
                    if r.message_type == "Decision"} - {""}
    params, source = load_model(cfg, reader.models, model_arg, recorded_ids)
    fn = offline if mode == "offline" else closed_loop
    report = fn(episodes, params, cfg, f"{params.model_id} ({source})")
    report.abnormal = abnormal_episodes(episodes)
    if bad:
        report.notes.append(f"{bad} recorded message(s) did not decode and were ignored")
    if reader.truncated:
        report.notes.append(reader.truncated)
    return report
