"""Configuration layering: typed defaults < TOML file < --set < zenoh flags."""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field

import numpy as np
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
                    '[viewer]\noutputs = ["spawn"]\n')  # another service's table: allowed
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
    args = _parse(["--config", str(path), "--set", "bus.mode=router", "--mode", "client",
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
    with pytest.raises(ConfigError, match="never peer"):
        zenoh_config(BusConfig(mode="peer"))
    with pytest.raises(ConfigError, match="bus.cfg") as err:
        zenoh_config(BusConfig(cfg=["no/such/key:1"]))
    assert ".rs:" not in str(err.value)  # zenoh's source locations are left out
    with pytest.raises(ConfigError, match="bus.zenoh_config /no/such.json5: No such file") as err:
        zenoh_config(BusConfig(zenoh_config="/no/such.json5"))
    assert ".rs:" not in str(err.value)


def test_planner_limits_off_only_at_minus_one():
    from shared.agentconfig import AgentConfig, planner_limits

    cfg = load_config(AgentConfig, None, ["planner.budget=2", "planner.time_budget=0"])
    assert planner_limits(cfg.planner) == (2, None, 0.0)
    with pytest.raises(ConfigError, match="planner.stop_threshold.*-0.05"):
        load_config(AgentConfig, None, ["planner.stop_threshold=-0.05"])
    cfg = AgentConfig()
    cfg.planner.stop_threshold = -0.05  # set past the loader: still refused
    with pytest.raises(ConfigError, match="planner.stop_threshold.*-0.05"):
        planner_limits(cfg.planner)


@pytest.mark.parametrize("sets, words", [
    (['planner.policy="psychic"'], "planner.policy: expected one of greedy, lazy_greedy"),
    (['planner.model_source="disk"'], "planner.model_source: expected one of auto, file"),
    (['world.kind="moon"'], "world.kind: expected one of dataset, synthetic, mujoco"),
    (['recorder.compression="gzip"'], "recorder.compression: expected one of zstd, lz4, none"),
    (['viewer.outputs=["save", "screen"]'], "viewer.outputs[1]: expected one of save, spawn"),
    (['bus.mode="peer"'], "bus.mode: expected one of client, router, got 'peer'"),
    (["planner.n_samples=-5"], "planner.n_samples: must be >= 2, got -5"),
    (["inference.n_samples=0"], "inference.n_samples: must be >= 2, got 0"),
    (["inference.n_samples=1"], "inference.n_samples: must be >= 2, got 1 (a standard error"),
    (["planner.n_samples=20001"], "planner.n_samples: 20001 exceeds 20000"),
    (["bus.queue_size=0"], "bus.queue_size: must be >= 1, got 0"),
    (["bus.heartbeat_s=0"], "bus.heartbeat_s: must be > 0, got 0"),
    (["planner.budget=-2"], "planner.budget: must be >= 0 or -1 (off), got -2"),
    (["planner.stop_threshold=-0.05"], "planner.stop_threshold: must be >= 0 or -1 (off)"),
    (["recorder.flush_s=0"], "recorder.flush_s: must be > 0"),
    (["viewer.image_period_s=-1"], "viewer.image_period_s: must be >= 0"),
])
def test_allowed_values_and_limits_are_refused_when_the_configuration_loads(sets, words):
    from services.nodes.recorder.service import RecorderConfig
    from services.nodes.viewer.service import ViewerConfig

    cls = ViewerConfig if sets[0].startswith("viewer.") else RecorderConfig
    with pytest.raises(ConfigError) as err:
        load_config(cls, None, sets)
    assert words in str(err.value)


def test_limits_at_the_edges_are_accepted():
    from shared.agentconfig import AgentConfig

    cfg = load_config(AgentConfig, None, ["inference.n_samples=2", "planner.n_samples=20000",
                                          "planner.budget=-1", "planner.budget=0",
                                          "bus.queue_size=1"])
    assert (cfg.inference.n_samples, cfg.planner.n_samples) == (2, 20000)
    assert (cfg.planner.budget, cfg.bus.queue_size) == (0, 1)


def test_sample_limits_agree_between_configuration_and_contract():
    """One limit: what the configuration refuses, a query refuses too, and vice versa."""
    from shared.agentconfig import AgentConfig
    from shared.contract import ContractError
    from shared.contract import messages as m

    obs = {"v": np.ones(3, np.int64)}
    for n in (0, 1, 2, 3, 20_000, 20_001, 10**8):
        verdicts = []
        for make in (lambda n: load_config(AgentConfig, None, [f"planner.n_samples={n}"]),
                     lambda n: load_config(AgentConfig, None, [f"inference.n_samples={n}"]),
                     lambda n: m.PlanQuery(header=m.header("r", "t"), observation=obs,
                                           n_samples=n),
                     lambda n: m.PosteriorQuery(header=m.header("r", "t"), n_samples=n)):
            try:
                make(n)
                verdicts.append(True)
            except (ConfigError, ContractError):
                verdicts.append(False)
        assert verdicts == [2 <= n <= 20_000] * 4, (n, verdicts)


def test_a_belief_needs_two_particles():
    from shared.contract import ContractError
    from shared.contract import messages as m

    with pytest.raises(ContractError, match="particles: must be >= 2, got 1"):
        m.BeliefState(observed=["v"], posterior=np.array([0.5, 0.5]),
                      particles=np.array([[0.5, 0.5]]))


def test_a_misspelt_table_or_key_is_refused(tmp_path):
    from shared.agentconfig import AgentConfig

    path = tmp_path / "c.toml"
    path.write_text('[planer]\npolicy = "greedy"\n')
    with pytest.raises(ConfigError, match="unknown configuration key 'planer'"):
        load_config(AgentConfig, path)
    with pytest.raises(ConfigError, match="unknown configuration key 'planer'"):
        load_config(ServiceConfig, path)  # even a process that reads only [bus]
    path.write_text('[planner]\npolcy = "greedy"\n')
    with pytest.raises(ConfigError, match="unknown configuration key 'planner.polcy'"):
        load_config(AgentConfig, path)


def test_sections_are_those_the_services_read():
    import dataclasses

    from services.nodes.recorder.service import RecorderConfig
    from services.nodes.viewer.service import ViewerConfig
    from shared.agentconfig import AgentConfig
    from shared.config import SECTIONS

    read = {f.name for c in (AgentConfig, RecorderConfig, ViewerConfig)
            for f in dataclasses.fields(c)}
    assert set(SECTIONS) == read


def _zenoh_file(tmp_path, text: str) -> str:
    path = tmp_path / "z.json5"
    path.write_text(text)
    return str(path)


def test_peer_mode_and_multicast_are_refused_from_every_source(tmp_path):
    multicast = _zenoh_file(tmp_path, "{ scouting: { multicast: { enabled: true } } }")
    with pytest.raises(ConfigError, match=f"bus.zenoh_config {multicast}: enables multicast"):
        zenoh_config(BusConfig(zenoh_config=multicast))
    peer = _zenoh_file(tmp_path, '{ mode: "peer" }')
    with pytest.raises(ConfigError, match=f"bus.zenoh_config {peer}: sets mode 'peer'"):
        zenoh_config(BusConfig(zenoh_config=peer))
    with pytest.raises(ConfigError, match="bus.cfg: sets mode 'peer'"):
        zenoh_config(BusConfig(cfg=['mode:"peer"']))
    with pytest.raises(ConfigError, match="bus.cfg: multicast"):
        zenoh_config(BusConfig(cfg=["scouting/multicast/enabled:true"]))
    with pytest.raises(SystemExit):
        _parse(["--mode", "peer"])
    # A file that says what the bus does anyway is fine.
    quiet = _zenoh_file(tmp_path, '{ mode: "client", scouting: { multicast: { enabled: false } } }')
    conf = zenoh_config(BusConfig(zenoh_config=quiet))
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False


@pytest.mark.parametrize("make, where", [
    (lambda f: BusConfig(mode="router", listen=["tcp/0.0.0.0:7447"], connect=[]), "bus.listen"),
    (lambda f: BusConfig(mode="router", connect=[]), "bus.listen"),  # zenoh's default: [::]
    (lambda f: BusConfig(listen=["udp/192.168.1.5:7447"]), "bus.listen"),
    (lambda f: BusConfig(cfg=['listen/endpoints:["tcp/[::]:7000"]']), "bus.cfg"),
    (lambda f: BusConfig(zenoh_config=f), "bus.zenoh_config"),
])
def test_a_plain_listener_off_loopback_needs_insecure_listen(tmp_path, make, where):
    path = _zenoh_file(tmp_path, '{ listen: { endpoints: ["tcp/10.1.2.3:7447"] } }')
    bus = make(path)
    with pytest.raises(ConfigError, match=f"^{where}.*unencrypted.*bus.insecure_listen"):
        zenoh_config(bus)
    bus.insecure_listen = True
    zenoh_config(bus)


def test_loopback_and_tls_listeners_need_nothing():
    for listen in (["tcp/127.0.0.1:7447"], ["tcp/[::1]:7447"], ["tcp/localhost:7447"],
                   ["tls/0.0.0.0:7448", "tcp/127.0.0.1:7447"]):
        conf = zenoh_config(BusConfig(mode="router", listen=listen, connect=[]))
        assert json.loads(conf.get_json("listen/endpoints")) == listen
    client = zenoh_config(BusConfig())
    assert json.loads(client.get_json("listen/endpoints")) == []
