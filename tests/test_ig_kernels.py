"""Kernels of the information-gain estimator: the two count draws agree exactly, the fused
eq. (3) kernel matches a float64 numpy evaluation (odd K, repeated particles, joint codebooks)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import logsumexp

from shared.model.ig_kernels import counts_linear, counts_sorted, eq3_terms, log_transposed


def _cdf(p):
    cdf = np.cumsum(p, axis=1)
    cdf[:, -1] = np.inf
    return cdf


def test_sorted_and_linear_counts_are_identical():
    rng = np.random.default_rng(0)
    k, v, n = 37, 9, 50
    p = rng.dirichlet(np.full(v, 0.4), size=k)
    p[:5, 3] = 0.0  # empty bins: a boundary repeated
    p /= p.sum(axis=1, keepdims=True)
    cdf = _cdf(p)
    u = rng.random((n + 5, k))
    u[0, :k] = cdf[:, 2]  # uniforms exactly on a boundary belong to the next bin
    u[1, 0] = 0.0
    for m in (1, 7, n):
        lin = counts_linear(cdf, u, m)
        srt = counts_sorted(cdf, np.sort(u[:m].T, axis=1))
        assert np.array_equal(lin, srt)
        assert np.all(lin.sum(axis=1) == m)
    lin = counts_linear(cdf, u, n)
    assert np.all(lin[:5, 3] == 0)
    assert lin[0, 3 if p[0, 3] > 0 else 4] >= 1  # the boundary uniform of row 0 went up a bin


@pytest.mark.parametrize("k, d, v", [(7, 7, 5), (31, 4, 9), (200, 200, 25), (1, 1, 3)])
def test_eq3_kernel_matches_float64(k, d, v):
    rng = np.random.default_rng(k + d + v)
    p = rng.dirichlet(np.full(v, 0.5), size=d)
    own = np.concatenate([np.arange(d), rng.integers(0, d, k - d)])  # every particle used
    mult = np.bincount(own, minlength=d).astype(np.float64)
    counts = np.stack([rng.multinomial(40, p[j]) for j in own]).astype(np.float32)
    lp = log_transposed(p)
    out = np.empty(k)
    eq3_terms(counts, lp, np.log(mult).astype(np.float32), own.astype(np.int64), math.log(k), out)
    ll = counts.astype(np.float64) @ np.log(p).T
    ref = ll[np.arange(k), own] - (logsumexp(ll + np.log(mult), axis=1) - math.log(k))
    assert out == pytest.approx(ref, abs=2e-5)  # float32: errors ~4e-6 here
