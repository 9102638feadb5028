"""Feature extraction: raw sensor data -> bag of features, with fitted codebooks.

    extract(modality, data, codebooks) -> (V,) int64 counts

`data` is a RawObservation's `data` dict: vision {"images"}, audio {"audio", "sample_rate"},
haptic {"finger_pos", "finger_force"} (see the modules for shapes and units); a dict holding
"counts" (dataset worlds) is validated and passed through. Malformed input raises FeatureError
(a ValueError) naming the problem.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from shared.features.codebooks import (
    Codebook,
    Codebooks,
    describe,
    fit_codebooks,
    register_descriptor,
)
from shared.features.errors import FeatureError
from shared.features.kmeans import assign

__all__ = ["Codebook", "Codebooks", "FeatureError", "describe", "extract", "fit_codebooks",
           "quantise", "register_descriptor"]


def quantise(descriptors: np.ndarray, codebook: Codebook) -> np.ndarray:
    z = (descriptors - codebook.mean) / codebook.scale
    return np.bincount(assign(z, codebook.centers), minlength=codebook.size).astype(np.int64)


def extract(modality: str, data: Mapping, codebooks: Mapping[str, Codebook] | None
            ) -> np.ndarray:
    if hasattr(data, "get") and "counts" in data:
        counts = np.asarray(data["counts"])
        if counts.ndim != 1 or counts.dtype.kind not in "iu" or counts.size == 0:
            raise FeatureError(f"{modality}: 'counts' must be a non-empty 1-D integer array, "
                               f"got {counts.dtype} {counts.shape}")
        if np.any(counts < 0):
            raise FeatureError(f"{modality}: 'counts' holds negative values")
        cb = (codebooks or {}).get(modality)
        if cb is not None and counts.size != cb.size:
            raise FeatureError(f"{modality}: {counts.size} counts, codebook has {cb.size}")
        return counts.astype(np.int64)
    if not codebooks or modality not in codebooks:
        raise FeatureError(f"no codebook for modality {modality!r}")
    d = describe(modality, data)
    cb = codebooks[modality]
    if d.shape[1] != cb.centers.shape[1]:
        raise FeatureError(f"{modality}: descriptors of {d.shape[1]} dims, codebook expects "
                           f"{cb.centers.shape[1]}")
    return quantise(d, cb)
