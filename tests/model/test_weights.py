"""Label-free modality-weight selection (held-out cross-modal predictive likelihood)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from services.cli.experiment import parse_weights
from shared.data.dataset import load_dataset
from shared.errors import UsageError
from shared.model.weights import (
    WeightSelectionError,
    auto_weights,
    select_modality_weights,
    split_bags,
)

FAST = {"n_iter": 60, "n_burnin": 30, "n_chains": 1}


def _corpus(seed, n_obj=24, n_cat=3, n_feat=(60, 60, 60)):
    """Two informative modalities ("a", "b": category-specific word distributions) and one
    pure-noise modality ("noise": every observation of every object draws its own sharp random
    word distribution, unrelated to the category and to the object's other observation).
    Two independent observations of every object: (training, heldout)."""
    rng = np.random.default_rng(seed)
    theta = {"a": rng.dirichlet(np.full(10, 0.2), size=n_cat),
             "b": rng.dirichlet(np.full(8, 0.2), size=n_cat)}
    cats = np.arange(n_obj) % n_cat
    draws = []
    for _ in range(2):
        bags = {m: np.array([rng.multinomial(n_feat[i], theta[m][k]) for k in cats])
                for i, m in enumerate(theta)}
        bags["noise"] = np.array([rng.multinomial(n_feat[2], rng.dirichlet(np.full(10, 0.1)))
                                  for _ in cats])
        draws.append(bags)
    return draws[0], draws[1]


@pytest.fixture(scope="module")
def noisy():
    train, held = _corpus(0)
    sel = select_modality_weights(train, held, grid=(5, 20, 80), seeds=(0,), n_samples=50,
                                  progress=False, mhdp_params=FAST)
    return train, held, sel


def test_noise_modality_is_down_weighted(noisy):
    _, _, sel = noisy
    w = sel.weights
    assert w["noise"] < w["a"] and w["noise"] < w["b"], sel.table
    assert w["noise"] == 5
    assert sel.start == {"a": 60, "b": 60, "noise": 60}  # "auto": the median bag size
    # the 4 best configurations of the search, re-scored on 9 more seeds; the best mean wins
    top = sorted(sel.table, key=lambda r: -r["score"])[:4]
    assert sorted(map(str, (r["weights"] for r in sel.refined))) == sorted(
        map(str, (r["weights"] for r in top)))
    for r in sel.refined:
        first = next(t["seed_scores"] for t in sel.table if t["weights"] == r["weights"])
        assert r["seed_scores"][:1] == first and len(r["seed_scores"]) == 10
        assert r["score"] == pytest.approx(np.mean(r["seed_scores"]))
    assert sel.score == sel.refined[0]["score"] == max(r["score"] for r in sel.refined)
    assert sel.weights == sel.refined[0]["weights"]
    # every configuration scored once
    keys = [tuple(r["weights"].values()) for r in sel.table]
    assert len(keys) == len(set(keys)) and 1 <= sel.n_passes <= 2


def test_selection_is_deterministic(noisy):
    train, held, sel = noisy
    again = select_modality_weights(train, held, grid=(5, 20, 80), seeds=(0,), n_samples=50,
                                    progress=False, mhdp_params=FAST)
    assert again.table == sel.table and again.weights == sel.weights
    doc = json.loads(json.dumps(sel.to_json()))
    assert doc["weights"] == sel.weights and "labels unused" in doc["criterion"]


def test_split_bags():
    train, _ = _corpus(1, n_obj=6)
    fit, held = split_bags(train, fraction=0.5, seed=3)
    for m in train:
        np.testing.assert_array_equal(fit[m] + held[m], train[m])
        assert 0.4 < held[m].sum() / train[m].sum() < 0.6
    fit2, _ = split_bags(train, fraction=0.5, seed=3)
    assert all(np.array_equal(fit[m], fit2[m]) for m in train)


@pytest.mark.parametrize("change, match", [
    (lambda t, h: (t, {k: v for k, v in h.items() if k != "b"}), "modalities"),
    (lambda t, h: (t, {**h, "a": h["a"][:, :5]}), "bins"),
    (lambda t, h: ({"a": t["a"]}, {"a": h["a"]}), ">= 2 modalities"),
    (lambda t, h: ({**t, "a": -t["a"]}, h), "negative"),
    (lambda t, h: ({**t, "a": t["a"][:3]}, h), "numbers of objects"),
    (lambda t, h: (t, {m: np.zeros_like(v) for m, v in h.items()} | {"a": h["a"]}),
     "two modalities"),
    (lambda t, h: (t, []), "mapping"),
])
def test_bad_data(change, match):
    train, held = _corpus(2, n_obj=6)
    t, h = change(train, held)
    with pytest.raises(WeightSelectionError, match=match):
        select_modality_weights(t, h, grid=(10,), seeds=(0,), n_samples=5, progress=False,
                                mhdp_params={"n_iter": 2, "n_burnin": 1, "n_chains": 1})


@pytest.mark.parametrize("kw, match", [
    ({"grid": ()}, "grid"), ({"grid": (0, 10)}, "grid"), ({"grid": (10, 10)}, "duplicate"),
    ({"grid": (1.5,)}, "grid"), ({"seeds": ()}, "seeds"), ({"seeds": (-1,)}, "seeds"),
    ({"n_samples": 0}, "n_samples"), ({"max_passes": 0}, "max_passes"),
    ({"mhdp_params": {"modality_weights": 3}}, "modality_weights"),
    ({"refine_top": -1}, "refine_top"), ({"refine_seeds": (1, 5)}, "must differ from seeds"),
])
def test_bad_settings(kw, match):
    train, held = _corpus(2, n_obj=6)
    with pytest.raises(WeightSelectionError, match=match):
        select_modality_weights(train, held, **{"progress": False, **kw})
    assert issubclass(WeightSelectionError, ValueError)


def test_parse_weights(tmp_path):
    assert parse_weights("select") == ("select", None, None)
    assert parse_weights("auto") == ("auto", None, None)
    kind, w, source = parse_weights("v=170,as=170,ah=170,h=50")
    assert kind == "given" and w == {"v": 170, "as": 170, "ah": 170, "h": 50}
    assert "command line" in source
    path = tmp_path / "w.json"
    path.write_text(json.dumps({"criterion": "held-out ...", "weights": {"v": 3, "h": 4}}))
    kind, w, source = parse_weights(str(path))
    assert kind == "file" and w == {"v": 3, "h": 4} and source.startswith("selected")
    path.write_text(json.dumps({"v": 3, "h": 4}))
    assert parse_weights(str(path))[1] == {"v": 3, "h": 4}
    for bad in ("v=abc", "v=0", "=3", "v170", str(tmp_path / "missing.json")):
        with pytest.raises(UsageError, match="--weights"):
            parse_weights(bad)


def test_auto_weights_on_paper_data(exp1_dir):
    ds = load_dataset(exp1_dir)
    assert auto_weights(ds.training) == {"v": 100, "as": 100, "ah": 100, "h": 100}


@pytest.mark.slow
def test_selection_on_paper_data(exp1_dir, exp1_weights):
    """The label-free choice on the paper's data (test/ observations as unlabeled held-out
    bags) with the grid reduced to {100, 170, 300}: the search's best is a local optimum on
    the grid; the chosen finalist is clearly better than the equal-totals default, and not the
    hand-set EXP1_WEIGHTS (conftest.py)."""
    ds = load_dataset(exp1_dir)
    grid = (100, 170, 300)
    sel = select_modality_weights(ds.training, ds.test, grid=grid, progress=False)
    scores = {tuple(sorted(row["weights"].items())): row["score"] for row in sel.table}
    found = dict(max(scores, key=scores.get))
    # Coordinate ascent converged: no single-modality move on the grid scores higher.
    for mod in found:
        for value in grid:
            moved = tuple(sorted({**found, mod: value}.items()))
            assert moved in scores and scores[moved] <= max(scores.values())
    auto = sel.table[0]
    assert auto["weights"] == {"v": 100, "as": 100, "ah": 100, "h": 100}
    chosen = sel.refined[0]
    assert sel.weights == chosen["weights"] and len(chosen["seed_scores"]) == 12
    # a margin of many standard errors of the 12-seed mean
    assert sel.score > auto["score"] + 5 * chosen["standard_error"]
    assert sel.weights != exp1_weights


def test_experiment_cli_selects_weights(tmp_path, monkeypatch):
    """The CLI plumbing (a cheap selection swapped in): weights.json, results.json records."""
    import functools

    import shared.experiments.exp1 as exp1
    from services.cli.main import main
    from shared.data.dataset import write_dataset

    monkeypatch.setattr(exp1, "select_modality_weights", functools.partial(
        select_modality_weights, grid=(5, 20, 80), seeds=(0,), n_samples=50, mhdp_params=FAST))
    monkeypatch.setattr(exp1, "MHDP", functools.partial(exp1.MHDP, **FAST))  # cheap fits too
    train, held = _corpus(3, n_obj=9, n_feat=(30, 30, 30))
    data = write_dataset(tmp_path / "data", train, test=held)
    out = tmp_path / "out"
    # without --seed: seeds 0-4, one selection for all, the claims on the medians
    assert main(["experiment", "exp1", "--data", str(data), "--out", str(out), "--initial", "a",
                 "--samples", "50", "--quiet"]) == 0
    sel = json.loads((out / "weights.json").read_text())
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seeds"] == [0, 1, 2, 3, 4] and len(summary["claims_per_seed"]) == 5
    assert (out / "report.md").read_text().startswith("# Experiment 1 (paper data): medians")
    r = json.loads((out / "seed-0" / "results.json").read_text())
    assert all(json.loads((out / f"seed-{s}" / "results.json").read_text())["parameters"]
               ["modality_weights"] == sel["weights"] for s in range(5))
    assert r["parameters"]["weights_source"].startswith("selected: held-out cross-modal")
    assert r["parameters"]["modality_weights"] == sel["weights"]
    assert r["weight_selection"] == sel and sel["weights"]["noise"] < sel["weights"]["a"]
    assert main(["experiment", "select-weights", "--data", str(data), "--out",
                 str(tmp_path / "w.json"), "--quiet"]) == 0
    assert json.loads((tmp_path / "w.json").read_text()) == sel
    assert main(["experiment", "exp1", "--data", str(data), "--out", str(tmp_path / "o2"),
                 "--initial", "a", "--samples", "50", "--quiet", "--seed", "0",
                 "--weights", str(tmp_path / "w.json")]) == 0
    r2 = json.loads((tmp_path / "o2" / "results.json").read_text())
    assert r2["parameters"]["modality_weights"] == sel["weights"]
    assert r2["parameters"]["weights_source"].startswith("selected (held-out")
    assert not (tmp_path / "o2" / "weights.json").exists()
