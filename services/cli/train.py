"""`saguri train`: collect observations with a world, fit codebooks (raw-sensor worlds), fit
the MHDP, save the model directory the services load (``--set model.dir=DIR``):

    DIR/params.npz      ModelParams (shared.persist kind "mhdp-params")
    DIR/codebooks.npz   codebooks (only for worlds with raw sensors, e.g. mujoco)
    DIR/train.json      world, seeds, timings, categories found, category -> reference group
"""

from __future__ import annotations

import json
from pathlib import Path

from shared.agentconfig import WORLDS, WorldConfig


def register(sub) -> None:
    p = sub.add_parser("train", help="collect with a world, fit codebooks and the MHDP, save",
                       description=__doc__)
    add_train_arguments(p)
    p.add_argument("--out", required=True, type=Path, help="model directory to write")
    p.set_defaults(func=_run)


def add_train_arguments(p) -> None:
    p.add_argument("--world", choices=WORLDS, default="dataset", help="default: dataset")
    p.add_argument("--data", default="", help="dataset directory (dataset world)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--trials", type=int, default=2,
                   help="observations per action and training object (raw-sensor worlds)")
    p.add_argument("--iters", type=int, default=100, help="Gibbs sweeps per chain")
    p.add_argument("--chains", type=int, default=2)


def _run(args) -> int:
    from shared.models import set_latest
    from sim.training import train

    meta = train(args.out, WorldConfig(kind=args.world, data=args.data), args.seed,
                 args.trials, args.iters, args.chains)
    set_latest(args.out)  # model.dir = "latest" loads it from now on
    print(json.dumps(meta, indent=2))
    return 0
