"""The whole agent as separate processes started by the launcher, on a real zenoh router on
loopback: a seeded run gives exactly the decisions of run_episode in process (no bus)."""

from __future__ import annotations

import pytest
from agent_fixtures import Observer, agent_sets, compare, reference_decisions, write_spec
from bus_fixtures import free_port

from services.launcher import Launcher, load_spec

pytestmark = pytest.mark.integration
ROBOT = "loop_bot"
OBJECTS = ("object01", "object06", "object16")


def test_launched_agent_equals_run_episode(tmp_path, model_dir, exp1_dir):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    sets = agent_sets(model_dir, exp1_dir, OBJECTS, seed=5)
    sets.append('episode.wait_for=["features","inference","planner","observer"]')
    spec = load_spec(write_spec(tmp_path / "spec.toml", endpoint, sets, ROBOT))
    launcher = Launcher(spec)
    observer = None
    try:
        launcher.start(None)
        observer = Observer(endpoint, ROBOT)
        observer.wait_episodes(len(OBJECTS))
        decisions = observer.decoded()
    finally:
        if observer is not None:
            observer.close()
        launcher.stop()
    ref = reference_decisions(model_dir, exp1_dir, OBJECTS, seed=5)
    assert any(len(r["actions"]) > 1 for r in ref)
    compare(decisions, ref)
    assert all(d.model_id for d in decisions)
