"""Posterior predictive draws and p-values (shared.model.predictive)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from shared.model.predictive import draw_observation, log_predictive, predictive_pvalue


def _params(phis):
    return SimpleNamespace(modalities=tuple(f"m{i}" for i in range(len(phis))),
                           phi=tuple(np.asarray(p, dtype=np.float64) for p in phis),
                           n_features=np.full(len(phis), 20, dtype=np.int64))


def _belief(seed=0, k=200, c=4):
    rng = np.random.default_rng(seed)
    return SimpleNamespace(particles=rng.dirichlet(np.full(c, 0.5), size=k))


def _phis(seed=1, c=4, v=(6, 9)):
    rng = np.random.default_rng(seed)
    return [rng.dirichlet(np.full(n, 0.5), size=c) for n in v]


def test_draw_has_the_totals_and_one_particle_for_every_modality():
    eps = 1e-9  # category 0 emits word 0 only, category 1 word 1 only, in both modalities
    phi = np.array([[1 - eps, eps, 0.0], [eps, 1 - eps, 0.0]])
    phi /= phi.sum(axis=1, keepdims=True)
    params = _params([phi, phi])
    belief = SimpleNamespace(particles=np.array([[1.0, 0.0], [0.0, 1.0]]))
    rng = np.random.default_rng(0)
    for _ in range(40):
        bags = draw_observation(belief, params, {"m0": 7, "m1": 12}, rng)
        assert bags["m0"].dtype == np.int64 and bags["m0"].sum() == 7 and bags["m1"].sum() == 12
        # the same particle (category) served both modalities
        assert np.argmax(bags["m0"]) == np.argmax(bags["m1"])
    with pytest.raises(ValueError, match=r"totals\['m1'\]"):
        draw_observation(belief, params, {"m1": 0}, rng)


def test_log_predictive_matches_a_direct_sum():
    belief, phis = _belief(), _phis()
    bag = np.array([3, 0, 1, 2, 0, 4])
    mix = belief.particles @ phis[0]
    direct = np.log(np.mean(np.prod(mix ** bag, axis=1)))
    assert log_predictive(belief.particles, phis[0], bag[None, :])[0] == pytest.approx(direct)


def test_pvalue_is_uniform_for_bags_the_model_draws():
    belief, phis = _belief(), _phis()
    params = _params(phis)
    rng = np.random.default_rng(5)
    p = np.array([predictive_pvalue(belief, params, "m1",
                                    draw_observation(belief, params, {"m1": 20}, rng)["m1"],
                                    n_draws=400, seed=i) for i in range(300)])
    # uniform: mean 0.5 (sd 0.017 over 300), 10 % below 0.1 (sd 1.7 %); bounds at 3 sd
    assert abs(p.mean() - 0.5) < 0.05
    assert 0.05 <= np.mean(p < 0.1) <= 0.15


def test_pvalue_flags_a_bag_the_model_does_not_expect():
    belief, phis = _belief(), _phis()
    params = _params(phis)
    least = np.argmin((belief.particles @ phis[0]).mean(axis=0))
    odd = np.zeros(6, dtype=np.int64)
    odd[least] = 20  # every feature on the least probable word
    assert predictive_pvalue(belief, params, "m0", odd, n_draws=999, seed=0) == 1 / 1000


@pytest.mark.parametrize("bag, kw, match", [
    (np.ones(5, dtype=np.int64), {}, r"bag: shape \(5,\), expected \(6,\)"),
    (np.zeros(6, dtype=np.int64), {}, "bag total"),
    (np.ones(6, dtype=np.int64), {"n_draws": 0}, "n_draws"),
    (np.ones(6, dtype=np.int64), {"m": "zz"}, "unknown modality 'zz'"),
])
def test_bad_inputs_are_named(bag, kw, match):
    params = _params(_phis())
    m = kw.pop("m", "m0")
    with pytest.raises(ValueError, match=match):
        predictive_pvalue(_belief(), params, m, bag, **kw)
