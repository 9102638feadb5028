"""Clustering scores."""

from __future__ import annotations

import numpy as np

from shared.model.errors import ModelError


def _comb2(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=np.float64)
    return float(np.sum(x * (x - 1) / 2))


def adjusted_rand_index(labels_true, labels_pred) -> float:
    """Hubert-Arabie adjusted Rand index of two partitions (1 = identical, ~0 = chance)."""
    a = np.asarray(labels_true).ravel()
    b = np.asarray(labels_pred).ravel()
    if a.shape != b.shape or a.size == 0:
        raise ModelError(f"labels: need two non-empty partitions of equal size, "
                         f"got {a.size} and {b.size}")
    _, ai = np.unique(a, return_inverse=True)
    _, bi = np.unique(b, return_inverse=True)
    table = np.zeros((ai.max() + 1, bi.max() + 1), np.int64)
    np.add.at(table, (ai, bi), 1)
    index = _comb2(table)
    rows, cols = _comb2(table.sum(axis=1)), _comb2(table.sum(axis=0))
    expected = rows * cols / _comb2(np.array([a.size])) if a.size > 1 else 0.0
    max_index = (rows + cols) / 2
    if max_index == expected:
        return 1.0
    return (index - expected) / (max_index - expected)


KL_EPSILON = 1e-12


def kl_divergence(p, q, eps: float = KL_EPSILON) -> float:
    """KL(p || q) in nats of two category distributions (1-D, same length, each summing to 1).

    `eps` is added to every entry of both and each is renormalised, so a q that is 0 where p is
    not gives a large finite value instead of inf (eps = 1e-12 caps a term at ~27.6 nats).
    """
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    if p.ndim != 1 or p.shape != q.shape or p.size == 0:
        raise ModelError(f"p, q: need two 1-D distributions of equal length, "
                         f"got shapes {p.shape} and {q.shape}")
    for name, a in (("p", p), ("q", q)):
        if not np.all(np.isfinite(a)) or np.any(a < 0) or abs(a.sum() - 1.0) > 1e-6:
            raise ModelError(f"{name}: must be finite, non-negative and sum to 1")
    if not eps >= 0:
        raise ModelError(f"eps: must be >= 0, got {eps}")
    p = (p + eps) / (1.0 + eps * p.size)
    q = (q + eps) / (1.0 + eps * q.size)
    mask = p > 0
    return float(np.sum(p[mask] * (np.log(p[mask]) - np.log(q[mask]))))
