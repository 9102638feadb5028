"""The MHDP's collapsed log joint log p(x, z | lam, gamma, alpha) of a categorisation z, with
the category word distributions, the object mixtures pi_j and the global weights beta all
integrated out. Unlike the sampler's own `joint_loglik` (which conditions on its current beta
draw), it is a function of the partition alone, so states of different chains and seeds, or
a reference partition, can be compared on it.

Chinese restaurant franchise: object j seats its n_j features at tables by a CRP(lam), each
table takes a category by a CRP(gamma). Given z, summing over the seatings that agree with it
(Stirling numbers of the first kind s(n, t) count the seatings of n features at t tables,
weighted by prod (size - 1)!), with m_jk tables of object j serving category k:

    p(z) = prod_j Γ(lam)/Γ(lam + n_j) * sum_m [ prod_jk s(n_jk, m_jk) lam^m_jk ]
           * gamma^K prod_k Γ(m_.k) * Γ(gamma)/Γ(gamma + m_..),

the probability of the partition of the features into categories (labels unordered). The data
term is the Dirichlet-multinomial per category and modality. The sum over table counts is
done by log-space convolutions (exact up to tails far below every peak).
"""

from __future__ import annotations

import numpy as np
from scipy.special import gammaln


def log_stirling_first(n_max: int) -> np.ndarray:
    """(n_max + 1, n_max + 1) table of log s(n, t) (unsigned), -inf where s = 0."""
    table = np.full((n_max + 1, n_max + 1), -np.inf)
    table[0, 0] = 0.0
    for n in range(n_max):
        # s(n + 1, t) = n s(n, t) + s(n, t - 1)
        prev = table[n]
        shifted = np.concatenate([[-np.inf], prev[:-1]])
        with np.errstate(divide="ignore"):
            table[n + 1] = np.logaddexp(np.log(n) + prev if n > 0 else np.full_like(prev, -np.inf),
                                        shifted)
    return table


def _trim(v: np.ndarray, depth: float = 60.0) -> np.ndarray:
    """Drop the tail beyond the peak where log-weights are `depth` nats below it."""
    keep = np.flatnonzero(v > v.max() - depth)
    return v[: keep[-1] + 1]


def _log_convolve(a: np.ndarray, b: np.ndarray, kernel=None) -> np.ndarray:
    """out[t] = log sum_{i + j = t} exp(a[i] + b[j] (+ kernel(i, j))), exactly in log space."""
    pair = a[:, None] + b[None, :]
    if kernel is not None:
        pair = pair + kernel(np.arange(a.size)[:, None], np.arange(b.size)[None, :])
    out = np.full(a.size + b.size - 1, -np.inf)
    for i in range(a.size):  # anti-diagonals, one row at a time
        out[i:i + b.size] = np.logaddexp(out[i:i + b.size], pair[i])
    return out


def _log_beta(i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """log B(i, j) = log Γ(i)Γ(j)/Γ(i + j) for table counts (0 where either is 0)."""
    with np.errstate(invalid="ignore"):
        return np.where((i > 0) & (j > 0),
                        gammaln(np.maximum(i, 1)) + gammaln(np.maximum(j, 1))
                        - gammaln(np.maximum(i + j, 1)), 0.0)


def log_partition_prior(n_jk: np.ndarray, lam: float, gamma: float,
                        stirling: np.ndarray | None = None) -> float:
    """log p(z) of the features' partition into categories, from the (objects, categories)
    counts n_jk (columns that are all zero are ignored).

    Per category, the object-level weights prod_j s(n_jk, m_jk) lam^m_jk are convolved over
    objects into A_k(m_.k); over categories, D(M) = sum prod_k A_k(m_k) Γ(m_k) / Γ(M) is built
    one category at a time with the factor B(M', m) = Γ(M')Γ(m)/Γ(M' + m) <= 1, so no term
    grows on the way; p(z) ∝ gamma^K sum_M D(M) Γ(M)Γ(gamma)/Γ(gamma + M). Every weight falls
    off fast beyond its peak in m; tails 60 nats below the peak are dropped."""
    n_jk = np.asarray(n_jk, dtype=np.int64)
    n_jk = n_jk[:, n_jk.sum(axis=0) > 0]
    if stirling is None:
        stirling = log_stirling_first(int(n_jk.max()))
    log_lam = np.log(lam)
    top = None
    for k in range(n_jk.shape[1]):
        tables = None  # log A_k(m), m = 0, 1, ...
        for n in n_jk[:, k][n_jk[:, k] > 0]:
            row = _trim(stirling[n, :n + 1] + np.arange(n + 1) * log_lam)
            tables = row if tables is None else _trim(_log_convolve(tables, row))
        top = tables if top is None else _trim(_log_convolve(top, tables, _log_beta))
    m_all = np.arange(top.size)
    with np.errstate(invalid="ignore"):
        terms = np.where(m_all > 0, top + gammaln(np.maximum(m_all, 1)) + gammaln(gamma)
                         - gammaln(gamma + m_all), -np.inf)
    log_sum = np.logaddexp.reduce(terms[np.isfinite(terms)])
    n_j = n_jk.sum(axis=1)
    n_j = n_j[n_j > 0]
    return float(n_jk.shape[1] * np.log(gamma) + log_sum
                 + np.sum(gammaln(lam) - gammaln(lam + n_j)))


def log_data(n_kw: np.ndarray, vocab_sizes, alpha) -> float:
    """log p(x | z): Dirichlet-multinomial of every (category, modality) from the
    (categories, concatenated vocabulary) word counts."""
    n_kw = np.asarray(n_kw, dtype=np.int64)
    n_kw = n_kw[n_kw.sum(axis=1) > 0]
    offsets = np.concatenate([[0], np.cumsum(vocab_sizes)])
    alpha = np.broadcast_to(np.asarray(alpha, dtype=np.float64), (len(vocab_sizes),))
    ll = 0.0
    for m, a in enumerate(alpha):
        block = n_kw[:, offsets[m]:offsets[m + 1]]
        v = block.shape[1]
        n_k = block.sum(axis=1)
        ll += float(np.sum(gammaln(v * a) - gammaln(n_k + v * a)))
        ll += float(np.sum(gammaln(block + a) - gammaln(a)))
    return ll


def collapsed_log_joint(tok_obj: np.ndarray, tok_w: np.ndarray, z: np.ndarray,
                        vocab_sizes, alpha, lam: float, gamma: float) -> dict[str, float]:
    """{"data", "prior", "total"}: log p(x | z), log p(z) and their sum for token assignments
    z (any integer labels)."""
    z = np.asarray(z)
    _, zc = np.unique(z, return_inverse=True)
    n_cat = int(zc.max()) + 1
    n_obj = int(np.max(tok_obj)) + 1
    n_jk = np.zeros((n_obj, n_cat), np.int64)
    np.add.at(n_jk, (tok_obj, zc), 1)
    n_kw = np.zeros((n_cat, int(np.sum(vocab_sizes))), np.int64)
    np.add.at(n_kw, (zc, tok_w), 1)
    data = log_data(n_kw, vocab_sizes, alpha)
    prior = log_partition_prior(n_jk, lam, gamma)
    return {"data": data, "prior": prior, "total": data + prior}
