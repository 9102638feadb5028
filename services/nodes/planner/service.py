"""The planner service: information gain per unobserved action, greedy / lazy greedy /
cost-aware / random selection and the stopping rule; publishes a ``Decision`` after every
belief of a live episode and answers remote ``PlanQuery`` (bags or a belief -> next action,
IG table with standard errors, remaining divergence). It needs only the bus and the model
parameters: from ``model.dir``/``model.params``, or fetched from inference by ``ModelQuery``."""

from __future__ import annotations

import logging
import time

from services.nodes.planner.logic import (
    LiveEpisode,
    answer,
    calibration_query,
    gain,
    gains_by_action,
    plan_cost,
)
from shared.agentconfig import AgentConfig, category_names, planner_limits
from shared.bus.base import QueryError
from shared.bus.early import EarlyMessages
from shared.bus.service import Service
from shared.contract import ContractError, Known, keys
from shared.contract import messages as m
from shared.contract.actions import action_map
from shared.contract.convert import model_params, to_belief
from shared.model.agent import PlannerSettings
from shared.model.params import ModelParams
from shared.model.warmup import warm_up

log = logging.getLogger("saguri.planner")


class PlannerService(Service):
    """Planner: next sensing action by information gain; remote plan queries."""

    name = "planner"
    config_class = AgentConfig

    @classmethod
    def check_config(cls, cfg: AgentConfig) -> None:
        planner_limits(cfg.planner)
        cfg.model.check(need_params=cfg.planner.model_from_file(cfg.model))

    def setup(self) -> None:
        pc = self.cfg.planner
        self.params, given, self.categories = self._load_model()
        self.model_id = self.params.model_id
        self.settings = PlannerSettings.from_config(self.cfg)
        self._set_actions(given)
        self.episodes: dict[int, LiveEpisode] = {}
        self.early = EarlyMessages()  # beliefs that overtook their episode's start
        self.subscribe(keys.episode(self.robot), m.EpisodeEvent, self.on_episode)
        self.subscribe(keys.belief(self.robot), m.BeliefMsg, self.on_belief,
                       lambda: self.known)
        warm_up(self.params, gains=True)
        self._calibrate()
        self.serve(keys.plan(self.robot), m.PlanQuery, m.PlanReply, self.on_plan,
                   lambda: self.known, cost=lambda q: plan_cost(q, self.settings),
                   record=True)
        log.info("model %s, policy %s", self.model_id, pc.policy)

    def _calibrate(self) -> None:
        """Time one query of the planner's own size: the first remote queries are then judged
        by a measured cost (the estimates follow every query answered after)."""
        q = calibration_query(self.params, self.settings, self.header())
        t0 = time.perf_counter()
        answer(self.params, q, self.settings, self.action_modality, self.action_duration)
        seconds = time.perf_counter() - t0
        self.queries.finished(keys.plan(self.robot), plan_cost(q, self.settings)[0], seconds)
        log.info("a plan query of K = %d particles takes %.0f ms here",
                 self.settings.n_samples, seconds * 1e3)

    def _load_model(self):
        if self.cfg.planner.model_from_file(self.cfg.model):
            params = ModelParams.load(self.cfg.model.params_path())
            return params, None, self.cfg.model.category_names(params.n_categories)
        deadline = time.monotonic() + self.cfg.planner.model_timeout_s
        while True:
            try:
                reply = self.request(keys.model(self.robot), m.ModelQuery(header=self.header()),
                                     m.ModelReply)
                log.info("model %s fetched from %s", reply.model_id, reply.header.source)
                params = model_params(reply)
                return params, dict(reply.action_modality), (
                    list(reply.categories) or category_names({}, params.n_categories))
            except QueryError as e:
                if time.monotonic() > deadline or self.stopping or e.code not in (
                        "unavailable", "timeout"):
                    raise
                time.sleep(0.2)

    def _set_actions(self, given, durations=None) -> None:
        p = self.params
        self.action_modality = action_map(p.modalities, given)
        self.action_duration = dict(durations or {})
        self.known = Known.of_model(p, actions=self.action_modality)

    def on_episode(self, ev: m.EpisodeEvent, key: str) -> None:
        e = ev.header.episode
        if ev.event == "end":
            self.episodes.pop(e, None)
            return
        live = self.episodes.get(e)
        if live is not None:  # a repeated start, or a resume for another service: the agent
            # goes on; if the sim driver is still a step behind, our decision was lost
            if ev.event == "resume" and live.last is not None and (
                    live.last.header.step == ev.header.step + 1):
                self.counters["decisions_resent"] += 1
                self.publish(keys.decision(self.robot), live.last)
            return
        self._set_actions(ev.action_modality, ev.action_duration)
        live = LiveEpisode(self.params, ev, self.settings)
        if ev.event == "resume":  # joined mid-episode: the steps taken so far
            live.replay(ev.performed)
        self.episodes = {e: live}
        for b in self.early.release(e):
            self.on_belief(b, "")

    def on_belief(self, msg: m.BeliefMsg, key: str) -> None:
        e, step = msg.header.episode, msg.header.step
        live = self.episodes.get(e)
        if live is None:
            if self.early.is_early(e, self.episodes) and not self.early.hold(e, msg):
                self.counters["early_dropped"] += 1
            return
        if msg.model_id != self.model_id:
            log.warning("belief of model %s ignored (planner holds %s)", msg.model_id,
                        self.model_id)
            self.counters["model_mismatch"] += 1
            return
        out = live.decide(to_belief(msg.belief), step)
        if out is None:
            self.counters["stale_beliefs"] += 1
            return
        d, ms = out
        self.counters["decisions"] += 1
        live.last = m.Decision(
            header=self.header(e, d.step), action=d.action, policy=self.settings.policy,
            gains=gains_by_action(d), remaining=gain(d.remaining), n_evals=d.n_ig_evaluations,
            compute_ms=ms, model_id=self.model_id, reason=d.stopped,
            category=self.categories[int(msg.belief.posterior.argmax())])
        self.publish(keys.decision(self.robot), live.last)

    def on_plan(self, q: m.PlanQuery) -> m.PlanReply:
        if q.model_id is not None and q.model_id != self.model_id:
            raise ContractError("model_id", f"this planner holds model {self.model_id}, not "
                                f"{q.model_id}", "model_mismatch")
        return answer(self.params, q, self.settings, self.action_modality, self.action_duration,
                      self.categories)
