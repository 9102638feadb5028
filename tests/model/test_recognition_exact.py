"""Recognition against the exact posterior of tiny frozen models.

The enumerator below is written for this test only and shares no code with the sampler. With
the model frozen (phi, beta, lam) and pi ~ Dir(lam beta) integrated out, the assignments z of
the object's N features have

    p(z | x) ∝ prod_k Γ(lam beta_k + n_k) / Γ(lam beta_k) * prod_n phi_{z_n}(x_n),

which depends on z only through the category counts n. Summing the likelihood over all z with
counts n is a polynomial product over features (one factor sum_k phi_k(x_n) t_k per feature),
done here by dynamic programming over count vectors. The exact posterior is then
E[(n + lam beta) / (N + lam)], the mean of recognition's Rao-Blackwellised particles.

The pooled estimate of 16 independent chains is compared with it by a z-score whose standard
error is the spread of the 16 chain means (autocorrelation included).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import gammaln

from shared.model.params import ModelParams
from shared.model.recognition import recognize

N_CHAINS = 16
PER_CHAIN = 20_000


def exact_posterior(phi: list[np.ndarray], beta: np.ndarray, lam: float,
                    bags: dict[int, np.ndarray]) -> np.ndarray:
    """E[(n + lam beta) / (N + lam) | x] by enumerating the category count vectors n."""
    n_cat = beta.size
    lik = [phi[m][:, w] for m, bag in bags.items() for w in np.repeat(np.arange(bag.size), bag)]
    n_feat = len(lik)
    log_e = np.full((n_feat + 1,) * n_cat, -np.inf)
    log_e[(0,) * n_cat] = 0.0
    for f in lik:  # log E[n] = log sum over z with counts n of prod phi
        terms = []
        for k in range(n_cat):
            shifted = np.full_like(log_e, -np.inf)
            src = [slice(None)] * n_cat
            dst = [slice(None)] * n_cat
            src[k], dst[k] = slice(0, n_feat), slice(1, n_feat + 1)
            shifted[tuple(dst)] = log_e[tuple(src)] + np.log(f[k])
            terms.append(shifted)
        log_e = np.logaddexp.reduce(np.stack(terms), axis=0)
    grids = np.meshgrid(*[np.arange(n_feat + 1)] * n_cat, indexing="ij")
    lb = lam * beta
    log_p = log_e + sum(gammaln(lb[k] + grids[k]) - gammaln(lb[k]) for k in range(n_cat))
    p = np.exp(log_p - log_p.max())
    p /= p.sum()
    return np.array([(p * (grids[k] + lb[k])).sum() for k in range(n_cat)]) / (n_feat + lam)


def _model(seed: int, lam: float) -> ModelParams:
    """3 categories + the new slot, 2 modalities of 4 words, raw counts (weights 0)."""
    rng = np.random.default_rng(seed)
    phi = []
    for _ in range(2):
        rows = rng.dirichlet(np.full(4, 0.7), size=3)
        phi.append(np.vstack([rows, np.full(4, 0.25)]))
    beta = np.array([0.34, 0.3, 0.26, 0.1])
    return ModelParams(modalities=("a", "b"), phi=tuple(phi), beta=beta, lam=lam,
                       weights=np.zeros(2), n_features=np.array([7, 7]))


def _bag(rng, params: ModelParams, mix: dict[int, int], modality: int) -> np.ndarray:
    """Counts of `mix[k]` features drawn from category k's words, for every k in `mix`."""
    out = np.zeros(4, np.int64)
    for k, n in mix.items():
        out += rng.multinomial(n, params.phi[modality][k])
    return out


# (model seed, lam, {category: features} per modality)
CASES = [
    pytest.param(1, 1.0, ({0: 4, 2: 3}, {0: 2, 2: 2}), id="mixed-0-2-11"),
    pytest.param(2, 1.0, ({1: 5, 2: 4}, {1: 3, 2: 4}), id="mixed-1-2-16"),
    pytest.param(3, 1.0, ({2: 7}, {2: 6}), id="single-2-13"),
    pytest.param(4, 1.0, ({0: 3, 1: 3, 2: 3}, {0: 1, 1: 2, 2: 1}), id="three-way-13"),
    pytest.param(5, 2.0, ({0: 7, 2: 6}, {0: 6, 2: 7}), id="mixed-lam2-26"),
    pytest.param(6, 2.0, ({1: 4}, {0: 3}), id="disagree-lam2-7"),
]


@pytest.mark.parametrize("seed, lam, mixes", CASES)
def test_pooled_recognition_equals_exact_posterior(seed, lam, mixes):
    params = _model(seed, lam)
    rng = np.random.default_rng(100 + seed)
    obs = {m: _bag(rng, params, mix, i) for i, (m, mix) in enumerate(zip("ab", mixes,
                                                                          strict=True))}
    exact = exact_posterior(list(params.phi), params.beta, lam, dict(enumerate(obs.values())))
    belief = recognize(params, obs, n_samples=N_CHAINS * PER_CHAIN, seed=seed,
                       n_chains=N_CHAINS)
    chain_means = belief.particles.reshape(N_CHAINS, PER_CHAIN, -1).mean(axis=1)
    se = chain_means.std(axis=0, ddof=1) / np.sqrt(N_CHAINS)
    bias = belief.posterior - exact
    z = bias / se
    bad = (np.abs(bias) > 0.003) & (np.abs(z) > 5)
    assert not bad.any(), (f"exact {exact.round(4)} pooled {belief.posterior.round(4)} "
                           f"z {z.round(1)}")


def test_enumerator_on_a_hand_computed_case():
    """One feature, two categories: p(k) ∝ beta_k phi_k(x), particle (1{k} + lam beta)/(1 + lam)."""
    phi = [np.array([[0.8, 0.2], [0.3, 0.7]])]
    beta = np.array([0.6, 0.4])
    lam = 1.5
    got = exact_posterior(phi, beta, lam, {0: np.array([1, 0])})
    pz = beta * phi[0][:, 0] / (beta * phi[0][:, 0]).sum()
    np.testing.assert_allclose(got, (pz + lam * beta) / (1 + lam), rtol=1e-12)


def test_enumerator_counts_every_assignment():
    """Three features, brute force over all 3^3 assignments."""
    import itertools

    rng = np.random.default_rng(0)
    phi = [rng.dirichlet(np.ones(3), size=3)]
    beta = np.array([0.5, 0.3, 0.2])
    lam = 0.7
    bag = np.array([2, 0, 1])
    words = np.repeat(np.arange(3), bag)
    lb = lam * beta
    total = 0.0
    acc = np.zeros(3)
    for z in itertools.product(range(3), repeat=3):
        n = np.bincount(z, minlength=3)
        w = np.prod([phi[0][k, x] for k, x in zip(z, words, strict=True)]) * np.exp(
            np.sum(gammaln(lb + n) - gammaln(lb)))
        total += w
        acc += w * (n + lb) / (3 + lam)
    np.testing.assert_allclose(exact_posterior(phi, beta, lam, {0: bag}), acc / total,
                               rtol=1e-10)
