"""Overload and replicas on a real router with the services as processes: a flood of plan
queries leaves the live decisions going and gets every query an answer or busy; an overloaded
planner answers busy at once; with two planner replicas a query reaches the live one when the
other is killed."""

from __future__ import annotations

import os
import signal
import time

from agent_fixtures import agent_sets
from bus_fixtures import bus_config, free_port, wait_until

from services.bench.flood import Decisions, OpenLoop, plan_payloads, spec_file
from services.launcher import Launcher, load_spec
from shared.bus.client import request
from shared.bus.zbus import ZenohBus
from shared.contract import decode, keys
from shared.contract import messages as m

ROBOT = "busy_bot"


def _launch(tmp_path, sets, names):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    launcher = Launcher(load_spec(spec_file(tmp_path / "spec.toml", endpoint, sets, names,
                                            robot=ROBOT)), log_dir=tmp_path)
    try:
        launcher.start(None)
    except BaseException:
        launcher.stop()
        raise
    return launcher, endpoint


def _world(exp1_dir):
    from shared.data.dataset import load_dataset
    from sim.dataset_world import DatasetWorld

    return DatasetWorld(load_dataset(exp1_dir), "test")


def test_a_query_flood_leaves_live_decisions_going(tmp_path, model_dir, exp1_dir):
    sets = agent_sets(model_dir, exp1_dir) + [
        "episode.repeat=0", 'episode.wait_for=["features","inference","planner","observer"]']
    launcher, endpoint = _launch(tmp_path, sets, ["features", "inference", "planner",
                                                  "simdriver"])
    payloads = plan_payloads(_world(exp1_dir), 16, 5.0, ROBOT)
    try:
        with ZenohBus.open(bus_config(endpoint, ROBOT)) as bus:
            decisions = Decisions(bus, ROBOT)
            token = bus.token(keys.alive(ROBOT, "observer", "test"))  # episodes start
            wait_until(lambda: len(decisions.times) >= 5, "live decisions", 120)
            flood, before = OpenLoop(bus.session, keys.plan(ROBOT)), len(decisions.times)
            deadline = time.monotonic() + 90
            while len(decisions.times) < before + 10 or len(flood.sent) < 400:
                assert time.monotonic() < deadline, (
                    f"{len(decisions.times) - before} live decisions while {len(flood.sent)} "
                    "queries flooded the planner")
                flood.send(payloads[len(flood.sent) % 16], 5.0)
                time.sleep(0.005)  # about 200 queries/s, far more than the planner answers
            flood.wait(15)
            token.undeclare()
            decisions.close()
    finally:
        launcher.stop()
    summary = flood.summary(5.0)
    assert summary["unfinished"] == 0 and summary["after_timeout"] == 0
    assert set(summary["outcomes"]) <= {"ok", "busy"}, summary  # never nothing, never late
    assert summary["outcomes"].get("busy", 0) > 0 and summary["outcomes"].get("ok", 0) > 0


def test_an_overloaded_planner_answers_busy_at_once(tmp_path, model_dir, exp1_dir):
    # 2,000 samples make each plan query far slower than sending one, so the burst fills the
    # queue of 2 however busy the machine is; what the planner then serves is the queue's few.
    launcher, endpoint = _launch(tmp_path, [f"model.dir={model_dir}", "planner.n_samples=2000",
                                            "bus.query_queue=2"], ["planner"])
    payloads = plan_payloads(_world(exp1_dir), 40, 10.0, ROBOT)
    try:
        with ZenohBus.open(bus_config(endpoint, ROBOT)) as bus:
            burst = OpenLoop(bus.session, keys.plan(ROBOT))
            for p in payloads:  # all at once
                burst.send(p, 10.0)
            burst.wait(20)
            raw = bus.query(keys.plan(ROBOT), payloads[0], 10.0)[0]
            busy = decode(raw, m.PlanReply)
            after = request(bus, keys.plan(ROBOT), decode(payloads[1], m.PlanQuery),
                            m.PlanReply, 10.0)
    finally:
        launcher.stop()
    outcomes = burst.summary(10.0)["outcomes"]
    assert set(outcomes) == {"ok", "busy"} and outcomes["busy"] >= 25, outcomes
    busy_rtts = [rtt for what, rtt in burst.results.values() if what == "busy"]
    assert max(busy_rtts) < 2.0  # refused at once, not after a wait
    assert busy.error is None or busy.error.code == "busy"
    assert after.action is not None and after.header.source == "planner/planner"


def test_a_query_reaches_the_live_replica_when_the_other_is_killed(tmp_path, model_dir,
                                                                   exp1_dir):
    launcher, endpoint = _launch(tmp_path, [f"model.dir={model_dir}", "planner.n_samples=300"],
                                 ["planner", "planner_b"])
    q = decode(plan_payloads(_world(exp1_dir), 1, None, ROBOT)[0], m.PlanQuery)
    try:
        with ZenohBus.open(bus_config(endpoint, ROBOT)) as bus:
            reply = request(bus, keys.plan(ROBOT), q, m.PlanReply, 10.0)
            first = reply.header.source
            serving = next(r for r in launcher.procs if f"planner/{r.spec.name}" == first)
            os.kill(serving.popen.pid, signal.SIGKILL)
            serving.popen.wait(10)
            again = request(bus, keys.plan(ROBOT), q, m.PlanReply, 10.0, retry=True)
    finally:
        launcher.stop()
    assert first in ("planner/planner", "planner/planner_b")
    assert again.header.source != first and again.header.source.startswith("planner/")
    assert again.action == reply.action and again.gains == reply.gains  # the same answer
