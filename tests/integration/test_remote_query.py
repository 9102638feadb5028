"""The README's remote-query example (zenoh + msgpack only), extracted from README.md and run
as written against a live planner: it must print a valid answer."""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from agent_fixtures import agent_sets, launch_agent

pytestmark = pytest.mark.integration
REPO = Path(__file__).resolve().parents[2]
ROBOT = "remote_bot"


def readme_example() -> str:
    text = (REPO / "README.md").read_text()
    m = re.search(r"<!-- remote-example:begin -->\s*```python\n(.*?)```\s*"
                  r"<!-- remote-example:end -->", text, re.S)
    assert m, "README.md has no remote-example block"
    return m.group(1)


@pytest.fixture(scope="module")
def planner_up(tmp_path_factory, model_dir, exp1_dir):
    with launch_agent(tmp_path_factory.mktemp("remote"), agent_sets(model_dir, exp1_dir),
                      ROBOT) as endpoint:
        yield endpoint


def test_readme_example_runs_as_written(planner_up):
    code = readme_example()
    assert "import msgpack, zenoh" in code and "numpy" not in code and "saguri" not in code.split(
        "robot =")[0].replace("SAGURI_", "")
    env = {**os.environ, "SAGURI_CONNECT": planner_up, "SAGURI_ROBOT": ROBOT}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=60, cwd="/")
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    action = lines[0].removeprefix("next action: ")
    assert action in {"grasp", "hit", "shake"}  # "look" (v) is observed already
    gains = {ln.split()[0]: float(ln.split()[2]) for ln in lines[1:-1]}
    assert set(gains) == {"grasp", "hit", "shake"} and max(gains, key=gains.get) == action
    assert all(g > 0 for g in gains.values())
    assert float(lines[-1].split(":")[1].split()[0]) >= max(gains.values()) - 0.05


def test_plan_cli(planner_up):
    look = ",".join(["0"] * 24 + ["30"])
    out = subprocess.run([sys.executable, "-m", "services.cli", "plan", "--connect", planner_up,
                          "--robot", ROBOT, "--bag", f"v={look}", "--seed", "3", "--json"],
                         capture_output=True, text=True, timeout=60, cwd=REPO)
    assert out.returncode == 0, out.stderr
    import json

    reply = json.loads(out.stdout)
    assert reply["action"] in {"grasp", "hit", "shake"}
    assert set(reply["gains"]) == {"grasp", "hit", "shake"}
    assert reply["remaining"][0] > 0 and reply["model_id"]


def readme_client() -> str:
    text = (REPO / "README.md").read_text()
    m = re.search(r"<!-- remote-client:begin -->\s*```python\n(.*?)```\s*"
                  r"<!-- remote-client:end -->", text, re.S)
    assert m, "README.md has no remote-client block"
    return m.group(1)


def test_readme_contract_client_runs_as_written(planner_up, model_dir):
    import json

    from shared.model.params import ModelParams

    code = readme_client()
    imports = [ln for ln in code.splitlines() if ln.startswith(("import", "from"))]
    assert imports == ["import array, os, sys, time", "import msgpack, zenoh"]
    env = {**os.environ, "SAGURI_CONNECT": planner_up, "SAGURI_ROBOT": ROBOT}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=60, cwd="/")
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    params = ModelParams.load(model_dir / "params.npz")
    names = json.loads((model_dir / "train.json").read_text())["category_names"]
    assert lines[0] == "vocab: " + str({mod: ph.shape[1] for mod, ph in
                                        zip(params.modalities, params.phi, strict=True)})
    actions = ast.literal_eval(lines[1].removeprefix("actions: "))
    assert actions == {"look": "v", "grasp": "h", "hit": "ah", "shake": "as"}
    assert lines[2] == f"categories: {names}" and len(names) == params.n_categories + 1
    action, category = lines[3].removeprefix("next action: ").split(" | most probable now: ")
    assert action in {"grasp", "hit", "shake"} and category in names
    top = [(ln.split(": ")[0].strip(), float(ln.split(": ")[1])) for ln in lines[4:]]
    assert len(top) == 3 and all(n in names for n, _ in top)
    assert [p for _, p in top] == sorted((p for _, p in top), reverse=True)
