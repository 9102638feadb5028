"""`saguri sim collect|analyse`: build a dataset from the MuJoCo world and check what each
modality tells apart."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from services.cli.parsing import modality_ints


def register(sub) -> None:
    parser = sub.add_parser("sim", help="simulated world: collect a dataset, analyse it")
    sim_sub = parser.add_subparsers(dest="sim_command", metavar="SIM_COMMAND", required=True)
    p = sim_sub.add_parser("collect", help="run look/grasp/hit/shake on the object set, fit "
                           "codebooks, write a dataset in the mhdp-exp1 layout")
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.add_argument("--trials", type=int, default=3,
                   help="observations per action summed into each training row (default 3)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sizes", default=None,
                   help="codebook sizes per modality, e.g. v=25,as=25,ah=25,h=5 (default: each "
                   "modality's registered size, the paper's 25/25/25/5)")
    p.set_defaults(func=_collect)
    a = sim_sub.add_parser("analyse", help="MHDP ARI (all modalities and each alone) and the "
                           "category pairs each modality separates, on a collected dataset")
    a.add_argument("data", type=Path)
    a.add_argument("--seeds", type=int, default=5, help="MHDP seeds (median reported)")
    a.add_argument("--json", type=Path, default=None,
                   help="write the analysis here (default DATA/analysis.json)")
    a.set_defaults(func=_analyse)


def _collect(args) -> int:
    from sim.training import collect
    sizes = None if args.sizes is None else modality_ints(args.sizes, "--sizes")
    meta = collect(args.out, trials=args.trials, seed=args.seed, sizes=sizes)
    print(json.dumps(meta, indent=2))
    return 0


def _analyse(args) -> int:
    from sim.analysis import analyse, format_report
    result = analyse(args.data, n_seeds=args.seeds)
    print(format_report(result))
    path = args.json or args.data / "analysis.json"
    path.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {path}", file=sys.stderr)
    return 0
