"""Kernels of the information-gain estimator: the stream count draw equals a plain
per-feature search on the same uniforms, the fused eq. (3) kernel (with its skipped exps) and
the category-entropy kernel (sparse and dense rows) match a float64 numpy evaluation (odd K,
repeated particles, joint codebooks)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import logsumexp

from shared.model.ig_kernels import (
    category_entropies,
    eq3_terms,
    log_transposed,
    mixture,
    mixture_counts,
    stream_uniforms,
)


def _cdf(p):
    cdf = np.cumsum(p, axis=1).astype(np.float32)
    cdf[:, -1] = np.inf
    return cdf


def _stream(base, k, n):
    """splitmix64 written out: the state walks the Weyl sequence from mix64(base ^ mix64(k+1)),
    each output's top 24 bits are the uniform."""
    golden, mask = 0x9E3779B97F4A7C15, (1 << 64) - 1

    def mix(z):
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & mask
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & mask
        return z ^ (z >> 31)

    s, out = mix(base ^ mix(k + 1)), []
    for _ in range(n):
        s = (s + golden) & mask
        out.append((mix(s) >> 40) * 2.0 ** -24)
    return np.array(out, dtype=np.float32)


def _streams(p, base, n):
    """mixture_counts with every particle its own category: the counts of the rows of p."""
    k = p.shape[0]
    return mixture_counts(np.eye(k), p, base, n, np.empty((0, 0), dtype=np.float32))


def _counts_by_search(cdf, base, n):
    """The same draw feature by feature, with np.searchsorted(side='right') on each cdf row."""
    out = np.zeros(cdf.shape)
    for k in range(cdf.shape[0]):
        for u in _stream(base, k, n):
            out[k, np.searchsorted(cdf[k], u, side="right")] += 1
    return out


def test_stream_uniforms_are_splitmix64():
    got = np.empty(50, dtype=np.float32)
    stream_uniforms(987654321, 3, got)
    assert np.array_equal(got, _stream(987654321, 3, 50))
    assert 0.0 <= got.min() and got.max() < 1.0


# per-edge counting (edges four at a time, then the rest: 4, 5, 7, 9 bins) / guide table (150)
@pytest.mark.parametrize("v", [4, 5, 7, 9, 150])
def test_stream_counts_match_a_per_feature_search(v):
    rng = np.random.default_rng(v)
    k = 37
    p = rng.dirichlet(np.full(v, 0.4), size=k)
    p[:5, 3] = 0.0  # empty bins: a boundary repeated
    p[6] = 0.0
    p[6, v - 1] = 1.0  # all mass in the last bin (the guide table's end)
    p[7] = 0.0
    p[7, 0] = 1.0  # all mass in the first bin
    p /= p.sum(axis=1, keepdims=True)
    cdf = _cdf(p)
    for n in (1, 7, 50):
        got = _streams(p, 12345, n)
        assert got.dtype == np.float32
        assert np.array_equal(got, _counts_by_search(cdf, 12345, n))
        assert np.all(got.sum(axis=1) == n)
    got = _streams(p, 12345, 400)
    assert np.all(got[:5, 3] == 0) and got[6, v - 1] == 400 and got[7, 0] == 400
    assert not np.array_equal(got, _streams(p, 12346, 400))  # the seed matters


@pytest.mark.parametrize("v", [9, 150])
def test_mixture_counts_draw_from_the_mixture_and_fill_its_logs(v):
    rng = np.random.default_rng(v + 1)
    w = rng.dirichlet(np.full(6, 0.3), size=131)
    w[3] = 0.0
    w[3, 2] = 1.0  # one category only: the zero weights are skipped
    phi = rng.dirichlet(np.full(v, 0.3), size=6)
    phi[:, 4] = 0.0  # an empty bin (log floored)
    phi /= phi.sum(axis=1, keepdims=True)
    p = mixture(w, phi)
    lp = np.empty((v, 131), dtype=np.float32)
    got = mixture_counts(w, phi, 99, 60, lp)
    assert np.array_equal(got, _streams(p, 99, 60))
    assert np.array_equal(lp, log_transposed(p))
    assert np.array_equal(mixture_counts(w, phi, 99, 60, np.empty((0, 0), np.float32)), got)


@pytest.mark.parametrize("v", [4, 100])
def test_stream_counts_follow_the_cdf(v):
    p = np.full((1, v), 1.0 / v)
    p[0, :4] = [0.5, 0.25, 0.125, 0.125] if v == 4 else [0.3, 0.2, 0.1, 0.4 / (v - 3)]
    p[0, 4:] = 0.4 / (v - 3)
    p /= p.sum()
    got = _streams(np.repeat(p, 200, axis=0), 7, 500).sum(axis=0)
    expected = p[0] * 200 * 500
    assert np.all(np.abs(got - expected) < 5 * np.sqrt(expected))  # multinomial spread


# n = 400, 2000: rows whose terms span hundreds of nats (the exp floor and float32 sums)
@pytest.mark.parametrize("k, d, v, n", [(7, 7, 5, 40), (31, 4, 9, 40), (200, 200, 25, 40),
                                        (1, 1, 3, 40), (300, 290, 25, 400), (70, 64, 5, 2000)])
def test_eq3_kernel_matches_float64(k, d, v, n):
    rng = np.random.default_rng(k + d + v)
    p = rng.dirichlet(np.full(v, 0.5), size=d)
    own = np.concatenate([np.arange(d), rng.integers(0, d, k - d)])  # every particle used
    mult = np.bincount(own, minlength=d).astype(np.float64)
    counts = np.stack([rng.multinomial(n, p[j]) for j in own]).astype(np.float32)
    lp = log_transposed(p)
    out = np.empty(k)
    eq3_terms(counts, lp, np.log(mult).astype(np.float32), own.astype(np.int64), math.log(k), out)
    ll = counts.astype(np.float64) @ np.log(p).T
    ref = ll[np.arange(k), own] - (logsumexp(ll + np.log(mult), axis=1) - math.log(k))
    assert out == pytest.approx(ref, abs=2e-5 * max(1, n / 100))  # float32 sums of n terms


def _category_case(seed, k, d, n_cat, v, n, spread):
    """counts of k hypothetical bags of n features, each drawn from one of d particles whose
    category weights are Dirichlet(spread): a small spread makes particles far apart (few
    within 25 nats of a row's best: the sparse path), a large one near-identical (dense)."""
    rng = np.random.default_rng(seed)
    w = rng.dirichlet(np.full(n_cat, spread), size=d)
    phi = rng.dirichlet(np.full(v, 0.3), size=n_cat)
    own = np.concatenate([np.arange(d), rng.integers(0, d, k - d)])
    mult = np.bincount(own, minlength=d).astype(np.float64)
    p = w @ phi
    counts = np.stack([rng.multinomial(n, p[j]) for j in own]).astype(np.float32)
    return counts, log_transposed(p), np.log(mult).astype(np.float32), w


def _category_reference(counts, lp, log_mult, w):
    ll = counts.astype(np.float64) @ lp.astype(np.float64) + log_mult
    post = np.exp(ll - ll.max(axis=1, keepdims=True)) @ w
    post /= post.sum(axis=1, keepdims=True)
    return -(post * np.log(np.where(post > 0, post, 1.0))).sum(axis=1), ll


def _heavy_fraction(ll):
    return ((ll > ll.max(axis=1, keepdims=True) - 25.0).sum(axis=1) / ll.shape[1])


@pytest.mark.parametrize("seed, k, d, spread, n", [(0, 301, 301, 0.3, 200), (1, 300, 120, 30.0, 60),
                                                   (2, 257, 257, 3.0, 100), (3, 9, 9, 0.3, 5)])
def test_category_entropies_match_float64(seed, k, d, spread, n):
    counts, lp, log_mult, w = _category_case(seed, k, d, 7, 25, n, spread)
    w32 = w.astype(np.float32)
    out = np.empty(k)
    category_entropies(counts, lp, log_mult, w32, np.ascontiguousarray(w32.T), out)
    ref, ll = _category_reference(counts, lp, log_mult, w32.astype(np.float64))
    assert out == pytest.approx(ref, abs=2e-5)
    dense = _heavy_fraction(ll) >= 0.25
    if spread == 0.3 and n > 5:
        assert dense.mean() < 0.1  # the case exercises the sparse path
    if spread == 30.0:
        assert dense.mean() > 0.9  # ... and the dense one


def test_a_rows_category_entropy_does_not_depend_on_the_row_beside_it():
    """Rows go through the kernel in pairs (two dense rows share a pass): a row's value is the
    same, bit for bit, whichever row is its partner, dense or sparse."""
    rng = np.random.default_rng(4)
    n_cat, v, d = 7, 25, 80
    # half the particles near-identical (their bags: dense rows), half far apart (sparse)
    w = np.vstack([rng.dirichlet(np.full(n_cat, 2000.0), size=d // 2),
                   rng.dirichlet(np.full(n_cat, 0.2), size=d // 2)])
    p = w @ rng.dirichlet(np.full(v, 0.3), size=n_cat)
    counts = np.stack([rng.multinomial(300, p[j]) for j in range(d)]).astype(np.float32)
    lp, log_mult = log_transposed(p), np.zeros(d, dtype=np.float32)
    w32 = w.astype(np.float32)
    _, ll = _category_reference(counts, lp, log_mult, w32.astype(np.float64))
    is_dense = _heavy_fraction(ll) >= 0.25
    assert 0.2 < is_dense.mean() < 0.8  # pairs of every kind: dense-dense, dense-sparse, ...
    values = []
    for order in (np.arange(d), rng.permutation(d), rng.permutation(d)):
        out = np.empty(d)
        category_entropies(counts[order], lp, log_mult, w32, np.ascontiguousarray(w32.T), out)
        back = np.empty_like(out)
        back[order] = out
        values.append(back)
    assert all(np.array_equal(x, values[0]) for x in values[1:])


@pytest.mark.parametrize("v", [30, 90])  # per-edge counts and the guide table
def test_results_do_not_depend_on_the_thread_count(v):
    import numba

    from shared.model import cores
    from shared.model.infogain import information_gain, set_information_gain
    from shared.model.params import ModelParams

    rng = np.random.default_rng(5)
    parts = rng.dirichlet(np.full(6, 0.3), size=333)  # not a multiple of any block size
    repeated = parts[rng.integers(0, 40, 333)]  # the distinct-particle path
    phi = rng.dirichlet(np.full(v, 0.3), size=6)
    params = ModelParams(("a", "b"), (phi, phi[::-1].copy()), np.full(6, 1 / 6), 1.0,
                         np.full(2, 120.0), np.full(2, 120))
    before, policy = numba.get_num_threads(), cores.set_policy("all")
    try:
        values = []
        n_max = numba.config.NUMBA_NUM_THREADS
        for threads in sorted({1, min(2, n_max), n_max}):
            numba.set_num_threads(threads)
            values.append([information_gain(p, phi, 120, seed=9) for p in (parts, repeated)]
                          + [set_information_gain(repeated, params, ["a", "b"], seed=9)])
    finally:
        numba.set_num_threads(before)
        cores.set_policy(policy)
    assert len(values) > 1 or numba.config.NUMBA_NUM_THREADS == 1
    assert all(v == values[0] for v in values)
    assert values[0][0].value > 0.01  # a real estimate, not the one-state shortcut
