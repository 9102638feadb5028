import numpy as np
import pytest

from shared.data.dataset import load_dataset
from shared.model.mhdp import MHDP
from shared.model.recognition import recognize


@pytest.fixture(scope="module")
def exp1(exp1_dir):
    return load_dataset(exp1_dir)


@pytest.fixture(scope="module")
def fitted(exp1, exp1_weights):
    # recognition, not training, is under test here: smaller chains than MHDP's defaults
    return [MHDP(modality_weights=exp1_weights, n_iter=200, n_chains=2,
                 random_state=s).fit(exp1.training) for s in range(5)]


def test_accuracy_all_modalities(exp1, fitted):
    for seed, model in enumerate(fitted):
        preds = [recognize(model.params_, {m: exp1.test[m][j] for m in exp1.modalities},
                           seed=seed * 100 + j).map_category for j in range(exp1.n_objects)]
        assert np.mean(np.array(preds) == model.labels_) == 1.0, (seed, preds)


def test_belief_shapes_and_determinism(exp1, fitted):
    params = fitted[0].params_
    obs = {"v": exp1.test["v"][4], "h": exp1.test["h"][4]}
    a = recognize(params, obs, n_samples=200, seed=3)
    b = recognize(params, obs, n_samples=200, seed=3)
    c = recognize(params, obs, n_samples=200, seed=4)
    assert a.particles.shape == (200, params.n_categories + 1)
    assert a.observed == ("v", "h")
    np.testing.assert_allclose(a.posterior.sum(), 1.0)
    np.testing.assert_allclose(a.particles.sum(axis=1), 1.0)
    np.testing.assert_allclose(a.posterior, a.particles.mean(axis=0))
    np.testing.assert_array_equal(a.particles, b.particles)
    assert not np.array_equal(a.particles, c.particles)


def test_empty_observation_gives_prior(fitted):
    params = fitted[0].params_
    belief = recognize(params, {}, n_samples=10)
    np.testing.assert_allclose(belief.posterior, params.beta)
    np.testing.assert_allclose(belief.particles, np.tile(params.beta, (10, 1)))
    assert belief.observed == ()
    zero = recognize(params, {"v": np.zeros(25, int)}, n_samples=10)  # all-zero = not observed
    np.testing.assert_allclose(zero.posterior, params.beta)


def test_more_modalities_sharpen(exp1, fitted):
    model = fitted[1]
    j = 12
    ent = []
    for obs in (("v",), ("v", "as"), ("v", "as", "ah", "h")):
        b = recognize(model.params_, {m: exp1.test[m][j] for m in obs}, seed=1)
        ent.append(-np.sum(b.posterior * np.log(b.posterior + 1e-300)))
    assert ent[2] <= ent[0] + 1e-9


@pytest.mark.parametrize("obs, match", [
    ({"x": np.ones(3, int)}, "unknown modality 'x'"),
    ({"v": -np.ones(25, int)}, "negative"),
    ({"v": np.full(25, 0.5)}, "non-integer"),
    ({"v": np.full(25, np.nan)}, "NaN"),
    ({"v": np.ones(24, int)}, "24 bins, the model has 25"),
    ({"v": np.ones((2, 25), int)}, "1-D"),
])
def test_bad_observations(fitted, obs, match):
    with pytest.raises(ValueError, match=match):
        recognize(fitted[0].params_, obs)


def test_bad_arguments(fitted):
    with pytest.raises(ValueError, match="n_samples"):
        recognize(fitted[0].params_, {}, n_samples=0)
    with pytest.raises(ValueError, match="seed"):
        recognize(fitted[0].params_, {}, seed=-1)
    with pytest.raises(ValueError, match="n_chains"):
        recognize(fitted[0].params_, {}, n_chains=0)


def test_chain_zero_of_several_is_the_single_chain(exp1, fitted):
    params = fitted[0].params_
    obs = {m: exp1.test[m][6] for m in exp1.modalities}
    one = recognize(params, obs, n_samples=120, seed=7)
    four = recognize(params, obs, n_samples=481, seed=7, n_chains=4)  # 121 + 3 x 120
    assert four.particles.shape == (481, params.beta.size)
    np.testing.assert_array_equal(four.particles[:120], one.particles)
    assert not np.array_equal(four.particles[121:241], one.particles)  # chain 1: its own seed
    np.testing.assert_allclose(four.posterior, four.particles.mean(axis=0))


def test_block_moves_steady_the_posterior(exp1, exp1_selected_weights):
    # With every modality observed, a chain without the block move keeps to one explanation of
    # an object for long stretches: its posterior varies from seed to seed far more than with
    # it. The model of `saguri experiment exp1 --seed 0` (its label-free weights).
    from shared.model.seeds import derive_seed

    params = MHDP(modality_weights=exp1_selected_weights,
                  random_state=derive_seed(0, "mhdp") % 2**31).fit(exp1.training).params_

    def spread(**kw):
        out = []
        for j in range(exp1.n_objects):
            obs = {m: exp1.test[m][j] for m in exp1.modalities}
            ps = [recognize(params, obs, seed=s, **kw).posterior for s in range(3)]
            out += [np.sum(ps[0] * np.log(ps[0] / ps[s])) for s in (1, 2)]
        return float(np.mean(out))

    single, no_blocks = spread(), spread(block_moves=False)
    assert single < 0.25 * no_blocks, (single, no_blocks)
