"""Sequential episodes (with a fake exact-Bayes recogniser), seed derivation, KL helper."""

from __future__ import annotations

import os
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from shared.model.episode import run_episode
from shared.model.metrics import kl_divergence
from shared.model.seeds import derive_seed

V, N = 6, 8


def _world(seed=0, n_cat=4):
    """Modalities of graded informativeness: 'u' uninformative, 'w' weak, 's' strong, plus
    'p' separating only categories {0,1} from {2,3} and 'q' separating {0,2} from {1,3}."""
    rng = np.random.default_rng(seed)
    base = rng.dirichlet(np.ones(V))
    distinct = rng.dirichlet(np.full(V, 0.3), size=n_cat)
    pair_p = rng.dirichlet(np.full(V, 0.3), size=2)[[0, 0, 1, 1]]
    pair_q = rng.dirichlet(np.full(V, 0.3), size=2)[[0, 1, 0, 1]]
    phis = {"u": np.tile(base, (n_cat, 1)), "w": 0.85 * base + 0.15 * distinct,
            "s": distinct, "p": pair_p, "q": pair_q}
    mods = tuple(phis)
    params = SimpleNamespace(modalities=mods, phi=tuple(phis[m] for m in mods),
                             n_features=np.full(len(mods), N, dtype=np.int64))
    return params


def fake_recognize(params, observation, n_samples=200, seed=0, calls=None):
    """Exact posterior over categories (uniform prior); particles are one-hot samples of it."""
    logpost = np.zeros(params.phi[0].shape[0])
    for m, x in observation.items():
        logpost += np.log(params.phi[params.modalities.index(m)]) @ np.asarray(x, float)
    post = np.exp(logpost - logpost.max())
    post /= post.sum()
    rng = np.random.default_rng(seed)
    particles = np.eye(post.size)[rng.choice(post.size, size=n_samples, p=post)]
    if calls is not None:
        calls.append(seed)
    return SimpleNamespace(posterior=particles.mean(axis=0), particles=particles,
                           observed=tuple(observation))


def _observer(params, category, seed=0):
    rng = np.random.default_rng(seed)
    bags = {m: rng.multinomial(N, params.phi[i][category]) for i, m in enumerate(params.modalities)}
    return lambda m: bags[m]


def _run(policy, seed=0, category=2, **kw):
    params = _world()
    return run_episode(params, _observer(params, category), ["u"], policy=policy, seed=seed,
                       n_samples=400, recognize=fake_recognize, **kw)


def test_greedy_episode_records_every_step():
    tr = _run("greedy")
    assert tr.stopped == "all_observed" and sorted(tr.order) == ["p", "q", "s", "w"]
    assert tr.order[0] == "s"  # the fully separating modality has the largest gain
    first = tr.steps[0]
    assert set(first.gains) == {"w", "s", "p", "q"} and first.n_ig_evaluations == 4
    assert [s.n_ig_evaluations for s in tr.steps] == [4, 3, 2, 1]
    assert tr.posteriors.shape == (5, 4)
    np.testing.assert_allclose(tr.posteriors.sum(axis=1), 1.0)
    assert tr.steps[-1].remaining_divergence.value == 0.0
    assert tr.initial_remaining.value > first.remaining_divergence.value


def test_lazy_greedy_same_choices_fewer_evaluations():
    # Re-planning is adaptive: after an observation a gain can exceed its stale bound, and only
    # then may lazy greedy choose differently. Where the two first differ, greedy's choice must
    # have gained over an earlier estimate of it (the stale bound lazy greedy trusted).
    same, diverged, lazy_evals, greedy_evals = 0, 0, 0, 0
    for seed in range(4):
        for cat in range(4):
            g = _run("greedy", seed=seed, category=cat)
            lazy = _run("lazy_greedy", seed=seed, category=cat)
            assert lazy.order[0] == g.order[0]  # step 1 evaluates everything
            same += lazy.order == g.order
            lazy_evals += lazy.n_ig_evaluations
            greedy_evals += g.n_ig_evaluations
            for s, (sg, sl) in enumerate(zip(g.steps, lazy.steps, strict=True)):
                for m, est in sl.gains.items():
                    assert est == sg.gains[m]  # same seeds: identical estimates
                if sg.modality != sl.modality:
                    diverged += 1
                    earlier = [t.gains[sg.modality].value for t in g.steps[:s]]
                    assert earlier and sg.gains[sg.modality].value > min(earlier)
                    break
    assert same + diverged == 16 and same > diverged
    assert lazy_evals < greedy_evals


def test_same_seed_same_trace_and_seeds_derived_per_step():
    a, b = _run("greedy", seed=3), _run("greedy", seed=3)
    assert a.order == b.order and a.steps[0].gains == b.steps[0].gains
    np.testing.assert_array_equal(a.posteriors, b.posteriors)
    calls = []
    params = _world()
    run_episode(params, _observer(params, 1), ["u"], policy="random", seed=5, n_samples=50,
                recognize=lambda *x, **k: fake_recognize(*x, **k, calls=calls))
    assert calls == [derive_seed(5, s, "recognize") for s in range(5)]


def test_random_and_fixed_policies():
    r1, r2 = _run("random", seed=1), _run("random", seed=1)
    assert r1.order == r2.order and sorted(r1.order) == ["p", "q", "s", "w"]
    assert r1.n_ig_evaluations == 0
    orders = {_run("random", seed=s).order for s in range(8)}
    assert len(orders) > 1
    fixed = _run(["q", "p"])
    assert fixed.order == ("q", "p") and fixed.policy == "fixed" and fixed.stopped == "budget"


def test_budget_and_stopping_threshold():
    assert _run("greedy", budget=2).order == ("s", _run("greedy", budget=2).order[1])
    assert len(_run("greedy", budget=2).steps) == 2
    tr = _run("greedy", stop_threshold=0.05)
    assert tr.stopped == "threshold"
    assert tr.steps[-1].remaining_divergence.value < 0.05
    assert all(s.remaining_divergence.value >= 0.05 for s in tr.steps[:-1])
    assert len(tr.steps) < 4
    assert _run("greedy", stop_threshold=100.0).steps == ()


def test_cost_aware_respects_time_budget():
    durations = {"u": 1.0, "w": 0.5, "s": 20.0, "p": 2.0, "q": 2.0}
    tr = _run("cost_aware", durations=durations, time_budget=5.0)
    assert tr.steps and tr.steps[-1].elapsed_s <= 5.0
    assert "s" not in tr.order  # too slow for the budget
    assert tr.stopped in ("time_budget", "no_gain", "all_observed")
    cheap = _run("greedy", durations=durations, time_budget=4.5)
    assert cheap.steps[-1].elapsed_s <= 4.5 and "s" not in cheap.order


def test_bad_episode_inputs():
    params = _world()
    obs = _observer(params, 0)
    with pytest.raises(ValueError, match="policy"):
        run_episode(params, obs, ["u"], policy="best", recognize=fake_recognize)
    with pytest.raises(ValueError, match="policy"):
        run_episode(params, obs, ["u"], policy=["u", "s"], recognize=fake_recognize)
    with pytest.raises(ValueError, match="initial"):
        run_episode(params, obs, ["zz"], recognize=fake_recognize)
    with pytest.raises(ValueError, match="durations"):
        run_episode(params, obs, ["u"], policy="cost_aware", recognize=fake_recognize)
    with pytest.raises(ValueError, match="budget"):
        run_episode(params, obs, ["u"], budget=-1, recognize=fake_recognize)


def test_derive_seed_is_stable_and_label_sensitive():
    s = derive_seed(7, 1, "gains")
    assert 0 <= s < 2**63
    assert s == derive_seed(7, 1, "gains")
    assert len({s, derive_seed(7, 2, "gains"), derive_seed(7, 1, "recognize"),
                derive_seed(7, "1", "gains"), derive_seed(8, 1, "gains"),
                derive_seed(-7, 1, "gains")}) == 6
    code = "from shared.model.seeds import derive_seed; print(derive_seed(7, 1, 'gains'))"
    env = {**os.environ, "PYTHONHASHSEED": "12345"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True).stdout
    assert int(out) == s
    with pytest.raises(ValueError, match="labels"):
        derive_seed(1, 2.5)
    with pytest.raises(ValueError, match="base"):
        derive_seed("1")


def test_kl_divergence():
    assert kl_divergence([0.5, 0.5], [0.5, 0.5]) == 0.0
    p, q = np.array([0.7, 0.2, 0.1]), np.array([0.3, 0.3, 0.4])
    assert kl_divergence(p, q) == pytest.approx(np.sum(p * np.log(p / q)), rel=1e-9)
    assert np.isfinite(kl_divergence([1.0, 0.0], [0.0, 1.0]))
    with pytest.raises(ValueError, match="p, q"):
        kl_divergence([1.0], [0.5, 0.5])
    with pytest.raises(ValueError, match="q"):
        kl_divergence([0.5, 0.5], [0.9, 0.9])


def test_episode_with_the_real_recogniser():
    from shared.model.params import ModelParams

    world = _world()
    c1 = world.phi[0].shape[0]
    phis = tuple(np.vstack([p, np.full((1, V), 1.0 / V)]) for p in world.phi)  # + new category
    beta = np.append(np.full(c1, 0.95 / c1), 0.05)
    params = ModelParams(modalities=world.modalities, phi=phis, beta=beta, lam=1.0,
                         weights=np.full(len(phis), float(N)),
                         n_features=np.full(len(phis), N, dtype=np.int64))
    obs = _observer(world, 1, seed=4)
    a = run_episode(params, obs, ["u"], policy="greedy", seed=2, n_samples=300)
    b = run_episode(params, obs, ["u"], policy="greedy", seed=2, n_samples=300)
    assert a.order == b.order
    gains = a.steps[0].gains
    assert max(gains, key=lambda m: gains[m].value) == a.order[0]
    assert gains["w"].value < min(gains[m].value for m in "spq")  # the weak modality ranks last
    np.testing.assert_array_equal(a.posteriors, b.posteriors)
    assert a.final_belief.particles.shape == (300, c1 + 1)
    assert int(np.argmax(a.steps[-1].posterior)) == 1
