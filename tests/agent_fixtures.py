"""Agent fixtures: a small MHDP trained on the paper's data (seconds), and the in-process
reference episodes the distributed agent must reproduce."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shared.agentconfig import AgentConfig, WorldConfig
from shared.model.episode import run_episode
from shared.model.params import ModelParams

N_SAMPLES = 300  # posterior samples in tests (fast, still a stable IG ranking)


@pytest.fixture(scope="session")
def model_dir(tmp_path_factory, exp1_dir) -> Path:
    from sim.training import train

    out = tmp_path_factory.mktemp("model")
    train(out, WorldConfig(kind="dataset", data=str(exp1_dir)), seed=0, iters=60, chains=1,
          progress=False)
    return out


def agent_sets(model_dir: Path, exp1_dir: Path, objects=("object02", "object09"),
               seed: int = 7, policy: str = "greedy") -> list[str]:
    """--set overrides of a test deployment (dataset world, small sample counts)."""
    return [f"model.dir={model_dir}", f"world.data={exp1_dir}",
            f'episode.objects={list(objects)!r}'.replace("'", '"'), f"episode.seed={seed}",
            f"inference.n_samples={N_SAMPLES}", f"planner.n_samples={N_SAMPLES}",
            f'planner.policy="{policy}"']


def reference_decisions(model_dir: Path, exp1_dir: Path, objects, seed: int,
                        policy: str = "greedy") -> list[dict]:
    """run_episode (no bus) for each episode the sim driver would run: the actions chosen,
    the gains and the stop reason."""
    from sim.worlds import episode_seed, make_world

    cfg = AgentConfig()
    params = ModelParams.load(Path(model_dir) / "params.npz")
    lw = make_world(WorldConfig(kind="dataset", data=str(exp1_dir)))
    w = lw.world
    mod_act = {mod: a for a, mod in w.action_modality.items()}
    out = []
    for i, oid in enumerate(objects, start=1):
        s = episode_seed(seed, i, oid)

        def observe(mod, oid=oid, s=s):
            return w.perform(oid, mod_act[mod], np.random.default_rng(s)).data["counts"]

        tr = run_episode(params, observe, [w.action_modality[a] for a in cfg.episode.initial],
                         policy=policy, seed=s, n_samples=N_SAMPLES,
                         durations={mod: w.action_duration[a] for a, mod in
                                    w.action_modality.items()},
                         recognize_kwargs={"n_burnin": cfg.inference.n_burnin})
        out.append({"object_id": oid, "actions": [mod_act[st.modality] for st in tr.steps],
                    "gains": [{mod_act[k]: g.value for k, g in st.gains.items()}
                              for st in tr.steps], "stopped": tr.stopped,
                    "posterior": tr.steps[-1].posterior if tr.steps else tr.initial_posterior})
    return out


AGENT = ("features", "inference", "planner", "simdriver")


def write_spec(path: Path, endpoint: str, sets: list[str], robot: str,
               processes=("router", *AGENT), listen: str | None = None,
               args: dict[str, list[str]] | None = None) -> Path:
    """A launch spec for a test deployment on `endpoint` (a free loopback port); ``args``:
    extra arguments of some processes (name -> list)."""
    lines = ["[launch]", f'robot = "{robot}"', f'connect = "{endpoint}"',
             "ready_timeout_s = 60", "grace_s = 5", "set = ["]
    lines += [f"  {s!r}," for s in sets] + ["]"]
    for p in processes:
        lines.append("[[process]]")
        lines.append(f'name = "{p}"')
        if p == "router":
            lines += [f'command = ["saguri", "router", "--listen", "{listen or endpoint}"]',
                      'service = "router"']
        else:
            lines.append(f'run = "{p}"')
        if p in (args or {}):
            lines.append("args = [" + ", ".join(f"{a!r}" for a in args[p]) + "]")
        lines.append('restart = "never"')
    path.write_text("\n".join(lines) + "\n")
    return path


class Observer:
    """A test client on the bus: declares alive/observer/<name> (the sim driver waits for it
    when "observer" is in episode.wait_for) and collects decisions and episode events."""

    def __init__(self, endpoint: str, robot: str):
        from bus_fixtures import bus_config

        from shared.bus.zbus import ZenohBus
        from shared.contract import keys

        self.bus = ZenohBus.open(bus_config(endpoint, robot))
        self.robot = robot
        self.decisions, self.events = [], []
        self.bus.subscribe(keys.decision(robot), lambda k, p: self.decisions.append(p))
        self.bus.subscribe(keys.episode(robot), lambda k, p: self.events.append(p))
        self.token = self.bus.token(keys.alive(robot, "observer", "test"))

    def ends(self):
        from shared.contract import decode
        from shared.contract import messages as m

        return [e for e in (decode(p, m.EpisodeEvent) for p in list(self.events))
                if e.event == "end"]

    def decoded(self):
        from shared.contract import decode
        from shared.contract import messages as m

        return [decode(p, m.Decision) for p in list(self.decisions)]

    def wait_episodes(self, n: int, timeout: float = 90.0) -> None:
        """Until n episodes ended and each one ended by a decision ("" abnormal) has its last
        decision here too: an end (episode key) can arrive before that decision (decision key:
        another subscriber, another delivery)."""
        import time

        deadline = time.monotonic() + timeout

        def complete() -> bool:
            ends = self.ends()
            stops = {d.header.episode for d in self.decoded() if d.action is None}
            return len(ends) >= n and all(e.header.episode in stops for e in ends
                                          if not e.abnormal)

        while not complete():
            assert time.monotonic() < deadline, (
                f"{len(self.ends())} of {n} episodes ended, or a normal end's last decision "
                "did not arrive")
            time.sleep(0.05)

    def close(self) -> None:
        self.token.undeclare()
        self.bus.close()


def compare(decisions, ref) -> None:
    """Decisions seen on the bus == run_episode's, episode by episode."""
    for i, r in enumerate(ref, start=1):
        ds = sorted((d for d in decisions if d.header.episode == i), key=lambda d: d.header.step)
        assert [d.action for d in ds] == r["actions"] + [None], (i, r["object_id"])
        for d, g in zip(ds, r["gains"], strict=False):
            assert {a: x.value for a, x in d.gains.items()} == g
        assert ds[-1].reason == r["stopped"]


class launch_agent:
    """Context manager: launch `processes` of a test deployment on a free loopback port with
    the real launcher; yields the router endpoint; stops everything on exit."""

    def __init__(self, tmp_dir: Path, sets: list[str], robot: str,
                 processes=("router", "inference", "planner"),
                 args: dict[str, list[str]] | None = None):
        from bus_fixtures import free_port

        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.path = write_spec(Path(tmp_dir) / "spec.toml", self.endpoint, sets, robot,
                               processes, args=args)

    def __enter__(self) -> str:
        from services.launcher import Launcher, load_spec

        self.launcher = Launcher(load_spec(self.path))
        try:
            self.launcher.start(None)
        except BaseException:
            self.launcher.stop()
            raise
        return self.endpoint

    def __exit__(self, *exc) -> None:
        self.launcher.stop()


def decision(robot: str, episode: int, step: int, action: str | None, **kw):
    """A planner's decision for (episode, step), as a sim driver receives it."""
    from shared.contract import messages as m

    return m.Decision(header=m.header(robot, "planner/x", episode, step), action=action,
                      policy="greedy", gains={}, remaining=m.Gain(0.0, 0.0), n_evals=0,
                      compute_ms=kw.pop("compute_ms", 0.0), **kw)


def memory_service(cls, robot: str, sets: list[str], bus):
    """A service of class ``cls`` for ``robot`` on the in-memory ``bus``, set up, not running:
    the test drives it message by message (``drain``, ``tick``)."""
    from shared.agentconfig import AgentConfig
    from shared.config import load_config

    s = cls(load_config(AgentConfig, None, [f"bus.robot={robot}", *sets]), bus)
    s.setup()
    return s


def drain(*services) -> None:
    """Let every service handle what is waiting for it, until none has anything left."""
    while any([s.process() for s in services]):
        pass


def sent(bus, kind: str, cls) -> list:
    """Every message of key kind ``kind`` published on the in-memory ``bus``, decoded."""
    from shared.contract import decode, keys

    return [decode(p, cls) for k, p in bus.published if keys.parse(k).kind == kind]


def decide(bus, driver, episode: int, step: int, action: str | None) -> None:
    """A planner's decision for (episode, step) reaches the sim driver ``driver``."""
    from shared.contract import encode, keys

    bus.publish(keys.decision(driver.robot), encode(decision(driver.robot, episode, step, action)))
    drain(driver)
