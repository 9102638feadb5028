"""The sim driver: owns the world and the episodes (object, step counter, seeds).

Episode i (1, 2, ...) on object o gets seed ``episode_seed(episode.seed, i, o)``. It publishes
``EpisodeEvent`` start, performs the initial actions (step 0) and publishes their
``RawSensing``; each ``Decision`` for the current (episode, step) is performed as the next step;
a stop decision (action None), the ``max_actions`` cap, a bad action or no decision within
``decision_timeout_s`` ends the episode (``EpisodeEvent`` end) and the next object starts.
Episodes start once every service named in ``episode.wait_for`` has a liveliness token.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from shared.agentconfig import AgentConfig
from shared.bus.service import Service
from shared.config import ConfigError
from shared.contract import keys
from shared.contract import messages as m
from sim.worlds import action_seed, check_world, episode_seed, make_world

log = logging.getLogger("saguri.simdriver")


@dataclass
class CurrentEpisode:
    """The episode the sim driver is running."""

    episode: int  # 1, 2, ...
    object_id: str
    seed: int
    step: int = 0  # last step performed
    performed: set[str] = field(default_factory=set)  # actions done so far
    n_actions: int = 0  # actions performed after step 0
    deadline: float = 0.0  # monotonic time by which the next decision must arrive


class SimDriver(Service):
    """Sim driver: world, episodes and seeds; performs decided actions."""

    name = "simdriver"
    config_class = AgentConfig
    tick_s = 0.05

    @classmethod
    def check_config(cls, cfg: AgentConfig) -> None:
        check_world(cfg.world)

    def setup(self) -> None:
        self.labelled = make_world(self.cfg.world)
        self.world = self.labelled.world
        ep = self.cfg.episode
        bad = [a for a in ep.initial if a not in self.world.action_modality]
        if bad:
            raise ConfigError(f"episode.initial: unknown action(s) {bad} for world "
                             f"{self.world.name} (known: {', '.join(self.world.actions)})")
        ids = self.labelled.object_ids()
        unknown = [o for o in ep.objects if o not in ids]
        if unknown:
            raise ConfigError(f"episode.objects: unknown object(s) {unknown}")
        self.objects = list(ep.objects) or ids
        self.index = 0  # episodes started so far
        self.current: CurrentEpisode | None = None
        self.done = False
        self._present: set[str] = set()
        self._lock = threading.Lock()
        self.own(self.bus.watch_alive(keys.alive(self.robot, "**"), self._on_alive))
        self.subscribe(keys.decision(self.robot), m.Decision, self.on_decision)

    def _on_alive(self, key: str, alive: bool) -> None:
        service = key.split("/")[-2]
        with self._lock:  # zenoh thread: only update the set
            (self._present.add if alive else self._present.discard)(f"{key}|{service}")

    def _ready(self) -> bool:
        with self._lock:
            present = {k.split("|")[1] for k in self._present}
        return all(s in present for s in self.cfg.episode.wait_for)

    # -- episodes ----------------------------------------------------------------------------
    def tick(self) -> None:
        if self.done:
            return
        if self.current is None:
            if self._ready():
                self.start_next()
            return
        if time.monotonic() > self.current.deadline:
            self.end_episode("timeout")

    def start_next(self) -> None:
        ep = self.cfg.episode
        n = len(self.objects)
        if ep.repeat and self.index >= n * ep.repeat:
            self.done, self.state = True, "done"
            log.info("all %d episodes done", self.index)
            return
        self.index += 1
        object_id = self.objects[(self.index - 1) % n]
        seed = episode_seed(ep.seed, self.index, object_id)
        self.current = CurrentEpisode(self.index, object_id, seed)
        w = self.world
        self.publish(keys.episode(self.robot), m.EpisodeEvent(
            header=self.header(self.index, 0), event="start", object_id=object_id, seed=seed,
            world=w.name, label=self.labelled.label(object_id),
            action_modality=dict(w.action_modality), action_duration=dict(w.action_duration),
            initial=list(ep.initial)))
        for action in ep.initial:
            self.perform(action, 0)
        self._arm()

    def _arm(self) -> None:
        self.current.deadline = time.monotonic() + self.cfg.episode.decision_timeout_s

    def perform(self, action: str, step: int) -> None:
        cur = self.current
        rng = np.random.default_rng(action_seed(cur.seed, step, action))
        raw = self.world.perform(cur.object_id, action, rng)
        cur.performed.add(action)
        self.publish(keys.raw(self.robot, action), m.RawSensing(
            header=self.header(cur.episode, step), object_id=raw.object_id, action=action,
            modality=raw.modality, duration_s=float(raw.duration_s),
            data={k: np.asarray(v) for k, v in raw.data.items()}))

    def end_episode(self, reason: str) -> None:
        cur = self.current
        self.publish(keys.episode(self.robot), m.EpisodeEvent(
            header=self.header(cur.episode, cur.step), event="end",
            object_id=cur.object_id, seed=cur.seed, world=self.world.name,
            label=self.labelled.label(cur.object_id), reason=reason))
        self.counters["episodes"] += 1
        self.current = None
        self.start_next()

    def on_decision(self, msg: m.Decision, key: str) -> None:
        cur = self.current
        h = msg.header
        if cur is None or h.episode != cur.episode or h.step != cur.step + 1:
            self.counters["stale_decisions"] += 1  # another planner instance, or an old one
            return
        cur.step = h.step
        if msg.action is None:
            self.end_episode(msg.reason or "stop")
            return
        if msg.action not in self.world.action_modality or msg.action in cur.performed:
            log.warning("episode %d: bad decision %r", cur.episode, msg.action)
            self.end_episode("bad_decision")
            return
        cap = self.cfg.episode.max_actions
        if cap and cur.n_actions >= cap:
            self.end_episode("max_actions")
            return
        cur.n_actions += 1
        self.perform(msg.action, h.step)
        self._arm()

    def teardown(self) -> None:
        close = getattr(getattr(self, "world", None), "close", None)
        if close:
            close()
