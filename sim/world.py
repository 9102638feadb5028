"""The interface every world shares: "perform action a on object o -> raw observation".

A world (the MuJoCo scene, a recorded dataset, a synthetic generator) exposes its object ids
per split, its actions, the modality each action reveals and each action's duration in
simulated seconds (the cost a planner charges). `perform` never keeps hidden state between
calls: all randomness comes from the generator passed in, so the same generator state gives
the same observation.

Actions, their modalities and default durations come from the table of sensing actions
(``shared.contract.actions``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from shared.errors import SaguriError

__all__ = ["RawObservation", "World", "WorldError", "check_action"]


class WorldError(SaguriError, ValueError):
    """An unknown object, action or split was asked of a world."""


@dataclass
class RawObservation:
    """What one action on one object returned.

    `data` holds the sensor arrays (see the world's module docstring for their shapes and
    units); dataset and synthetic worlds return `{"counts": (V,) int64}`.
    """

    object_id: str
    action: str
    modality: str
    duration_s: float
    data: dict[str, np.ndarray] = field(default_factory=dict)


@runtime_checkable
class World(Protocol):
    name: str
    actions: tuple[str, ...]
    action_modality: dict[str, str]
    action_duration: dict[str, float]

    def object_ids(self, split: str) -> list[str]: ...

    def perform(self, object_id: str, action: str,
                rng: np.random.Generator) -> RawObservation: ...


def check_action(world: World, action: str) -> str:
    """Return the modality of `action`, or raise WorldError naming it."""
    try:
        return world.action_modality[action]
    except KeyError:
        raise WorldError(
            f"unknown action {action!r} for world {world.name!r}; "
            f"known: {', '.join(world.actions)}") from None
