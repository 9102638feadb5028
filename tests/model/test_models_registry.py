"""The model registry: `latest` points at the model trained last; model.dir accepts a
directory, "latest" or a model id; `saguri models` lists them."""

from __future__ import annotations

import json
import os
import subprocess

import numpy as np
import pytest
from bus_fixtures import REPO, saguri_argv

from shared.agentconfig import ModelConfig
from shared.config import ConfigError
from shared.model.params import ModelParams
from shared.models import latest, list_models, resolve, set_latest


def fake_model(d, seed: int) -> str:
    rng = np.random.default_rng(seed)
    phi = rng.dirichlet(np.ones(4), size=3)
    p = ModelParams(modalities=("v",), phi=(phi,), beta=np.array([0.5, 0.3, 0.2]), lam=1.0,
                    weights=np.array([10.0]), n_features=np.array([10]))
    d.mkdir(parents=True)
    p.save(d / "params.npz")
    (d / "train.json").write_text(json.dumps({
        "model_id": p.model_id, "world": "dataset", "n_categories": 2,
        "category_names": ["c0 cup", "c1 bell", "new"]}))
    return p.model_id


@pytest.fixture
def registry(tmp_path, monkeypatch):
    monkeypatch.setenv("SAGURI_MODELS", str(tmp_path / "reg"))
    return tmp_path / "reg"


def test_latest_and_ids(registry, tmp_path):
    with pytest.raises(ConfigError, match="no model trained yet"):
        resolve("latest")
    with pytest.raises(ConfigError, match="no model trained yet"):
        ModelConfig(dir="latest").params_path()
    a = fake_model(registry / "model-a", 1)
    b = fake_model(tmp_path / "elsewhere" / "model-b", 2)  # --out outside the registry
    set_latest(registry / "model-a")
    assert resolve("latest") == (registry / "model-a").resolve()
    set_latest(tmp_path / "elsewhere" / "model-b")
    assert latest() == (tmp_path / "elsewhere" / "model-b").resolve()
    assert ModelConfig(dir="latest").params_path() == latest() / "params.npz"
    assert ModelConfig(dir="latest").category_names(2) == ["c0 cup", "c1 bell", "new"]
    assert resolve(a) == (registry / "model-a").resolve()  # a model id
    listed = list_models()
    assert {m["model_id"] for m in listed} == {a, b}
    assert [m["model_id"] for m in listed if m["latest"]] == [b]
    assert str(resolve("some/dir")) == "some/dir"  # a path stays a path


def test_saguri_models_lists_them(registry):
    fake_model(registry / "model-a", 1)
    set_latest(registry / "model-a")
    env = {"SAGURI_MODELS": str(registry)}
    out = subprocess.run(saguri_argv("models"), capture_output=True, text=True, cwd=REPO,
                         timeout=60, env={**os.environ, **env})
    assert out.returncode == 0, out.stderr
    first, second = out.stdout.splitlines()[:2]
    assert first.startswith("* ") and "dataset" in first
    assert second.strip() == "categories: c0 cup, c1 bell, new"
    empty = subprocess.run(saguri_argv("models"), capture_output=True, text=True, cwd=REPO,
                           timeout=60, env={**os.environ, "SAGURI_MODELS": str(registry / "x")})
    assert empty.returncode == 1 and "no trained model" in empty.stderr


def test_training_stages_say_what_they_do(tmp_path, capsys, exp1_dir):
    from shared.agentconfig import WorldConfig
    from sim.training import train

    train(tmp_path / "m", WorldConfig(kind="dataset", data=str(exp1_dir)), iters=4, chains=1)
    err = capsys.readouterr().err
    assert "train: MHDP, 1 chain(s) x 4 sweeps over 17 objects ..." in err
    assert "train: MHDP, 1 chain(s) x 4 sweeps over 17 objects: done in" in err
    assert "0/1" not in err  # no one-step bar sitting at 0/1


def _check(service, sets):
    from shared.config import load_config

    cls = service.config_class
    service.check_config(load_config(cls, None, sets))


def test_latest_is_the_default_and_a_model_id_is_accepted(registry, tmp_path):
    """Every agent service starts from model.dir = "latest"; with nothing trained the ones
    that need a model refuse at load, naming model.dir; a model id loads that model."""
    from services.nodes.features.service import FeatureService
    from services.nodes.inference.service import InferenceService
    from services.nodes.planner.service import PlannerService
    from shared.agentconfig import AgentConfig, PlannerConfig

    assert AgentConfig().model.dir == "latest"
    for service in (InferenceService, PlannerService):
        with pytest.raises(ConfigError, match='^model.dir = "latest": no model trained yet'):
            _check(service, ['planner.model_source="file"'])
    with pytest.raises(ConfigError, match="^model.dir: the mujoco world's raw sensor data"):
        _check(FeatureService, ['world.kind="mujoco"'])
    _check(FeatureService, [])  # a counts-only world needs no codebooks
    # auto with nothing trained here: the planner asks inference for the model
    assert not PlannerConfig().model_from_file(ModelConfig())
    with pytest.raises(ConfigError, match="^model.dir: 'nosuchid' is neither a directory nor"):
        _check(InferenceService, ["model.dir=nosuchid"])

    a = fake_model(registry / "model-a", 1)
    b = fake_model(registry / "model-b", 2)
    set_latest(registry / "model-b")
    _check(InferenceService, [])
    assert PlannerConfig().model_from_file(ModelConfig())
    assert ModelConfig().params_path() == (registry / "model-b").resolve() / "params.npz"
    by_id = ModelConfig(dir=a)
    assert by_id.params_path() == (registry / "model-a").resolve() / "params.npz"
    assert ModelParams.load(by_id.params_path()).model_id == a != b
    _check(InferenceService, [f"model.dir={a}"])

    (registry / "model-b" / "params.npz").unlink()
    (registry / "model-b" / "train.json").unlink()
    (registry / "model-b").rmdir()
    with pytest.raises(ConfigError, match='^model.dir = "latest": it points at .*model-b'):
        _check(InferenceService, [])
