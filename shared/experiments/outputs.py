"""Write an experiment's OUT directory: results.json, report.md and the PNG figures."""

from __future__ import annotations

import os
from pathlib import Path

from shared.experiments import figures
from shared.experiments.report import (
    exp1_claims,
    summarize_seeds,
    synthetic_claims,
    write_json,
    write_report,
    write_summary_report,
)

EXP1_NOTES = [
    "Experiment 1 of Taniguchi et al. (2018): MHDP trained on training/, test/ objects "
    "recognised from the initial modality, then one action at a time.",
    "Final state = posterior with every modality of the test object observed. Each recognition "
    "result depends only on the observed set (seeded by it), so all policies share posteriors.",
    "best / worst / average: over all orders of the remaining actions, in hindsight.",
    "KL per step index s = after s actions (s = 0: initial modality only).",
    "test_from = model: every test object's bags are drawn from the trained model given its "
    "real observations, so the model is right by construction (the method's own check).",
]
SYNTHETIC_NOTES = [
    "Experiment 2: synthetic data from the MHDP generative process (shared.data.synthetic).",
    "Random average over sampled orders; best / worst by greedy in hindsight on the true KL "
    "(a heuristic, 19! orders cannot be enumerated), on a subset of objects: see "
    "kl_per_step_hindsight.png and results.json hindsight_subset.",
]


def write_exp1(out: str | os.PathLike, results: dict) -> dict[str, Path]:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results["claims"] = exp1_claims(results)
    paths = {
        "kl_after_one_action": figures.kl_one_action_box(
            results["kl_after_one_action"], out / "kl_after_one_action.png",
            initial=results["initial"][0]),
        "kl_per_step": figures.kl_per_step(results["kl_per_step"], out / "kl_per_step.png"),
    }
    results["figures"] = [p.name for p in paths.values()]
    paths["results"] = write_json(out / "results.json", results)
    paths["report"] = write_report(out / "report.md", results, "Experiment 1 (paper data)",
                                   EXP1_NOTES, results["figures"])
    return paths


def write_synthetic(out: str | os.PathLike, results: dict) -> dict[str, Path]:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results["claims"] = synthetic_claims(results)
    steps = {k: v for k, v in results["kl_per_step"].items() if k not in ("best", "worst")}
    paths = {
        "kl_after_one_action": figures.kl_one_action_box(
            results["kl_after_one_action"], out / "kl_after_one_action.png",
            initial=results["initial"][0]),
        "kl_per_step": figures.kl_per_step(steps, out / "kl_per_step.png",
                                           title="KL to the final state (all evaluated objects)"),
    }
    if "hindsight_subset" in results:
        paths["kl_per_step_hindsight"] = figures.kl_per_step(
            results["hindsight_subset"]["kl_per_step"], out / "kl_per_step_hindsight.png",
            title="hindsight subset: greedy vs best/worst (greedy in hindsight)")
    if "_confusing" in results:
        post, cats, orders = results["_confusing"]
        paths["confusing_posterior"] = figures.posterior_over_steps(
            post, cats, orders, out / "confusing_posterior.png")
    results["figures"] = [p.name for p in paths.values()]
    paths["results"] = write_json(out / "results.json", results)
    paths["report"] = write_report(out / "report.md", results, "Experiment 2 (synthetic)",
                                   SYNTHETIC_NOTES, results["figures"])
    return paths


def write_summary(out: str | os.PathLike, runs: list[dict], kind: str) -> Path:
    """summary.json (medians over seeds, the claims on them and per seed) and report.md."""
    fn = exp1_claims if kind == "exp1" else synthetic_claims
    summary = summarize_seeds(runs, fn)
    title = "Experiment 1 (paper data)" if kind == "exp1" else "Experiment 2 (synthetic)"
    if kind == "exp1" and runs[0].get("test_from") == "model":
        title += ", test bags drawn from the model"
    write_summary_report(Path(out) / "report.md", summary, title)
    return write_json(Path(out) / "summary.json", summary)
