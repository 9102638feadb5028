"""`saguri experiment exp1|synthetic`: the paper's experiments, written to an OUT directory
(results.json, report.md, PNG figures). With several `--seed` values each run goes to
OUT/seed-S and OUT/summary.json holds the medians over seeds and the claims checked on them."""

from __future__ import annotations

import sys
from pathlib import Path


def _seeds(values: list[int] | None) -> list[int]:
    seeds = values or [0]
    if any(s < 0 for s in seeds) or len(set(seeds)) != len(seeds):
        raise SystemExit(f"--seed: distinct non-negative integers, got {seeds}")
    return seeds


def _print_claims(results: dict, out: Path) -> None:
    for c in results["claims"]:
        print(f"[{'ok' if c['passed'] else 'FAIL'}] {c['claim']}", file=sys.stderr)
    print(out / "results.json")


def _run_many(args, run_one, kind: str) -> int:
    from shared.experiments.outputs import write_summary

    seeds = _seeds(args.seed)
    out = Path(args.out)
    runs = []
    for s in seeds:
        target = out if len(seeds) == 1 else out / f"seed-{s}"
        results = run_one(s, target)
        _print_claims(results, target)
        runs.append(results)
    if len(seeds) > 1:
        print(write_summary(out, runs, kind))
    return 0


def run_exp1(args) -> int:
    from shared.experiments.exp1 import Exp1Config
    from shared.experiments.exp1 import run_exp1 as run
    from shared.experiments.outputs import write_exp1

    def one(seed, target):
        cfg = Exp1Config(seed=seed, initial=args.initial, n_samples=args.samples)
        results = run(args.data, cfg, progress=not args.quiet)
        write_exp1(target, results)
        return results

    return _run_many(args, one, "exp1")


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

    return _run_many(args, one, "synthetic")


def register(sub) -> None:
    parser = sub.add_parser("experiment", help="run the paper's experiments (results.json, "
                            "report.md, PNG figures)")
    exp_sub = parser.add_subparsers(dest="experiment", metavar="EXPERIMENT", required=True)
    p = exp_sub.add_parser("exp1", help="experiment 1 on the paper's data (Fig. 3)")
    p.add_argument("--data", required=True, help="dataset directory (training/, test/, "
                   "optional labels.csv), e.g. ../shared/data/mhdp-exp1")
    p.add_argument("--initial", default="v", help="modality observed first (default: v)")
    p.add_argument("--samples", type=int, default=1000, help="recognition samples K (1000)")
    _common(p)
    p.set_defaults(func=run_exp1)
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
                   help="base seed (default 0); repeat for several runs + summary.json")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
