"""`saguri experiment exp1|synthetic`: the paper's experiments, written to an OUT directory
(results.json, report.md, PNG figures). With several seeds (exp1's default: 0-4) each run goes
to OUT/seed-S, and OUT/summary.json and OUT/report.md hold the medians over seeds and the claims
checked on them."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from services.cli.parsing import modality_ints
from shared.errors import UsageError

SELECTED = ("selected: held-out cross-modal predictive likelihood, labels unused (MHDP fitted "
            "on training/, test/ observations as unlabeled held-out bags; "
            "shared.model.weights)")


EXP1_SEEDS = [0, 1, 2, 3, 4]  # exp1's claims are judged on the medians over these seeds


def _seeds(values: list[int] | None, default: list[int]) -> list[int]:
    seeds = values or list(default)
    if any(s < 0 for s in seeds) or len(set(seeds)) != len(seeds):
        raise UsageError(f"--seed: distinct non-negative integers, got {seeds}")
    return seeds


def _print_claims(claims: list[dict]) -> None:
    for c in claims:
        print(f"[{'ok' if c['passed'] else 'FAIL'}] {c['claim']}", file=sys.stderr)


def _run_many(args, run_one, kind: str, default_seeds: list[int]) -> int:
    from shared.experiments.outputs import write_summary

    seeds = _seeds(args.seed, default_seeds)
    out = Path(args.out)
    runs = []
    for s in seeds:
        target = out if len(seeds) == 1 else out / f"seed-{s}"
        results = run_one(s, target)
        runs.append(results)
        if len(seeds) == 1:
            _print_claims(results["claims"])
        else:
            held = sum(c["passed"] for c in results["claims"])
            print(f"seed {s}: {held} of {len(results['claims'])} claims hold "
                  f"({target / 'report.md'})", file=sys.stderr)
        print(target / "results.json")
    if len(seeds) > 1:
        summary = write_summary(out, runs, kind)
        print(f"claims on the medians over seeds {seeds}:", file=sys.stderr)
        _print_claims(json.loads(summary.read_text())["claims"])
        print(summary)
    elif kind == "exp1":
        print(f"one seed only: the claims are judged on the medians over seeds {EXP1_SEEDS} "
              f"(run without --seed, or repeat --seed; OUT/summary.json, OUT/report.md)",
              file=sys.stderr)
    return 0


def _weights_file(path: Path) -> tuple[dict, str]:
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise UsageError(f"--weights {path}: cannot read a JSON file ({exc})") from None
    weights = doc.get("weights", doc) if isinstance(doc, dict) else None
    if not isinstance(weights, dict) or not weights or not all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in weights.values()):
        raise UsageError(f"--weights {path}: expected {{modality: total}} or a select-weights "
                         f"file with a 'weights' object")
    if "criterion" in doc:
        return weights, f"selected ({doc['criterion']}), read from {path}"
    return weights, f"from file {path}"


def parse_weights(spec: str) -> tuple[str, dict | None, str | None]:
    """--weights value -> (kind 'select'|'auto'|'file'|'given', weights or None, source)."""
    if spec in ("select", "auto"):
        return spec, None, None
    if spec.endswith(".json"):
        return "file", *_weights_file(Path(spec))
    weights = modality_ints(spec, "--weights", "select, auto, FILE.json or m=N,... with "
                            "integers N >= 1")
    return "given", weights, f"given on the command line: {spec}"


def _selection(args, out: Path) -> tuple[dict | None, str | None, dict | None]:
    """(weights, weights_source, selection JSON) for exp1's --weights."""
    from shared.experiments.exp1 import select_weights
    from shared.experiments.report import write_json

    kind, weights, source = parse_weights(args.weights)
    if kind != "select":
        return weights, source, None
    sel = select_weights(args.data, progress=not args.quiet).to_json()
    write_json(out / "weights.json", sel)
    print(f"selected modality weights {sel['weights']} (score {sel['score']:.4f}): "
          f"{out / 'weights.json'}", file=sys.stderr)
    return sel["weights"], SELECTED, sel


def run_exp1(args) -> int:
    from shared.experiments.exp1 import Exp1Config
    from shared.experiments.exp1 import run_exp1 as run
    from shared.experiments.outputs import write_exp1

    if args.chains < 1 or args.burnin < 0:  # before the weight selection's minutes of work
        raise UsageError(f"--chains must be >= 1 and --burnin >= 0, got {args.chains} and "
                         f"{args.burnin}")
    weights, source, selection = _selection(args, Path(args.out))
    mhdp = {} if weights is None else {"modality_weights": weights}

    def one(seed, target):
        cfg = Exp1Config(seed=seed, initial=args.initial, n_samples=args.samples, mhdp=mhdp,
                         weights_source=source, recognition_chains=args.chains,
                         recognition_burnin=args.burnin, test_from=args.test_from,
                         ig_target=args.ig_target)
        results = run(args.data, cfg, progress=not args.quiet)
        if selection is not None:
            results["weight_selection"] = selection
        write_exp1(target, results)
        return results

    return _run_many(args, one, "exp1", EXP1_SEEDS)


def run_select_weights(args) -> int:
    from shared.experiments.exp1 import select_weights
    from shared.experiments.report import write_json

    sel = select_weights(args.data, progress=not args.quiet)
    print(write_json(Path(args.out), sel.to_json()))
    print(f"selected modality weights {sel.weights} (score {sel.score:.4f})", file=sys.stderr)
    return 0


def run_synthetic(args) -> int:
    from shared.experiments.outputs import write_synthetic
    from shared.experiments.synthetic import SyntheticConfig
    from shared.experiments.synthetic import run_synthetic as run

    def one(seed, target):
        cfg = SyntheticConfig(seed=seed, n_eval_objects=args.objects,
                              n_hindsight_objects=args.hindsight_objects,
                              n_random_orders=args.random_orders, n_samples=args.samples)
        results = run(cfg, progress=not args.quiet)
        write_synthetic(target, results)
        return results

    return _run_many(args, one, "synthetic", [0])


def register(sub) -> None:
    parser = sub.add_parser("experiment", help="run the paper's experiments (results.json, "
                            "report.md, PNG figures)")
    exp_sub = parser.add_subparsers(dest="experiment", metavar="EXPERIMENT", required=True)
    p = exp_sub.add_parser("exp1", help="experiment 1 on the paper's data (Fig. 3)")
    p.add_argument("--data", required=True, help="dataset directory (training/, test/, "
                   "optional labels.csv), e.g. ../shared/data/mhdp-exp1")
    p.add_argument("--initial", default="v", help="modality observed first (default: v)")
    p.add_argument("--samples", type=int, default=1000, help="recognition samples K (1000)")
    p.add_argument("--chains", type=int, default=1, help="independent recognition chains "
                   "pooled into the K samples (1)")
    p.add_argument("--burnin", type=int, default=50,
                   help="recognition burn-in sweeps per chain (50)")
    p.add_argument("--test-from", choices=("data", "model"), default="data",
                   help="test observations: data (test/, default) or model (each test object's "
                   "bags drawn from the trained model given its real observations: the check "
                   "where the model is right by construction)")
    p.add_argument("--ig-target", choices=("category", "particle"), default="category",
                   help="what the planner's information gains are about: the category "
                   "posterior the KL scores (default) or the recognition particle (paper eq. 3)")
    p.add_argument("--weights", default="select",
                   help="modality weights: select (default; label-free held-out cross-modal "
                   "likelihood, written to OUT/weights.json), auto (MHDP default), FILE.json, "
                   "or v=170,as=170,ah=170,h=50")
    _common(p)
    p.set_defaults(func=run_exp1)
    p = exp_sub.add_parser("select-weights", help="label-free modality weights for a dataset "
                           "(held-out cross-modal predictive likelihood)")
    p.add_argument("--data", required=True, help="dataset directory (training/, test/ used "
                   "as unlabeled held-out observations)")
    p.add_argument("--out", required=True, help="output JSON file (weights, score, table)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run_select_weights)
    p = exp_sub.add_parser("synthetic", help="experiment 2 on synthetic data (Fig. 4)")
    p.add_argument("--objects", type=int, default=22, help="test objects evaluated (22)")
    p.add_argument("--hindsight-objects", type=int, default=3,
                   help="objects with greedy-in-hindsight best/worst orders (3)")
    p.add_argument("--random-orders", type=int, default=4, help="random orders per object (4)")
    p.add_argument("--samples", type=int, default=300, help="recognition samples K (300)")
    _common(p)
    p.set_defaults(func=run_synthetic)


def _common(p) -> None:
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--seed", type=int, action="append",
                   help="base seed; repeat for several runs, each in OUT/seed-S, with the "
                   "medians and the claims on them in OUT/summary.json and OUT/report.md "
                   "(default: exp1 seeds 0-4, synthetic seed 0)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
