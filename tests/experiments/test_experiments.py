"""Experiments end to end: exp1 on the paper's data (one seed) and a small synthetic exp2,
through the `saguri experiment` command; results.json keys/values, claims, PNG figures."""

from __future__ import annotations

import json

import numpy as np
import pytest

from services.cli.main import main
from shared.experiments.figures import is_png
from shared.experiments.report import exp1_claims, kl_step_claims, lazy_claims, summarize_seeds

EXP1_KEYS = {"ari", "n_categories", "test_accuracy_all_modalities", "kl_after_one_action",
             "kl_per_step", "ig_evaluations", "ig_eval_ms_median", "greedy_equals_lazy",
             "parameters", "seeds", "model_id", "claims", "figures"}


@pytest.fixture(scope="module")
def exp1(exp1_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("exp1")
    assert main(["experiment", "exp1", "--data", str(exp1_dir), "--out", str(out),
                 "--seed", "0", "--samples", "500", "--weights", "auto", "--quiet"]) == 0
    return out, json.loads((out / "results.json").read_text())


@pytest.mark.slow
def test_exp1_results_file(exp1):
    out, r = exp1
    assert EXP1_KEYS <= set(r)
    assert r["initial"] == ["v"] and r["n_objects"] == 17
    assert set(r["kl_after_one_action"]) == {"v_only", "ig_min", "ig_mid", "ig_max"}
    assert all(len(v) == 17 for v in r["kl_after_one_action"].values())
    assert set(r["kl_per_step"]) == {"greedy", "lazy_greedy", "random_average", "best", "worst"}
    steps = {k: np.array(v) for k, v in r["kl_per_step"].items()}
    for v in steps.values():
        assert v.shape == (4,) and v[-1] == 0.0  # after all actions = the final state
    assert np.all(steps["best"] <= steps["random_average"] + 1e-12)
    assert np.all(steps["random_average"] <= steps["worst"] + 1e-12)
    assert r["ig_evaluations"]["greedy"] == 17 * (3 + 2 + 1)
    inc = r["gain_increases"]
    assert inc["compared"] == 17 * (2 + 1) and 0 <= inc["increased"] <= inc["compared"]
    if not r["greedy_equals_lazy"]:  # lazy greedy can only part ways where a gain grew
        assert inc["increased"] > 0
    assert 0 < r["ig_eval_ms_median"] < 1000  # paper: one IG evaluation well under a second
    assert r["parameters"]["config"]["n_samples"] == 500 and r["seeds"]["base"] == 0
    assert r["claims"] == exp1_claims(r)
    assert r["test_from"] == "data"
    regrets = []
    for o in r["per_object"]:
        kl1 = o["kl_first_action"]
        assert set(kl1) == set(o["predictive_p"]) == {"as", "ah", "h"}
        assert all(1 / 1001 <= p <= 1 for p in o["predictive_p"].values())
        regrets.append(kl1[o["orders"]["greedy"][0]] - min(kl1.values()))
    assert r["first_action_regret"]["mean"] == pytest.approx(np.mean(regrets))
    # the best-case curve at step 1 is every object's best single action (the best order, of
    # least area, need not start with it)
    assert steps["best"][1] == pytest.approx(np.mean([min(o["kl_first_action"].values())
                                                      for o in r["per_object"]]))
    fixed = r["first_action_regret"]["fixed_action_kl"]
    for m in ("as", "ah", "h"):
        assert fixed[m] == pytest.approx(np.mean([o["kl_first_action"][m]
                                                  for o in r["per_object"]]))
    # hindsight per object is at least as good as the best fixed first action
    assert steps["best"][1] <= min(fixed.values()) + 1e-12
    assert np.mean(regrets) == pytest.approx(steps["greedy"][1] - np.mean(
        [min(o["kl_first_action"].values()) for o in r["per_object"]]))
    for name in r["figures"]:
        assert is_png(out / name)
    assert {"kl_after_one_action.png", "kl_per_step.png"} <= set(r["figures"])
    assert (out / "report.md").read_text().startswith("# Experiment 1")


@pytest.mark.slow
def test_exp1_paper_claims(exp1):
    _, r = exp1
    assert r["ari"] >= 0.9
    assert r["n_categories"] >= 6
    one = r["kl_after_one_action_mean"]
    # Fig. 3 left: the highest-IG action brings the posterior closest to the final state.
    assert one["ig_max"] < one["v_only"] and one["ig_max"] < one["ig_min"]
    steps = {k: np.array(v) for k, v in r["kl_per_step"].items()}
    # Fig. 3 right: greedy at or below the random-order average at every step.
    assert np.all(steps["greedy"] <= steps["random_average"] + 1e-9)
    assert steps["greedy"][1] < steps["random_average"][1]
    # lazy greedy never needs more IG evaluations than greedy
    assert r["ig_evaluations"]["lazy_greedy"] <= r["ig_evaluations"]["greedy"]


@pytest.mark.slow
def test_exp1_claims_on_model_replicates(exp1_dir, exp1_selected_weights):
    """With every test object's bags drawn from the trained model (given its real
    observations), on the medians over 5 seeds, every strict claim holds: the IG ordering after
    one action, greedy below the random average, greedy's first action at least as good as
    the best fixed one and closer to the hindsight best than to random, greedy within 1.2 x
    best + 0.02, and lazy greedy on greedy's curve with its choices."""
    from shared.experiments.exp1 import Exp1Config, run_exp1

    runs = [run_exp1(exp1_dir, Exp1Config(seed=s, mhdp={"modality_weights": exp1_selected_weights},
                                          test_from="model", predictive_draws=0),
                     progress=False) for s in range(5)]
    assert all(r["test_from"] == "model" for r in runs)
    summary = summarize_seeds(runs, exp1_claims)
    passed = {c["claim"]: c["passed"] for c in summary["claims"]}
    assert len(passed) == 8  # the strict claims; test accuracy is reported, not claimed
    assert all(passed.values()), summary["claims"]


def test_model_replicates_have_the_totals_recognition_sees(exp1_dir, exp1_selected_weights):
    from shared.data.dataset import load_dataset
    from shared.experiments.exp1 import Exp1Config, replicate_test
    from shared.model.mhdp import MHDP

    ds = load_dataset(exp1_dir)
    params = MHDP(modality_weights=exp1_selected_weights, random_state=0, n_chains=1,
                  n_iter=30, n_burnin=10).fit(ds.training).params_
    cfg = Exp1Config(n_samples=50, recognition_burnin=5)
    rep = replicate_test(params, ds.test, cfg)
    for m, w in exp1_selected_weights.items():
        assert rep[m].shape == ds.test[m].shape and np.all(rep[m].sum(axis=1) == w)
        assert not np.array_equal(rep[m], ds.test[m])
    again = replicate_test(params, ds.test, cfg)
    assert all(np.array_equal(rep[m], again[m]) for m in rep)  # seeded


def test_claims_on_a_constructed_result():
    steps = {"greedy": [1.0, 0.3, 0.0], "random_average": [1.0, 0.5, 0.0],
             "best": [1.0, 0.25, 0.0]}
    one = {"ig_max": 0.3, "ig_mid": 0.4, "ig_min": 0.6, "v_only": 1.0}
    fixed = {"a": 0.35, "b": 0.5}
    claims = kl_step_claims(steps, one, fixed, strict=True)
    assert len(claims) == 5 and all(c["passed"] for c in claims)
    assert len(kl_step_claims(steps, one, fixed)) == 4  # 1.2 x best + 0.02: strict only
    bad = dict(steps, greedy=[1.0, 0.6, 0.0])
    assert [c["passed"] for c in kl_step_claims(bad, dict(one, ig_mid=0.2), fixed, True)] == [
        False] * 5
    # greedy 0.3 vs best 0.25 and random 0.5: closer to best; 0.4 is not (0.15 > 0.125)
    closer = [c for c in kl_step_claims(dict(steps, greedy=[1.0, 0.4, 0.0]), one, fixed)
              if "closer" in c["claim"]]
    assert closer and not closer[0]["passed"]
    lazy = {"greedy": [1.0, 0.3, 0.05, 0.0], "lazy_greedy": [1.0, 0.3, 0.062, 0.0]}
    ev = {"greedy": 6, "lazy_greedy": 5}
    assert not lazy_claims(lazy, ev, False)[0]["passed"]  # 0.012 apart at step 2
    assert lazy_claims(lazy, ev, False, gap=0.004)[0]["passed"]  # the median of runs' gaps
    assert [c["passed"] for c in lazy_claims(dict(lazy, lazy_greedy=lazy["greedy"]), ev, False,
                                             strict=True)] == [True, False]
    steps = dict(steps, lazy_greedy=steps["greedy"])
    runs = [{"ari": a, "test_accuracy_all_modalities": 1.0, "kl_after_one_action_mean": one,
             "kl_per_step": steps, "ig_evaluations": {"greedy": 6, "lazy_greedy": 5},
             "greedy_equals_lazy": True, "seeds": {"base": s}} for s, a in enumerate([0.8, 1, 1])]
    for r, fixed in zip(runs, ({"a": 0.3, "b": 0.4}, {"a": 0.5, "b": 0.35}, {"a": 0.4, "b": 0.9}),
                        strict=True):
        r["first_action_regret"] = {"mean": fixed["b"], "fixed_action_kl": fixed}
    summary = summarize_seeds(runs, exp1_claims)
    assert summary["median"]["ari"] == 1.0 and summary["seeds"] == [0, 1, 2]
    assert summary["median"]["first_action_regret"] == {
        "mean": 0.4, "fixed_action_kl": {"a": 0.4, "b": 0.4}}
    assert summary["median"]["lazy_gap"] == 0.0
    assert all(c["passed"] for c in summary["claims"]), summary["claims"]
    assert not summary["claims_per_seed"][0][0]["passed"]  # ARI 0.8 on seed 0
    # test accuracy is claimed on the real test bags, reported only for model-drawn ones
    low = dict(runs[1], test_accuracy_all_modalities=0.9)
    accuracy = [c for c in exp1_claims(low) if "accuracy" in c["claim"]]
    assert len(accuracy) == 1 and not accuracy[0]["passed"]
    assert not [c for c in exp1_claims(dict(low, test_from="model")) if "accuracy" in c["claim"]]


@pytest.mark.slow
def test_synthetic_small(tmp_path):
    out = tmp_path / "syn"
    assert main(["experiment", "synthetic", "--seed", "0", "--out", str(out), "--objects", "8",
                 "--hindsight-objects", "1", "--random-orders", "3", "--samples", "200",
                 "--quiet"]) == 0
    r = json.loads((out / "results.json").read_text())
    assert len(r["modalities"]) == 20 and r["n_objects"] == 63
    assert len(r["evaluated_objects"]) == 8
    assert r["ari"] >= 0.9
    assert all(len(v) == 20 for v in r["kl_per_step"].values())
    claims = {c["claim"]: c["passed"] for c in r["claims"]}
    assert all(claims.values()), r["claims"]
    assert r["kl_auc"]["greedy"] < r["kl_auc"]["random_average"]
    assert r["lazy_saving"] >= 0.4
    conf = r["confusing_object"]
    assert conf["object"] == r["evaluated_objects"][0]
    assert min(conf["final_mass"]) >= 0.3
    mass = np.array(conf["mass_per_step"]["greedy"])
    assert mass.shape == (20, 2) and np.allclose(mass[-1], conf["final_mass"])
    names = set(r["figures"])
    assert {"confusing_posterior.png", "kl_per_step.png", "kl_per_step_hindsight.png"} <= names
    for name in names:
        assert is_png(out / name)


def test_bad_arguments(tmp_path, exp1_dir, capsys):
    from shared.experiments.exp1 import Exp1Config, ExperimentError, run_exp1
    from shared.experiments.synthetic import SyntheticConfig, run_synthetic

    with pytest.raises(ExperimentError, match="initial"):
        run_exp1(exp1_dir, Exp1Config(initial="x"), progress=False)
    with pytest.raises(ExperimentError, match="n_features: 'vv' is not a modality"):
        run_exp1(exp1_dir, Exp1Config(n_features={"vv": 10}), progress=False)
    with pytest.raises(ExperimentError, match="test_from: one of"):
        run_exp1(exp1_dir, Exp1Config(test_from="test"), progress=False)
    with pytest.raises(ExperimentError, match="predictive_draws"):
        run_exp1(exp1_dir, Exp1Config(predictive_draws=-1), progress=False)
    with pytest.raises(ExperimentError, match=r"n_features\.h: an int >= 1, got 0"):
        run_exp1(exp1_dir, Exp1Config(n_features={"h": 0}), progress=False)
    with pytest.raises(ExperimentError, match="n_random_orders"):
        run_synthetic(SyntheticConfig(n_random_orders=0), progress=False)
    with pytest.raises(SystemExit):
        main(["experiment", "exp1", "--out", str(tmp_path)])  # --data is required
    with pytest.raises(SystemExit):
        main(["experiment", "exp1", "--data", str(exp1_dir), "--out", str(tmp_path),
              "--test-from", "test"])
    assert "argument --test-from: invalid choice: 'test'" in capsys.readouterr().err


def test_gain_increases_count_candidates_whose_gain_grew():
    from types import SimpleNamespace

    from shared.experiments.evaluation import gain_increases
    from shared.model.infogain import GainEstimate

    def step(**gains):
        return SimpleNamespace(gains={m: GainEstimate(v, 0.0) for m, v in gains.items()})

    trace = SimpleNamespace(steps=[step(a=1.0, b=0.5, c=0.2), step(b=0.6, c=0.1), step(c=0.1)])
    assert gain_increases(trace) == (1, 3)  # b grew; c fell, then stayed
    assert gain_increases(SimpleNamespace(steps=[step(a=1.0)])) == (0, 0)
