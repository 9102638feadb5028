"""Synthetic experiment-2 generator: structure, determinism, layout round trip."""

from __future__ import annotations

import numpy as np
import pytest

from shared.data.dataset import load_dataset
from shared.data.synthetic import generate_synthetic, write_synthetic
from shared.model.infogain import information_gain


@pytest.fixture(scope="module")
def data():
    return generate_synthetic(seed=3)


def test_shapes_and_labels(data):
    assert len(data.modalities) == 20 and data.modalities[0] == "m01"
    for m in data.modalities:
        assert data.training[m].shape == (63, 25) and data.test[m].shape == (63, 25)
        assert data.training[m].dtype == np.int64
        assert np.all(data.training[m].sum(axis=1) == 200)
        assert np.all(data.test[m].sum(axis=1) == 200)
        assert data.phi[m].shape == (21, 25)
        np.testing.assert_allclose(data.phi[m].sum(axis=1), 1.0)
    assert np.array_equal(np.bincount(data.categories), np.full(21, 3))
    assert data.labels.min() == 1 and data.labels.max() == 21
    assert not np.array_equal(data.training["m05"], data.test["m05"])  # a fresh draw


def test_confusing_object_mixes_two_categories(data):
    a, b = data.confusing_categories
    j = data.confusing_object
    assert a != b and data.categories[j] == a
    assert data.mixtures[j, a] == 0.5 and data.mixtures[j, b] == 0.5
    others = np.delete(data.mixtures, j, axis=0)
    assert np.all(others.max(axis=1) == 1.0)  # every other object is pure
    assert data.training_mixtures[j, a] == 1.0  # pure in training by default
    both = generate_synthetic(seed=3, confusing_in_training=True)
    assert both.training_mixtures[j, a] == 0.5 and both.training_mixtures[j, b] == 0.5
    separating = sum(data.groups[m][a] != data.groups[m][b] for m in data.modalities)
    assert separating >= 2


def test_modalities_differ_in_informativeness(data):
    n_groups = np.array([len(np.unique(data.groups[m])) for m in data.modalities])
    assert n_groups[0] == 2 and n_groups[-1] == 8 and np.all(np.diff(n_groups) >= 0)
    for m in data.modalities:  # same group <=> same word distribution
        g = data.groups[m]
        same = g[:, None] == g[None, :]
        close = np.all(np.isclose(data.phi[m][:, None], data.phi[m][None, :]), axis=2)
        assert np.array_equal(same, close)
    seps = sum((data.groups[m][:, None] != data.groups[m][None, :]) for m in data.modalities)
    np.fill_diagonal(seps, 99)
    assert seps.min() >= 2  # every pair of categories is separable somewhere
    # under the true model with a uniform category prior, IG ~ log(groups) grows with groups
    parts = np.repeat(np.eye(21), 20, axis=0)
    ig = np.array([information_gain(parts, data.phi[m], 25, seed=0).value
                   for m in data.modalities])
    assert np.all(ig <= np.log(n_groups) + 0.05)
    assert np.corrcoef(ig, np.log(n_groups))[0, 1] > 0.9
    assert ig.max() < np.log(21) - 0.9  # no single modality identifies a category


def test_deterministic_for_a_seed():
    a, b, c = generate_synthetic(seed=1), generate_synthetic(seed=1), generate_synthetic(seed=2)
    for m in a.modalities:
        assert np.array_equal(a.training[m], b.training[m])
        assert np.array_equal(a.test[m], b.test[m])
    assert a.confusing_object == b.confusing_object
    assert not np.array_equal(a.training["m01"], c.training["m01"])


def test_write_and_load_round_trip(tmp_path):
    small = generate_synthetic(seed=0, n_types=4, objects_per_type=2, n_modalities=3,
                               n_bins=5, n_tokens=30, max_groups=4)
    write_synthetic(tmp_path, small)
    ds = load_dataset(tmp_path)
    assert set(ds.modalities) == set(small.modalities)
    for m in small.modalities:
        assert np.array_equal(ds.training[m], small.training[m])
        assert np.array_equal(ds.test[m], small.test[m])
    assert np.array_equal(ds.labels, small.labels)


@pytest.mark.parametrize("kw, match", [
    ({"n_types": 1}, "n_types"), ({"max_groups": 30}, "max_groups"),
    ({"phi_concentration": 0.0}, "phi_concentration"), ({"n_tokens": 0}, "n_tokens"),
    ({"seed": -1}, "seed"), ({"max_groups": 2, "min_separating": 20}, "separate"),
])
def test_bad_parameters_rejected(kw, match):
    with pytest.raises(ValueError, match=match):
        generate_synthetic(**kw)
