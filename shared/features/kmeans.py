"""Seeded k-means (k-means++ initialisation, Lloyd iterations) and nearest-centre assignment."""

from __future__ import annotations

import numpy as np

from shared.features.errors import FeatureError


def _sqdist(x: np.ndarray, c: np.ndarray) -> np.ndarray:
    return np.maximum((x * x).sum(1)[:, None] - 2.0 * x @ c.T + (c * c).sum(1)[None, :], 0.0)


def assign(x: np.ndarray, centers: np.ndarray, chunk: int = 65536) -> np.ndarray:
    """Index of the nearest centre for each row of x, (n,) int64."""
    out = np.empty(x.shape[0], dtype=np.int64)
    for s in range(0, x.shape[0], chunk):
        out[s:s + chunk] = np.argmin(_sqdist(x[s:s + chunk], centers), axis=1)
    return out


def kmeans(x: np.ndarray, k: int, seed: int, n_iter: int = 100, max_points: int = 20000,
           ) -> np.ndarray:
    """(k, D) centres fitted to the rows of x (a seeded subsample of at most max_points)."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] == 0:
        raise FeatureError(f"kmeans needs a non-empty (n, D) array, got shape {x.shape}")
    if k < 1:
        raise FeatureError(f"kmeans needs k >= 1, got {k}")
    rng = np.random.default_rng(seed)
    if x.shape[0] > max_points:
        x = x[np.sort(rng.choice(x.shape[0], max_points, replace=False))]
    uniq = np.unique(x, axis=0)
    if uniq.shape[0] < k:
        raise FeatureError(f"kmeans: {uniq.shape[0]} distinct points cannot make {k} clusters")
    centers = [x[rng.integers(x.shape[0])]]
    d2 = _sqdist(x, np.asarray(centers)).ravel()
    for _ in range(1, k):
        p = d2 / d2.sum() if d2.sum() > 0 else None
        centers.append(x[rng.choice(x.shape[0], p=p)])
        d2 = np.minimum(d2, _sqdist(x, centers[-1][None, :]).ravel())
    c = np.asarray(centers)
    for _ in range(n_iter):
        lab = assign(x, c)
        sums = np.zeros_like(c)
        np.add.at(sums, lab, x)
        counts = np.bincount(lab, minlength=k)
        new = np.where(counts[:, None] > 0, sums / np.maximum(counts, 1)[:, None], c)
        if np.allclose(new, c, rtol=0, atol=1e-10):
            break
        c = new
    return c
