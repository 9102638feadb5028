"""Configuration of the agent's services (sim driver, features, inference, planner).

Every agent service reads the same ``AgentConfig``, so one TOML file (``deploy/config/*.toml``)
and one list of ``--set`` overrides serve them all; each service uses only its sections.

    [model]    dir = "latest" | a model id | "<saguri train --out>"  # params.npz (+ codebooks.npz)
    [world]    kind = "dataset" | "synthetic" | "mujoco", data, split, synthetic_seed
    [episode]  seed, objects, initial, max_actions, repeat, wait_for, decision_timeout_s
    [inference] n_samples, n_burnin
    [planner]  policy, budget, stop_threshold, time_budget, n_samples, model_source
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal, get_args

from shared.config import ConfigError, ServiceConfig
from shared.limits import (
    COUNT,
    COUNT_OR_OFF,
    N_BURNIN,
    N_SAMPLES,
    POSITIVE_SECONDS,
    IgTarget,
    Policy,
)

WorldKind = Literal["dataset", "synthetic", "mujoco"]
WORLDS: tuple[str, ...] = get_args(WorldKind)
PARAMS_FILE = "params.npz"
CODEBOOKS_FILE = "codebooks.npz"
TRAIN_FILE = "train.json"


@dataclass
class ModelConfig:
    # a directory written by `saguri train`, "latest" (the model trained last) or a model id
    # (`saguri models`); "" = none
    dir: str = "latest"
    params: str = ""  # explicit ModelParams file (overrides dir/params.npz)
    codebooks: str = ""  # explicit codebooks file (overrides dir/codebooks.npz)

    def directory(self) -> Path | None:
        """The model directory ``dir`` names (``shared.models.resolve``), None if unset; a
        ConfigError naming ``model.dir`` if it names nothing there is."""
        from shared.models import resolve

        return resolve(self.dir) if self.dir else None

    def given(self) -> bool:
        """Whether the configuration names a model file: ``model.params``, or a ``model.dir``
        other than a ``latest`` with nothing trained yet (the default then names none)."""
        from shared.models import LATEST, latest

        return bool(self.params) or (bool(self.dir) and (self.dir != LATEST
                                                         or latest() is not None))

    def _known_directory(self) -> Path | None:
        return self.directory() if self.given() and self.dir else None

    def params_path(self) -> Path:
        if self.params:
            return Path(self.params)
        if not self.dir:
            raise ConfigError("model.dir (or model.params): no trained model given; run "
                              "`saguri train --out DIR` and pass --set model.dir=DIR (or "
                              "model.dir=latest)")
        return self.directory() / PARAMS_FILE

    def category_names(self, n_categories: int) -> list[str]:
        """The names of the model's C categories and of the new one (``category_names``)
        from the model directory's train.json; generic names without one."""
        meta = {}
        d = self._known_directory()
        path = d / TRAIN_FILE if d is not None else None
        if path is not None and path.is_file():
            try:
                meta = json.loads(path.read_text())
            except (OSError, ValueError) as e:
                raise ConfigError(f"model.dir: {path} is unreadable: {e}") from None
        return category_names(meta, n_categories)

    def codebooks_path(self) -> Path | None:
        if self.codebooks:
            return Path(self.codebooks)
        d = self._known_directory()
        if d is not None and (d / CODEBOOKS_FILE).is_file():
            return d / CODEBOOKS_FILE
        return None

    def check(self, need_params: bool = True) -> None:
        """Refuse, naming the key, a model the configuration names but that is not there
        (``need_params``: a service that cannot run without the parameters)."""
        if self.dir and (need_params and not self.params or self.given()):
            d = self.directory()
            if not d.is_dir() and self.dir == "latest":
                raise ConfigError(f"model.dir = \"latest\": it points at {d}, which is gone "
                                  "(`saguri demo` or `saguri train --out DIR` writes a model)")
            if not d.is_dir() and "/" in self.dir:
                raise ConfigError(f"model.dir: {d} is not a directory (write a model there "
                                  f"with `saguri train --out {self.dir}`)")
            if not d.is_dir():
                from shared.models import root

                raise ConfigError(f"model.dir: {self.dir!r} is neither a directory nor the id "
                                  f"of a model under {root()} (`saguri models` lists them)")
        for key, value in (("model.params", self.params), ("model.codebooks", self.codebooks)):
            if value and not Path(value).is_file():
                raise ConfigError(f"{key}: {value} not found")
        if need_params and not self.params:
            path = self.params_path()
            if not path.is_file():
                raise ConfigError(f"model.dir: {path.parent} has no {PARAMS_FILE} (write a "
                                  f"model there with `saguri train --out {path.parent}`)")


def category_names(train_meta: dict, n_categories: int) -> list[str]:
    """Names of the C+1 posterior entries: ``c<k> <group>`` for category k (the reference
    group most of its training objects belong to: its name, else ``group <id>``), ``c<k>``
    without labels, and ``new`` for a category the model has not seen."""
    given = train_meta.get("category_names")
    if isinstance(given, list) and len(given) == n_categories + 1:
        return [str(x) for x in given]
    groups = {str(k): g for k, g in (train_meta.get("category_groups") or {}).items()}
    names = {str(k): x for k, x in (train_meta.get("group_names") or {}).items()}
    out = []
    for k in range(n_categories):
        g = groups.get(str(k))
        group = names.get(str(g)) or (f"group {g}" if g else "")  # group 0: no label
        out.append(f"c{k} {group}" if group else f"c{k}")
    return out + ["new"]


@dataclass
class WorldConfig:
    kind: WorldKind = "dataset"
    data: str = ""  # dataset directory ("" -> $SAGURI_DATA or the paper's data)
    split: str = ""  # "" -> test (dataset, synthetic) or novel (mujoco)
    synthetic_seed: int = 0  # generator seed of the synthetic world


@dataclass
class EpisodeConfig:
    seed: int = 0  # base seed; episode i's seed = derive_seed(seed, "episode", i, object_id)
    objects: list[str] = field(default_factory=list)  # [] -> every object of the split
    initial: list[str] = field(default_factory=lambda: ["look"])  # actions before planning
    max_actions: Annotated[int, COUNT] = 0  # cap on actions after the initial ones (0: none)
    repeat: Annotated[int, COUNT] = 1  # passes over the object list (0: forever)
    wait_for: list[str] = field(default_factory=lambda: ["features", "inference", "planner"])
    # end an episode ("timeout") if no decision comes
    decision_timeout_s: Annotated[float, POSITIVE_SECONDS] = 30.0


@dataclass
class InferenceConfig:
    n_samples: Annotated[int, N_SAMPLES] = 1000  # posterior samples K of recognition
    n_burnin: Annotated[int, N_BURNIN] = 50


@dataclass
class PlannerConfig:
    policy: Policy = "greedy"
    # what the gains are about: the category posterior the agent reports ("category") or the
    # recognition particle of paper eq. (3) ("particle"); shared/model/METHOD.md section 4
    ig_target: IgTarget = "category"
    budget: Annotated[int, COUNT_OR_OFF] = -1  # actions after the initial ones (-1: no limit)
    # stop when the remaining divergence < this (nats; -1: off)
    stop_threshold: Annotated[float, COUNT_OR_OFF] = -1.0
    time_budget: Annotated[float, COUNT_OR_OFF] = -1.0  # seconds of actions (-1: no limit)
    n_samples: Annotated[int, N_SAMPLES] = 1000  # recognition samples for plan queries of bags
    n_burnin: Annotated[int, N_BURNIN] = 50
    model_source: Literal["auto", "file", "query"] = "auto"  # auto: file if [model] names one
    # how long to keep asking inference for the model
    model_timeout_s: Annotated[float, POSITIVE_SECONDS] = 60.0

    def model_from_file(self, model: ModelConfig) -> bool:
        """auto: the file the configuration names (``ModelConfig.given``), else a query."""
        return self.model_source == "file" or (self.model_source == "auto" and model.given())


@dataclass
class AgentConfig(ServiceConfig):
    model: ModelConfig = field(default_factory=ModelConfig)
    world: WorldConfig = field(default_factory=WorldConfig)
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    inference: InferenceConfig = field(default_factory=InferenceConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)


def optional(value: float | int, key: str) -> float | int | None:
    """The config's -1 "off" value -> None; another negative value is a ConfigError naming
    `key` (a typo must not silently switch a limit off)."""
    if value == -1:
        return None
    if value < 0:
        raise ConfigError(f"{key}: -1 (off) or a value >= 0 expected, got {value!r}")
    return value


def planner_limits(pc: PlannerConfig) -> tuple[int | None, float | None, float | None]:
    """(budget, stop_threshold, time_budget) of the planner section, None where off."""
    return (optional(pc.budget, "planner.budget"),
            optional(pc.stop_threshold, "planner.stop_threshold"),
            optional(pc.time_budget, "planner.time_budget"))
