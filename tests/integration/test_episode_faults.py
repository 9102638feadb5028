"""Episodes under service faults, on a real router with every service a process: inference, or
the router, SIGKILLed mid-episode and started again, the episode resumes and completes with all
its observations and the decisions of run_episode, not marked abnormal; inference that never comes
back, the episode ends abnormally (timeout) and the recording, `saguri info`, offline replay's
report and the demo's table say so; a launch stopped inside an episode records its interrupted
end."""

from __future__ import annotations

import json
import queue
import signal
import time

import pytest
from agent_fixtures import Observer, agent_sets, launch_agent, reference_decisions
from bus_fixtures import Proc, bus_config, saguri_argv, wait_until

from services.cli.main import main as saguri
from shared.bus.zbus import ZenohBus
from shared.contract import decode, keys
from shared.contract import messages as m
from shared.recording import RunReader

pytestmark = pytest.mark.integration
ROBOT = "fault_bot"
OBJECTS = ("object04", "object13")
AGENT = ("features", "inference", "planner", "simdriver")


class Stack:
    """Services as processes on ``endpoint`` (instance ``<name>_t``, so a restarted one holds
    the same token), and a client that sees episodes, decisions and tokens."""

    def __init__(self, tmp, endpoint: str, sets: list[str]):
        self.tmp, self.endpoint, self.sets = tmp, endpoint, sets
        self.procs: dict[str, Proc] = {}
        self.bus = ZenohBus.open(bus_config(endpoint, ROBOT))
        self.events: queue.Queue = queue.Queue()
        self.seen: list[m.EpisodeEvent] = []
        self.decisions: list[m.Decision] = []
        self.alive: dict[str, bool] = {}
        self.bus.subscribe(keys.episode(ROBOT), lambda k, p: self.events.put(
            decode(p, m.EpisodeEvent)))
        self.bus.subscribe(keys.decision(ROBOT), lambda k, p: self.decisions.append(
            decode(p, m.Decision)))
        self.bus.watch_alive(keys.alive(ROBOT, "*", "*"), lambda k, a: self.alive.__setitem__(
            k.split("/")[-2], a))

    def start(self, name: str, *extra: str) -> Proc:
        args = ["run", name, "--connect", self.endpoint, "--set", f"bus.robot={ROBOT}",
                "--instance", f"{name}_t"]
        for s in self.sets:
            args += ["--set", s]
        p = Proc(saguri_argv(*args, *extra), self.tmp / f"{name}-{len(self.procs)}.log")
        self.procs[f"{name}-{len(self.procs)}"] = p
        wait_until(lambda: self.alive.get(name), f"{name}'s token", 90)
        return p

    def kill(self, name: str) -> None:
        p = next(p for k, p in reversed(self.procs.items()) if k.startswith(f"{name}-"))
        p.popen.send_signal(signal.SIGKILL)
        p.popen.wait(10)
        wait_until(lambda: not self.alive.get(name), f"{name}'s token to vanish", 30)

    def next_event(self, what: str, timeout: float = 120.0) -> m.EpisodeEvent:
        deadline = time.monotonic() + timeout
        while True:
            try:
                ev = self.events.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                seen = [(e.header.episode, e.event) for e in self.seen]
                raise AssertionError(f"no episode {what} within {timeout} s; seen {seen}"
                                     ) from None
            self.seen.append(ev)
            if ev.event == what:
                return ev

    def close(self) -> None:
        for p in reversed(self.procs.values()):
            p.stop()
        self.bus.close()


@pytest.fixture
def stack(tmp_path, start_router):
    made = []

    def make(sets):
        endpoint, router = start_router()
        s = Stack(tmp_path, endpoint, sets)
        s.router = router

        def restart_router():  # SIGKILLed, and started again on its port
            s.router.popen.send_signal(signal.SIGKILL)
            s.router.popen.wait(10)
            s.router = start_router(int(endpoint.rsplit(":", 1)[1]))[1]

        s.restart_router = restart_router
        made.append(s)
        return s

    yield make
    for s in made:
        s.close()


@pytest.mark.parametrize("fault", ["inference", "router"])
def test_a_fault_mid_episode_is_resumed_and_the_episode_completes(stack, model_dir, exp1_dir,
                                                                  fault):
    """inference SIGKILLed and started again, or the router SIGKILLed and started again on
    its port, right after episode 1 started."""
    ref = reference_decisions(model_dir, exp1_dir, OBJECTS, seed=5)
    assert len(ref[0]["actions"]) >= 2, "episode 1 must need inference after its start"
    s = stack(agent_sets(model_dir, exp1_dir, OBJECTS, seed=5) + [
        'episode.wait_for=["features","inference","planner","observer"]',
        "episode.decision_timeout_s=120"])
    for name in AGENT:
        s.start(name)
    token = s.bus.token(keys.alive(ROBOT, "observer", "test"))
    try:
        s.next_event("start")  # episode 1 runs: the fault falls under it
        if fault == "router":
            s.restart_router()
        else:
            s.kill("inference")
            s.start("inference")
        resume = s.next_event("resume")
        ends = [s.next_event("end"), s.next_event("end")]
        # an episode's end (episode key) can reach this client before its last decision
        # (decision key): another subscriber, another delivery
        wait_until(lambda: all(any(d.header.episode == e and d.action is None
                                   for d in list(s.decisions)) for e in (1, 2)),
                   "each episode's last decision", 30)
    finally:
        token.undeclare()
    assert resume.header.episode == 1
    assert [(e.header.episode, e.abnormal, e.unobserved) for e in ends] == [(1, "", []),
                                                                            (2, "", [])]
    for i, r in enumerate(ref, start=1):
        by_step = {d.header.step: d for d in s.decisions if d.header.episode == i}
        ds = [by_step[k] for k in sorted(by_step)]
        assert [d.action for d in ds] == r["actions"] + [None], (i, r["object_id"])
        for d, g in zip(ds, r["gains"], strict=False):
            assert {a: x.value for a, x in d.gains.items()} == g
        assert ends[i - 1].reason == r["stopped"]


def test_an_inference_that_never_returns_ends_the_episode_abnormally(stack, model_dir,
                                                                     exp1_dir, tmp_path,
                                                                     capsys):
    from services.demo.view import Collector, print_report

    run = tmp_path / "run.mcap"
    s = stack(agent_sets(model_dir, exp1_dir, OBJECTS, seed=5) + [
        'episode.wait_for=["features","inference","planner","observer","recorder"]',
        "episode.decision_timeout_s=3"])
    s.start("recorder", "--set", f"recorder.path={run}")
    for name in AGENT:
        s.start(name)
    demo = Collector(s.bus, ROBOT)  # the demo's observer: the episodes start
    s.next_event("start")
    s.kill("inference")
    end = s.next_event("end", timeout=60)
    assert (end.header.episode, end.reason, end.abnormal) == (1, "timeout", "timeout")
    assert end.unobserved, "the last step's observation was used by no decision"
    demo.wait(0)
    assert demo.abnormal() == [(1, "timeout")]
    print_report(demo, json.loads((model_dir / "train.json").read_text()), {})
    table = capsys.readouterr().out
    assert "ABN: episode 1 (object04) ended abnormally: timeout" in table
    s.close()  # the recorder finishes the run file

    assert saguri(["info", str(run), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    (ep,) = [e for e in info["episodes"] if e["episode"] == 1]
    assert (ep["end"], ep["abnormal"], ep["unobserved"]) == ("timeout", "timeout",
                                                            end.unobserved)
    assert saguri(["info", str(run)]) == 0
    assert "timeout ABNORMAL" in capsys.readouterr().out
    out = tmp_path / "replay.json"
    assert saguri(["replay", str(run), "--mode", "offline", "--model", str(model_dir),
                   "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert [(a["episode"], a["abnormal"]) for a in report["abnormal"]] == [(1, "timeout")]
    assert "ABNORMAL episode 1 (object04): ended timeout" in capsys.readouterr().out


def test_a_launch_stopped_inside_an_episode_records_its_interrupted_end(tmp_path, model_dir,
                                                                        exp1_dir):
    """The launcher stopped while episode 1 waits for a decision (no planner): the sim
    driver's last publication, the episode's end marked interrupted, is in the recording,
    round after round (stopped together with the sim driver, the recorder missed it in 9 of
    10 rounds)."""
    sets = [*agent_sets(model_dir, exp1_dir, OBJECTS),
            'episode.wait_for=["recorder","observer"]', "episode.decision_timeout_s=120"]
    for round_ in range(4):
        run = tmp_path / f"run-{round_}.mcap"
        launch = launch_agent(tmp_path, sets, ROBOT, ("router", "recorder", "simdriver"),
                              args={"recorder": ["--set", f"recorder.path={run}"]})
        with launch as endpoint:
            observer = Observer(endpoint, ROBOT)  # the episode starts once it is there
            try:
                wait_until(lambda: observer.events, "episode 1's start", 60)  # noqa: B023
            finally:
                observer.close()
        events = [decode(r.payload, m.EpisodeEvent) for r in RunReader(run).records()
                  if keys.parse(r.key).kind == "episode"]
        assert [(e.event, e.header.episode, e.reason, e.abnormal) for e in events] == [
            ("start", 1, "", ""), ("end", 1, "interrupted", "interrupted")], round_
