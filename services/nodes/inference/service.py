"""The inference service: holds the trained MHDP parameters, accumulates each episode's bags,
publishes the belief after each step (``BeliefMsg``: posterior + the particles a planner needs),
and answers ``PosteriorQuery`` (the current belief, or the belief of given bags) and
``ModelQuery`` (the parameters themselves, so a planner anywhere can fetch them)."""

from __future__ import annotations

import logging

from services.nodes.inference.state import EpisodeBags, recognise_due
from shared.agentconfig import AgentConfig
from shared.bus.early import EarlyMessages
from shared.bus.service import Service
from shared.contract import ContractError, Known, keys
from shared.contract import messages as m
from shared.contract.actions import action_map, initial_modalities
from shared.contract.convert import belief_state, model_reply
from shared.model.params import ModelParams
from shared.model.planner import recognize_step
from shared.model.warmup import warm_up

log = logging.getLogger("saguri.inference")
KEEP_EPISODES = 4  # recent episodes whose late features are still recognised


class InferenceService(Service):
    """Inference: MHDP recognition of the current object from its observed modalities."""

    name = "inference"
    config_class = AgentConfig

    @classmethod
    def check_config(cls, cfg: AgentConfig) -> None:
        cfg.model.check()

    def setup(self) -> None:
        path = self.cfg.model.params_path()
        self.params = ModelParams.load(path)
        self.model_id = self.params.model_id
        self.categories = self.cfg.model.category_names(self.params.n_categories)
        p = self.params
        log.info("model %s from %s: %d categories, modalities %s", p.model_id, path,
                 p.n_categories, ",".join(p.modalities))
        self.known = Known.of_model(p)
        self.kwargs = {"n_burnin": self.cfg.inference.n_burnin}
        warm_up(p)
        self.episodes: dict[int, EpisodeBags] = {}
        self.early = EarlyMessages()  # features that overtook their episode's start
        self.action_modality = action_map(self.params.modalities)  # until a world announces its own
        self.subscribe(keys.episode(self.robot), m.EpisodeEvent, self.on_episode)
        self.subscribe(keys.features(self.robot, "*"), m.Features, self.on_features,
                       self.known)
        self.serve(keys.posterior(self.robot), m.PosteriorQuery, m.PosteriorReply,
                   self.on_posterior, self.known, cost=self.posterior_cost, record=True)
        self.serve(keys.model(self.robot), m.ModelQuery, m.ModelReply, self.on_model)

    # -- the loop ------------------------------------------------------------------------------
    def on_episode(self, ev: m.EpisodeEvent, key: str) -> None:
        e = ev.header.episode
        if ev.event == "end":
            return  # its bags stay (see KEEP_EPISODES): late features still count
        known = self.episodes.get(e)
        if known is not None:  # a repeated start, or a resume for another service: the
            # bags stay; a planner that rejoined needs the belief of the current step again
            if ev.event == "resume" and known.recognised == ev.header.step:
                self._publish(known, known.recognised, known.belief)
            return
        am = action_map(self.params.modalities, ev.action_modality)
        initial = initial_modalities(am, ev.initial)
        self.action_modality = am
        # Joining at a resume: the steps before it are recognised once, as the resumed step.
        catch_up = ev.header.step if ev.event == "resume" else 0
        bags = EpisodeBags(e, ev.seed, ev.object_id, initial, catch_up=catch_up)
        self.episodes[e] = bags
        # A few recent episodes stay: on a replayed or congested bus the next episode's start
        # can overtake this episode's last features, which must still be recognised.
        for old in sorted(self.episodes)[:-KEEP_EPISODES]:
            del self.episodes[old]
        if not initial and not catch_up:
            self._recognise(bags, [0])
        for f in self.early.release(e):
            self.on_features(f, "")

    def on_features(self, f: m.Features, key: str) -> None:
        e = f.header.episode
        bags = self.episodes.get(e)
        if bags is None:
            if self.early.is_early(e, self.episodes):
                if not self.early.hold(e, f):  # its start event is on its way
                    self.counters["early_dropped"] += 1
            else:
                self.counters["stale_features"] += 1
                log.warning("features of episode %d step %d are older than the %d episodes "
                            "kept; ignored", e, f.header.step, KEEP_EPISODES)
            return
        self._recognise(bags, bags.add(f.header.step, f.modality, f.counts))

    def _recognise(self, bags: EpisodeBags, due: list[int]) -> None:
        n = self.cfg.inference.n_samples
        for step, belief in recognise_due(self.params, bags, due, n, self.kwargs):
            self.counters["beliefs"] += 1
            self._publish(bags, step, belief)

    def _publish(self, bags: EpisodeBags, step: int, belief) -> None:
        self.publish(keys.belief(self.robot), m.BeliefMsg(
            header=self.header(bags.episode, step), belief=belief_state(belief),
            model_id=self.model_id, object_id=bags.object_id, categories=self.categories))

    # -- queries -------------------------------------------------------------------------------
    def posterior_cost(self, q: m.PosteriorQuery) -> tuple[float, str]:
        """Work units of a posterior query (for the skeleton's estimates): recognition costs
        O(K) sweeps in its K samples; the current episode's belief costs nothing to send."""
        if q.observation is None:
            return 0.05, ""
        return 0.2 + (q.n_samples or self.cfg.inference.n_samples) / 1000, "n_samples"

    def on_posterior(self, q: m.PosteriorQuery) -> m.PosteriorReply:
        if q.observation is None:
            live = [b for b in self.episodes.values() if b.belief is not None]
            if not live:
                raise ContractError("observation", "no episode belief yet; send bags",
                                    "unavailable")
            belief = live[-1].belief
        else:
            n = q.n_samples or self.cfg.inference.n_samples  # within shared.limits.N_SAMPLES
            belief = recognize_step(self.params, q.observation, q.seed, q.header.step, n,
                                    recognize_kwargs=self.kwargs)
        return m.PosteriorReply(header=self.header(), belief=belief_state(belief),
                                model_id=self.model_id, categories=self.categories)

    def on_model(self, q: m.ModelQuery) -> m.ModelReply:
        if q.model_id is not None and q.model_id != self.model_id:
            raise ContractError("model_id", f"this inference holds model {self.model_id}, "
                                f"not {q.model_id}", "model_mismatch")
        return model_reply(self.header(), self.params, self.action_modality, self.categories)
