"""A point estimate of the objects' categorisation from posterior samples.

The MHDP's posterior puts every object's features in several categories; an object's category
is the one holding most of its features, so every sample gives a partition of the objects. On
the paper's data the samples' joint log-likelihood is no guide to that partition: it spreads
over ~2000 nats between chains with how the stray features of the objects are placed, while the
partitions differ by one or two objects. The estimate is the least-squares clustering of
Dahl (2006): among the sampled partitions, the one closest to the posterior co-clustering
probabilities P_ij (pooled over every chain's post-burn-in samples),

    argmin over sampled c of  sum_ij (1[c_i = c_j] - P_ij)^2,

which minimises the posterior expected Binder loss among the sampled partitions. Labels are
never used; ties go to the earliest sample.
"""

from __future__ import annotations

import numpy as np


def canonical(labels) -> np.ndarray:
    """Relabel a partition by order of first appearance (0, 1, ...)."""
    labels = np.asarray(labels)
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    rank = np.argsort(np.argsort(first))
    return rank[inverse.reshape(labels.shape)]


def coclustering(samples: np.ndarray) -> np.ndarray:
    """(n, n) fraction of the samples (rows: one label per object) putting i and j together."""
    samples = np.asarray(samples)
    if samples.ndim != 2 or samples.shape[0] < 1:
        raise ValueError(f"samples: expected (n_samples, n_objects) labels, got {samples.shape}")
    p = np.zeros((samples.shape[1],) * 2)
    for row in samples:
        p += row[:, None] == row[None, :]
    return p / samples.shape[0]


def least_squares_partition(samples: np.ndarray) -> tuple[int, np.ndarray]:
    """(index of the chosen sample, co-clustering matrix) for Dahl's least-squares estimate."""
    samples = np.asarray(samples)
    p = coclustering(samples)
    keys = {}
    for i, row in enumerate(samples):
        keys.setdefault(canonical(row).tobytes(), i)
    best, best_loss = -1, np.inf
    for i in sorted(keys.values()):
        row = samples[i]
        loss = float(np.sum(((row[:, None] == row[None, :]) - p) ** 2))
        if loss < best_loss:
            best, best_loss = i, loss
    return best, p
