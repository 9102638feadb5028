import itertools

import numpy as np
import pytest

from shared.model.partition import canonical, coclustering, least_squares_partition


def test_canonical_relabels_by_first_appearance():
    assert canonical([7, 7, 3, 9, 3]).tolist() == [0, 0, 1, 2, 1]
    assert canonical([0, 1, 2]).tolist() == [0, 1, 2]


def test_coclustering_counts_pairs():
    samples = np.array([[0, 0, 1], [5, 6, 6], [2, 2, 2], [0, 0, 1]])
    p = coclustering(samples)
    assert p[0, 1] == 0.75 and p[1, 2] == 0.5 and p[0, 2] == 0.25
    np.testing.assert_array_equal(np.diag(p), 1.0)


def test_least_squares_minimises_the_distance_to_the_coclustering():
    rng = np.random.default_rng(3)
    samples = rng.integers(0, 3, size=(40, 5))
    i, p = least_squares_partition(samples)
    losses = [np.sum(((s[:, None] == s[None, :]) - p) ** 2) for s in samples]
    assert losses[i] == pytest.approx(min(losses))
    assert i == int(np.argmin(losses))  # ties to the earliest sample


def test_least_squares_is_not_the_most_frequent_partition():
    """Object 2 sits with objects 0-1 in 40 % of the samples and with 3-4 in 40 %: the least
    sampled partition (20 %, object 2 alone) is the compromise and the estimate. With 70 % of
    the samples putting it with 0-1, that one is."""
    a, b, alone = [0, 0, 0, 1, 1], [0, 0, 1, 1, 1], [0, 0, 2, 1, 1]
    samples = np.array([a] * 4 + [b] * 4 + [alone] * 2)
    i, _ = least_squares_partition(samples)
    assert canonical(samples[i]).tolist() == canonical(alone).tolist()
    majority = np.array([a] * 7 + [b] * 2 + [alone] * 1)
    i, _ = least_squares_partition(majority)
    assert canonical(majority[i]).tolist() == canonical(a).tolist()


def test_least_squares_chooses_among_the_samples():
    samples = np.array(list(itertools.product(range(2), repeat=4)))
    i, _ = least_squares_partition(samples)
    assert 0 <= i < len(samples)
    with pytest.raises(ValueError, match="samples"):
        coclustering(np.zeros((0, 3)))
