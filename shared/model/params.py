"""Trained-model parameters and recognition beliefs, as plain arrays.

`ModelParams` is everything recognition and information gain need (no Gibbs state), so it
can be saved, sent over the bus, and rebuilt in another process. `Belief` is a recognition
result: the category posterior and the per-sample predictive category mixtures (particles).
Category index C (the last) is "a new category": its word distributions are the Dirichlet
prior mean (uniform) and its weight is the global mass not yet given to any category.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from shared.model.errors import ModelError
from shared.persist import ArraySpec, ModelFileError, load_arrays, save_arrays

KIND = "mhdp-params"
VERSION = 1
_TOL = 1e-6


def _check_simplex(name: str, arr: np.ndarray, axis: int = -1) -> None:
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ModelError(f"{name}: must be finite and non-negative")
    if not np.allclose(arr.sum(axis=axis), 1.0, atol=_TOL):
        raise ModelError(f"{name}: must sum to 1 along its last axis")


def _hash(*arrays: np.ndarray, extra: str = "") -> str:
    h = hashlib.sha256(extra.encode())
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:12]


@dataclass(frozen=True)
class ModelParams:
    modalities: tuple[str, ...]
    phi: tuple[np.ndarray, ...]
    beta: np.ndarray
    lam: float
    weights: np.ndarray
    n_features: np.ndarray
    model_id: str = field(default="")

    def __post_init__(self) -> None:
        mods = tuple(str(m) for m in self.modalities)
        if not mods or len(set(mods)) != len(mods):
            raise ModelError(f"modalities: need distinct names, got {mods}")
        phi = tuple(np.asarray(p, dtype=np.float64) for p in self.phi)
        beta = np.asarray(self.beta, dtype=np.float64)
        if beta.ndim != 1 or beta.size < 1:
            raise ModelError("beta: expected a 1-D array of C+1 weights")
        _check_simplex("beta", beta)
        if len(phi) != len(mods):
            raise ModelError(f"phi: {len(phi)} arrays for {len(mods)} modalities")
        for m, p in zip(mods, phi, strict=True):
            if p.ndim != 2 or p.shape[0] != beta.size or p.shape[1] < 1:
                raise ModelError(f"phi[{m!r}]: shape {p.shape}, expected ({beta.size}, V)")
            _check_simplex(f"phi[{m!r}]", p)
        lam = float(self.lam)
        if not np.isfinite(lam) or lam <= 0:
            raise ModelError(f"lam: must be positive, got {self.lam}")
        weights = np.asarray(self.weights, dtype=np.float64)
        n_features = np.asarray(self.n_features)
        if weights.shape != (len(mods),) or not np.all(np.isfinite(weights)) \
                or np.any(weights < 0):
            raise ModelError(f"weights: expected {len(mods)} non-negative values (0 = raw)")
        if n_features.shape != (len(mods),) or n_features.dtype.kind not in "iu" \
                or np.any(n_features < 1):
            raise ModelError(f"n_features: expected {len(mods)} positive integers")
        n_features = n_features.astype(np.int64)
        for a in (*phi, beta, weights, n_features):
            a.setflags(write=False)
        object.__setattr__(self, "modalities", mods)
        object.__setattr__(self, "phi", phi)
        object.__setattr__(self, "beta", beta)
        object.__setattr__(self, "lam", lam)
        object.__setattr__(self, "weights", weights)
        object.__setattr__(self, "n_features", n_features)
        computed = _hash(*phi, beta, weights, n_features, np.array([lam]),
                         extra="|".join(mods))
        if self.model_id and self.model_id != computed:
            raise ModelError(f"model_id {self.model_id!r} does not match the arrays ({computed})")
        object.__setattr__(self, "model_id", computed)

    @property
    def n_categories(self) -> int:
        """C, the number of formed categories (excluding the new-category slot)."""
        return int(self.beta.size - 1)

    def index(self, modality: str) -> int:
        try:
            return self.modalities.index(modality)
        except ValueError:
            raise ModelError(
                f"unknown modality {modality!r}; model has {list(self.modalities)}") from None

    def arrays(self) -> dict[str, np.ndarray]:
        """Flat arrays (phi concatenated over modalities, split by `vocab_sizes`)."""
        return {"modalities": np.array(self.modalities), "phi": np.concatenate(self.phi, axis=1),
                "vocab_sizes": np.array([p.shape[1] for p in self.phi], dtype=np.int64),
                "beta": self.beta, "lam": np.array(self.lam), "weights": self.weights,
                "n_features": self.n_features, "model_id": np.array(self.model_id)}

    @classmethod
    def from_arrays(cls, data: dict[str, np.ndarray], source: str = "arrays") -> ModelParams:
        """Inverse of `arrays`; any inconsistency is a `ModelFileError` naming `source`."""
        try:
            mods = tuple(str(m) for m in np.atleast_1d(data["modalities"]))
            sizes = np.asarray(data["vocab_sizes"])
            phi_all = np.asarray(data["phi"])
            if sizes.shape != (len(mods),) or np.any(sizes < 1) \
                    or phi_all.ndim != 2 or int(sizes.sum()) != phi_all.shape[1]:
                raise ModelError("vocab_sizes do not match phi and modalities")
            phi = tuple(np.split(phi_all, np.cumsum(sizes)[:-1], axis=1))
            return cls(modalities=mods, phi=phi, beta=data["beta"], lam=float(data["lam"]),
                       weights=data["weights"], n_features=data["n_features"],
                       model_id=str(data["model_id"]))
        except (KeyError, ValueError, TypeError) as exc:
            raise ModelFileError(f"{source}: inconsistent model parameters ({exc})") from exc

    def save(self, path: str | os.PathLike) -> Path:
        return save_arrays(path, KIND, VERSION, self.arrays())

    @classmethod
    def load(cls, path: str | os.PathLike) -> ModelParams:
        data = load_arrays(path, KIND, VERSION, PARAM_SPEC)
        return cls.from_arrays(data, source=str(path))


PARAM_SPEC = {"modalities": ArraySpec("U", 1), "phi": ArraySpec("f", 2),
              "vocab_sizes": ArraySpec("i", 1), "beta": ArraySpec("f", 1),
              "lam": ArraySpec("f", 0), "weights": ArraySpec("f", 1),
              "n_features": ArraySpec("i", 1), "model_id": ArraySpec("U", 0)}


@dataclass(frozen=True)
class Belief:
    posterior: np.ndarray
    particles: np.ndarray
    observed: tuple[str, ...]

    def __post_init__(self) -> None:
        post = np.asarray(self.posterior, dtype=np.float64)
        parts = np.asarray(self.particles, dtype=np.float64)
        if post.ndim != 1:
            raise ModelError("posterior: expected a 1-D array")
        _check_simplex("posterior", post)
        if parts.ndim != 2 or parts.shape[1] != post.size or parts.shape[0] < 1:
            raise ModelError(f"particles: shape {parts.shape}, expected (K, {post.size})")
        _check_simplex("particles", parts)
        object.__setattr__(self, "posterior", post)
        object.__setattr__(self, "particles", parts)
        object.__setattr__(self, "observed", tuple(str(m) for m in self.observed))

    @property
    def map_category(self) -> int:
        return int(np.argmax(self.posterior))
