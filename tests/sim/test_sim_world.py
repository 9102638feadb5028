"""MuJoCo world: scene, the four actions' shapes and units, physics-driven differences,
determinism, and the dataset world."""

import numpy as np
import pytest

from shared.data.dataset import default_data_dir, load_dataset
from sim.dataset_world import DatasetWorld
from sim.mujoco.objects import NOVEL, TRAINING
from sim.mujoco.world import MujocoWorld  # sim.mujoco selects the GL backend
from sim.world import RawObservation, World, WorldError


@pytest.fixture(scope="module")
def world():
    w = MujocoWorld()
    yield w
    w.close()


def _do(world, oid, action, seed=0):
    return world.perform(oid, action, np.random.default_rng(seed))


def test_object_set_mirrors_the_paper():
    groups = [o.group for o in TRAINING]
    assert groups == [1, 2, 2, 2, 3, 3, 3, 4, 5, 5, 5, 6, 6, 6, 7, 7, 7]
    novel = np.bincount([o.group for o in NOVEL])[1:]
    assert np.all(novel >= 2) and novel.size == 7
    # Empty and bell bottles look alike: same sizes and colours, only the bells differ.
    for e, b in zip(TRAINING[11:14], TRAINING[14:17], strict=True):
        assert (e.radius, e.height, e.rgba) == (b.radius, b.height, b.rgba)
        assert e.n_bells == 0 < b.n_bells


def test_world_protocol_and_splits(world):
    assert isinstance(world, World)
    assert world.object_ids("training") == world.object_ids("test")
    assert len(world.object_ids("training")) == 17 and len(world.object_ids("novel")) == 14
    with pytest.raises(WorldError, match="nope"):
        world.object_ids("nope")
    with pytest.raises(WorldError, match="object99"):
        _do(world, "object99", "look")
    with pytest.raises(WorldError, match="squeeze"):
        _do(world, "object01", "squeeze")


def test_scene_loads(world):
    sc = world.scene("object15")
    assert sc.model.nbody == 1 + 1 + 5 + 3 + 1   # world, object, 5 bells, hand+2 fingers, striker
    assert len(sc.cameras) == 4 and sc.model.nsensor == 4 + 1 + 5   # fingers + contacts


def test_look_shapes(world):
    r = _do(world, "object08", "look")
    assert isinstance(r, RawObservation) and (r.modality, r.duration_s) == ("v", 2.0)
    img = r.data["images"]
    assert img.shape == (4, 64, 64, 3) and img.dtype == np.uint8
    assert 20 < img.mean() < 235 and img.std() > 10


def test_grasp_soft_ball_gives_by_its_stiffness(world):
    soft = _do(world, "object01", "grasp").data      # soft ball, 80 mm, 3000 N/m
    hard = _do(world, "object02", "grasp").data      # hard ball, 72 mm
    assert soft["finger_pos"].shape == (100, 2) and soft["finger_force"].shape == (100, 2)
    assert soft["time"].shape == (100,) and soft["time"][-1] == pytest.approx(3.0)
    ap_soft, ap_hard = soft["finger_pos"][-1].sum(), hard["finger_pos"][-1].sum()
    f_soft = soft["finger_force"][-1].mean()
    assert f_soft == pytest.approx(15.0, rel=0.1)
    assert ap_hard == pytest.approx(0.072, abs=0.001)   # a rigid ball: its diameter
    # The vinyl ball is a 3000 N/m spring at each pad: it gives 2 F / k (10 mm at 15 N).
    give = 0.080 - ap_soft
    assert give == pytest.approx(2 * f_soft / 3000.0, rel=0.1)
    assert give > 10 * abs(0.072 - ap_hard)   # the hard ball's give, either sign of noise
    # At the approach force (the first samples after both pads touch) it has barely given.
    both = np.flatnonzero(soft["finger_force"].min(axis=1) >= 0.5)
    assert 0.080 - soft["finger_pos"][both[3]].sum() < 0.003


def test_soft_ball_rests_on_the_table_without_sinking(world):
    sc = world.scene("object01")
    z = sc.qpos_rest[sc.free_adr[0] + 2]
    assert z == pytest.approx(sc.spec.radius, abs=0.0005)   # its weight: < 0.5 mm


def test_shake_bells_louder_than_empty(world):
    bells = _do(world, "object15", "shake").data
    empty = _do(world, "object12", "shake").data
    assert bells["audio"].shape == (64000,) and bells["audio"].dtype == np.float32
    assert int(bells["sample_rate"]) == 16000

    def rms(a):
        return float(np.sqrt(np.mean(a["audio"].astype(np.float64) ** 2)))

    assert rms(bells) > 3 * rms(empty)
    assert rms(empty) < 0.003   # room noise only


def test_hit_metal_rings_longer_than_soft(world):
    metal = _do(world, "object09", "hit")
    soft = _do(world, "object01", "hit")
    assert metal.duration_s == 1.5 and metal.data["audio"].shape == (24000,)
    tail = slice(8000, 24000)   # 0.5 s .. 1.5 s
    assert np.abs(metal.data["audio"][tail]).mean() > 5 * np.abs(soft.data["audio"][tail]).mean()
    assert np.all(np.abs(metal.data["audio"]) <= 1.0)


def test_same_seed_same_bytes(world):
    for action in world.actions:
        a, b = _do(world, "object16", action, 7), _do(world, "object16", action, 7)
        assert a.data.keys() == b.data.keys()
        for k in a.data:
            assert a.data[k].tobytes() == b.data[k].tobytes(), (action, k)
    seven, eight = _do(world, "object16", "look", 7), _do(world, "object16", "look", 8)
    assert seven.data["images"].tobytes() != eight.data["images"].tobytes()


def test_dataset_world_answers_recorded_bags():
    ds = load_dataset(default_data_dir())
    w = DatasetWorld(ds, split="test", durations={"shake": 5.0})
    assert isinstance(w, World)
    assert w.action_modality == {"look": "v", "shake": "as", "hit": "ah", "grasp": "h"}
    assert w.action_duration == {"look": 2.0, "shake": 5.0, "hit": 1.5, "grasp": 3.0}
    r = w.perform("object03", "shake", np.random.default_rng(0))
    np.testing.assert_array_equal(r.data["counts"], ds.test["as"][2])
    with pytest.raises(WorldError, match="object18"):
        w.perform("object18", "look", None)
    with pytest.raises(WorldError, match="lick"):
        w.perform("object01", "lick", None)
    with pytest.raises(WorldError, match="spin"):
        DatasetWorld(ds, durations={"spin": 1.0})
