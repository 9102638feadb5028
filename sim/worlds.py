"""World selection for the sim driver and `saguri train`: dataset, synthetic or MuJoCo."""

from __future__ import annotations

from pathlib import Path

from shared.agentconfig import WORLDS, WorldConfig
from shared.config import ConfigError
from shared.model.seeds import derive_seed


def default_split(kind: str) -> str:
    return "novel" if kind == "mujoco" else "test"


class Labelled:
    """A world plus the reference category of each object (scoring only)."""

    def __init__(self, world, labels: dict[str, int], split: str,
                 names: dict[int, str] | None = None):
        self.world, self.labels, self.split = world, labels, split
        self.names = names or {}  # reference group id -> category name

    def object_ids(self) -> list[str]:
        return self.world.object_ids(self.split)

    def label(self, object_id: str) -> int | None:
        return self.labels.get(object_id)


def _dataset(data: str):
    from shared.data.dataset import default_data_dir, load_dataset

    return load_dataset(Path(data) if data else default_data_dir())


def check_world(cfg: WorldConfig, split: str | None = None) -> str:
    """The split `make_world` will serve; a ConfigError naming the key if the section cannot
    make a world (checked without building it)."""
    if cfg.kind not in WORLDS:
        raise ConfigError(f"world.kind: expected one of {', '.join(WORLDS)}, got {cfg.kind!r}")
    split = split or cfg.split or default_split(cfg.kind)
    if cfg.kind == "mujoco":
        from sim.mujoco.objects import SPLITS

        if split not in SPLITS:
            raise ConfigError(f"world.split: mujoco splits are {', '.join(SPLITS)}, "
                              f"got {split!r}")
    elif split not in ("training", "test"):
        raise ConfigError(f"world.split: {cfg.kind} splits are training, test; got {split!r}")
    if cfg.kind == "dataset" and cfg.data and not Path(cfg.data).is_dir():
        raise ConfigError(f"world.data: {cfg.data} is not a directory")
    return split


def make_world(cfg: WorldConfig, split: str | None = None) -> Labelled:
    """The configured world serving `split` (default: cfg.split, else the kind's default)."""
    split = check_world(cfg, split)
    if cfg.kind == "mujoco":
        from sim.mujoco.objects import CATEGORIES, SPLITS
        from sim.mujoco.world import MujocoWorld

        return Labelled(MujocoWorld(), {o.object_id: o.group for o in SPLITS[split]}, split,
                        {i + 1: c for i, c in enumerate(CATEGORIES)})
    from sim.dataset_world import DatasetWorld, object_id

    if cfg.kind == "dataset":
        dataset = _dataset(cfg.data)
    else:
        from shared.data.dataset import Dataset
        from shared.data.synthetic import generate_synthetic

        syn = generate_synthetic(seed=cfg.synthetic_seed)
        dataset = Dataset(root=Path(f"synthetic{cfg.synthetic_seed}"),
                          modalities=syn.modalities, training=syn.training, test=syn.test,
                          labels=syn.labels)
    world = DatasetWorld(dataset, split)
    labels = {} if dataset.labels is None else {
        object_id(j): int(g) for j, g in enumerate(dataset.labels)}
    return Labelled(world, labels, split)


def episode_seed(base: int, index: int, object_id: str) -> int:
    """The seed of episode `index` (1, 2, ...) on `object_id`: every random number of the
    episode (recognition, gains, world noise) derives from it and the step."""
    return derive_seed(base, "episode", index, object_id)


def action_seed(seed: int, step: int, action: str) -> int:
    """Seed of the world's generator for `action` at `step` of an episode seeded `seed`."""
    return derive_seed(seed, step, "world", action)
