"""Record a seeded run of the real agent on a loopback router, then replay it: offline and
closed loop reproduce every decision, a bus replay into live services reproduces the beliefs,
--to-rrd gives the viewer's entities with one row per step."""

from __future__ import annotations

import json
import os
import queue
import time
from collections import Counter

import numpy as np
import pytest
from agent_fixtures import agent_sets
from bus_fixtures import bus_config, on_disk, run_service, wait_until
from run_rows import rrd_rows

from services.cli.main import main as saguri
from shared.bus.zbus import ZenohBus
from shared.contract import decode, keys
from shared.contract import messages as m
from shared.recording import read_run

pytestmark = pytest.mark.integration
ROBOT = "rec_bot"
OBJECTS = ("object04", "object13")
AGENT = ("features", "inference", "planner")


def _collect(router, key_expr):
    bus = ZenohBus.open(bus_config(router, ROBOT))
    q: queue.Queue = queue.Queue()
    bus.subscribe(key_expr, lambda k, p: q.put((k, p)))
    return bus, q


def _wait_ends(q, n, timeout=120.0):
    ends, got = 0, []
    deadline = time.monotonic() + timeout
    while ends < n:
        assert time.monotonic() < deadline, f"{ends} of {n} episodes ended"
        try:
            k, p = q.get(timeout=0.5)
        except queue.Empty:
            continue
        got.append((k, p))
        if k == keys.episode(ROBOT) and decode(p, m.EpisodeEvent).event == "end":
            ends += 1
    return got


@pytest.fixture(scope="module")
def recorded(router, model_dir, exp1_dir, tmp_path_factory):
    """A run of two seeded episodes recorded through the real bus."""
    from bus_fixtures import Proc

    tmp = tmp_path_factory.mktemp("replay")
    sets = agent_sets(model_dir, exp1_dir, OBJECTS, seed=3)
    path = tmp / "run.mcap"
    procs = []

    def start(argv, name):
        p = Proc(argv, tmp / f"{name}.log")
        procs.append(p)
        return p

    try:
        rec = run_service(start, router, "recorder", ROBOT, sets, "--set", f"recorder.path={path}")
        rec.wait_for_output("ready", 30)
        agent = [run_service(start, router, s, ROBOT, sets) for s in AGENT]
        for p in agent:
            p.wait_for_output("ready", 60)
        bus, q = _collect(router, keys.episode(ROBOT))
        sim = run_service(start, router, "simdriver", ROBOT, sets, "--set",
                          'episode.wait_for=["features","inference","planner","recorder"]')
        _wait_ends(q, len(OBJECTS))
        bus.close()
        for p in (sim, *agent):  # each publishes its final Status, then the recorder stops
            assert p.stop() == 0, p.output()[-2000:]
        wait_until(lambda: {"simdriver", *AGENT} <= {
            st.service for st in (r.decode() for r in on_disk(path)
                                  if r.message_type == "Status") if st.state == "stopping"},
            "every final status in the run file")
        assert rec.stop() == 0, rec.output()[-2000:]
    finally:
        for p in procs:
            p.stop()
    return path, tmp, sets


def test_run_has_one_channel_per_key_and_every_published_message(recorded):
    path, _, _ = recorded
    records, reader = read_run(path)
    assert reader.files[0].complete and not reader.truncated
    per_key = Counter(r.key for r in records)
    assert set(reader.end["counts"]) == set(per_key)  # one channel per key used
    assert dict(per_key) == reader.end["counts"]
    final: dict[str, m.Status] = {}
    for r in records:
        if r.message_type == "Status":
            st = r.decode()
            final[st.service] = st
    assert {"simdriver", "features", "inference", "planner"} <= set(final)
    sent: Counter = Counter()
    for svc, st in final.items():
        if svc not in ("simdriver", *AGENT):
            continue  # the recorder itself, the test router
        assert st.state == "stopping", svc
        for name, n in st.counters.items():
            if name.startswith("sent.") and name != "sent.status":
                sent[name.removeprefix("sent.")] += n
    got = Counter(keys.parse(r.key).kind for r in records if "/status/" not in r.key)
    assert got == sent and got["decision"] >= len(OBJECTS) + 1
    assert reader.meta["config"]["episode"]["seed"] == 3 and reader.meta["model_sha256"]
    assert reader.meta["model_id"] in reader.models  # the model was fetched and attached
    assert len(reader.end["seeds"]) == len(OBJECTS)


@pytest.mark.parametrize("mode", ["offline", "closed-loop"])
def test_replay_reproduces_every_decision(recorded, mode):
    path, tmp, _ = recorded
    out = tmp / f"{mode}.json"
    assert saguri(["replay", str(path), "--mode", mode, "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    records, _ = read_run(path)
    n_decisions = sum(r.message_type == "Decision" for r in records)
    assert report["ok"] and report["decisions"] == report["same"] == n_decisions
    assert report["episodes"] == len(OBJECTS)


def test_changed_planner_is_reported_not_hidden(recorded):
    path, tmp, _ = recorded
    out = tmp / "changed.json"
    code = saguri(["replay", str(path), "--mode", "offline", "--json", str(out),
                   "--set", "inference.n_samples=150"])
    report = json.loads(out.read_text())
    assert code == 1 and not report["ok"]
    assert {d["what"] for d in report["differences"]} >= {"belief posterior", "gains"}


def test_to_rrd_has_the_viewer_entities_per_step(recorded):
    path, tmp, _ = recorded
    out = tmp / "run.rrd"
    assert saguri(["replay", str(path), "--to-rrd", str(out)]) == 0
    records, _ = read_run(path)
    kinds = Counter(r.message_type for r in records)
    rows, blueprints = rrd_rows(out)
    assert blueprints
    assert rows["/log/decisions"] == kinds["Decision"]
    assert rows["/planner/remaining"] == kinds["Decision"]
    assert rows["/belief/posterior"] == kinds["BeliefMsg"]
    assert rows["/log/episodes"] == kinds["EpisodeEvent"] == 2 * len(OBJECTS)
    feats = Counter(r.decode().modality for r in records if r.message_type == "Features")
    for mod, n in feats.items():
        assert rows[f"/features/{mod}"] == n


def test_bus_replay_into_live_services_reproduces_the_beliefs(recorded, router,
                                                            start_process):
    path, _, sets = recorded
    records, _ = read_run(path)
    want = {(b.header.episode, b.header.step): b.belief.posterior
            for b in (r.decode() for r in records if r.message_type == "BeliefMsg")}
    agent = [run_service(start_process, router, s, ROBOT, sets) for s in AGENT]
    for p in agent:
        p.wait_for_output("ready", 60)
    bus, q = _collect(router, keys.belief(ROBOT))
    try:
        code = saguri(["replay", str(path), "--mode", "bus", "--connect", router,
                       "--keys", keys.raw(ROBOT, "*"), "--keys", keys.episode(ROBOT),
                       "--speed", "1"])
        assert code == 0
        got = {}
        deadline = time.monotonic() + 60
        while len(got) < len(want) and time.monotonic() < deadline:
            try:
                _, p = q.get(timeout=0.5)
            except queue.Empty:
                continue
            b = decode(p, m.BeliefMsg)
            got[(b.header.episode, b.header.step)] = b.belief.posterior
    finally:
        bus.close()
    assert set(got) == set(want)
    for k, post in want.items():
        assert np.array_equal(got[k], post), k
    assert os.path.exists(path)
