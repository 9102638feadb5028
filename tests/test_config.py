"""Configuration layering: typed defaults < TOML file < --set < zenoh flags."""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field

import pytest

from shared.bus.args import add_bus_arguments, config_from_args
from shared.bus.zconfig import zenoh_config
from shared.config import BusConfig, ConfigError, ServiceConfig, as_dict, load_config, parse_set


@dataclass
class PlannerSection:
    policy: str = "greedy"
    n_samples: int = 100
    budget_s: float = 10.0
    candidates: list[str] = field(default_factory=list)


@dataclass
class PlannerConfig(ServiceConfig):
    planner: PlannerSection = field(default_factory=PlannerSection)


def _parse(argv):
    p = argparse.ArgumentParser()
    add_bus_arguments(p)
    return p.parse_args(argv)


def test_layers(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('[bus]\nrobot = "arm_1"\n[planner]\npolicy = "lazy"\nn_samples = 50\n'
                    '[viewer]\nspawn = true\n')  # another service's table: allowed
    cfg = load_config(PlannerConfig, path, ["planner.n_samples=7", "planner.budget_s=3",
                                            'planner.candidates=["look", "hit"]'])
    assert cfg.bus.robot == "arm_1" and cfg.planner.policy == "lazy"
    assert cfg.planner.n_samples == 7 and cfg.planner.budget_s == 3.0
    assert cfg.planner.candidates == ["look", "hit"]
    assert load_config(PlannerConfig).planner.n_samples == 100  # defaults untouched
    assert as_dict(cfg)["planner"]["policy"] == "lazy"


def test_zenoh_flags_win(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('[bus]\nconnect = ["tcp/10.0.0.1:7447"]\n')
    args = _parse(["--config", str(path), "--set", "bus.mode=peer", "--mode", "client",
                   "--connect", "tcp/127.0.0.1:9", "--cfg", "transport/link/tx/lease:5000"])
    cfg = config_from_args(args)
    assert cfg.bus.mode == "client" and cfg.bus.connect == ["tcp/127.0.0.1:9"]
    conf = zenoh_config(cfg.bus)
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/127.0.0.1:9"]
    assert json.loads(conf.get_json("transport/link/tx/lease")) == 5000
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("mode")) == "client"


@pytest.mark.parametrize("sets, words", [
    (["planner.polcy=x"], "unknown configuration key 'planner.polcy'"),
    (["planner.n_samples=many"], "planner.n_samples: expected int"),
    (["planner.n_samples=true"], "planner.n_samples: expected int"),
    (["nosuch.key=1"], "unknown configuration key 'nosuch'"),
    (["planner=3"], "planner: is a section"),
    (["novalue"], "expected section.key=value"),
])
def test_bad_overrides_name_the_key(sets, words):
    with pytest.raises(ConfigError, match=words.replace(".", r"\.")):
        load_config(PlannerConfig, None, sets)


def test_bad_file(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_config(PlannerConfig, tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[bus\n")
    with pytest.raises(ConfigError, match="bad.toml"):
        load_config(PlannerConfig, bad)
    bad.write_text("[bus]\nrobbot = 1\n")
    with pytest.raises(ConfigError, match="bus.robbot"):
        load_config(PlannerConfig, bad)


def test_set_values_are_toml_or_bare_strings():
    assert parse_set("a.b=3") == {"a": {"b": 3}}
    assert parse_set("a.b=tcp/127.0.0.1:7447") == {"a": {"b": "tcp/127.0.0.1:7447"}}
    assert parse_set('a.b="x y"') == {"a": {"b": "x y"}}


def test_zenoh_config_refuses_multicast_and_clients_without_router():
    with pytest.raises(ConfigError, match="multicast"):
        zenoh_config(BusConfig(cfg=["scouting/multicast/enabled:true"]))
    with pytest.raises(ConfigError, match="at least one router"):
        zenoh_config(BusConfig(connect=[]))
    with pytest.raises(ConfigError, match="bus.mode"):
        zenoh_config(BusConfig(mode="server"))
    with pytest.raises(ConfigError, match="bus.cfg"):
        zenoh_config(BusConfig(cfg=["no/such/key:1"]))


def test_planner_limits_off_only_at_minus_one():
    from shared.agentconfig import AgentConfig, planner_limits

    cfg = load_config(AgentConfig, None, ["planner.budget=2", "planner.time_budget=0"])
    assert planner_limits(cfg.planner) == (2, None, 0.0)
    cfg = load_config(AgentConfig, None, ["planner.stop_threshold=-0.05"])
    with pytest.raises(ConfigError, match="planner.stop_threshold.*-0.05"):
        planner_limits(cfg.planner)
