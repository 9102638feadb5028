"""Codebooks: per modality a standardisation (mean, scale) and k-means centres.

Each modality's descriptor registers here (``register_descriptor``) against the table of
sensing actions (``shared.contract.actions``), which also gives its default codebook size.

Saved with `shared.persist` (kind "codebooks", version 1): key "modalities" (M,) str, and for
each modality m: "m.centers" (K, D), "m.mean" (D,), "m.scale" (D,) float64.
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from shared.contract.actions import codebook_sizes, modality_action
from shared.features import audio, haptic, vision
from shared.features.errors import FeatureError
from shared.features.kmeans import kmeans
from shared.persist import ArraySpec, ModelFileError, load_arrays, save_arrays

KIND, VERSION = "codebooks", 1
Descriptor = Callable[[Mapping], np.ndarray]   # raw sensor data -> (n, D) descriptors
#: modality -> its descriptor function.
DESCRIPTORS: dict[str, Descriptor] = {}


def register_descriptor(modality: str, fn: Descriptor) -> Descriptor:
    """Register `fn` as the descriptor of a modality some registered action senses."""
    if modality_action(modality) is None:
        raise FeatureError(f"modality {modality!r} is sensed by no registered action")
    DESCRIPTORS[modality] = fn
    return fn


for _modality, _fn in (("v", vision.descriptors), ("as", audio.descriptors),
                       ("ah", audio.descriptors), ("h", haptic.descriptors)):
    register_descriptor(_modality, _fn)


def describe(modality: str, data) -> np.ndarray:
    try:
        fn = DESCRIPTORS[modality]
    except KeyError:
        raise FeatureError(f"unknown modality {modality!r}; known: "
                           f"{', '.join(DESCRIPTORS)}") from None
    return fn(data)


@dataclass(frozen=True)
class Codebook:
    centers: np.ndarray   # (K, D) in standardised units
    mean: np.ndarray      # (D,)
    scale: np.ndarray     # (D,)

    @property
    def size(self) -> int:
        return int(self.centers.shape[0])


class Codebooks(dict):
    """modality -> Codebook."""

    def save(self, path: str | os.PathLike):
        arrays = {"modalities": np.array(sorted(self), dtype=str)}
        for m, cb in self.items():
            arrays[f"{m}.centers"], arrays[f"{m}.mean"], arrays[f"{m}.scale"] = (
                cb.centers, cb.mean, cb.scale)
        return save_arrays(path, KIND, VERSION, arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> Codebooks:
        try:   # the modality names decide which keys the full, validated load expects
            with np.load(path, allow_pickle=False) as npz:
                names = [str(m) for m in npz["modalities"]] if "modalities" in npz.files else []
        except (ValueError, OSError, EOFError, KeyError, zipfile.BadZipFile) as exc:
            raise ModelFileError(f"{path}: not a readable codebooks file ({exc})") from exc
        spec = {"modalities": ArraySpec("U", 1)}
        for m in names:
            spec |= {f"{m}.centers": ArraySpec("f", 2), f"{m}.mean": ArraySpec("f", 1),
                     f"{m}.scale": ArraySpec("f", 1)}
        raw = load_arrays(path, KIND, VERSION, spec)
        out = cls()
        for m in names:
            cb = Codebook(raw[f"{m}.centers"], raw[f"{m}.mean"], raw[f"{m}.scale"])
            if not (cb.mean.shape == cb.scale.shape == cb.centers.shape[1:]):
                raise ModelFileError(f"{path}: codebook {m!r} has inconsistent shapes")
            out[m] = cb
        return out


def fit_codebooks(observations: Iterable[tuple[str, Mapping]], sizes: Mapping[str, int] | None
                  = None, seed: int = 0) -> Codebooks:
    """Fit one codebook per modality from (modality, raw data) pairs (e.g. RawObservation's
    `.modality, .data`), of `sizes` words (default: each observed modality's registered size).
    Descriptors are standardised per dimension, then k-means clustered."""
    pools: dict[str, list[np.ndarray]] = {}
    for modality, data in observations:
        pools.setdefault(modality, []).append(describe(modality, data))
    sizes = dict(codebook_sizes(pools) if sizes is None else sizes)
    missing = sorted(set(sizes) - set(pools))
    if missing:
        raise FeatureError(f"no observations for modality(ies) {', '.join(missing)}")
    out = Codebooks()
    for i, m in enumerate(sorted(sizes)):
        x = np.concatenate(pools[m])
        mean, scale = x.mean(0), x.std(0)
        scale = np.where(scale > 1e-12, scale, 1.0)
        out[m] = Codebook(kmeans((x - mean) / scale, int(sizes[m]), seed + i), mean, scale)
    return out
