"""Mistakes a user makes: one line ``saguri: error: ...`` on stderr naming what is wrong, exit
code 2, nothing done. In process for pure command-line mistakes; as real processes (a real
router, a real port held by another socket) where the mistake is about the bus."""

from __future__ import annotations

import json
import socket
import subprocess

import pytest
from bus_fixtures import REPO, free_port, saguri_argv

from services.cli.main import main


def one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("saguri: error: "), err
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize("argv, words", [
    (["sim", "collect", "--out", "{out}", "--sizes", "v=10"],
     ["sizes:", "v, as, ah, h", "got 'v'"]),
    (["train", "--out", "{out}", "--trials", "0"], ["trials must be an int >= 1, got 0"]),
    (["train", "--out", "{out}", "--chains", "0"], ["chains must be an int >= 1, got 0"]),
    (["experiment", "exp1", "--data", "{out}", "--out", "{out}", "--chains", "0"],
     ["--chains must be >= 1", "got 0"]),
    (["sim", "collect", "--sizes", "v=25,as=25,ah=25,h=5,v=9", "--out", "{out}"],
     ["--sizes: 'v' given twice"]),
    (["sim", "collect", "--sizes", "v=25,as=0", "--out", "{out}"],
     ["--sizes: expected MODALITY=N"]),
    (["experiment", "exp1", "--data", "{out}", "--weights", "v=3,v=4", "--out", "{out}"],
     ["--weights: 'v' given twice"]),
    (["plan", "--bag", "v=1,2", "--bag", "v=3,4", "--connect", "tcp/127.0.0.1:9"],
     ["--bag v: given twice"]),
    (["plan", "--bag", "v=1,2", "--timeout", "0"], ["plan: argument --timeout", "> 0"]),
    (["nosuch"], ["argument COMMAND: invalid choice: 'nosuch'", "see `saguri --help`"]),
    (["run", "nosuch"], ["run: unknown service 'nosuch' (available:", "planner"]),
    (["run", "Planner"], ["run: 'Planner' is not a service"]),
    (["launch", "{out}/missing.toml"], ["configuration file", "missing.toml not found"]),
    (["replay", "{out}/missing.mcap", "--mode", "offline"], ["missing.mcap not found"]),
    (["replay", "{out}/missing.mcap"], ["replay: give --mode"]),
    (["run", "planner", "--mode", "peer"], ["run planner: argument --mode", "'peer'"]),
    (["router", "--set", "bus.mode=peer"], ["bus.mode: expected one of client, router"]),
    (["run", "planner", "--set", "planer.policy=greedy"], ["unknown configuration key 'planer'"]),
    (["run", "planner", "--set", "planner.policy=psychic"],
     ["planner: planner.policy: expected one of greedy, lazy_greedy, random, cost_aware"]),
    (["run", "planner", "--set", "planner.n_samples=-5"], ["planner.n_samples: must be >= 2"]),
    (["run", "inference", "--set", "inference.n_samples=0"], ["inference.n_samples: must be"]),
    (["run", "features", "--set", "bus.queue_size=0"], ["bus.queue_size: must be >= 1, got 0"]),
    (["run", "inference", "--set", "model.dir={out}/nomodel"],
     ["inference: model.dir: ", "nomodel is not a directory", "saguri train --out"]),
    (["run", "planner", "--set", "model.dir={tmp}"], ["model.dir: ", "has no params.npz"]),
    (["run", "viewer", "--set", 'viewer.outputs=["serve"]', "--set", 'viewer.bind="0.0.0.0"'],
     ["viewer.bind: the viewer's gRPC server and web viewer would listen unencrypted",
      "insecure_listen"]),
    (["run", "viewer", "--set", 'viewer.outputs=["spawn"]', "--set", 'viewer.bind="0.0.0.0"'],
     ["viewer.bind: the spawned viewer's gRPC server would listen unencrypted"]),
    (["ls", "--connect", "foo"], ["bus.connect: 'foo' is not a zenoh endpoint (<protocol>/"]),
    (["router", "--listen", "127.0.0.1:7447"], ["bus.listen: '127.0.0.1:7447' is not a zenoh"]),
    (["run", "simdriver", "--set", 'world.split="novel"'],
     ["world.split: dataset splits are training, test; got 'novel'"]),
])
def test_a_mistake_is_one_error_line_and_exit_2(tmp_path, capsys, argv, words):
    """Every one of these fails before any connection: no router runs in this test."""
    out = tmp_path / "out"
    argv = [a.format(out=out, tmp=tmp_path) for a in argv]
    if argv[0] in ("run", "router"):
        argv += ["--connect", f"tcp/127.0.0.1:{free_port()}"]
    try:
        code = main(argv)
    except SystemExit as e:  # argparse's mistakes end the parser
        code = e.code
    assert code == 2
    line = one_error_line(capsys.readouterr().err)
    for w in words:
        assert w in line
    assert not out.exists()


def test_a_bug_keeps_its_traceback(monkeypatch):
    """Only the project's errors become one line: an unexpected numpy error propagates."""
    import numpy as np

    import services.cli.train as train

    def broken(args):
        return np.zeros(2) @ np.zeros(3)  # ValueError from numpy, not a SaguriError

    monkeypatch.setattr(train, "_run", broken)
    with pytest.raises(ValueError, match="matmul"):
        main(["train", "--out", "x"])


def _run(argv: list[str], timeout: float = 60) -> tuple[int, str, str]:
    done = subprocess.run(saguri_argv(*argv), cwd=REPO, capture_output=True, text=True,
                          timeout=timeout)
    return done.returncode, done.stderr, done.stdout


@pytest.mark.integration
def test_no_router_reachable_is_one_line_and_exit_2():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    code, err, _ = _run(["plan", "--connect", endpoint, "--bag", "v=1,2,3"])
    assert code == 2
    line = one_error_line(err)
    assert f"no router reachable at {endpoint}: nothing accepts connections there" in line
    code, err, _ = _run(["run", "features", "--connect", endpoint])
    assert code == 2
    assert f"features: no router reachable at {endpoint}" in one_error_line(err)


@pytest.mark.integration
def test_port_in_use_is_one_line_and_exit_2():
    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        endpoint = f"tcp/127.0.0.1:{held.getsockname()[1]}"
        code, err, _ = _run(["router", "--listen", endpoint])
    assert code == 2
    line = one_error_line(err)
    assert f"router: cannot listen on {endpoint}" in line and "Address already in use" in line
    assert ".rs:" not in line


def _spec(tmp_path, service: str = "inference") -> str:
    port = free_port()
    spec = tmp_path / "spec.toml"
    spec.write_text(f"""
[launch]
connect = "tcp/127.0.0.1:{port}"
ready_timeout_s = 60
[[process]]
name = "router"
command = ["saguri", "router", "--listen", "tcp/127.0.0.1:{port}"]
service = "router"
[[process]]
name = "{service}_1"
run = "{service}"
""")
    return str(spec)


@pytest.mark.integration
@pytest.mark.parametrize("service, sets, words", [
    ("inference", ["model.dir={tmp}/nomodel"],
     "inference_1: model.dir: {tmp}/nomodel is not a directory"),
    ("planner", ["planner.n_samples=-5"], "planner_1: planner.n_samples: must be >= 2, got -5"),
    ("planner", ["planer.policy=greedy"], "planner_1: unknown configuration key 'planer'"),
    ("nosuch", [], "nosuch_1: unknown service 'nosuch'"),
])
def test_a_misconfigured_launch_starts_nothing(tmp_path, service, sets, words):
    """Every process's configuration is checked before the first one starts: a missing model
    or a bad value is one line naming the process and the key, with nothing started."""
    argv = ["launch", _spec(tmp_path, service)]
    for item in sets:
        argv += ["--set", item.format(tmp=tmp_path)]
    code, err, out = _run(argv)
    assert code == 2, err
    assert one_error_line(err).startswith(f"saguri: error: {words.format(tmp=tmp_path)}")
    assert "started" not in out


@pytest.mark.integration
def test_run_check_says_whether_a_service_would_start(tmp_path, model_dir, exp1_dir):
    from agent_fixtures import agent_sets

    sets = [x for s in agent_sets(model_dir, exp1_dir) for x in ("--set", s)]
    code, err, out = _run(["run", "planner", "--check", *sets])
    assert (code, err, out) == (0, "", "")
    code, err, _ = _run(["run", "planner", "--check", *sets, "--set", "inference.n_samples=1"])
    assert code == 2
    assert "planner: inference.n_samples: must be >= 2, got 1" in one_error_line(err)


@pytest.mark.integration
def test_a_zenoh_file_enabling_multicast_is_refused(tmp_path):
    path = tmp_path / "z.json5"
    path.write_text(json.dumps({"scouting": {"multicast": {"enabled": True}}}))
    code, err, _ = _run(["router", "--listen", f"tcp/127.0.0.1:{free_port()}", "--set",
                         f"bus.zenoh_config={path}"])
    assert code == 2
    assert f"bus.zenoh_config {path}: enables multicast scouting" in one_error_line(err)
