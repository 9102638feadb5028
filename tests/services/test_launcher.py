"""The launcher: spec parsing, and a real run (router + test service) with readiness, log
prefixes, restart after a kill, and a clean stop."""

from __future__ import annotations

import os
import re
import signal
import sys
import time
from pathlib import Path

import pytest
from bus_fixtures import free_port, saguri_argv

from services.launcher import load_spec
from shared.config import ConfigError

REPO = Path(__file__).resolve().parents[2]
SPEC = """
[launch]
robot = "lt_bot"
connect = "{ep}"
ready_timeout_s = 20
grace_s = 3
backoff_s = [0.2, 2.0]

[[process]]
name = "router"
command = ["saguri", "router", "--listen", "{ep}"]
service = "router"

[[process]]
name = "echo_a"
command = ["python", "-m", "tests.echo_service"]
service = "echo"
bus_flags = true
args = ["--set", "bus.heartbeat_s=0.2"]
"""


def _spec(tmp_path, text: str) -> Path:
    p = tmp_path / "spec.toml"
    p.write_text(text)
    return p


def test_spec_builds_commands(tmp_path):
    (tmp_path / "conf.toml").write_text("[bus]\nheartbeat_s = 0.5\n")
    text = SPEC.format(ep="tcp/127.0.0.1:7999").replace(
        "ready_timeout_s", 'config = "conf.toml"\nset = ["planner.k=1"]\nready_timeout_s')
    text += '[[process]]\nname = "plan"\nrun = "planner"\nargs = "--verbose"\nrestart = "never"\n'
    spec = load_spec(_spec(tmp_path, text), sets=["bus.heartbeat_s=2"])
    router, echo, plan = spec.processes
    assert router.argv[:3] == (sys.executable, "-m", "services.cli")
    assert "--connect" not in router.argv and "--config" not in router.argv
    assert echo.argv[:3] == (sys.executable, "-m", "tests.echo_service")
    assert plan.argv[3:5] == ("run", "planner") and plan.argv[-1] == "--verbose"
    a = list(plan.argv)
    assert a[a.index("--instance") + 1] == "plan" and a[a.index("--connect") + 1].endswith("7999")
    assert a[a.index("--config") + 1] == str(tmp_path / "conf.toml")
    assert "bus.robot=lt_bot" in a and "planner.k=1" in a and "bus.heartbeat_s=2" in a
    assert (plan.service, plan.restart) == ("planner", "never")
    assert [p.name for p in load_spec(_spec(tmp_path, text), only=["echo_a"]).processes] == [
        "echo_a"]


@pytest.mark.parametrize("extra, words", [
    ('[[process]]\nname = "x"\n', "exactly one of run or command"),
    ('[[process]]\nname = "router"\nrun = "a"\n', "duplicate name"),
    ('[[process]]\nname = "x"\nrun = "a"\nrestart = "sometimes"\n', "restart must be"),
    ('[[process]]\nname = "x"\nrun = "a"\nbogus = 1\n', "unknown key"),
    ('[[process]]\nname = "Bad Name"\nrun = "a"\n', "snake_case"),
    ('[other]\n', "unknown table"),
])
def test_spec_errors(tmp_path, extra, words):
    with pytest.raises(ConfigError, match=words):
        load_spec(_spec(tmp_path, SPEC.format(ep="tcp/127.0.0.1:7999") + extra))


@pytest.mark.parametrize("old, new, words", [
    ("grace_s = 3", 'grace_s = "3s"', "launch.grace_s must be a number of seconds"),
    ("ready_timeout_s = 20", "ready_timeout_s = -1", "launch.ready_timeout_s must be"),
    ("backoff_s = [0.2, 2.0]", 'backoff_s = [0.2, "x"]', "launch.backoff_s must be"),
    ("grace_s = 3", 'grace_s = 3\nset = "bus.heartbeat_s=1"', "launch.set must be a list"),
    ('service = "echo"', 'service = "echo"\nenv = "A=1"', "env must be a table"),
])
def test_spec_value_type_errors(tmp_path, old, new, words):
    text = SPEC.format(ep="tcp/127.0.0.1:7999")
    assert old in text
    with pytest.raises(ConfigError, match=words):
        load_spec(_spec(tmp_path, text.replace(old, new, 1)))


def test_shipped_specs_parse():
    for name in ("local", "robot", "planner"):
        spec = load_spec(REPO / "deploy" / f"{name}.toml")
        assert spec.processes, name
    local = load_spec(REPO / "deploy" / "local.toml")
    assert local.processes[0].service == "router"


def test_shipped_specs_pass_their_preflight(model_dir, exp1_dir):
    """Every process of the shipped specs would start with its configuration (given a model),
    and the pre-flight refuses the same spec with a bad value, naming process and key."""
    from services.launcher import LaunchError
    from services.launcher.preflight import preflight

    world = [f"model.dir={model_dir}", 'world.kind="dataset"', 'world.split="test"',
             f"world.data={exp1_dir}"]
    for name in ("local", "robot", "planner", "planner-replicas"):
        preflight(load_spec(REPO / "deploy" / f"{name}.toml", world))
    bad = load_spec(REPO / "deploy" / "local.toml", [*world, 'planner.policy="psychic"'])
    with pytest.raises(LaunchError, match="^features: planner.policy: expected one of"):
        preflight(bad)


def test_the_replicas_spec_runs_two_planners_under_their_own_names():
    spec = load_spec(REPO / "deploy" / "planner-replicas.toml")
    assert [(p.name, p.service) for p in spec.processes] == [("planner_a", "planner"),
                                                              ("planner_b", "planner")]
    for p in spec.processes:  # each its own liveliness instance, the same TLS configuration
        assert p.argv[p.argv.index("--instance") + 1] == p.name
        assert p.argv[p.argv.index("--config") + 1].endswith("config/planner-host.toml")


def test_shipped_configs_have_only_known_sections():
    """A service ignores the tables of other services, so a misspelt table would be ignored
    by all of them: every table must belong to some service's configuration."""
    import dataclasses

    from services.nodes.recorder.service import RecorderConfig
    from services.nodes.viewer.service import ViewerConfig
    from shared.agentconfig import AgentConfig
    from shared.config import load_config, read_toml

    classes = (AgentConfig, RecorderConfig, ViewerConfig)
    known = {f.name for c in classes for f in dataclasses.fields(c)}
    paths = sorted((REPO / "deploy" / "config").glob("*.toml"))
    assert paths
    for path in paths:
        unknown = set(read_toml(path)) - known
        assert not unknown, f"{path.name}: unknown table(s) {sorted(unknown)}"
        for c in classes:
            load_config(c, path)  # the keys and types of the sections c reads


@pytest.mark.integration
def test_launch_ready_prefix_restart_and_clean_stop(tmp_path, start_process):
    ep = f"tcp/127.0.0.1:{free_port()}"
    proc = start_process(saguri_argv("launch", str(_spec(tmp_path, SPEC.format(ep=ep)))),
                         "launch")
    proc.wait_for_output("all 2 processes ready", 30)
    out = proc.output()
    assert "[echo_a] echo says hello from echo_a" in out
    assert out.index("[launch] router ready") < out.index("started echo_a")
    pid = int(re.search(r"started echo_a \(pid (\d+)\)", out).group(1))
    os.kill(pid, signal.SIGKILL)
    proc.wait_for_output("echo_a exited with code -9; restart #1 in 0.2 s", 10)
    deadline = time.monotonic() + 20
    while proc.output().count("[launch] echo_a ready") < 2:
        assert time.monotonic() < deadline, proc.output()
        time.sleep(0.05)
    new_pid = int(re.findall(r"started echo_a \(pid (\d+)\)", proc.output())[-1])
    assert new_pid != pid and proc.output().count("echo says hello") == 2
    proc.popen.send_signal(signal.SIGTERM)
    assert proc.popen.wait(15) == 0
    out = proc.output()
    assert "[launch] echo_a stopped (code 0)" in out
    assert "[launch] router stopped (code 0)" in out
    assert out.index("echo_a stopped") < out.index("router stopped")
    for p in (new_pid,):
        with pytest.raises(ProcessLookupError):
            os.kill(p, 0)


@pytest.mark.integration
def test_a_quiet_launch_keeps_every_line_in_its_log_file(tmp_path, capsys):
    """echo=False (the demo without -v): nothing on stdout; the log file holds the
    processes' output and the launcher's own lines; on_ready names each process in order."""
    from services.launcher import Launcher

    ep = f"tcp/127.0.0.1:{free_port()}"
    log, ready = tmp_path / "launch.log", []
    launcher = Launcher(load_spec(_spec(tmp_path, SPEC.format(ep=ep))), log_file=log,
                        echo=False, on_ready=ready.append)
    try:
        launcher.start()
        deadline = time.monotonic() + 20
        while "echo says hello" not in log.read_text():
            assert time.monotonic() < deadline, log.read_text()
            time.sleep(0.05)
    finally:
        launcher.stop()
    assert ready == ["router", "echo_a"]
    assert capsys.readouterr().out == ""
    text = log.read_text()
    for line in ("[launch] router ready", "[echo_a] echo says hello from echo_a",
                 "[launch] echo_a stopped (code 0)", "[launch] router stopped (code 0)"):
        assert line in text, text
