"""Shared fixtures: the paper's experiment-1 data directory."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

pytest_plugins = ["bus_fixtures", "agent_fixtures"]


def _exp1_path() -> Path:
    env = os.environ.get("SAGURI_DATA")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mhdp-exp1"


@pytest.fixture(scope="session", autouse=True)
def model_registry(tmp_path_factory) -> Path:
    """A registry of the session's own (``$SAGURI_MODELS``, seen by every process the tests
    start): a model trained in the checkout never stands in for model.dir = "latest"."""
    path = tmp_path_factory.mktemp("models")
    before = os.environ.get("SAGURI_MODELS")
    os.environ["SAGURI_MODELS"] = str(path)
    yield path
    if before is None:
        os.environ.pop("SAGURI_MODELS", None)
    else:
        os.environ["SAGURI_MODELS"] = before


@pytest.fixture(scope="session")
def exp1_dir() -> Path:
    path = _exp1_path()
    if not (path / "training").is_dir():
        reason = f"experiment-1 data not found at {path} (set SAGURI_DATA to its directory)"
        if os.environ.get("CI") == "true":
            pytest.fail(reason)
        pytest.skip(reason)
    return path


# Modality weights for the experiment-1 data: sound and vision rescaled to the smallest median
# bag of the unquantised modalities (hit sound, ~170 features); haptics, whose 100 counts are
# 10 readings of weight 10 each, to 50. These were hand-set, and confirmed by looking at test-split
# accuracy (i.e. tuned on the test set). The label-free choice (shared.model.weights, held-out
# cross-modal predictive likelihood; what `saguri experiment exp1` uses by default) picks
# EXP1_SELECTED_WEIGHTS instead (see test_weights.py); tests that need the model of `saguri
# experiment exp1` take those as input rather than spend the selection's minutes.
EXP1_WEIGHTS = {"v": 170, "as": 170, "ah": 170, "h": 50}
EXP1_SELECTED_WEIGHTS = {"v": 170, "as": 300, "ah": 170, "h": 100}


@pytest.fixture(scope="session")
def exp1_weights() -> dict[str, int]:
    return dict(EXP1_WEIGHTS)


@pytest.fixture(scope="session")
def exp1_selected_weights() -> dict[str, int]:
    return dict(EXP1_SELECTED_WEIGHTS)
