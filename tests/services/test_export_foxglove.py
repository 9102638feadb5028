"""`saguri export --to foxglove`: a run holding real MuJoCo sensing (camera frames, sound,
grasp traces) and the loop's messages, exported and read back with the plain mcap reader;
every message validates against its schema and the frames are foxglove.RawImage."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
from bus_fixtures import REPO, saguri_argv
from foxglove_check import read_validated

from services.export.foxglove import export_foxglove
from shared.agentconfig import WorldConfig
from shared.contract import encode, keys
from shared.contract import messages as m
from shared.recording import RunWriter

ROBOT = "fox"


def _h(episode: int, step: int, seq: int = 0) -> m.Header:
    return m.Header(schema=1, robot=ROBOT, episode=episode, step=step, seq=seq,
                    stamp_ns=1_700_000_000_000_000_000 + 10**6 * (10 * step + seq),
                    source="test/export")


@pytest.fixture(scope="module")
def mujoco_run(tmp_path_factory):
    from sim.worlds import make_world

    lw = make_world(WorldConfig(kind="mujoco"), "novel")
    w, oid = lw.world, lw.object_ids()[0]
    rng = np.random.default_rng(0)
    raws = {a: w.perform(oid, a, rng) for a in ("look", "hit", "grasp")}
    getattr(w, "close", lambda: None)()
    post = np.array([0.6, 0.3, 0.1])
    belief = m.BeliefState(observed=["v"], posterior=post, particles=np.tile(post, (20, 1)))
    gains = {"hit": m.Gain(0.4, 0.02), "grasp": m.Gain(0.2, 0.01)}
    msgs = [(keys.episode(ROBOT), m.EpisodeEvent(header=_h(1, 0), event="start",
                                                 object_id=oid, seed=3, world="mujoco",
                                                 label=2, initial=["look"]))]
    for step, (a, raw) in enumerate(raws.items()):
        msgs.append((keys.raw(ROBOT, a), m.RawSensing(
            header=_h(1, step), object_id=oid, action=a, modality=raw.modality,
            duration_s=float(raw.duration_s), data={k: np.asarray(v) for k, v in
                                                    raw.data.items()})))
    msgs += [
        (keys.features(ROBOT, "v"), m.Features(header=_h(1, 0), object_id=oid, action="look",
                                               modality="v", counts=np.arange(25))),
        (keys.belief(ROBOT), m.BeliefMsg(header=_h(1, 0), belief=belief, model_id="mid",
                                         object_id=oid)),
        (keys.decision(ROBOT), m.Decision(header=_h(1, 0), action="hit", policy="greedy",
                                          gains=gains, remaining=m.Gain(0.5, 0.03),
                                          n_evals=2, compute_ms=3.0, model_id="mid")),
        (keys.decision(ROBOT), m.Decision(header=_h(1, 1), action=None, policy="greedy",
                                          gains={}, remaining=m.Gain(0.01, 0.0), n_evals=0,
                                          compute_ms=0.1, reason="threshold")),
        (keys.status(ROBOT, "planner"), m.Status(header=_h(0, 0), service="planner",
                                                 instance="p1", counters={"sent.decision": 2},
                                                 model_id="mid")),
        (keys.episode(ROBOT), m.EpisodeEvent(header=_h(1, 2), event="end", object_id=oid,
                                             seed=3, world="mujoco", reason="stop")),
    ]
    path = tmp_path_factory.mktemp("fox") / "run.mcap"
    with RunWriter(path, {"run_id": "fox_run", "robot": ROBOT}) as wr:
        for i, (k, msg) in enumerate(msgs):
            wr.write(k, encode(msg), 1_700_000_000_000_000_000 + i * 10**7)
        wr.write(keys.belief(ROBOT), b"\x81\xa1x\x01", 1_700_000_001_000_000_000)  # invalid
    return path, raws, msgs


def test_export_validates_and_keeps_the_frames(mujoco_run, tmp_path):
    path, raws, msgs = mujoco_run
    out = tmp_path / "fox.mcap"
    counts = export_foxglove(path, out)
    assert counts["rejected"] == 1 and counts["image"] == 4
    topics = read_validated(out)
    frames = raws["look"].data["images"]
    for i in range(4):
        (img,) = topics[f"/{ROBOT}/camera/look/view{i}"]
        assert type(img).DESCRIPTOR.full_name == "foxglove.RawImage"
        assert (img.width, img.height, img.encoding, img.step) == (64, 64, "rgb8", 64 * 3)
        assert img.data == frames[i].tobytes()
    (look,) = topics[f"/{ROBOT}/raw/look"]
    assert look["images"] == [f"/{ROBOT}/camera/look/view{i}" for i in range(4)]
    assert "images" not in look["streams"]
    (hit,) = topics[f"/{ROBOT}/raw/hit"]
    audio = np.asarray(raws["hit"].data["audio"], np.float64).ravel()
    assert hit["streams"]["audio"]["values"] == pytest.approx(audio.tolist())
    (belief,) = topics[f"/{ROBOT}/belief"]
    assert belief["posterior"] == pytest.approx([0.6, 0.3, 0.1])
    assert belief["categories"] == ["c0", "c1", "new"] and belief["map_name"] == "c0"
    assert belief["map_probability"] == pytest.approx(0.6)
    assert belief["entropy"] == pytest.approx(-(0.6 * np.log(0.6) + 0.3 * np.log(0.3)
                                                + 0.1 * np.log(0.1)))
    go, stop = topics[f"/{ROBOT}/decision"]
    assert go["gains"]["hit"] == {"value": 0.4, "stderr": 0.02} and go["best_gain"] == 0.4
    assert go["remaining"]["value"] == 0.5 and not go["stop"]
    assert stop["action"] == "stop" and stop["stop"] and stop["reason"] == "threshold"
    (status,) = topics[f"/{ROBOT}/status/planner"]
    assert status["type"] == "status" and status["counters"] == {"sent.decision": 2}
    log = [x.message for x in topics[f"/{ROBOT}/log"]]
    assert len(log) == 4 and log[1].startswith("episode 1 step 0: hit")
    assert topics[f"/{ROBOT}/features/v"][0]["counts"] == list(range(25))


def test_export_cli_refuses_to_overwrite(mujoco_run, tmp_path):
    path, _, _ = mujoco_run
    out = tmp_path / "x.mcap"
    argv = saguri_argv("export", str(path), "--to", "foxglove", str(out))
    first = subprocess.run(argv, capture_output=True, text=True, cwd=REPO, timeout=120)
    assert first.returncode == 0, first.stderr
    assert "4 camera frames" in first.stderr and "1 undecodable skipped" in first.stderr
    again = subprocess.run(argv, capture_output=True, text=True, cwd=REPO, timeout=120)
    assert again.returncode == 2 and "--overwrite" in again.stderr
    read_validated(out)
