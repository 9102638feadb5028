"""The viewer's logging: synthetic loop messages -> .rrd (offline conversion and the live
service on a loopback router), read back with rerun's own reader and CLI."""

from __future__ import annotations

import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from bus_fixtures import ROBOT, bus_config, saguri_argv, wait_until
from contract_samples import samples
from run_rows import rrd_rows

from services.nodes.viewer.blueprint import blueprint  # the package turns analytics off
from services.nodes.viewer.convert import to_rrd
from services.nodes.viewer.views import spectrogram
from shared.contract import decode, encode, keys
from shared.contract import messages as m
from shared.recording import RunReader, RunWriter

N_STEPS = 4
RERUN = Path(sys.executable).with_name("rerun")


def loop_messages(n_steps: int = N_STEPS):
    """One episode of n_steps: start, then per step raw + features + belief + decision, end."""
    s = samples(robot=ROBOT)
    out = []

    def add(key, msg, step):
        msg.header.episode, msg.header.step = 1, step
        out.append((key, encode(msg)))

    add(keys.episode(ROBOT), s["EpisodeEvent"], 0)
    raw = s["RawSensing"]
    raw.data = {"images": np.zeros((4, 8, 8, 3), np.uint8),
                "audio": np.sin(np.arange(4000) / 7.0).astype(np.float32),
                "finger_force": np.linspace(0, 1, 60).reshape(30, 2)}
    for step in range(n_steps):
        add(keys.raw(ROBOT, "look"), raw, step)
        add(keys.features(ROBOT, "v"), s["Features"], step)
        add(keys.belief(ROBOT), s["BeliefMsg"], step)
        add(keys.decision(ROBOT), s["Decision"], step + 1)
    end = s["EpisodeEvent"]
    end.event, end.reason = "end", "stop"
    add(keys.episode(ROBOT), end, n_steps)
    return out


def expect(rows: Counter, n: int, images: int) -> None:
    for entity in ("/features/v", "/belief/posterior", "/belief/map_probability",
                   "/belief/entropy", "/planner/gain/grasp", "/planner/gain/hit",
                   "/planner/gains", "/planner/remaining", "/log/decisions",
                   "/sensors/look/waveform", "/sensors/look/finger_force"):
        assert rows[entity] == n, entity
    assert rows["/log/episodes"] == 2 and rows["/episode/boundary"] == 2
    for i in range(4):
        assert rows[f"/camera/look/view{i}"] == images
    assert rows["/sensors/look/spectrogram"] == images


def test_to_rrd_from_a_run_file(tmp_path):
    t0 = 1_700_000_000_000_000_000
    with RunWriter(tmp_path / "run.mcap", {"run_id": "t"}) as w:
        for i, (key, payload) in enumerate(loop_messages()):
            w.write(key, payload, t0 + i * 100_000_000)  # 0.1 s apart: 0.4 s per step
        w.write(keys.belief(ROBOT), b"\x81\xa4type\xa6belief", t0 + 10**10)  # invalid
    counts = to_rrd(RunReader(tmp_path / "run.mcap").records(), tmp_path / "run.rrd", "t",
                    image_period_s=0.5)
    assert counts["rejected"] == 1
    rows, blueprints = rrd_rows(tmp_path / "run.rrd")
    # images rate limited: steps 0.4 s apart, period 0.5 s -> every other step
    expect(rows, N_STEPS, images=N_STEPS // 2)
    assert blueprints, "the blueprint is saved in the .rrd"
    if RERUN.exists():
        out = subprocess.run([str(RERUN), "rrd", "verify", str(tmp_path / "run.rrd")],
                             capture_output=True, text=True, timeout=60,
                             env=dict(os.environ))  # XDG_CONFIG_HOME: analytics off
        assert out.returncode == 0, out.stderr[-2000:]


def test_spectrogram_and_blueprint():
    sr = 8000
    t = np.arange(sr) / sr
    img = spectrogram(np.sin(2 * np.pi * 1000 * t), n_fft=256)
    assert img.dtype == np.uint8 and img.shape == (129, 61)
    row = int(np.argmax(img.mean(axis=1)))
    assert abs((128 - row) * sr / 256 - 1000) <= sr / 256  # the tone's bin is brightest
    assert blueprint() is not None


@pytest.mark.integration
def test_live_viewer_saves_the_loop(router, start_process, tmp_path):
    from shared.bus.zbus import ZenohBus

    path = tmp_path / "live.rrd"
    proc = start_process(saguri_argv(
        "run", "viewer", "--connect", router, "--set", f"bus.robot={ROBOT}",
        "--set", f"viewer.path={path}", "--set", "viewer.image_period_s=0",
        "--set", "viewer.run_id=live_test", "--set", "bus.heartbeat_s=0.2",
        "--instance", "viewer_test"), "viewer")
    proc.wait_for_output("ready", timeout=30)
    messages = loop_messages()
    with ZenohBus.open(bus_config(router)) as bus:
        logged: list[int] = []
        bus.subscribe(keys.status(ROBOT, "viewer"), lambda k, p: logged.append(
            decode(p, m.Status).counters.get("logged", 0)))
        assert bus.wait_matching(sorted({k for k, _ in messages}), 10) == set()
        for key, payload in messages:
            bus.publish(key, payload)
        wait_until(lambda: logged and logged[-1] >= len(messages), "the viewer to log them all")
    assert proc.stop() == 0, proc.output()[-2000:]
    rows, blueprints = rrd_rows(path)
    expect(rows, N_STEPS, images=N_STEPS)
    assert blueprints


def test_bad_output_is_a_config_error():
    from services.nodes.viewer.service import ViewerSection, open_recording
    from shared.config import ConfigError

    with pytest.raises(ConfigError, match="viewer.outputs"):
        open_recording(ViewerSection(outputs=["screen"]), "x")


@pytest.mark.integration
def test_demo_writes_the_run_file_and_its_rrd(tmp_path, exp1_dir):
    """`saguri demo` (dataset world, on a free port) leaves runs/<id>.mcap and runs/<id>.rrd:
    rerun's reader finds one decision row per recorded decision, one posterior per belief."""
    from bus_fixtures import REPO, free_port

    from shared.recording import read_run

    port = free_port()
    (tmp_path / "config").mkdir()
    (tmp_path / "config" / "local.toml").write_text(
        (REPO / "deploy" / "config" / "local.toml").read_text())
    spec = (REPO / "deploy" / "local.toml").read_text().replace("\nport = 7447\n",
                                                                 f"\nport = {port}\n")
    assert f"port = {port}" in spec  # the spec's one port argument
    (tmp_path / "spec.toml").write_text(spec)
    out = subprocess.run(saguri_argv("demo", "--world", "dataset", "--data", str(exp1_dir),
                                     "--objects", "object02,object07", "--samples", "200",
                                     "--iters", "40", "--chains", "1", "--spec",
                                     str(tmp_path / "spec.toml"), "--cache",
                                     str(tmp_path / "cache")),
                         cwd=tmp_path, capture_output=True, text=True, timeout=300,
                         env={**os.environ, "PYTHONPATH": str(REPO),
                              "SAGURI_MODELS": str(tmp_path / "models")})  # its own latest
    assert out.returncode == 0, out.stderr[-3000:]
    mcaps = list((tmp_path / "runs").glob("*.mcap"))
    assert len(mcaps) == 1
    records, reader = read_run(mcaps[0])
    assert not reader.truncated
    kinds = Counter(r.message_type for r in records)
    rows, blueprints = rrd_rows(mcaps[0].with_suffix(".rrd"))
    assert blueprints and kinds["Decision"] >= 3
    assert rows["/log/decisions"] == rows["/planner/remaining"] == kinds["Decision"]
    assert rows["/belief/posterior"] == kinds["BeliefMsg"]
    assert rows["/log/episodes"] == kinds["EpisodeEvent"] == 4
    # quiet: progress bars with their totals, the table; the services' lines only in the log
    assert "[launch]" not in out.stdout and "[inference]" not in out.stdout
    assert "demo: episodes: 100%" in out.stderr and " 2/2 " in out.stderr
    assert "demo: starting: 100%" in out.stderr and " 7/7 " in out.stderr
    log = mcaps[0].with_suffix(".log")
    assert f"service logs: runs/{log.name}" in out.stdout
    assert "[simdriver]" in log.read_text() and "all 2 episodes done" in log.read_text()
