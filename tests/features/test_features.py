"""Feature extraction: descriptors, codebooks (fit, save/load), extract, malformed input."""

import numpy as np
import pytest

from shared.features import Codebooks, FeatureError, describe, extract, fit_codebooks
from shared.features.kmeans import kmeans
from shared.persist import ModelFileError
from sim.mujoco.world import MujocoWorld  # sim.mujoco selects the GL backend


@pytest.fixture(scope="module")
def observations():
    w = MujocoWorld()
    obs = [w.perform(oid, a, np.random.default_rng(i))
           for i, oid in enumerate(["object01", "object09", "object12", "object15"])
           for a in w.actions]
    w.close()
    return obs


@pytest.fixture(scope="module")
def codebooks(observations):
    return fit_codebooks([(o.modality, o.data) for o in observations],
                         {"v": 25, "as": 25, "ah": 25, "h": 5}, seed=3)


def test_counts_have_codebook_sizes_and_fixed_totals(observations, codebooks):
    totals = {"v": 4 * 225, "as": 398, "ah": 148}
    for o in observations:
        c = extract(o.modality, o.data, codebooks)
        assert c.dtype == np.int64 and c.shape == (codebooks[o.modality].size,)
        if o.modality == "h":   # the samples of 100 at which both pads touch
            both = int((o.data["finger_force"].min(axis=1) >= 0.5).sum())
            assert c.sum() == both and 85 <= both < 100
        else:
            assert c.sum() == totals[o.modality]


def test_haptic_soft_ball_squeezes_and_metal_cup_does_not(observations):
    grasp = {o.object_id: describe("h", o.data) for o in observations if o.modality == "h"}
    soft, metal = grasp["object01"], grasp["object09"]
    # At 15 N a 3000 N/m ball gives 2 * 15 / 3000 = 10 mm less its give at contact (~1 mm).
    assert 0.007 < soft[-1, 0] < 0.010 and soft[-1, 1] > 13.5
    assert metal[:, 0].max() < 0.0015     # encoder noise and the rigid contact's creep only


def test_haptic_descriptor_of_a_synthetic_squeeze():
    # 4 approach samples, then both pads on a 3000 N/m object of 80 mm under a 1.5 -> 15 N ramp.
    force = np.concatenate([np.zeros(4), np.linspace(1.5, 15.0, 10)])
    aperture = np.concatenate([[0.15, 0.13, 0.11, 0.09], 0.080 - 2 * force[4:] / 3000.0])
    pos = np.column_stack([aperture / 2, aperture / 2])
    f = np.column_stack([force, force])
    f[3, 1] = 1.0                        # one pad touching: still the approach
    d = describe("h", {"finger_pos": pos, "finger_force": f})
    assert d.shape == (10, 2)            # (squeeze, force) at each sample with both pads on
    np.testing.assert_allclose(d[:, 0], 2 * (force[4:] - 1.5) / 3000.0, atol=1e-12)
    np.testing.assert_allclose(d[:, 1], force[4:])
    # The same object 8 mm wider: the same points (the size is not a haptic dimension).
    wide = describe("h", {"finger_pos": pos + np.where(force[:, None] > 0.5, 0.004, 0.0),
                          "finger_force": f})
    np.testing.assert_allclose(wide, d, atol=1e-12)
    with pytest.raises(FeatureError, match="never both touch"):
        describe("h", {"finger_pos": pos[:4], "finger_force": f[:4]})


def test_features_deterministic(observations, codebooks):
    again = fit_codebooks([(o.modality, o.data) for o in observations],
                          {"v": 25, "as": 25, "ah": 25, "h": 5}, seed=3)
    for m in codebooks:
        assert codebooks[m].centers.tobytes() == again[m].centers.tobytes()
    o = observations[0]
    assert extract(o.modality, o.data, codebooks).tobytes() == \
        extract(o.modality, o.data, again).tobytes()


def test_shake_bag_of_bells_differs_from_empty(observations, codebooks):
    by = {(o.object_id, o.action): extract(o.modality, o.data, codebooks) for o in observations}
    empty, bells = by[("object12", "shake")], by[("object15", "shake")]
    soft_ball = by[("object01", "shake")]
    l1 = np.abs(empty / empty.sum() - bells / bells.sum()).sum()
    assert l1 > 2 * np.abs(empty / empty.sum() - soft_ball / soft_ball.sum()).sum()


def test_codebooks_roundtrip(tmp_path, codebooks):
    path = codebooks.save(tmp_path / "cb.npz")
    loaded = Codebooks.load(path)
    assert set(loaded) == set(codebooks)
    for m in codebooks:
        np.testing.assert_array_equal(loaded[m].centers, codebooks[m].centers)
    (tmp_path / "bad.npz").write_bytes(b"junk")
    with pytest.raises(ModelFileError):
        Codebooks.load(tmp_path / "bad.npz")


def test_counts_pass_through(codebooks):
    c = extract("h", {"counts": np.array([1, 2, 3, 4, 0])}, codebooks)
    assert c.tolist() == [1, 2, 3, 4, 0]
    with pytest.raises(FeatureError, match="codebook has 5"):
        extract("h", {"counts": np.ones(3, dtype=np.int64)}, codebooks)
    with pytest.raises(FeatureError, match="negative"):
        extract("h", {"counts": np.array([1, -1, 0, 0, 0])}, None)


@pytest.mark.parametrize("modality,data,message", [
    ("v", {"images": np.zeros((4, 64, 64, 3), np.float32)}, "dtype"),
    ("v", {"images": np.zeros((64, 64, 3), np.uint8)}, "dimension"),
    ("v", {"images": np.zeros((1, 64, 64, 4), np.uint8)}, "channels"),
    ("v", {"images": np.zeros((0, 64, 64, 3), np.uint8)}, "empty"),
    ("v", {"pictures": np.zeros((1, 64, 64, 3), np.uint8)}, "no 'images'"),
    ("as", {"audio": np.full(2000, np.nan, np.float32), "sample_rate": np.array(16000)}, "NaN"),
    ("as", {"audio": np.zeros(100, np.float32), "sample_rate": np.array(16000)}, "frame"),
    ("ah", {"audio": np.zeros(2000, np.float32)}, "sample_rate"),
    ("ah", {"audio": np.zeros(2000, np.int16), "sample_rate": np.array(16000)}, "dtype"),
    ("h", {"finger_pos": np.zeros((10, 2)), "finger_force": np.zeros((9, 2))}, "must both"),
    ("h", {"finger_pos": np.zeros((10, 2))}, "finger_force"),
    ("h", {"finger_pos": np.full((10, 2), np.inf), "finger_force": np.zeros((10, 2))}, "NaN"),
    ("h", {"finger_pos": np.zeros((10, 2)), "finger_force": np.zeros((10, 2))}, "never both"),
    ("x", {"audio": np.zeros(2000)}, "no codebook"),
])
def test_malformed_input_rejected(codebooks, modality, data, message):
    with pytest.raises(FeatureError, match=message):
        extract(modality, data, codebooks)


def test_kmeans_recovers_separated_clusters():
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.normal(c, 0.05, size=(50, 2)) for c in (0.0, 3.0, 6.0)])
    c = np.sort(kmeans(x, 3, seed=1)[:, 0])
    np.testing.assert_allclose(c, [0.0, 3.0, 6.0], atol=0.05)
    with pytest.raises(ValueError, match="distinct"):
        kmeans(np.zeros((10, 2)), 3, seed=0)
