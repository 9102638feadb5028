"""Safe, versioned array files: `.npz` without pickles, written atomically, validated on load.

Every saved file carries two scalar entries besides its arrays: `__kind__` (what the file
holds, e.g. "mhdp" or "codebook") and `__version__` (the layout version of that kind). A
loader states what it expects with an `ArraySpec` per key; anything else is a `ModelFileError`
naming the file and the offending key.
"""

from __future__ import annotations

import os
import tempfile
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shared.errors import SaguriError


class ModelFileError(SaguriError, ValueError):
    """A model file is missing, corrupt, of another kind or version, or fails validation."""


@dataclass(frozen=True)
class ArraySpec:
    """What one key must hold: a dtype kind ('f' float, 'i' signed int, 'u', 'b', 'U' str),
    a number of dimensions (None: any), and whether float values must all be finite."""

    kind: str
    ndim: int | None = None
    finite: bool = True


def save_arrays(path: str | os.PathLike, kind: str, version: int,
                arrays: Mapping[str, np.ndarray]) -> Path:
    """Write `arrays` to `path` (an `.npz`) atomically: temp file in the same folder, then
    `os.replace`, so a reader never sees a half-written file."""
    path = Path(path)
    for key in arrays:
        if key.startswith("__"):
            raise ValueError(f"array key {key!r} is reserved")
    payload = {k: np.asarray(v) for k, v in arrays.items()}
    for key, value in payload.items():
        if value.dtype == object:
            raise ValueError(f"array {key!r} has dtype object; refusing to pickle")
    payload["__kind__"] = np.array(kind)
    payload["__version__"] = np.array(version, dtype=np.int64)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # A file object, not a name: np.savez would append ".npz" to a name.
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **payload)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def load_arrays(path: str | os.PathLike, kind: str, version: int,
                spec: Mapping[str, ArraySpec], optional: Mapping[str, ArraySpec] | None = None,
                ) -> dict[str, np.ndarray]:
    """Read and validate a file written by `save_arrays`. Keys in `spec` are required,
    keys in `optional` may be absent, any other key is an error."""
    path = Path(path)
    optional = dict(optional or {})
    if not path.is_file():
        raise ModelFileError(f"{path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as npz:
            data = {key: npz[key] for key in npz.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError) as exc:
        raise ModelFileError(f"{path}: not a readable .npz file ({exc})") from exc
    file_kind = data.pop("__kind__", None)
    file_version = data.pop("__version__", None)
    if file_kind is None or file_version is None:
        raise ModelFileError(f"{path}: missing __kind__/__version__; not a saguri file")
    if str(file_kind) != kind:
        raise ModelFileError(f"{path}: holds a {str(file_kind)!r}, expected a {kind!r}")
    if int(file_version) != version:
        raise ModelFileError(
            f"{path}: {kind} file version {int(file_version)}, this code reads version {version}")
    missing = sorted(set(spec) - set(data))
    if missing:
        raise ModelFileError(f"{path}: missing key(s) {', '.join(missing)}")
    unknown = sorted(set(data) - set(spec) - set(optional))
    if unknown:
        raise ModelFileError(f"{path}: unexpected key(s) {', '.join(unknown)}")
    for key, value in data.items():
        _check(path, key, value, spec.get(key) or optional[key])
    return data


def _check(path: Path, key: str, value: np.ndarray, spec: ArraySpec) -> None:
    if value.dtype.kind != spec.kind:
        raise ModelFileError(
            f"{path}: key {key!r} has dtype {value.dtype}, expected kind {spec.kind!r}")
    if spec.ndim is not None and value.ndim != spec.ndim:
        raise ModelFileError(
            f"{path}: key {key!r} has {value.ndim} dimension(s), expected {spec.ndim}")
    if spec.finite and value.dtype.kind == "f" and not np.all(np.isfinite(value)):
        raise ModelFileError(f"{path}: key {key!r} holds non-finite values")
