"""The sim driver: owns the world and the episodes (object, step counter, seeds).

Episode i (1, 2, ...) on object o gets seed ``episode_seed(episode.seed, i, o)``. It publishes
``EpisodeEvent`` start, performs the initial actions (step 0) and publishes their
``RawSensing``; each ``Decision`` for the current (episode, step) is performed as the next step;
a stop decision (action None), the ``max_actions`` cap, a bad action or no decision within
``decision_timeout_s`` ends the episode (``EpisodeEvent`` end; the last two are ``abnormal``,
with the actions whose observation no decision used) and the next object starts.
Each episode starts once every service named in ``episode.wait_for`` has a liveliness token.

The driver follows those tokens during an episode (``ServiceWatch``): when a service whose state
the episode feeds (features, inference, planner) leaves and comes back, or a new instance of it
appears, it re-sends what that state needs once every awaited service is present again: an
``EpisodeEvent`` resume (the start's fields, the step and the actions performed so far), and,
for features or inference, every ``RawSensing`` of the episode so far. The services treat a
resume and repeated observations idempotently, so the episode goes on where it stopped instead
of waiting out ``decision_timeout_s`` (which is re-armed). A resume that no decision follows is
sent again after ``RESUME_RETRY_S`` (doubling).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from services.nodes.simdriver.watch import ServiceWatch
from shared.agentconfig import AgentConfig
from shared.bus.service import Service
from shared.config import ConfigError
from shared.contract import keys
from shared.contract import messages as m
from sim.worlds import action_seed, check_world, episode_seed, make_world

log = logging.getLogger("saguri.simdriver")
# A resume no decision followed is sent again after these seconds, doubling: right after a
# router restart a session can hold back or miss it while its routes are re-declared.
RESUME_RETRY_S = (1.0, 8.0)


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
    start: m.EpisodeEvent | None = None  # the start event (a resume repeats it)
    decided: list[str] = field(default_factory=list)  # the action of each step 1..step
    raws: list[m.RawSensing] = field(default_factory=list)  # every observation so far
    resumes: int = 0
    retry_at: float | None = None  # resume again then, if no decision came since the last
    retry_s: float = 0.0
    rejoined: set[str] = field(default_factory=set)  # the services of the last resume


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
        self.watch = ServiceWatch(self.cfg.episode.wait_for)
        self.own(self.bus.watch_alive(keys.alive(self.robot, "**"), self.watch.on_alive))
        self.subscribe(keys.decision(self.robot), m.Decision, self.on_decision)

    def _ready(self) -> bool:
        return self.watch.ready()

    # -- episodes ----------------------------------------------------------------------------
    def tick(self) -> None:
        rejoined = self.watch.update()
        if self.done:
            return
        cur = self.current
        if cur is not None and self.watch.ready():
            if rejoined:
                self.resume(rejoined)
            elif cur.retry_at is not None and time.monotonic() >= cur.retry_at:
                self.resume(cur.rejoined, again=True)
        if self.current is None:
            if self._ready():
                self.start_next()
            return
        if time.monotonic() > self.current.deadline:
            self.end_episode("timeout", abnormal="timeout")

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
        self.watch.synced()
        w = self.world
        self.current.start = m.EpisodeEvent(
            header=self.header(self.index, 0), event="start", object_id=object_id, seed=seed,
            world=w.name, label=self.labelled.label(object_id),
            action_modality=dict(w.action_modality), action_duration=dict(w.action_duration),
            initial=list(ep.initial))
        self.publish(keys.episode(self.robot), self.current.start)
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
        if step > 0:
            cur.decided.append(action)
        msg = m.RawSensing(
            header=self.header(cur.episode, step), object_id=raw.object_id, action=action,
            modality=raw.modality, duration_s=float(raw.duration_s),
            data={k: np.asarray(v) for k, v in raw.data.items()})
        cur.raws.append(msg)
        self.publish(keys.raw(self.robot, action), msg)

    def resume(self, rejoined: set[str], again: bool = False) -> None:
        """Re-send what the (re)joined services need to go on with the current episode
        (``again``: no decision followed the last resume)."""
        cur = self.current
        self.watch.synced()
        cur.resumes += 1
        self.counters["resumes"] += 1
        if not again:  # (with the services of a resume still unanswered)
            pending = cur.rejoined if cur.retry_at is not None else set()
            cur.rejoined, cur.retry_s = set(rejoined) | pending, RESUME_RETRY_S[0]
        else:
            cur.rejoined |= rejoined
            cur.retry_s = min(2 * cur.retry_s, RESUME_RETRY_S[1])
        cur.retry_at = time.monotonic() + cur.retry_s
        observations = {"features", "inference"} & cur.rejoined
        log.info("episode %d step %d: %s%s; resuming (%s)", cur.episode, cur.step,
                 ", ".join(sorted(cur.rejoined)), " back" if not again else
                 ": no decision since the last resume", f"{len(cur.raws)} observation(s) "
                 "re-sent" if observations else "episode state only")
        ev = cur.start
        self.publish(keys.episode(self.robot), m.EpisodeEvent(
            header=self.header(cur.episode, cur.step), event="resume",
            object_id=ev.object_id, seed=ev.seed, world=ev.world, label=ev.label,
            action_modality=ev.action_modality, action_duration=ev.action_duration,
            initial=ev.initial, performed=list(cur.decided)))
        if observations:
            for raw in cur.raws:
                raw.header = self.header(cur.episode, raw.header.step)
                self.publish(keys.raw(self.robot, raw.action), raw)
        if not again:  # the services are back: the decision has its time again (once)
            self._arm()

    def end_episode(self, reason: str, abnormal: str = "", start_next: bool = True) -> None:
        """End the current episode; ``abnormal`` (``m.ABNORMAL_ENDS``) when no decision
        ended it: the actions of the last step then had no decision using them."""
        cur = self.current
        unobserved = []
        if abnormal:
            unobserved = [r.action for r in cur.raws if r.header.step == cur.step]
            self.counters["abnormal_episodes"] += 1
            log.warning("episode %d (%s) ended abnormally: %s at step %d; no decision used "
                        "%s", cur.episode, cur.object_id, abnormal, cur.step,
                        ", ".join(unobserved) or "-")
        self.publish(keys.episode(self.robot), m.EpisodeEvent(
            header=self.header(cur.episode, cur.step), event="end",
            object_id=cur.object_id, seed=cur.seed, world=self.world.name,
            label=self.labelled.label(cur.object_id), reason=reason, abnormal=abnormal,
            unobserved=unobserved))
        self.counters["episodes"] += 1
        self.current = None
        if not start_next:
            return
        if self._ready():
            self.start_next()
        else:  # tick starts it once they are back
            log.warning("next episode waits for %s", ", ".join(self.watch.missing()))

    def on_decision(self, msg: m.Decision, key: str) -> None:
        cur = self.current
        h = msg.header
        if cur is None or h.episode != cur.episode or h.step != cur.step + 1:
            self.counters["stale_decisions"] += 1  # another planner instance, or an old one
            return
        cur.step, cur.retry_at = h.step, None
        if msg.action is None:
            self.end_episode(msg.reason or "stop")
            return
        if msg.action not in self.world.action_modality or msg.action in cur.performed:
            log.warning("episode %d: bad decision %r", cur.episode, msg.action)
            self.end_episode("bad_decision", abnormal="bad_decision")
            return
        cap = self.cfg.episode.max_actions
        if cap and cur.n_actions >= cap:
            self.end_episode("max_actions")
            return
        cur.n_actions += 1
        self.perform(msg.action, h.step)
        self._arm()

    def teardown(self) -> None:
        if getattr(self, "current", None) is not None and self.bus is not None:
            try:  # stopped inside an episode: say so (the session is still open)
                self.end_episode("interrupted", abnormal="interrupted", start_next=False)
            except Exception as e:  # noqa: BLE001 - a closing bus must not hide the rest
                log.warning("could not publish the interrupted episode's end: %s", e)
        close = getattr(getattr(self, "world", None), "close", None)
        if close:
            close()
