"""Launch arguments: `saguri launch SPEC port:=7450 robot:=arm1` fills every $(var NAME) of the
spec, one port for the router's listener and every client's endpoint."""

from __future__ import annotations

from pathlib import Path

import pytest

from services.launcher import load_spec
from services.launcher.spec_args import parse_assignments
from shared.config import ConfigError

SPEC = """
[args]
port = 7447
robot = "sim"

[launch]
robot = "$(var robot)"
connect = "tcp/127.0.0.1:$(var port)"

[[process]]
name = "router"
command = ["saguri", "router", "--listen", "tcp/127.0.0.1:$(var port)"]
service = "router"

[[process]]
name = "planner"
run = "planner"
"""


@pytest.fixture
def spec(tmp_path):
    path = tmp_path / "spec.toml"
    path.write_text(SPEC)
    return path


def test_defaults_and_overrides(spec):
    s = load_spec(spec)
    assert (s.robot, s.connect) == ("sim", "tcp/127.0.0.1:7447")
    s = load_spec(spec, args=parse_assignments(["port:=7450", "robot:=arm1"]))
    assert (s.robot, s.connect) == ("arm1", "tcp/127.0.0.1:7450")
    router, planner = s.processes
    assert "tcp/127.0.0.1:7450" in router.argv and "tcp/127.0.0.1:7447" not in router.argv
    i = planner.argv.index("--connect")
    assert planner.argv[i + 1] == "tcp/127.0.0.1:7450"
    assert "bus.robot=arm1" in planner.argv


def test_bad_arguments_are_named(spec, tmp_path):
    with pytest.raises(ConfigError, match=r"unknown launch argument\(s\) prot .*port, robot"):
        load_spec(spec, args={"prot": "1"})
    for item in ("port=7450", ":=3", "Port:=1"):
        with pytest.raises(ConfigError, match="expected NAME:=VALUE"):
            parse_assignments([item])
    with pytest.raises(ConfigError, match="given twice"):
        parse_assignments(["port:=1", "port:=2"])
    other = tmp_path / "other.toml"
    other.write_text(SPEC.replace("tcp/127.0.0.1:$(var port)\"\n\n[[process]]",
                                  "tcp/127.0.0.1:$(var host)\"\n\n[[process]]", 1))
    with pytest.raises(ConfigError, match=r"launch.connect uses \$\(var host\)"):
        load_spec(other)


def test_built_in_specs_by_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no checkout around: only the package's own files
    local = load_spec("local", args={"port": "7460"})
    assert local.path.parent.name == "specs" and local.connect == "tcp/127.0.0.1:7460"
    assert local.config is not None and local.config.is_file()  # shipped beside it
    robot = load_spec("robot")
    router = robot.processes[0].argv
    zc = [a for a in router if a.startswith("bus.zenoh_config=")][0].split("=", 1)[1]
    assert Path(zc).is_file() and Path(zc).name == "router-tls.json5"
    planner = load_spec("planner")
    assert any(s.startswith("bus.zenoh_config=") and Path(s.split("=", 1)[1]).is_file()
               for s in planner.sets)
    with pytest.raises(ConfigError,
                       match=r"not a built-in spec \(local, planner, planner-replicas, robot\)"):
        load_spec("lcoal")
