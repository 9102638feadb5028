"""Input validation shared by the extractors."""

from __future__ import annotations

import numpy as np

from shared.features.errors import FeatureError


def array(data, key: str, ndim: int, kinds: str, what: str) -> np.ndarray:
    if not hasattr(data, "get"):
        raise FeatureError(f"{what}: raw data must be a mapping of arrays, got {type(data)!r}")
    if key not in data:
        raise FeatureError(f"{what}: raw data has no {key!r} array (keys: {sorted(data)})")
    a = np.asarray(data[key])
    if a.dtype.kind not in kinds:
        raise FeatureError(f"{what}: {key!r} has dtype {a.dtype}, expected kind(s) {kinds!r}")
    if a.ndim != ndim:
        raise FeatureError(f"{what}: {key!r} has shape {a.shape}, expected {ndim} dimension(s)")
    if a.size == 0:
        raise FeatureError(f"{what}: {key!r} is empty (shape {a.shape})")
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise FeatureError(f"{what}: {key!r} holds NaN or infinite values")
    return a
