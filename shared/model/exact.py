"""Exact mutual information by enumeration: the test oracle of ``shared.model.infogain``.

Same model as the estimator: the latent is a particle k, uniform over the K given particles;
given k, modality m yields X^m ~ Multinomial(N^m, p_k^m) with p_k^m = w_k @ phi^m, the
modalities independent given k. Then

    I(k; X^A) = (1/K) sum_k sum_x P(x | k) [log P(x | k) - log (1/K) sum_k' P(x | k')],

summed over every joint count vector x (the product over m in A of the compositions of N^m into
V^m parts). About the category c of a feature (P(c | k) = w_kc, the estimator's default target):

    I(c; X^A) = H(c) - sum_x P(x) H(c | x),   P(c | x) = sum_k P(x | k) w_kc / sum_k P(x | k).
 Only for small cases: the number of outcomes is bounded by ``max_outcomes``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np
from scipy.special import entr, gammaln, logsumexp

from shared.model.errors import ModelError
from shared.model.infogain import check_n_features, check_stochastic, check_target


def compositions(n: int, v: int) -> np.ndarray:
    """All count vectors of length v summing to n, shape (C(n+v-1, v-1), v) (stars and bars)."""
    rows = []
    for bars in itertools.combinations(range(n + v - 1), v - 1):
        edges = (-1, *bars, n + v - 1)
        rows.append([edges[i + 1] - edges[i] - 1 for i in range(v)])
    return np.asarray(rows, dtype=np.int64)


def _log_multinomial(counts: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(K, n_outcomes) log Mult(counts | N, p_k) for every particle k and outcome."""
    n = counts.sum(axis=1)
    log_coef = gammaln(n + 1.0) - gammaln(counts + 1.0).sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        logp = np.log(p)
        # 0 * log 0 = 0: a zero count contributes nothing even where p is 0
        terms = np.where(counts[None, :, :] > 0, counts[None, :, :] * logp[:, None, :], 0.0)
    return log_coef[None, :] + terms.sum(axis=2)


def exact_information_gain(particles, phis, n_features, max_outcomes: int = 2_000_000,
                           target: str = "particle") -> float:
    """I(k; X^A) (target "particle") or I(c; X^A) (target "category") in nats, k uniform over
    the rows of `particles` (K, C+1).

    `phis`: one (C+1, V) array or a sequence of them (the modalities of A, observed jointly);
    `n_features`: an int or one int per modality.
    """
    particles = check_stochastic("particles", particles)
    if isinstance(phis, np.ndarray) and phis.ndim == 2:
        phis = [phis]
    phis = [check_stochastic(f"phis[{i}]", phi) for i, phi in enumerate(phis)]
    if not phis:
        return 0.0
    if isinstance(n_features, (int, np.integer)):
        n_features = [n_features] * len(phis)
    if len(n_features) != len(phis):
        raise ModelError(
            f"n_features has {len(n_features)} entries for {len(phis)} modalities")
    ns = [check_n_features(f"n_features[{i}]", n) for i, n in enumerate(n_features)]
    for i, phi in enumerate(phis):
        if phi.shape[0] != particles.shape[1]:
            raise ModelError(
                f"phis[{i}] has {phi.shape[0]} rows but particles have {particles.shape[1]}")
    sizes = [math.comb(n + p.shape[1] - 1, p.shape[1] - 1) for p, n in zip(phis, ns, strict=True)]
    if math.prod(sizes) > max_outcomes:
        raise ModelError(f"too many outcomes to enumerate: {math.prod(sizes)} > {max_outcomes}")

    k = particles.shape[0]
    joint = np.zeros((k, 1))
    for phi, n in zip(phis, ns, strict=True):
        ll = _log_multinomial(compositions(n, phi.shape[1]), particles @ phi)
        joint = (joint[:, :, None] + ll[:, None, :]).reshape(k, -1)
    log_marginal = logsumexp(joint, axis=0) - math.log(k)
    if check_target(target) == "category":
        post = np.exp(joint - logsumexp(joint, axis=0)[None, :]).T @ particles  # (x, C+1)
        h_post = entr(post).sum(axis=1)
        return float(entr(particles.mean(axis=0)).sum()) - float(np.exp(log_marginal) @ h_post)
    prob = np.exp(joint)
    with np.errstate(invalid="ignore"):
        integrand = np.where(prob > 0, prob * (joint - log_marginal[None, :]), 0.0)
    return float(integrand.sum() / k)


def exact_set_function(particles, phis: Sequence[np.ndarray], n_features: Sequence[int],
                       target: str = "particle"):
    """f(A) = I(k; X^A) (or I(c; X^A)) for index subsets A of `phis`, memoised (for
    submodularity checks)."""
    cache: dict[frozenset, float] = {}

    def f(subset) -> float:
        key = frozenset(subset)
        if key not in cache:
            idx = sorted(key)
            cache[key] = exact_information_gain(
                particles, [phis[i] for i in idx], [n_features[i] for i in idx],
                target=target) if idx else 0.0
        return cache[key]

    return f
