"""results.json and report.md writers, and the checks of the paper's claims.

A claim is {"claim", "value", "target", "passed"}; `exp1_claims` / `synthetic_claims` compute
them from one run's results, `summarize_seeds` from the medians over several runs.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

TOL = 1e-9  # float slack for "<=" between KL curves that coincide


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items() if not str(k).startswith("_")}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_json(path: str | os.PathLike, results: dict) -> Path:
    """Write `results` (keys starting with "_" dropped) atomically as indented JSON."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(_jsonable(results), indent=1) + "\n")
    os.replace(tmp, path)
    return path


def _claim(text: str, value, target: str, passed: bool) -> dict:
    return {"claim": text, "value": _jsonable(value), "target": target, "passed": bool(passed)}


LAZY_TOLERANCE = 0.01  # nats: lazy greedy's KL curve "overlaps" greedy's (paper Fig. 3)


def kl_step_claims(steps: dict, one_mean: dict | None, fixed_first: dict | None = None,
                   strict: bool = False) -> list[dict]:
    """The paper's claims on the KL curves (Fig. 3), as restated for real observations.

    Always: the one-action KL ordering by IG; greedy <= random average at every step; greedy's
    first action at least as good as the best fixed first action (the same action for every
    object, chosen in hindsight; `fixed_first`: its mean KL per action); greedy closer to the
    per-object hindsight best than to the random average at step 1. `strict` (test bags drawn
    from the model) adds greedy <= 1.2 x best + 0.02 at every step."""
    g = np.asarray(steps["greedy"])
    out = []
    if one_mean is not None:
        v = [one_mean[k] for k in ("ig_max", "ig_mid", "ig_min", "v_only")]
        out.append(_claim("mean KL after one action: IG.max < IG.mid < IG.min < vision only",
                          dict(zip(("ig_max", "ig_mid", "ig_min", "v_only"), v, strict=True)),
                          "strictly increasing", all(np.diff(v) > 0)))
    if "random_average" in steps:
        r = np.asarray(steps["random_average"])
        out.append(_claim("greedy <= random average at every step",
                          {"greedy": g, "random_average": r}, "all steps",
                          np.all(g <= r + TOL)))
    if fixed_first:
        best_fixed = min(fixed_first, key=fixed_first.get)
        out.append(_claim("greedy's first action <= the best fixed first action (in hindsight)",
                          {"greedy": g[1], "best_fixed": fixed_first[best_fixed],
                           "action": best_fixed}, "step 1",
                          g[1] <= fixed_first[best_fixed] + TOL))
    if "best" in steps and "random_average" in steps:
        b, r = np.asarray(steps["best"]), np.asarray(steps["random_average"])
        out.append(_claim("greedy closer to best than to random at step 1: "
                          "greedy - best <= 0.5 (random - best)",
                          {"greedy": g[1], "best": b[1], "random_average": r[1]}, "step 1",
                          g[1] - b[1] <= 0.5 * (r[1] - b[1]) + TOL))
    if strict and "best" in steps:
        b = np.asarray(steps["best"])
        out.append(_claim("greedy <= 1.2 x best + 0.02 at every step",
                          {"greedy": g, "bound": 1.2 * b + 0.02}, "all steps",
                          np.all(g <= 1.2 * b + 0.02 + TOL)))
    return out


def lazy_gap(steps: dict) -> float:
    """Largest |KL lazy greedy - KL greedy| over the steps of one run."""
    return float(np.max(np.abs(np.asarray(steps["lazy_greedy"]) - np.asarray(steps["greedy"]))))


def lazy_claims(steps: dict, evaluations: dict, same_choices: bool | None,
                strict: bool = False, gap: float | None = None) -> list[dict]:
    """Lazy greedy's KL curve within LAZY_TOLERANCE of greedy's at every step with no more IG
    evaluations; `strict` adds the same choices as greedy. `gap`: the largest step gap (over
    several runs: the median of the runs' own gaps, a paired statistic), else from `steps`."""
    gap = lazy_gap(steps) if gap is None else float(gap)
    out = [_claim(f"lazy greedy's KL within {LAZY_TOLERANCE} nats of greedy's at every step, "
                  "no more IG evaluations", {"max_gap": gap, **evaluations},
                  f"<= {LAZY_TOLERANCE} and <=",
                  gap <= LAZY_TOLERANCE + TOL
                  and evaluations["lazy_greedy"] <= evaluations["greedy"])]
    if strict:
        out.append(_claim("lazy greedy: same choices as greedy", same_choices, "same",
                          bool(same_choices)))
    return out


def exp1_claims(r: dict) -> list[dict]:
    """The claims checked by `saguri experiment exp1` (see kl_step_claims / lazy_claims);
    the strict ones when the test bags were drawn from the model (test_from = "model")."""
    strict = r.get("test_from") == "model"
    out = []
    if r.get("ari") is not None:
        out.append(_claim("ARI vs labels.csv >= 0.9", r["ari"], ">= 0.9", r["ari"] >= 0.9))
    if not strict:
        # a bag drawn from the model for an object whose real observations split the posterior
        # between two categories has no single right category: reported, not claimed
        acc = r["test_accuracy_all_modalities"]
        out.append(_claim("test accuracy with all modalities = 1", acc, "1.0", acc == 1.0))
    fixed = (r.get("first_action_regret") or {}).get("fixed_action_kl")
    out += kl_step_claims(r["kl_per_step"], r["kl_after_one_action_mean"], fixed, strict)
    out += lazy_claims(r["kl_per_step"], r["ig_evaluations"], r.get("greedy_equals_lazy"),
                       strict, r.get("lazy_gap"))
    return out


def synthetic_claims(r: dict) -> list[dict]:
    auc = r["kl_auc"]
    out = [_claim("greedy beats random: area under the KL-per-step curve",
                  {"greedy": auc["greedy"], "random_average": auc["random_average"]},
                  "greedy < random", auc["greedy"] < auc["random_average"]),
           _claim("lazy greedy saves >= 40% of IG evaluations", r["lazy_saving"], ">= 0.4",
                  r["lazy_saving"] >= 0.4)]
    mass = r["confusing_object"]["final_mass"]
    out.append(_claim("confusing object: final mass >= 0.3 on each of its two categories",
                      mass, ">= 0.3 each", min(mass) >= 0.3))
    return out


def summarize_seeds(runs: list[dict], claims_fn) -> dict:
    """Median over runs of every scalar used by the claims, and the claims on the medians."""
    med = {}
    for key in ("ari", "test_accuracy_all_modalities", "lazy_saving", "ig_eval_ms_median",
                "greedy_equals_lazy_fraction"):
        vals = [r[key] for r in runs if r.get(key) is not None]
        med[key] = float(np.median(vals)) if vals else None
    for key in ("kl_after_one_action_mean", "kl_auc", "ig_evaluations"):
        if key in runs[0]:
            med[key] = {k: float(np.median([r[key][k] for r in runs])) for k in runs[0][key]}
    med["kl_per_step"] = {k: np.median([r["kl_per_step"][k] for r in runs], axis=0).tolist()
                          for k in runs[0]["kl_per_step"]}
    med["greedy_equals_lazy"] = bool(np.median([r["greedy_equals_lazy"] for r in runs]) >= 0.5)
    med["greedy_equals_lazy_runs"] = int(sum(bool(r["greedy_equals_lazy"]) for r in runs))
    if all("lazy_greedy" in r["kl_per_step"] for r in runs):
        # the median of each run's own gap: lazy and greedy are paired within a run, and the
        # gap between the two median curves would mix different runs at each step
        med["lazy_gap"] = float(np.median([lazy_gap(r["kl_per_step"]) for r in runs]))
    if "test_from" in runs[0]:
        med["test_from"] = runs[0]["test_from"]
    if all(r.get("first_action_regret", {}).get("fixed_action_kl") for r in runs):
        regret = [r["first_action_regret"] for r in runs]
        med["first_action_regret"] = {
            "mean": float(np.median([g["mean"] for g in regret])),
            "fixed_action_kl": {m: float(np.median([g["fixed_action_kl"][m] for g in regret]))
                                for m in regret[0]["fixed_action_kl"]}}
    if "confusing_object" in runs[0]:
        med["confusing_object"] = {"final_mass": np.median(
            [r["confusing_object"]["final_mass"] for r in runs], axis=0).tolist()}
    claims = claims_fn(med)
    return {"n_runs": len(runs), "seeds": [r["seeds"]["base"] for r in runs], "median": med,
            "claims": claims, "claims_per_seed": [claims_fn(r) for r in runs]}


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, dict):
        return ", ".join(f"{k}={_fmt(x)}" for k, x in v.items())
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def claims_table(claims: list[dict]) -> str:
    lines = ["| claim | value | target | passed |", "|---|---|---|---|"]
    for c in claims:
        lines.append(f"| {c['claim']} | {_fmt(c['value'])} | {c['target']} | "
                     f"{'yes' if c['passed'] else 'NO'} |")
    return "\n".join(lines)


def regret_table(regret: dict, n: int = 8) -> list[str]:
    """Markdown lines: the objects where greedy's first action lost most to the best one."""
    rows = [o for o in regret["objects"] if o["regret"] > 0][:n]
    fixed = ", ".join(f"{m} {v:.4f}" for m, v in regret["fixed_action_kl"].items())
    lines = ["## Greedy's first action against the best one in hindsight", "",
             f"Mean KL after the same first action for every object: {fixed} (best: "
             f"{regret['best_fixed_action']}).", "",
             f"Mean regret {regret['mean']:.4f} (KL after greedy's first action minus the "
             f"smallest KL any first action reaches). p: posterior predictive p-value of the "
             f"bag greedy chose at the initial belief (small: the model did not expect it; near 1: "
             f"more typical than the model's own draws, i.e. less noisy than independent "
             f"features).", ""]
    if not rows:
        return lines + ["Greedy's first action was the best one for every object.", ""]
    lines += ["| object | greedy | best | regret | p |", "|---|---|---|---|---|"]
    for o in rows:
        p = "" if o["greedy_p"] is None else f"{o['greedy_p']:.3g}"
        lines.append(f"| {o['object']} | {o['greedy']} | {o['best']} | {o['regret']:.4f} | "
                     f"{p} |")
    return lines + [""]


def write_report(path: str | os.PathLike, r: dict, title: str, notes: list[str],
                 figures: list[str]) -> Path:
    """A short markdown report: claims, curves, parameters, figures."""
    lines = [f"# {title}", ""]
    lines += [f"- {n}" for n in notes] + [""]
    lines += ["## Claims", "", claims_table(r["claims"]), ""]
    n = len(r["kl_per_step"]["greedy"])
    lines += ["## KL to the final state per step (mean over objects)", "",
              "| policy | " + " | ".join(f"step {s}" for s in range(n)) + " |",
              "|---|" + "---|" * n]
    for k, v in r["kl_per_step"].items():
        lines.append(f"| {k} | " + " | ".join(f"{x:.4f}" for x in v) + " |")
    lines.append("")
    if r.get("first_action_regret", {}).get("objects"):
        lines += regret_table(r["first_action_regret"])
    lines += ["## Numbers", ""]
    for key in ("test_from", "ari", "n_categories", "test_accuracy_all_modalities",
                "ig_evaluations", "lazy_saving", "greedy_equals_lazy", "gain_increases",
                "ig_eval_ms_median", "kl_auc", "kl_after_one_action_mean", "model_id", "timing_s"):
        if key in r:
            lines.append(f"- `{key}`: {_fmt(r[key])}")
    lines += ["", "## Parameters", "", "```json", json.dumps(_jsonable(r["parameters"]),
                                                               indent=1), "```", ""]
    lines += ["## Figures", ""] + [f"![{f}]({f})" for f in figures] + [""]
    path = Path(path)
    path.write_text("\n".join(lines))
    return path


def write_summary_report(path: str | os.PathLike, summary: dict, title: str) -> Path:
    """report.md beside summary.json: the claims on the medians over seeds, which seeds each
    claim holds on, and the median curves."""
    med, seeds = summary["median"], summary["seeds"]
    lines = [f"# {title}: medians over {summary['n_runs']} seeds", "",
             f"Seeds {seeds}; one report per seed in `seed-S/report.md`. The claims are judged on "
             "the medians over the seeds (for lazy greedy's gap to greedy: the median of each "
             "seed's own largest gap).", "", "## Claims on the medians", "",
             claims_table(summary["claims"]), "", "## Claims per seed", "",
             "| claim | " + " | ".join(f"seed {s}" for s in seeds) + " |",
             "|---|" + "---|" * len(seeds)]
    for i, c in enumerate(summary["claims"]):
        marks = [("yes" if per[i]["passed"] else "NO") if i < len(per) else ""
                 for per in summary["claims_per_seed"]]
        lines.append(f"| {c['claim']} | " + " | ".join(marks) + " |")
    lines.append("")
    if "kl_per_step" in med:
        n = len(med["kl_per_step"]["greedy"])
        lines += ["## Median KL to the final state per step", "",
                  "| policy | " + " | ".join(f"step {s}" for s in range(n)) + " |",
                  "|---|" + "---|" * n]
        lines += [f"| {k} | " + " | ".join(f"{x:.4f}" for x in v) + " |"
                  for k, v in med["kl_per_step"].items()]
        lines.append("")
    lines += ["## Medians", ""]
    lines += [f"- `{k}`: {_fmt(v)}" for k, v in med.items() if k != "kl_per_step"]
    path = Path(path)
    path.write_text("\n".join(lines + [""]))
    return path
