"""Bag-of-features datasets in the layout of the paper's experiment-1 data.

    ROOT/training/<m>data.csv     one row per object (row j = object j+1), integer counts
    ROOT/test/objectJJ_<m>.csv    a second observation of object JJ (01, 02, ...), one row
    ROOT/labels.csv               optional: one reference group id per training object

Modalities are discovered from the training file names (`<m>` is the suffix before
`data.csv`); their order is the paper's (v, as, ah, h) for those names, then the others sorted.
Lines made only of commas (present in the paper's test files) are dropped; anything else that
is not a row of non-negative integers of the right width is a `DatasetError` naming file and line.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shared.errors import SaguriError

PAPER_ORDER = ("v", "as", "ah", "h")
_INT = re.compile(r"^\s*(-?)\d+\s*$")
_SUFFIX = "data.csv"


class DatasetError(SaguriError, ValueError):
    """A dataset directory or file is missing or malformed."""


@dataclass(frozen=True)
class Dataset:
    root: Path
    modalities: tuple[str, ...]
    training: dict[str, np.ndarray]
    test: dict[str, np.ndarray] | None
    labels: np.ndarray | None

    @property
    def n_objects(self) -> int:
        return int(next(iter(self.training.values())).shape[0])


def default_data_dir() -> Path:
    """$SAGURI_DATA if set, else `<repo>/../shared/data/mhdp-exp1`."""
    env = os.environ.get("SAGURI_DATA")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2].parent / "shared" / "data" / "mhdp-exp1"


def modality_order(names: Sequence[str]) -> tuple[str, ...]:
    """`names` in the dataset order: the paper's (v, as, ah, h), then the others sorted."""
    known = [m for m in PAPER_ORDER if m in names]
    return tuple(known + sorted(m for m in names if m not in PAPER_ORDER))


def read_counts(path: Path, width: int | None = None) -> np.ndarray:
    """Parse a CSV of non-negative integer counts into an (rows, width) int64 array."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read ({exc})") from exc
    rows: list[list[int]] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        fields = line.split(",")
        if all(not f.strip() for f in fields):
            continue  # blank or comma-only line
        row = []
        for col, field in enumerate(fields, start=1):
            match = _INT.match(field)
            if match is None:
                raise DatasetError(
                    f"{path}, line {lineno}, field {col}: {field.strip()!r} is not an integer")
            if match.group(1):
                raise DatasetError(f"{path}, line {lineno}, field {col}: negative count {field}")
            row.append(int(field))
        if width is None:
            width = len(row)
        if len(row) != width:
            raise DatasetError(
                f"{path}, line {lineno}: {len(row)} fields, expected {width}")
        rows.append(row)
    if not rows:
        raise DatasetError(f"{path}: no data rows")
    return np.asarray(rows, dtype=np.int64)


def _test_path(root: Path, j: int, m: str) -> Path:
    return root / "test" / f"object{j + 1:02d}_{m}.csv"


def load_dataset(root: str | os.PathLike, modalities: Sequence[str] | None = None) -> Dataset:
    """Load a dataset directory (see the module docstring); `modalities` selects a subset."""
    root = Path(root)
    train_dir = root / "training"
    if not train_dir.is_dir():
        raise DatasetError(f"{root}: no training/ directory")
    found = [p.name[: -len(_SUFFIX)] for p in train_dir.glob(f"*{_SUFFIX}")]
    found = [m for m in found if m]
    if not found:
        raise DatasetError(f"{train_dir}: no <modality>data.csv files")
    if modalities is None:
        mods = modality_order(found)
    else:
        mods = tuple(modalities)
        unknown = [m for m in mods if m not in found]
        if unknown or not mods or len(set(mods)) != len(mods):
            raise DatasetError(f"{root}: modalities {list(mods)} invalid; available: "
                               f"{list(modality_order(found))}")
    training: dict[str, np.ndarray] = {}
    n_objects = None
    for m in mods:
        path = train_dir / f"{m}{_SUFFIX}"
        arr = read_counts(path)
        if n_objects is None:
            n_objects = arr.shape[0]
        elif arr.shape[0] != n_objects:
            raise DatasetError(
                f"{path}: {arr.shape[0]} rows, but {mods[0]}{_SUFFIX} has {n_objects}")
        training[m] = arr
    assert n_objects is not None
    test = None
    if (root / "test").is_dir():
        test = {}
        for m in mods:
            rows = []
            for j in range(n_objects):
                path = _test_path(root, j, m)
                if not path.is_file():
                    raise DatasetError(f"{path}: missing test file")
                arr = read_counts(path, width=training[m].shape[1])
                if arr.shape[0] != 1:
                    raise DatasetError(f"{path}: {arr.shape[0]} data rows, expected 1")
                rows.append(arr[0])
            test[m] = np.stack(rows)
    labels = None
    label_path = root / "labels.csv"
    if label_path.is_file():
        arr = read_counts(label_path, width=1)
        if arr.shape[0] != n_objects:
            raise DatasetError(f"{label_path}: {arr.shape[0]} rows, expected {n_objects}")
        labels = arr[:, 0]
    return Dataset(root=root, modalities=mods, training=training, test=test, labels=labels)


def _validated(name: str, arrays: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    out = {}
    n = None
    for m, value in arrays.items():
        if not m or not re.fullmatch(r"[A-Za-z0-9_]+", m) or m.endswith("data"):
            raise DatasetError(f"{name}: bad modality name {m!r}")
        arr = np.asarray(value)
        if arr.ndim != 2 or arr.shape[1] == 0:
            raise DatasetError(f"{name}[{m!r}]: expected a 2-D (objects, bins) array")
        if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
            raise DatasetError(f"{name}[{m!r}]: non-finite values")
        if arr.dtype.kind not in "iu" and not np.all(arr == np.round(arr)):
            raise DatasetError(f"{name}[{m!r}]: non-integer counts")
        if np.any(arr < 0):
            raise DatasetError(f"{name}[{m!r}]: negative counts")
        if n is not None and arr.shape[0] != n:
            raise DatasetError(f"{name}[{m!r}]: {arr.shape[0]} objects, expected {n}")
        n = arr.shape[0]
        out[m] = arr.astype(np.int64)
    if not out:
        raise DatasetError(f"{name}: no modalities")
    return out


def _write_rows(path: Path, rows: np.ndarray) -> None:
    path.write_text("".join(",".join(str(int(v)) for v in row) + "\n" for row in rows))


def write_dataset(root: str | os.PathLike, training: Mapping[str, np.ndarray],
                  test: Mapping[str, np.ndarray] | None = None,
                  labels: np.ndarray | None = None) -> Path:
    """Write counts in the layout `load_dataset` reads; returns `root`."""
    root = Path(root)
    train = _validated("training", training)
    n_objects = next(iter(train.values())).shape[0]
    tst = None
    if test is not None:
        tst = _validated("test", test)
        if set(tst) != set(train):
            raise DatasetError("test: modalities differ from training")
        for m, arr in tst.items():
            if arr.shape != train[m].shape:
                raise DatasetError(f"test[{m!r}]: shape {arr.shape}, expected {train[m].shape}")
    if labels is not None:
        labels = np.asarray(labels)
        if labels.shape != (n_objects,) or labels.dtype.kind not in "iu" or np.any(labels < 0):
            raise DatasetError(f"labels: expected {n_objects} non-negative integers")
    (root / "training").mkdir(parents=True, exist_ok=True)
    for m, arr in train.items():
        _write_rows(root / "training" / f"{m}{_SUFFIX}", arr)
    if tst is not None:
        (root / "test").mkdir(exist_ok=True)
        for m, arr in tst.items():
            for j in range(n_objects):
                _write_rows(_test_path(root, j, m), arr[j : j + 1])
    if labels is not None:
        _write_rows(root / "labels.csv", labels.reshape(-1, 1))
    return root
