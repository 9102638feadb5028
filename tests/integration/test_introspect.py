"""`saguri ls`, `echo`, `hz`, `query` and `info` against a real router and the real services
as separate processes (dataset world, two episodes), each command run as a user would."""

from __future__ import annotations

import json
import subprocess

import pytest
from agent_fixtures import Observer, agent_sets, launch_agent
from bus_fixtures import REPO, saguri_argv

from shared.contract import keys
from shared.model.params import ModelParams
from shared.recording import RunReader

pytestmark = pytest.mark.integration
ROBOT = "intro_bot"
OBJECTS = ("object02", "object09")
STACK = ("router", "features", "inference", "planner", "recorder", "simdriver")
LOOK = ",".join(["0"] * 24 + ["30"])


def saguri(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(saguri_argv(*args), capture_output=True, text=True, timeout=timeout,
                          cwd=REPO)


@pytest.fixture(scope="module")
def stack(tmp_path_factory, model_dir, exp1_dir):
    tmp = tmp_path_factory.mktemp("intro")
    sets = agent_sets(model_dir, exp1_dir, OBJECTS, seed=3) + [
        "bus.heartbeat_s=0.2",
        'episode.wait_for=["features","inference","planner","recorder","observer"]']
    agent = launch_agent(tmp, sets, ROBOT, STACK, args={"recorder": [
        "--set", f"recorder.dir={tmp}", "--set", "recorder.run_id=intro"]})
    endpoint = agent.__enter__()
    observer = Observer(endpoint, ROBOT)
    try:
        observer.wait_episodes(len(OBJECTS))
        yield {"endpoint": endpoint, "agent": agent, "observer": observer,
               "run": tmp / "intro.mcap", "decisions": observer.decoded(),
               "ends": observer.ends()}
    finally:
        observer.close()
        agent.__exit__(None, None, None)


def test_ls_lists_every_service_with_its_heartbeat(stack):
    out = saguri("ls", "--connect", stack["endpoint"], "--json")
    assert out.returncode == 0, out.stderr
    rows = json.loads(out.stdout)
    assert sorted(r["service"] for r in rows) == sorted([*STACK, "observer"])
    assert {r["robot"] for r in rows} == {ROBOT}
    by = {r["service"]: r for r in rows}
    assert by.pop("observer")["state"] == "(no heartbeat)"  # a token without a service
    assert {s: r["state"] for s, r in by.items()} == {
        **{s: "running" for s in STACK}, "simdriver": "done"}  # both episodes ran
    assert all(r["uptime_s"] > 0 for r in by.values())
    assert by["planner"]["model_id"] == stack["decisions"][0].model_id != ""
    assert by["planner"]["counters"]["sent.decision"] == len(stack["decisions"])
    assert by["simdriver"]["counters"]["received.decision"] == len(stack["decisions"])
    text = saguri("ls", "--connect", stack["endpoint"], "--robot", ROBOT)
    assert text.returncode == 0 and text.stdout.splitlines()[0].split()[:3] == [
        "ROBOT", "SERVICE", "INSTANCE"]
    assert len(text.stdout.splitlines()) == 1 + len(STACK) + 1


def test_ls_of_a_robot_nobody_runs_is_empty(stack):
    out = saguri("ls", "--connect", stack["endpoint"], "--robot", "nobody", "--wait", "0.5")
    assert out.returncode == 1 and "no service is alive" in out.stderr


def test_echo_decodes_heartbeats(stack):
    out = saguri("echo", "status/planner", "--robot", ROBOT, "--connect", stack["endpoint"],
                 "-n", "2", "--timeout", "30")
    assert out.returncode == 0, out.stderr
    lines = [json.loads(x) for x in out.stdout.splitlines()]
    assert len(lines) == 2
    for ln in lines:
        assert ln["key"] == keys.status(ROBOT, "planner")
        assert ln["message"]["type"] == "status" and ln["message"]["service"] == "planner"
        assert ln["message"]["header"]["robot"] == ROBOT
    assert lines[1]["message"]["header"]["seq"] > lines[0]["message"]["header"]["seq"]


def test_hz_measures_the_heartbeat_rate(stack):
    out = saguri("hz", "status/inference", "--robot", ROBOT, "--connect", stack["endpoint"],
                 "-n", "8", "--json")
    assert out.returncode == 0, out.stderr
    (line,) = [json.loads(x) for x in out.stdout.splitlines()]
    assert line["key"] == keys.status(ROBOT, "inference") and line["count"] == 8
    assert line["window"] == 7
    # heartbeats every 0.2 s: loose bounds, the machine may be loaded
    assert 1.0 < line["rate_hz"] < 25.0
    assert line["min_s"] <= 1 / line["rate_hz"] <= line["max_s"]


def test_query_model_describes_the_model(stack, model_dir):
    out = saguri("query", "model", "--connect", stack["endpoint"], "--json")  # robot found
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    params = ModelParams.load(model_dir / "params.npz")
    assert d["model_id"] == params.model_id
    assert d["n_categories"] == params.n_categories
    assert d["modalities"] == {mod: ph.shape[1] for mod, ph in
                               zip(params.modalities, params.phi, strict=True)}
    assert d["action_modality"] == {"look": "v", "grasp": "h", "hit": "ah", "shake": "as"}


def test_query_posterior_and_plan(stack, model_dir):
    n_cat = ModelParams.load(model_dir / "params.npz").n_categories
    out = saguri("query", "posterior", "--connect", stack["endpoint"], "--bag", f"v={LOOK}",
                 "--json")
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert d["observed"] == ["v"] and len(d["posterior"]) == n_cat + 1
    assert abs(sum(d["posterior"]) - 1) < 1e-4
    out = saguri("query", "plan", "--connect", stack["endpoint"], "--bag", f"v={LOOK}",
                 "--json")
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert d["action"] in {"grasp", "hit", "shake"} and set(d["gains"]) == {"grasp", "hit",
                                                                           "shake"}


def test_query_errors_are_clear(stack):
    out = saguri("query", "plan", "--connect", stack["endpoint"])
    assert out.returncode != 0 and "--bag" in out.stderr
    out = saguri("query", "model", "--connect", stack["endpoint"], "--robot", "nobody",
                 "--timeout", "3")
    assert out.returncode == 2 and "nobody" in out.stderr
    bad = ",".join(["1"] * 7)
    out = saguri("query", "posterior", "--connect", stack["endpoint"], "--bag", f"v={bad}")
    assert out.returncode == 2 and "observation.v" in out.stderr and "25" in out.stderr


def test_info_summarises_the_recorded_run(stack):
    stack["agent"].__exit__(None, None, None)  # the recorder finishes the file
    out = saguri("info", str(stack["run"]), "--json")
    assert out.returncode == 0, out.stderr
    info = json.loads(out.stdout)
    assert info["run_id"] == "intro" and info["robot"] == ROBOT
    assert info["files"][0]["finished"] and not info["truncated"]
    assert info["end_record"]["reason"] == "finished"
    chans = {c["key"]: c for c in info["channels"]}
    dec = chans[keys.decision(ROBOT)]
    assert dec["count"] == len(stack["decisions"]) and dec["schema"] == "saguri.v1.Decision"
    assert chans[keys.episode(ROBOT)]["count"] == 2 * len(OBJECTS)
    assert info["messages"] == sum(c["count"] for c in info["channels"])
    assert info["duration_s"] > 0
    eps = info["episodes"]
    assert [e["object_id"] for e in eps] == list(OBJECTS)
    for e, end in zip(eps, stack["ends"], strict=True):
        assert e["end"] == end.reason
        mine = [d.action for d in stack["decisions"] if d.header.episode == e["episode"]
                and d.action]
        assert e["actions"] == mine and e["initial"] == ["look"]
    # the queries of the tests above, on their own channels: who asked what
    assert chans[keys.served(ROBOT, "plan")]["count"] == 1
    assert chans[keys.served(ROBOT, "posterior")]["count"] == 2
    records = RunReader(stack["run"]).read_all()
    served = [r.decode() for r in records if r.key == keys.served(ROBOT, "posterior")]
    assert [s.client for s in served] == ["cli/query", ""]  # the second did not validate
    assert served[0].reply.ok and served[0].query.observation["v"].sum() == 30
    assert served[1].query is None and served[1].reply.error.field == "observation.v"
    # heartbeats: one per instance per 10 s, plus every change of state
    beats: dict[str, list] = {}
    for r in records:
        if "/status/" in r.key:
            beats.setdefault(r.decode().instance, []).append((r.log_time_ns, r.decode().state))
    assert set(beats) >= {"planner", "inference", "simdriver", "features"}
    for kept in beats.values():
        for (t0, s0), (t1, s1) in zip(kept, kept[1:], strict=False):
            assert s1 != s0 or t1 - t0 >= 10 * 10**9
    assert ("done" in {s for _, s in beats["simdriver"]})
    text = saguri("info", str(stack["run"]))
    assert text.returncode == 0 and "saguri.v1.Decision" in text.stdout
    assert "object09" in text.stdout


def test_info_refuses_a_file_that_is_not_a_run(tmp_path):
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"not an mcap file at all")
    out = saguri("info", str(bad))
    assert out.returncode == 2 and "not an MCAP file" in out.stderr


def test_export_of_the_recorded_run_validates(stack, tmp_path):
    from foxglove_check import read_validated

    stack["agent"].__exit__(None, None, None)
    out = tmp_path / "run.foxglove.mcap"
    res = saguri("export", str(stack["run"]), "--to", "foxglove", str(out))
    assert res.returncode == 0, res.stderr
    topics = read_validated(out)
    decisions = topics[f"/{ROBOT}/decision"]
    assert [d["action"] for d in decisions] == [d.action or "stop" for d in stack["decisions"]]
    beliefs = topics[f"/{ROBOT}/belief"]
    assert beliefs and all(abs(sum(b["posterior"]) - 1) < 1e-6 for b in beliefs)
    assert len(topics[f"/{ROBOT}/log"]) == len(decisions) + 2 * len(OBJECTS)
