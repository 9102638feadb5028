"""The real agent recorded by a recorder that is SIGKILLed mid-episode and restarted: the run
keeps both segments, offline replay runs on the model the run carries (no model file at
hand) and reproduces every recorded decision, and `saguri recover` gives a plain MCAP file."""

from __future__ import annotations

import json
import signal

import pytest
from agent_fixtures import agent_sets
from bus_fixtures import bus_config, run_service, wait_until
from run_rows import plain_rows, rows

from services.cli.main import main as saguri
from shared.bus.zbus import ZenohBus
from shared.contract import decode, keys
from shared.contract import messages as m
from shared.recording import read_run

pytestmark = pytest.mark.integration
ROBOT = "crash_bot"
OBJECTS = ("object04", "object13", "object02")


class Watch:
    """What the test waits for, gathered on zenoh's threads: the recorder's attached models,
    the episodes decided and ended."""

    def __init__(self):
        self.attached = 0
        self.decided: set[int] = set()
        self.ended: set[int] = set()

    def __call__(self, key: str, payload: bytes) -> None:
        if key == keys.status(ROBOT, "recorder"):
            st = decode(payload, m.Status)
            self.attached = max(self.attached, st.counters.get("models_attached", 0))
        elif key == keys.decision(ROBOT):
            self.decided.add(decode(payload, m.Decision).header.episode)
        elif key == keys.episode(ROBOT):
            ev = decode(payload, m.EpisodeEvent)
            if ev.event == "end":
                self.ended.add(ev.header.episode)



def test_recorder_killed_mid_episode(router, start_process, model_dir, exp1_dir, tmp_path):
    sets = agent_sets(model_dir, exp1_dir, OBJECTS, seed=5)
    path = tmp_path / "crash.mcap"
    rec_sets = ("--set", f"recorder.path={path}", "--set", "recorder.flush_s=0.1")
    bus = ZenohBus.open(bus_config(router, ROBOT))
    watch = Watch()
    for key in (keys.status(ROBOT, "recorder"), keys.decision(ROBOT), keys.episode(ROBOT)):
        bus.subscribe(key, watch)
    try:
        rec = run_service(start_process, router, "recorder", ROBOT, sets, *rec_sets)
        rec.wait_for_output("ready", 30)
        agent = [run_service(start_process, router, s, ROBOT, sets)
                 for s in ("features", "inference", "planner")]
        for p in agent:
            p.wait_for_output("ready", 120)
        sim = run_service(start_process, router, "simdriver", ROBOT, sets, "--set",
                          'episode.wait_for=["features","inference","planner","recorder"]')
        wait_until(lambda: watch.attached >= 1, "the recorder to attach the model", 180)
        wait_until(lambda: 2 in watch.decided, "a decision of episode 2", 180)
        rec.popen.send_signal(signal.SIGKILL)
        rec.popen.wait(10)
        rec2 = run_service(start_process, router, "recorder", ROBOT, sets, *rec_sets)
        rec2.wait_for_output("ready", 30)
        wait_until(lambda: len(watch.ended) == len(OBJECTS), "every episode to end", 180)
        for p in (sim, *agent):
            assert p.stop() == 0, p.output()[-2000:]
        assert rec2.stop() == 0, rec2.output()[-2000:]
    finally:
        bus.close()
    records, reader = read_run(path)
    assert [(s["segment"], s["finished"]) for s in reader.segments] == [(0, False), (1, True)]
    assert "crash.mcap: truncated" in reader.truncated and len(reader.gaps) == 1
    model_id = reader.meta["model_id"]
    assert model_id in reader.files[0].models  # attached before the kill, and it survived
    out = tmp_path / "offline.json"
    code = saguri(["replay", str(path), "--mode", "offline", "--json", str(out),
                   "--set", f"model.dir={tmp_path / 'no-model-here'}"])
    report = json.loads(out.read_text())
    assert code == 0 and report["ok"], report
    assert report["model"] == f"{model_id} (attached model {model_id})"
    starts = {ev.header.episode for ev in (r.decode() for r in records
                                           if r.message_type == "EpisodeEvent")
              if ev.event == "start"}
    assert report["episodes"] == len(starts) >= 1
    assert report["same"] == report["decisions"] >= 1
    assert saguri(["recover", str(path)]) == 0
    assert plain_rows(tmp_path / "crash.recovered.mcap", True) == rows(records)
