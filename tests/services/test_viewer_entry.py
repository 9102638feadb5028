"""rerun entry points: the venv's viewer binary found without PATH, analytics off, names and
per-episode steps in the recording, one run id per launch, `saguri view` serving a run."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import urllib.request
from pathlib import Path

import msgspec
import pytest
from bus_fixtures import REPO, ROBOT, free_port, saguri_argv, wait_until
from test_viewer import RERUN, loop_messages

from shared.contract import decode, encode, keys
from shared.contract import messages as m
from shared.recording import RunReader, RunWriter


def _py(code: str, env: dict) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60, cwd=REPO, env=env)


def test_viewer_binary_found_without_path_and_analytics_off(tmp_path):
    env = {**os.environ, "PATH": "/usr/bin:/bin", "XDG_CACHE_HOME": str(tmp_path)}
    env.pop("XDG_CONFIG_HOME", None)
    out = _py("import os, services.nodes.viewer\n"
              "from services.nodes.viewer.rerun_env import viewer_binary\n"
              "print(viewer_binary()); print(os.environ['XDG_CONFIG_HOME'])", env)
    assert out.returncode == 0, out.stderr
    binary, home = out.stdout.split()
    assert Path(binary) == RERUN and Path(home) == tmp_path / "saguri" / "rerun-config"
    config = subprocess.run([binary, "analytics", "config"], capture_output=True, text=True,
                            timeout=60, env={**env, "XDG_CONFIG_HOME": home})
    assert json.loads(config.stdout)["analytics_enabled"] is False
    assert json.loads((Path(home) / "rerun" / "analytics.json").read_text())[
        "analytics_enabled"] is False


def two_episodes() -> list[tuple[str, bytes]]:
    """The loop of test_viewer twice (episodes 1 and 2), beliefs with category names."""
    out = []
    for episode in (1, 2):
        for key, payload in loop_messages():
            if key == keys.belief(ROBOT):
                msg = decode(payload, m.BeliefMsg)
                msg.categories = ["c0 cup", "c1 bell", "new"]
                payload = encode(msg)
            raw = msgspec.msgpack.decode(payload)
            raw["header"]["episode"] = episode
            out.append((key, msgspec.msgpack.encode(raw)))
    return out


def test_named_posterior_and_per_episode_steps(tmp_path):
    from rerun.chunk import RrdReader

    from services.nodes.viewer.convert import to_rrd

    path = tmp_path / "run.mcap"
    with RunWriter(path, {"run_id": "named"}) as w:
        for i, (key, payload) in enumerate(two_episodes()):
            w.write(key, payload, 1_700_000_000_000_000_000 + i * 10**8)
    to_rrd(RunReader(path).records(), tmp_path / "run.rrd", "named")
    steps, names, docs = [], {}, []
    for ch in RrdReader(tmp_path / "run.rrd").stream():
        rb = ch.to_record_batch()
        if ch.entity_path == "/belief/posterior" and not ch.is_static:
            steps += list(zip(rb.column("episode").to_pylist(), rb.column("step").to_pylist(),
                              rb.column("run_step").to_pylist(), strict=True))
        elif ch.entity_path.startswith("/belief/category/") and ch.is_static:
            names[ch.entity_path] = rb.column("SeriesLines:names").to_pylist()[0][0]
        elif ch.entity_path == "/belief/named" and not ch.is_static:
            docs += [str(x) for x in rb.column(rb.schema.names[-1]).to_pylist()]
    assert sorted(steps) == [(e, s, (e - 1) * 5 + s) for e in (1, 2) for s in range(4)]
    assert names == {"/belief/category/0": "c0 cup", "/belief/category/1": "c1 bell",
                     "/belief/category/2": "new"}
    assert docs and all("| c0 cup | 0.500 |" in d for d in docs)


@pytest.mark.integration
def test_one_run_id_for_the_mcap_and_the_rrd_of_a_launch(tmp_path):
    from agent_fixtures import write_spec

    from services.launcher import Launcher, load_spec

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    env = os.environ.pop("SAGURI_RUN_ID", None)
    try:
        spec = load_spec(write_spec(tmp_path / "spec.toml", endpoint, [], ROBOT,
                                    ("router", "recorder", "viewer"),
                                    args={"viewer": ["--set", f"viewer.dir={tmp_path}"],
                                          "recorder": ["--set", f"recorder.dir={tmp_path}"]}))
        launcher = Launcher(spec)
        try:
            launcher.start(None)
        finally:
            launcher.stop()
    finally:
        if env is not None:
            os.environ["SAGURI_RUN_ID"] = env
    mcaps, rrds = list(tmp_path.glob("*.mcap")), list(tmp_path.glob("*.rrd"))
    assert len(mcaps) == 1 and len(rrds) == 1
    assert mcaps[0].stem == rrds[0].stem == launcher.run_id
    assert RunReader(mcaps[0]).meta["run_id"] == launcher.run_id


@pytest.mark.integration
def test_saguri_view_serves_a_run_to_the_browser(start_process, tmp_path):
    path = tmp_path / "run.mcap"
    with RunWriter(path, {"run_id": "viewed"}) as w:
        for i, (key, payload) in enumerate(loop_messages()):
            w.write(key, payload, 1_700_000_000_000_000_000 + i * 10**8)
    port, web = free_port(), free_port()
    proc = start_process(saguri_argv("view", str(path), "--web", "--port", str(port),
                                     "--web-port", str(web)), "view")
    proc.wait_for_output("saguri view: open", timeout=60)
    wait_until(lambda: b"<html" in _page(web).lower(), "the web viewer's page", 60)
    assert f"127.0.0.1%3A{port}" in proc.output()
    assert proc.stop() == 0
    wait_until(lambda: not _accepts(web), "the viewer it started to be gone with it")
    assert not _accepts(port)


def _page(port: int) -> bytes:
    """The page served on loopback ``port``, or b"" while nothing answers there."""
    try:
        return urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2).read()
    except OSError:
        return b""


def _listeners(port: int) -> set[str]:
    """The local addresses listening on TCP ``port`` (from /proc/net/tcp and tcp6)."""
    found = set()
    for table, size in (("/proc/net/tcp", 8), ("/proc/net/tcp6", 32)):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            addr, hexport = local.split(":")
            if state != "0A" or int(hexport, 16) != port:
                continue
            raw = bytes.fromhex(addr)
            if size == 8:
                found.add(socket.inet_ntop(socket.AF_INET, raw[::-1]))
            else:
                words = b"".join(raw[i:i + 4][::-1] for i in range(0, 16, 4))
                found.add(socket.inet_ntop(socket.AF_INET6, words))
    return found


@pytest.mark.integration
def test_the_served_viewer_listens_on_loopback_only(router, start_process, tmp_path):
    """viewer.outputs=["serve"]: the gRPC server and the web viewer listen on 127.0.0.1 (the
    default viewer.bind), not on every interface, and stop with the service."""
    port, web = free_port(), free_port()
    proc = start_process(saguri_argv(
        "run", "viewer", "--connect", router, "--set", f"bus.robot={ROBOT}",
        "--set", 'viewer.outputs=["serve"]', "--set", f"viewer.port={port}",
        "--set", f"viewer.web_port={web}", "--instance", "viewer_served"), "viewer")
    proc.wait_for_output("ready", timeout=60)
    assert _listeners(port) == {"127.0.0.1"}, proc.output()[-2000:]
    assert _listeners(web) == {"127.0.0.1"}
    page = urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=10).read()
    assert b"<html" in page.lower()
    assert f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{port}" \
        in proc.output()
    assert proc.stop() == 0, proc.output()[-2000:]
    wait_until(lambda: not _listeners(port) and not _listeners(web), "rerun's ports to close")


def test_the_spawned_viewer_is_bound_to_viewer_bind():
    from services.nodes.viewer.processes import rerun_argv

    argv = rerun_argv("spawn", "127.0.0.1", 9876, 9090, "25%", "256MiB")
    assert argv[0] == str(RERUN) and "--serve-web" not in argv
    assert argv[argv.index("--bind") + 1] == "127.0.0.1"
    assert argv[argv.index("--port") + 1] == "9876"


def _accepts(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.5):
            return True
    except OSError:
        return False


def test_view_refuses_what_it_cannot_open(tmp_path):
    bad = tmp_path / "x.txt"
    bad.write_text("x")
    for arg, text in ((str(bad), "expected a run file"), (str(tmp_path / "none.rrd"),
                                                          "no such file")):
        out = subprocess.run(saguri_argv("view", arg), capture_output=True, text=True,
                             timeout=60, cwd=REPO)
        assert out.returncode == 2 and text in out.stderr


def test_view_without_a_display_says_to_use_web(tmp_path):
    rrd = tmp_path / "run.rrd"
    rrd.write_bytes(b"")
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    out = subprocess.run(saguri_argv("view", str(rrd)), capture_output=True, text=True,
                         timeout=60, cwd=REPO, env=env)
    assert out.returncode == 2
    assert out.stderr.strip() == ("saguri: error: no display here (neither DISPLAY nor "
                                  "WAYLAND_DISPLAY is set) for rerun's native viewer: give "
                                  "--web and open the address it prints")
