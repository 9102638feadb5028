"""Information-gain estimators (about the category, the default, and about the particle, paper
eq. 3) against exact enumeration, and their properties.

Estimator cases use a fixed set of Kp distinct particles, each repeated 2000 / Kp times, so the
estimator's K = 2000 joint samples cover the particle set exactly (its denominator is then the
exact mixture; only the hypothetical observations are random). One test instead draws the 2000
particles uniformly from the set.
"""

from __future__ import annotations

import itertools
from types import SimpleNamespace

import numpy as np
import pytest

from shared.model.exact import compositions, exact_information_gain, exact_set_function
from shared.model.infogain import (
    GainEstimate,
    information_gain,
    information_gains,
    remaining_divergence,
    set_information_gain,
)

K = 2000


def _model(seed, kp, c1, v, n_mod, a_w=0.3, a_phi=0.3):
    rng = np.random.default_rng(seed)
    w = rng.dirichlet(np.full(c1, a_w), size=kp)
    phis = [rng.dirichlet(np.full(v, a_phi), size=c1) for _ in range(n_mod)]
    return w, phis


def _params(phis, ns):
    return SimpleNamespace(modalities=tuple(f"m{i}" for i in range(len(phis))),
                           phi=tuple(phis), n_features=np.asarray(ns, dtype=np.int64))


# (model seed, distinct particles, C+1, V, N, modalities observed jointly)
CASES = [(0, 10, 5, 4, 8, 1), (2, 6, 6, 3, 12, 1), (1, 16, 6, 4, 6, 1),
         (0, 10, 5, 3, 4, 2), (1, 12, 6, 3, 3, 3)]


@pytest.mark.parametrize("target", ["category", "particle"])
@pytest.mark.parametrize("case", CASES)
def test_estimate_within_5_percent_of_exact(case, target):
    mseed, kp, c1, v, n, n_mod = case
    w, phis = _model(mseed, kp, c1, v, n_mod)
    exact = exact_information_gain(w, phis, n, target=target)
    params = _params(phis, [n] * n_mod)
    parts = np.repeat(w, K // kp, axis=0)
    ests = [set_information_gain(parts, params, params.modalities, seed=s, target=target)
            for s in range(32)]
    values = np.array([e.value for e in ests])
    # one estimate's spread at K = 2000 is ~2-3 % here: its RMS error over 32 seeds must be
    # within 5 %, the mean (the estimator's bias) within 1.5 %
    assert np.sqrt(np.mean((values - exact) ** 2)) <= 0.05 * exact
    assert abs(values.mean() - exact) <= 0.015 * exact
    for e in ests:
        assert abs(e.value - exact) <= 4 * e.stderr


def test_single_modality_entry_points_agree_with_set_version():
    w, phis = _model(3, 8, 4, 5, 1)
    parts = np.repeat(w, 100, axis=0)
    params = _params(phis, [5])
    a = information_gain(parts, phis[0], 5, seed=11)
    b = information_gains(parts, params, ["m0"], seed=11)["m0"]
    c = set_information_gain(parts, params, ["m0"], seed=11)
    assert a == b == c


@pytest.mark.parametrize("target", ["category", "particle"])
def test_particles_drawn_uniformly_from_the_set(target):
    w, phis = _model(0, 10, 5, 4, 1)
    exact = exact_information_gain(w, phis, 8, target=target)
    values = []
    for s in range(8):
        idx = np.random.default_rng(100 + s).integers(0, len(w), K)
        values.append(information_gain(w[idx], phis[0], 8, seed=s, target=target).value)
    assert abs(np.mean(values) - exact) <= 0.05 * exact


def test_nonnegative_up_to_stderr():
    for s in range(6):
        w, phis = _model(s, 20, 6, 5, 1, a_w=2.0, a_phi=3.0)  # weakly informative
        g = information_gain(np.repeat(w, 25, axis=0), phis[0], 3, seed=s)
        assert g.value >= -2 * g.stderr
        assert g.stderr > 0


def test_uninformative_modality_is_zero():
    w, _ = _model(0, 10, 5, 4, 1)
    row = np.random.default_rng(1).dirichlet(np.ones(4))
    phi = np.tile(row, (5, 1))
    assert exact_information_gain(w, phi, 6) == pytest.approx(0.0, abs=1e-12)
    g = information_gain(np.repeat(w, 100, axis=0), phi, 6, seed=0)
    assert abs(g.value) < 1e-5 and g.stderr < 1e-5


def test_fully_informative_modality_reaches_log_k():
    eye = np.eye(4)
    phi = eye  # category c emits only word c
    g = information_gain(np.repeat(eye, 250, axis=0), phi, 3, seed=0)
    assert g.value == pytest.approx(np.log(4), abs=1e-5)
    assert exact_information_gain(eye, phi, 3) == pytest.approx(np.log(4), abs=1e-12)


def test_common_random_numbers_across_candidates():
    w, phis = _model(5, 12, 5, 4, 1)
    twin = phis[0].copy()
    rng = np.random.default_rng(9)
    near = 0.97 * phis[0] + 0.03 * rng.dirichlet(np.ones(4), size=5)  # slightly less informative
    params = _params([phis[0], twin, near], [6, 6, 6])
    parts = np.repeat(w, 50, axis=0)
    true_gap = exact_information_gain(w, phis[0], 6) - exact_information_gain(w, near, 6)
    assert true_gap > 0
    crn_gaps, indep_gaps = [], []
    for s in range(40):
        g = information_gains(parts, params, ["m0", "m1", "m2"], seed=s)
        assert g["m0"] == g["m1"]  # identical modalities: identical estimates, never a noisy tie
        if s < 5:  # batch and one-at-a-time evaluation agree (lazy greedy relies on it)
            assert information_gains(parts, params, ["m2"], seed=s)["m2"] == g["m2"]
        crn_gaps.append(g["m0"].value - g["m2"].value)
        indep_gaps.append(information_gain(parts, phis[0], 6, seed=s).value
                          - information_gain(parts, near, 6, seed=1000 + s).value)
    crn_gaps, indep_gaps = np.array(crn_gaps), np.array(indep_gaps)
    # measured over 100 seeds: right order 94% with CRN vs 67% independent; sd 4x smaller
    assert np.mean(crn_gaps > 0) >= 0.85
    assert np.mean(crn_gaps > 0) > np.mean(indep_gaps > 0)
    assert np.std(crn_gaps) < 0.5 * np.std(indep_gaps)


def test_exact_category_gain_is_monotone_on_random_models():
    checked = 0
    for s in range(6):
        w, phis = _model(s, 6, 4, 3, 4, a_w=0.5, a_phi=0.5)
        f = exact_set_function(w, phis, [2, 3, 2, 3], target="category")
        subsets = [frozenset(c) for r in range(4) for c in itertools.combinations(range(4), r)]
        for a in subsets:
            for m in set(range(4)) - a:
                assert f(a | {m}) >= f(a) - 1e-12
                checked += 1
    assert checked == 6 * 32


def _expected_kl_to_final(w, phis, ns, first):
    """E_x KL(P(c | x_all) || P(c | x_first)) by enumeration: the experiment's score of
    observing modality `first` before the others, in expectation under the model."""
    from scipy.special import logsumexp

    from shared.model.exact import _log_multinomial

    lls = [_log_multinomial(compositions(n, phi.shape[1]), w @ phi)
           for phi, n in zip(phis, ns, strict=True)]
    joint = lls[0][:, :, None] + lls[1][:, None, :]  # (K, x0, x1)
    k = w.shape[0]
    p_x = np.exp(logsumexp(joint, axis=0) - np.log(k))
    post_all = np.einsum("kab,kc->abc", np.exp(joint - logsumexp(joint, axis=0)), w)
    part = lls[first]
    post_first = np.exp(part - logsumexp(part, axis=0)).T @ w  # (x_first, C+1)
    post_first = post_first[:, None, :] if first == 0 else post_first[None, :, :]
    kl = (post_all * (np.log(post_all) - np.log(post_first))).sum(axis=2)
    return float((p_x * kl).sum())


def test_the_category_gain_is_what_the_kl_to_the_final_state_scores():
    """Chain rule (METHOD.md section 4): E KL(P(c | X^{m,m'}) || P(c | X^m)) = I(c; X^{m,m'})
    - I(c; X^m), so the larger category gain leaves the smaller expected KL to the final
    state. The particle gain obeys the same identity for the particle posterior, not for the
    category posterior the KL scores: on this model (2 of the first 40 seeds of _model) it
    ranks the two modalities the other way."""
    w, phis = _model(2, 8, 4, 3, 2, a_w=0.5, a_phi=0.5)
    ns = [3, 3]
    both = exact_information_gain(w, phis, ns, target="category")
    kl = [_expected_kl_to_final(w, phis, ns, m) for m in (0, 1)]
    cat = [exact_information_gain(w, phis[m], ns[m], target="category") for m in (0, 1)]
    part = [exact_information_gain(w, phis[m], ns[m], target="particle") for m in (0, 1)]
    for m in (0, 1):
        assert kl[m] == pytest.approx(both - cat[m], abs=1e-10)
    assert np.argmax(cat) == np.argmin(kl)
    assert np.argmax(part) != np.argmin(kl)


def test_exact_gain_is_monotone_and_submodular_on_random_models():
    checked = 0
    for s in range(6):
        w, phis = _model(s, 6, 4, 3, 4, a_w=0.5, a_phi=0.5)
        f = exact_set_function(w, phis, [2, 3, 2, 3])
        ground = range(4)
        subsets = [frozenset(c) for r in range(5) for c in itertools.combinations(ground, r)]
        for a in subsets:
            for m in set(ground) - a:
                assert f(a | {m}) >= f(a) - 1e-12  # non-decreasing
                for b in subsets:
                    if a <= b and m not in b:
                        assert f(a | {m}) - f(a) >= f(b | {m}) - f(b) - 1e-12  # submodular
                        checked += 1
    assert checked > 300


def test_remaining_divergence_is_the_joint_gain_of_the_unobserved():
    w, phis = _model(4, 8, 4, 3, 3)
    params = _params(phis, [3, 3, 3])
    parts = np.repeat(w, 125, axis=0)
    belief = SimpleNamespace(particles=parts, observed=("m1",))
    r = remaining_divergence(belief, params, seed=3)
    assert r == set_information_gain(parts, params, ["m0", "m2"], seed=3)
    exact = exact_information_gain(w, [phis[0], phis[2]], [3, 3], target="category")
    assert abs(r.value - exact) <= 4 * r.stderr
    done = SimpleNamespace(particles=parts, observed=params.modalities)
    assert remaining_divergence(done, params, seed=3) == GainEstimate(0.0, 0.0)


def test_deterministic_for_a_seed():
    w, phis = _model(0, 10, 5, 4, 1)
    parts = np.repeat(w, 30, axis=0)
    assert information_gain(parts, phis[0], 8, 5) == information_gain(parts, phis[0], 8, 5)
    assert information_gain(parts, phis[0], 8, 5) != information_gain(parts, phis[0], 8, 6)


def test_compositions_enumerates_all_count_vectors():
    c = compositions(4, 3)
    assert c.shape == (15, 3) and np.all(c.sum(axis=1) == 4)
    assert len({tuple(r) for r in c}) == 15


@pytest.mark.parametrize("mutate, match", [
    (lambda p, phi, n: (np.where(p == p.max(), np.nan, p), phi, n), "particles"),
    (lambda p, phi, n: (p * 1.1, phi, n), "particles"),
    (lambda p, phi, n: (p, phi[:, :-1] * 2, n), "phi_m"),
    (lambda p, phi, n: (p, phi[:-1], n), "phi_m"),
    (lambda p, phi, n: (p[:, :-1], phi, n), "particles"),
    (lambda p, phi, n: (p, phi, 0), "n_features"),
    (lambda p, phi, n: (p, phi, 2.5), "n_features"),
    (lambda p, phi, n: (p, -phi, n), "phi_m"),
])
def test_bad_inputs_rejected(mutate, match):
    w, phis = _model(0, 10, 5, 4, 1)
    p, phi, n = mutate(w, phis[0], 3)
    with pytest.raises(ValueError, match=match):
        information_gain(p, phi, n, seed=0)


def test_unknown_modality_and_bad_params_rejected():
    w, phis = _model(0, 10, 5, 4, 2)
    params = _params(phis, [3, 3])
    with pytest.raises(ValueError, match="unknown modality 'x'"):
        information_gains(w, params, ["m0", "x"], seed=0)
    with pytest.raises(ValueError, match="duplicates"):
        set_information_gain(w, params, ["m0", "m0"], seed=0)
    with pytest.raises(ValueError, match="n_features"):
        information_gains(w, _params(phis, [3, 0]), ["m1"], seed=0)
    with pytest.raises(ValueError, match="observed"):
        remaining_divergence(SimpleNamespace(particles=w, observed=("zz",)), params, seed=0)
    with pytest.raises(ValueError, match="too many outcomes"):
        exact_information_gain(w, phis[0], 400, max_outcomes=1000)


def _reference(particles, phi, n, seed, target):
    """Plain float64 numpy estimate on the same hypothetical observations."""
    from scipy.special import logsumexp

    from shared.model.ig_kernels import mixture_counts
    from shared.model.infogain import _mixture, _stream_base

    p = _mixture(particles, phi)
    counts = mixture_counts(particles, phi, _stream_base(seed, 0), n,
                            np.empty((0, 0), dtype=np.float32)).astype(np.float64)
    loglik = counts @ np.log(np.maximum(p, 1e-30)).T
    if target == "category":
        post = np.exp(loglik - logsumexp(loglik, axis=1, keepdims=True)) @ particles
        prior = particles.mean(axis=0)
        return -(prior * np.log(prior)).sum() + (post * np.log(post)).sum(axis=1).mean()
    terms = np.diag(loglik) - (logsumexp(loglik, axis=1) - np.log(len(particles)))
    return terms.mean()


@pytest.mark.parametrize("target", ["category", "particle"])
@pytest.mark.parametrize("repeat", [1, 40])  # distinct particles / repeated (deduplicated)
def test_kernel_matches_float64_reference(repeat, target):
    w, phis = _model(8, 1000 // repeat, 6, 5, 1, a_w=0.5)
    parts = np.repeat(w, repeat, axis=0)
    got = information_gain(parts, phis[0], 7, seed=4, target=target).value
    assert got == pytest.approx(_reference(parts, phis[0], 7, 4, target), abs=2e-5)


def test_beyond_the_cap_an_estimate_is_eq3_on_a_seeded_subsample():
    from shared.model.infogain import capped

    w, phis = _model(11, 50, 4, 6, 2)
    parts = w[np.random.default_rng(3).integers(0, 50, 600)]
    params = _params(phis, [30, 30])
    sub = capped(parts, 7, 256)
    assert sub.shape == (256, 4)
    rows = {r.tobytes() for r in parts}
    assert all(r.tobytes() in rows for r in sub)  # rows of the belief, not new ones
    assert capped(parts, 7, 600) is parts and capped(parts, 7, 0) is parts
    assert not np.array_equal(capped(parts, 8, 256), sub)  # the seed picks the subsample
    got = information_gains(parts, params, ["m0", "m1"], seed=7, max_particles=256)
    want = information_gains(sub, params, ["m0", "m1"], seed=7, max_particles=0)
    assert got == want
    assert set_information_gain(parts, params, ["m0", "m1"], 7, max_particles=256) == \
        set_information_gain(sub, params, ["m0", "m1"], 7, max_particles=0)
    assert got["m0"].value > 0.05


def test_the_cap_keeps_common_random_numbers_across_candidates():
    w, phis = _model(12, 3000, 4, 6, 1)
    params = _params([phis[0], phis[0].copy()], [40, 40])
    g = information_gains(w, params, ["m0", "m1"], seed=3, max_particles=500)
    assert g["m0"] == g["m1"]


@pytest.mark.parametrize("cap", [1, -1, 2.5, True, "10"])
def test_a_bad_cap_is_refused_by_name(cap):
    w, phis = _model(13, 10, 3, 4, 1)
    with pytest.raises(ValueError, match="max_particles"):
        information_gain(w, phis[0], 10, seed=0, max_particles=cap)
