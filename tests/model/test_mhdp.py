import numpy as np
import pytest

from shared.data.dataset import load_dataset
from shared.model.metrics import adjusted_rand_index
from shared.model.mhdp import MHDP, rescale_counts
from shared.model.params import ModelParams
from shared.persist import ModelFileError


@pytest.fixture(scope="module")
def exp1(exp1_dir):
    return load_dataset(exp1_dir)


def test_metrics_ari():
    assert adjusted_rand_index([0, 0, 1, 1], [5, 5, 2, 2]) == 1.0
    assert adjusted_rand_index([0, 0, 1, 1], [0, 1, 0, 1]) < 0
    assert adjusted_rand_index([1, 1, 2, 2, 3, 3], [1, 1, 2, 2, 2, 2]) == pytest.approx(1.6 / 3.6)


def test_rescale_counts():
    # exact 0.5, 0.5, 0.5, 3.5: largest remainders, ties to the lower bin
    assert rescale_counts(np.array([1, 1, 1, 7]), 5).tolist() == [1, 1, 0, 3]
    assert rescale_counts(np.array([3, 1]), 8).tolist() == [6, 2]
    assert rescale_counts(np.array([0, 10, 0]), 3).tolist() == [0, 3, 0]
    assert rescale_counts(np.array([2, 3]), 0).tolist() == [2, 3]  # 0 = raw
    assert rescale_counts(np.zeros(3, int), 10).sum() == 0


def test_exp1_categories(exp1, exp1_weights):
    aris, n_cats = [], []
    for seed in range(5):
        model = MHDP(modality_weights=exp1_weights, random_state=seed).fit(exp1.training)
        aris.append(adjusted_rand_index(exp1.labels, model.labels_))
        n_cats.append(model.n_categories_)
        np.testing.assert_allclose(model.object_posterior_.sum(axis=1), 1.0)
    assert np.median(aris) >= 0.9, aris
    assert np.median(n_cats) == 7, n_cats


def test_exp1_categories_on_every_seed_with_label_free_weights(exp1, exp1_selected_weights):
    """The weights `saguri experiment exp1` selects without labels; the seeds exp1 derives.
    The least-squares partition over 8 chains: ARI >= 0.9 on every seed, and at least as close
    to the reference partition in total as the sample of highest joint log-likelihood."""
    from shared.model.seeds import derive_seed

    lsq, best_ll = [], []
    for seed in range(5):
        kw = dict(modality_weights=exp1_selected_weights,
                  random_state=derive_seed(seed, "mhdp") % 2**31)
        model = MHDP(**kw).fit(exp1.training)
        lsq.append(adjusted_rand_index(exp1.labels, model.labels_))
        assert model.coclustering_.shape == (17, 17)
        assert 0 < model.partition_probability_ <= 1
        best_ll.append(adjusted_rand_index(exp1.labels, MHDP(
            **kw, point_estimate="max_loglik").fit(exp1.training).labels_))
    assert min(lsq) >= 0.9, lsq
    assert sum(lsq) >= sum(best_ll), (lsq, best_ll)


def test_modality_weights_matter(exp1, exp1_weights):
    """Raw counts: vision (10-60x more features) swamps the other modalities: the model
    over-splits, and every split it makes inside a reference group vision alone makes too."""
    kw = dict(n_iter=120, n_burnin=60, n_chains=2, random_state=0)
    raw = MHDP(modality_weights="raw", **kw).fit(exp1.training)
    vision = MHDP(modality_weights="raw", **kw).fit({"v": exp1.training["v"]})
    scaled = MHDP(modality_weights=exp1_weights, **kw).fit(exp1.training)
    ari_raw = adjusted_rand_index(exp1.labels, raw.labels_)
    assert ari_raw < 0.6 and raw.n_categories_ >= 10
    same = exp1.labels[:, None] == exp1.labels[None, :]
    raw_apart = raw.labels_[:, None] != raw.labels_[None, :]
    vision_apart = vision.labels_[:, None] != vision.labels_[None, :]
    assert np.any(same & raw_apart)
    assert not np.any(same & raw_apart & ~vision_apart)
    assert adjusted_rand_index(exp1.labels, scaled.labels_) >= 0.9
    assert raw.params_.weights.tolist() == [0, 0, 0, 0]
    assert raw.params_.n_features[3] == 100
    auto = MHDP(n_iter=20, n_burnin=10, n_chains=1, random_state=0).fit(exp1.training)
    assert auto.params_.weights.tolist() == [100.0] * 4  # smallest median bag (haptics)


def _synthetic(seed, n_obj=40, n_cat=4, vocab=(12, 8, 6), n_feat=60):
    rng = np.random.default_rng(seed)
    theta = [rng.dirichlet(np.full(v, 0.3), size=n_cat) for v in vocab]
    truth = np.arange(n_obj) % n_cat
    X = {}
    for m, v in enumerate(vocab):
        rows = []
        for j in range(n_obj):
            # mostly the object's own category, a little of another
            pi = np.full(n_cat, 0.05 / (n_cat - 1))
            pi[truth[j]] = 0.95
            z = rng.choice(n_cat, size=n_feat, p=pi)
            rows.append(np.bincount([rng.choice(v, p=theta[m][k]) for k in z], minlength=v))
        X[f"m{m}"] = np.array(rows)
    X["m2"][:5] = 0  # a few objects lack a modality
    return X, truth


def test_category_recovery_synthetic():
    X, truth = _synthetic(3)
    model = MHDP(modality_weights=60, n_iter=100, n_burnin=50, n_chains=2,
                 random_state=1).fit(X)
    assert adjusted_rand_index(truth, model.labels_) >= 0.9
    assert 4 <= model.n_categories_ <= 5


def test_deterministic_and_round_trip(tmp_path):
    X, _ = _synthetic(4, n_obj=16)
    kw = dict(n_iter=40, n_burnin=20, n_chains=2, random_state=7)
    a, b = MHDP(**kw).fit(X), MHDP(**kw).fit(X)
    assert a.params_.model_id == b.params_.model_id
    np.testing.assert_array_equal(a.trace_, b.trace_)
    c = MHDP(**{**kw, "random_state": 8}).fit(X)
    assert not np.array_equal(a.trace_, c.trace_)
    path = a.save(tmp_path / "m.npz")
    loaded = MHDP.load(path)
    assert loaded.params_.model_id == a.params_.model_id
    np.testing.assert_array_equal(loaded.labels_, a.labels_)
    np.testing.assert_allclose(loaded.object_posterior_, a.object_posterior_)
    assert loaded.get_params() == a.get_params()
    p = a.params_.save(tmp_path / "p.npz")
    assert ModelParams.load(p).model_id == a.params_.model_id


def test_corrupted_files_rejected(tmp_path):
    X, _ = _synthetic(5, n_obj=12)
    model = MHDP(n_iter=20, n_burnin=10, n_chains=1, random_state=0).fit(X)
    path = model.save(tmp_path / "m.npz")
    data = path.read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelFileError, match="not a readable"):
        MHDP.load(tmp_path / "cut.npz")
    with pytest.raises(ModelFileError, match="holds a 'mhdp'"):
        ModelParams.load(path)
    arrays = model.params_.arrays()
    arrays["phi"] = arrays["phi"] * 1.5
    from shared.persist import save_arrays
    save_arrays(tmp_path / "bad.npz", "mhdp-params", 1, arrays)
    with pytest.raises(ModelFileError, match="sum to 1"):
        ModelParams.load(tmp_path / "bad.npz")
    arrays = model.params_.arrays()
    arrays["beta"] = arrays["beta"][::-1].copy()
    save_arrays(tmp_path / "id.npz", "mhdp-params", 1, arrays)
    with pytest.raises(ModelFileError, match="model_id"):
        ModelParams.load(tmp_path / "id.npz")


@pytest.mark.parametrize("X, match", [
    ({"a": np.array([[1, -1], [2, 2]])}, "negative"),
    ({"a": np.array([[1.5, 1], [2, 2]])}, "non-integer"),
    ({"a": np.array([[np.nan, 1], [2, 2]])}, "NaN"),
    ({"a": np.array([[1, 1], [2, 2]]), "b": np.ones((3, 2), int)}, "different numbers"),
    ({"a": np.array([[0, 0], [2, 2]])}, r"object\(s\) \[0\] have no features"),
    ({"a": np.ones(3, int)}, "2-D"),
    ({}, "non-empty mapping"),
])
def test_bad_inputs(X, match):
    with pytest.raises(ValueError, match=match):
        MHDP(n_iter=5, n_burnin=1).fit(X)


@pytest.mark.parametrize("kw, match", [
    (dict(gamma=-1.0), "gamma"), (dict(lam=0), "lam"), (dict(alpha=0.0), "alpha"),
    (dict(n_iter=10, n_burnin=10), "n_burnin"), (dict(n_chains=0), "n_chains"),
    (dict(modality_weights="loud"), "modality_weights"),
    (dict(modality_weights={"zz": 3}), "modality_weights"),
    (dict(random_state=-2), "random_state"), (dict(lam_prior=(1.0,)), "lam_prior"),
    (dict(point_estimate="mode"), "point_estimate"),
])
def test_bad_parameters(kw, match):
    with pytest.raises(ValueError, match=match):
        MHDP(**kw).fit({"a": np.ones((3, 2), int)})


@pytest.mark.parametrize("seed, resample", [(7, False), (8, False), (9, True)])
def test_kept_state_is_the_replayed_state(monkeypatch, seed, resample):
    """The least-squares estimate takes the state a chain kept when it is the chosen sweep;
    replaying the chain to that sweep instead gives a bit-identical fitted model."""
    import shared.model.mhdp as mhdp

    X, _ = _synthetic(4, n_obj=16)
    kw = dict(modality_weights=30, n_iter=40, n_burnin=20, n_chains=3, random_state=seed,
              resample_concentrations=resample)
    taken = []
    real = mhdp.kept_is_sweep
    monkeypatch.setattr(mhdp, "kept_is_sweep", lambda *a: taken.append(real(*a)) or taken[-1])
    kept = MHDP(**kw).fit(X)
    monkeypatch.setattr(mhdp, "kept_is_sweep", lambda *a: False)
    replayed = MHDP(**kw).fit(X)
    assert taken == [True], taken  # the shortcut was taken, so the comparison means something
    assert kept.params_.model_id == replayed.params_.model_id
    for a, b in zip(kept.params_.phi, replayed.params_.phi, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(kept.params_.beta, replayed.params_.beta)
    np.testing.assert_array_equal(kept.category_counts_, replayed.category_counts_)
    assert kept.log_likelihood_ == replayed.log_likelihood_
    assert (kept.lam_, kept.gamma_) == (replayed.lam_, replayed.gamma_)
