"""A world that answers actions from recorded bags of features (e.g. the paper's data).

`DatasetWorld(dataset, split)` returns, for action a on object "objectJJ", the recorded counts
of a's modality: `RawObservation.data == {"counts": (V_m,) int64}`. Split "training" reads
`dataset.training` row JJ-1, split "test" reads `dataset.test`. Actions are the registered
sensing actions (``shared.contract.actions``) of the dataset's modalities when every modality
has one (the paper's data: look -> v, grasp -> h, hit -> ah, shake -> as); otherwise (e.g.
synthetic modalities "m01".."m20") each action is named after its modality. Durations default
to the registered ones and to 1 s for actions named after their modality; pass `durations` to
change them.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from shared.contract.actions import ACTIONS, action_map
from sim.world import RawObservation, WorldError, check_action

DEFAULT_OTHER_DURATION = 1.0


def object_id(index: int) -> str:
    """Object id of row `index` (0-based): "object01", "object02", ..."""
    return f"object{index + 1:02d}"


class DatasetWorld:
    def __init__(self, dataset, split: str = "test",
                 durations: Mapping[str, float] | None = None) -> None:
        if split == "training":
            bags = dataset.training
        elif split == "test":
            if dataset.test is None:
                raise WorldError(f"dataset {dataset.root} has no test split")
            bags = dataset.test
        else:
            raise WorldError(f"unknown split {split!r}; known: training, test")
        self.name = f"dataset:{dataset.root.name}:{split}"
        self.split = split
        self._bags = {m: np.asarray(bags[m], dtype=np.int64) for m in dataset.modalities}
        self.action_modality = action_map(dataset.modalities)
        self.actions = tuple(self.action_modality)
        durations = dict(durations or {})
        unknown = sorted(set(durations) - set(self.actions))
        if unknown:
            raise WorldError(f"durations given for unknown action(s) {', '.join(unknown)}")
        self.action_duration = {
            a: float(durations[a] if a in durations else
                     ACTIONS[a].duration_s if a in ACTIONS else DEFAULT_OTHER_DURATION)
            for a in self.actions}
        for a, d in self.action_duration.items():
            if not np.isfinite(d) or d <= 0:
                raise WorldError(f"duration of action {a!r} must be positive, got {d}")
        n = next(iter(self._bags.values())).shape[0]
        self._ids = [object_id(j) for j in range(n)]
        self._index = {oid: j for j, oid in enumerate(self._ids)}

    def object_ids(self, split: str | None = None) -> list[str]:
        if split not in (None, self.split):
            raise WorldError(f"world {self.name!r} serves split {self.split!r}, not {split!r}")
        return list(self._ids)

    def perform(self, object_id: str, action: str,
                rng: np.random.Generator | None = None) -> RawObservation:
        if object_id not in self._index:
            raise WorldError(f"unknown object {object_id!r} in world {self.name!r}")
        modality = check_action(self, action)
        counts = self._bags[modality][self._index[object_id]].copy()
        return RawObservation(object_id=object_id, action=action, modality=modality,
                              duration_s=self.action_duration[action], data={"counts": counts})
