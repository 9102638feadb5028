"""``RecordedWorld``: a ``sim.world.World`` answering each action from a run's recordings.

``perform(object_id, action)`` returns a recorded observation of the same object and action:
the one of the episode being replayed (``prefer_episode``) if it has one, else the first one
recorded in another episode. An action never recorded for that object raises ``Divergence``:
the replay reports it, it never makes an observation up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared.errors import SaguriError
from sim.world import RawObservation


class Divergence(SaguriError, ValueError):
    """The replayed agent asked for an observation the recording does not have."""


@dataclass(frozen=True)
class _Obs:
    episode: int
    step: int
    raw: object  # messages.RawSensing
    counts: np.ndarray | None  # the recorded bag of features of that sensing, if any


class RecordedWorld:
    name = "recorded"

    def __init__(self, episodes):
        self.obs: dict[str, dict[str, list[_Obs]]] = {}
        self.action_modality: dict[str, str] = {}
        self.action_duration: dict[str, float] = {}
        for ep in episodes.values():
            self.action_modality.update(ep.start.action_modality)
            self.action_duration.update(ep.start.action_duration)
            for raw in ep.raws:
                f = ep.features.get(raw.header.step, {}).get(raw.modality)
                self.obs.setdefault(ep.object_id, {}).setdefault(raw.action, []).append(
                    _Obs(ep.episode, raw.header.step, raw, None if f is None else f.counts))
            for step, by_mod in ep.features.items():  # bags without their raw message
                for f in by_mod.values():
                    have = self.obs.setdefault(ep.object_id, {}).setdefault(f.action, [])
                    if not any(o.episode == ep.episode and o.step == step for o in have):
                        have.append(_Obs(ep.episode, step, raw=None, counts=f.counts))
        self.actions = tuple(self.action_modality)
        self.prefer_episode: int | None = None
        self.borrowed: list[str] = []  # observations taken from another episode

    def object_ids(self, split: str = "recorded") -> list[str]:
        return sorted(self.obs)

    def _find(self, object_id: str, action: str) -> _Obs:
        have = self.obs.get(object_id, {}).get(action, [])
        if not have:
            raise Divergence(f"action {action!r} was never recorded for object {object_id!r}")
        same = [o for o in have if o.episode == self.prefer_episode]
        if not same:
            self.borrowed.append(f"{object_id}/{action} from episode {have[0].episode}")
        return (same or have)[0]

    def perform(self, object_id: str, action: str, rng: np.random.Generator | None = None
                ) -> RawObservation:
        o = self._find(object_id, action)
        if o.raw is not None:
            r = o.raw
            return RawObservation(object_id, action, r.modality, r.duration_s, dict(r.data))
        if action not in self.action_modality or action not in self.action_duration:
            raise Divergence(f"the recording announces no modality or duration for action "
                             f"{action!r}")
        return RawObservation(object_id, action, self.action_modality[action],
                              self.action_duration[action], {"counts": o.counts})

    def bag(self, object_id: str, action: str) -> np.ndarray:
        """The recorded bag of features for the observation ``perform`` would return."""
        o = self._find(object_id, action)
        if o.counts is None:
            raise Divergence(f"no recorded features for {object_id!r}/{action!r}")
        return o.counts
