"""Multi-host: the planner on a second "machine" (its own network namespace) connected to the
robot's router across a veth pair serves every decision of full episodes, fetching the model
from the robot's inference over the link. Both namespaces, the veth and its 10.200.x.x/30
addresses are created by this test and removed in ``finally``, even on failure."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from agent_fixtures import agent_sets, compare, reference_decisions, write_spec

pytestmark = [pytest.mark.integration, pytest.mark.netns]
REPO = Path(__file__).resolve().parents[2]
ROBOT = "netns_bot"
OBJECTS = ("object04", "object13")

OBSERVER = """
import json, sys, time
sys.path.insert(0, "tests")
from agent_fixtures import Observer
obs = Observer(sys.argv[1], sys.argv[2])
try:
    obs.wait_episodes(int(sys.argv[3]), timeout=90)
    out = [{"episode": d.header.episode, "step": d.header.step, "action": d.action,
            "gains": {a: g.value for a, g in d.gains.items()}, "reason": d.reason,
            "source": d.header.source} for d in obs.decoded()]
    open(sys.argv[4], "w").write(json.dumps(out))
finally:
    obs.close()
"""


def _need_root() -> None:
    why = None
    if shutil.which("ip") is None:
        why = "needs the ip command (iproute2)"
    elif os.geteuid() != 0:
        why = "needs root for ip netns"
    if why:
        if os.environ.get("CI") == "true":
            pytest.fail(f"multi-host test {why}, and CI must run it")
        pytest.skip(why)


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)


class Decision:
    """Just enough of contract Decision for ``compare`` (decoded in the observer process)."""

    def __init__(self, d: dict):
        from types import SimpleNamespace

        self.header = SimpleNamespace(episode=d["episode"], step=d["step"])
        self.action, self.reason, self.source = d["action"], d["reason"], d["source"]
        self.gains = {a: SimpleNamespace(value=v) for a, v in d["gains"].items()}


def test_planner_in_another_namespace_serves_full_episodes(tmp_path, model_dir, exp1_dir):
    _need_root()
    tag = f"{os.getpid() % 100000}"
    ns_robot, ns_plan = f"sgr_r{tag}", f"sgr_p{tag}"
    veth_r, veth_p = f"sgr{tag}a", f"sgr{tag}b"
    net = 200 + os.getpid() % 50
    robot_ip, planner_ip = f"10.200.{net}.1", f"10.200.{net}.2"
    endpoint = f"tcp/{robot_ip}:7447"  # inside the test's namespace: no clash with anything
    procs: list[subprocess.Popen] = []
    logs: list[Path] = []
    try:
        _ip("netns", "add", ns_robot)
        _ip("netns", "add", ns_plan)
        _ip("link", "add", veth_r, "netns", ns_robot, "type", "veth", "peer", "name", veth_p,
            "netns", ns_plan)
        for ns, dev, addr in ((ns_robot, veth_r, robot_ip), (ns_plan, veth_p, planner_ip)):
            _ip("-n", ns, "addr", "add", f"{addr}/30", "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "link", "set", "lo", "up")

        sets = agent_sets(model_dir, exp1_dir, OBJECTS, seed=3)
        sets.append('episode.wait_for=["features","inference","planner","observer"]')
        # Plain TCP between hosts: the deploy spec must say so (tests only; a real robot
        # uses the TLS endpoint of deploy/robot.toml).
        robot_spec = write_spec(tmp_path / "robot.toml", endpoint, sets, ROBOT,
                                ("router", "features", "inference", "simdriver"),
                                args={"router": ["--set", "bus.insecure_listen=true"]})
        plan_sets = [s for s in sets if not s.startswith("model.")]
        plan_sets.append('planner.model_source="query"')
        plan_spec = write_spec(tmp_path / "planner.toml", endpoint, plan_sets, ROBOT,
                               ("planner",))
        out = tmp_path / "decisions.json"

        def start(ns: str, name: str, *argv: str) -> None:
            log = tmp_path / f"{name}.log"
            logs.append(log)
            procs.append(subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, *argv],
                                          cwd=REPO, stdout=open(log, "wb"),
                                          stderr=subprocess.STDOUT, start_new_session=True))

        start(ns_robot, "robot", "-m", "services.cli", "launch", str(robot_spec))
        deadline = time.monotonic() + 60
        while "all 4 processes ready" not in logs[0].read_text():
            assert procs[0].poll() is None and time.monotonic() < deadline, logs[0].read_text()
            time.sleep(0.1)
        start(ns_robot, "observer", "-c", OBSERVER, endpoint, ROBOT, str(len(OBJECTS)),
              str(out))
        start(ns_plan, "planner", "-m", "services.cli", "launch", str(plan_spec))
        observer = procs[1]
        observer.wait(timeout=120)
        assert observer.returncode == 0, "\n".join(p.read_text()[-3000:] for p in logs)
        decisions = [Decision(d) for d in json.loads(out.read_text())]
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
        for ns in (ns_robot, ns_plan):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)
    assert all(d.source.startswith("planner/") for d in decisions)
    compare(decisions, reference_decisions(model_dir, exp1_dir, OBJECTS, seed=3))
    planner_log = next(p for p in logs if p.name == "planner.log").read_text()
    assert "fetched from inference/" in planner_log
    listing = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert ns_robot not in listing and ns_plan not in listing
