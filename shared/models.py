"""The model registry: every model `saguri train` and `saguri demo` write, and a ``latest``
pointer, under one root (``$SAGURI_MODELS``, else ``.cache/saguri`` of the working directory).

``model.dir`` may name a model directory, ``"latest"`` (the model trained last) or a model id
(``resolve``); ``saguri models`` lists them (``list_models``).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from shared.config import ConfigError

LATEST = "latest"
PARAMS_FILE = "params.npz"
TRAIN_FILE = "train.json"


def root() -> Path:
    return Path(os.environ.get("SAGURI_MODELS") or ".cache/saguri")


def set_latest(model_dir: str | Path) -> None:
    """Point ``latest`` at ``model_dir`` (written atomically: a reader never sees half)."""
    r = root()
    r.mkdir(parents=True, exist_ok=True)
    tmp = r / f".{LATEST}.{os.getpid()}"
    tmp.write_text(str(Path(model_dir).resolve()) + "\n")
    tmp.replace(r / LATEST)


def latest() -> Path | None:
    path = root() / LATEST
    if not path.is_file():
        return None
    return Path(path.read_text().strip())


def _meta(model_dir: Path) -> dict | None:
    try:
        return json.loads((model_dir / TRAIN_FILE).read_text())
    except (OSError, ValueError):
        return None


def resolve(value: str) -> Path:
    """The model directory ``model.dir = value`` names: ``latest``, a model id of the
    registry, or a directory path. A ``ConfigError`` says what to do when there is none."""
    if value == LATEST:
        found = latest()
        if found is None:
            raise ConfigError(f"model.dir = \"latest\": no model trained yet under {root()} "
                              f"(run `saguri demo` or `saguri train --out DIR`, or set "
                              f"model.dir to a model directory)")
        return found
    if "/" not in value and not Path(value).is_dir():
        ids = {m["model_id"]: Path(m["path"]) for m in list_models()}
        if value in ids:
            return ids[value]
    return Path(value)


def list_models() -> list[dict]:
    """Every model directory directly under the root (newest first): id, world, date,
    categories, path, and whether ``latest`` points at it."""
    r, now_latest = root(), latest()
    dirs = sorted(r.glob("*/")) if r.is_dir() else []
    if now_latest is not None and now_latest.resolve() not in {d.resolve() for d in dirs}:
        dirs.append(now_latest)  # trained with --out outside the root
    out = []
    for d in dirs:
        meta = _meta(d)
        if meta is None or not (d / PARAMS_FILE).is_file():
            continue
        mtime = (d / PARAMS_FILE).stat().st_mtime
        out.append({"model_id": meta.get("model_id", ""), "world": meta.get("world", ""),
                    "date": time.strftime("%Y-%m-%d %H:%M", time.localtime(mtime)),
                    "n_categories": meta.get("n_categories"),
                    "categories": meta.get("category_names", []),
                    "path": str(d.resolve()), "latest": now_latest is not None
                    and d.resolve() == now_latest.resolve(), "_mtime": mtime})
    out.sort(key=lambda x: -x.pop("_mtime"))
    return out
