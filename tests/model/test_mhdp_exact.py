"""The training sampler and the collapsed log joint against exact enumeration.

A tiny data set (3 objects, 8 features, two modalities) has 4140 partitions of its features
into categories. The exact posterior over them is computed here from the Chinese restaurant
franchise by brute force over seatings (independent of shared.model.marginal, which is
checked against it), and the sampler's chains (token sweep, block move, beta) must visit the
partitions with those probabilities: co-clustering of every pair of features and the number
of categories, by a z-test over independent chains.
"""

from __future__ import annotations

import itertools
import math
from functools import lru_cache

import numpy as np
import pytest
from scipy.special import gammaln

from shared.model.gibbs import run_chain
from shared.model.marginal import collapsed_log_joint, log_data, log_partition_prior

# features sorted by object, modality, word (the sampler's token order)
TOK_OBJ = np.array([0, 0, 0, 1, 1, 1, 2, 2])
TOK_MOD = np.array([0, 0, 1, 0, 0, 1, 0, 1])
TOK_W = np.array([0, 0, 3, 0, 1, 4, 2, 4])  # words 0..2 of modality 0, 3..4 of modality 1
VSZ = np.array([3, 2])
ALPHA = np.array([0.5, 0.5])
LAM, GAMMA = 1.0, 1.0


def set_partitions(n: int):
    """Restricted growth strings of length n: every set partition once."""
    def grow(prefix, k):
        if len(prefix) == n:
            yield tuple(prefix)
            return
        for b in range(k + 1):
            yield from grow(prefix + [b], max(k, b + 1))
    yield from grow([0], 1)


def _crp_seatings(n: int, conc: float):
    """Every table partition of n customers with its CRP(conc) probability."""
    for tables in set_partitions(n):
        sizes = np.bincount(tables)
        p = conc ** sizes.size * np.prod([math.factorial(s - 1) for s in sizes])
        yield tables, p / np.prod([conc + i for i in range(n)])


def brute_partition_prior(labels: tuple[int, ...], obj: np.ndarray) -> float:
    """p(partition) summed over every seating of every object and every dish assignment of
    the tables (tables of one object that share a category must all serve it)."""
    objects = sorted(set(obj.tolist()))
    members = [np.flatnonzero(obj == j) for j in objects]
    total = 0.0
    for seatings in itertools.product(*[list(_crp_seatings(len(m), LAM)) for m in members]):
        tables = []  # (object, table index) -> feature indices
        p_seat = 1.0
        for m, (seating, p) in zip(members, seatings, strict=True):
            p_seat *= p
            for t in range(max(seating) + 1):
                tables.append(m[np.asarray(seating) == t])
        # a table's features must share one label; its dish is that label's category
        dish = []
        for feats in tables:
            labs = {labels[i] for i in feats}
            if len(labs) != 1:
                break
            dish.append(labs.pop())
        else:
            _, dish_rgs = np.unique(dish, return_inverse=True)
            sizes = np.bincount(dish_rgs)
            p_dish = GAMMA ** sizes.size * np.prod([math.factorial(s - 1) for s in sizes])
            p_dish /= np.prod([GAMMA + i for i in range(len(dish))])
            total += p_seat * p_dish
    return total


@lru_cache(maxsize=1)
def exact_distribution() -> tuple[np.ndarray, np.ndarray]:
    """(pairwise co-clustering probabilities, P(number of categories = K) for K = 0..8)."""
    parts = list(set_partitions(TOK_W.size))
    logp = np.array([collapsed_log_joint(TOK_OBJ, TOK_W, np.array(z), VSZ, ALPHA, LAM,
                                         GAMMA)["total"] for z in parts])
    p = np.exp(logp - logp.max())
    p /= p.sum()
    z = np.array(parts)
    same = (z[:, :, None] == z[:, None, :]).astype(float)
    co = np.tensordot(p, same, axes=1)
    n_cat = np.bincount(z.max(axis=1) + 1, weights=p, minlength=TOK_W.size + 1)
    return co, n_cat


def test_partition_prior_equals_the_franchise_by_brute_force():
    rng = np.random.default_rng(0)
    parts = list(set_partitions(TOK_W.size))
    for idx in rng.choice(len(parts), size=12, replace=False):
        z = np.array(parts[idx])
        n_jk = np.zeros((3, z.max() + 1), np.int64)
        np.add.at(n_jk, (TOK_OBJ, z), 1)
        assert log_partition_prior(n_jk, LAM, GAMMA) == pytest.approx(
            math.log(brute_partition_prior(tuple(z), TOK_OBJ)), rel=1e-10)


def _big_int_prior(n_jk: np.ndarray, lam: int = 1) -> float:
    """log p(z) for an integer lam and gamma = 1 in exact integer arithmetic: the sum over the
    table counts of prod_jk s(n_jk, m_jk) lam^m_jk * prod_k (m_.k - 1)! / M! over
    prod_j lam (lam + 1) ... (lam + n_j - 1)."""
    def stirling_row(n):  # s(n, t) lam^t for t = 0..n: the coefficients of prod (x + i)
        row = [1]
        for i in range(n):
            row = [i * a + lam * b for a, b in zip(row + [0], [0] + row, strict=True)]
        return row

    def conv(a, b):
        out = [0] * (len(a) + len(b) - 1)
        for i, x in enumerate(a):
            for j, y in enumerate(b):
                out[i + j] += x * y
        return out

    top = [1]
    for k in range(n_jk.shape[1]):
        tables = [1]
        for n in n_jk[:, k]:
            if n:
                tables = conv(tables, stirling_row(int(n)))
        top = conv(top, [0] + [tables[m] * math.factorial(m - 1) for m in range(1, len(tables))])
    num, tail = 0, 1  # sum_M D(M) (M_max)! / M!
    for m in range(len(top) - 1, -1, -1):
        num += top[m] * tail
        tail *= max(m, 1)
    den = math.factorial(len(top) - 1) * math.prod(math.prod(range(lam, lam + int(n)))
                                                   for n in n_jk.sum(axis=1))
    return math.log(num) - math.log(den)


def test_partition_prior_on_large_counts_equals_integer_arithmetic():
    """Counts of the size the real data has (log weights spanning thousands of nats)."""
    n_jk = np.array([[180, 3, 0], [0, 150, 7], [40, 0, 220], [1, 0, 90]])
    assert log_partition_prior(n_jk, 1.0, 1.0) == pytest.approx(_big_int_prior(n_jk), abs=1e-8)
    # the order of the categories and objects does not matter
    assert log_partition_prior(n_jk[::-1, [2, 0, 1]], 1.0, 1.0) == pytest.approx(
        _big_int_prior(n_jk), abs=1e-8)
    # categories shared by many objects: Γ(m) at m = 640 tables is 1500 nats above the
    # weights that matter (a plain scaled convolution loses them: -83.6 here)
    n_jk = np.array([[80, 0]] * 8 + [[0, 30], [5, 20]])
    assert log_partition_prior(n_jk, 1.0, 1.0) == pytest.approx(_big_int_prior(n_jk), abs=1e-8)
    n_jk = np.array([[60, 0], [60, 0], [60, 0], [0, 60]])  # many tables per object
    assert log_partition_prior(n_jk, 1e4, 1.0) == pytest.approx(_big_int_prior(n_jk, 10_000),
                                                                 abs=1e-8)


def test_partition_prior_sums_to_one():
    obj = np.array([0, 0, 1, 1, 1])
    total = 0.0
    for z in set_partitions(obj.size):
        z = np.array(z)
        n_jk = np.zeros((2, z.max() + 1), np.int64)
        np.add.at(n_jk, (obj, z), 1)
        total += math.exp(log_partition_prior(n_jk, 0.7, 2.5))
    assert total == pytest.approx(1.0, rel=1e-10)


def test_log_data_is_the_polya_sequence():
    """Dirichlet-multinomial of one category = the product of Pólya predictive terms."""
    words = [0, 2, 0, 1, 0]
    a, v = 0.3, 3
    seq = 0.0
    counts = np.zeros(v)
    for n, w in enumerate(words):
        seq += math.log((counts[w] + a) / (n + v * a))
        counts[w] += 1
    got = log_data(counts[None, :].astype(int), [v], a)
    assert got == pytest.approx(seq, rel=1e-12)
    assert gammaln(1.0) == 0.0


def _chains(use_blocks: bool, n_chains: int, n_iter: int) -> np.ndarray:
    obj_start = np.searchsorted(TOK_OBJ, np.arange(4)).astype(np.int64)
    word_mod = np.repeat(np.arange(2), VSZ).astype(np.int64)
    out = []
    for c in range(n_chains):
        res = run_chain(1000 + c, obj_start, TOK_OBJ, TOK_MOD, TOK_W, word_mod, VSZ, ALPHA,
                        TOK_OBJ.copy(), 32, n_iter, 0, LAM, GAMMA, False,
                        np.ones(4), use_blocks, True)
        assert res[0].size, "category slots exhausted"
        out.append(res[8])
    return np.stack(out)  # (chains, sweeps, features)


@pytest.mark.parametrize("use_blocks", [True, False], ids=["blocks", "tokens-only"])
def test_sampler_visits_partitions_with_exact_probabilities(use_blocks):
    co, n_cat = exact_distribution()
    states = _chains(use_blocks, n_chains=16, n_iter=40_000)[:, 100:]
    same = (states[:, :, :, None] == states[:, :, None, :]).mean(axis=1)  # (chains, f, f)
    srt = np.sort(states, axis=2)
    k = 1 + (np.diff(srt, axis=2) != 0).sum(axis=2)  # distinct categories per state
    k_freq = np.stack([np.bincount(kc, minlength=TOK_W.size + 1) / kc.size for kc in k])
    for name, est, exact in (("co-clustering", same, co), ("categories", k_freq, n_cat)):
        mean = est.mean(axis=0)
        se = est.std(axis=0, ddof=1) / np.sqrt(est.shape[0])
        bias = mean - exact
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(se > 0, bias / se, 0.0)
        bad = (np.abs(bias) > 0.005) & (np.abs(z) > 5)
        assert not bad.any(), (name, np.round(bias[bad], 4), np.round(z[bad], 1))
