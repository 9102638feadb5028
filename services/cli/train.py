"""`saguri train`: collect observations with a world, fit codebooks (raw-sensor worlds), fit
the MHDP, save the model directory the services load (``--set model.dir=DIR``):

    DIR/params.npz      ModelParams (shared.persist kind "mhdp-params")
    DIR/codebooks.npz   codebooks (only for worlds with raw sensors, e.g. mujoco)
    DIR/train.json      world, seeds, timings, categories found, category -> reference group
"""

from __future__ import annotations

import json
import time
from collections import Counter
from pathlib import Path

import numpy as np
from tqdm import tqdm

from shared.agentconfig import CODEBOOKS_FILE, PARAMS_FILE, WORLDS, WorldConfig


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


def train(out: Path, world: WorldConfig, seed: int = 0, trials: int = 2, iters: int = 100,
          chains: int = 2, progress: bool = True) -> dict:
    """Train and save a model directory; returns the metadata written to train.json."""
    from shared.features import extract, fit_codebooks
    from shared.model.metrics import adjusted_rand_index
    from shared.model.mhdp import MHDP
    from shared.model.seeds import derive_seed
    from shared.model.warmup import warm_up
    from sim.worlds import make_world

    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise ValueError(f"trials must be an int >= 1, got {trials!r}")
    t0 = time.perf_counter()
    lw = make_world(world, "training")
    w = lw.world
    ids = lw.object_ids()
    raw_world = world.kind == "mujoco"
    n = trials if raw_world else 1
    bar = tqdm(total=len(ids) * len(w.actions) * n, desc="train: collect", unit="action",
               disable=not progress)
    obs = []
    for j, oid in enumerate(ids):
        for a in w.actions:
            for t in range(n):
                rng = np.random.default_rng(derive_seed(seed, "train", oid, a, t))
                obs.append((j, w.perform(oid, a, rng)))
                bar.update()
    bar.close()
    t_collect = time.perf_counter() - t0
    codebooks = None
    if raw_world:
        with tqdm(total=1, desc="train: codebooks", disable=not progress) as b:
            codebooks = fit_codebooks([(o.modality, o.data) for _, o in obs], seed=seed)
            b.update()
    mods = list(dict.fromkeys(w.action_modality[a] for a in w.actions))
    bags: dict[str, np.ndarray] = {}
    for j, o in obs:
        c = extract(o.modality, o.data, codebooks)
        bags.setdefault(o.modality, np.zeros((len(ids), c.size), np.int64))[j] += c
    with tqdm(total=1, desc="train: MHDP", disable=not progress) as b:
        model = MHDP(n_iter=iters, n_burnin=iters // 2, n_chains=chains,
                     random_state=seed).fit({m: bags[m] for m in mods})
        b.update()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    model.params_.save(out / PARAMS_FILE)
    if codebooks is not None:
        codebooks.save(out / CODEBOOKS_FILE)
    labels = np.array([lw.label(o) or 0 for o in ids])
    groups = {}  # model category -> majority reference group of its training objects
    for k in range(model.params_.n_categories):
        members = Counter(int(g) for g, c in zip(labels, model.labels_, strict=True) if c == k)
        groups[k] = members.most_common(1)[0][0] if members else 0
    meta = {"world": world.kind, "data": world.data, "seed": seed, "trials": n, "iters": iters,
            "chains": chains, "model_id": model.params_.model_id,
            "modalities": list(model.params_.modalities),
            "n_categories": model.params_.n_categories,
            "training_ari": round(float(adjusted_rand_index(labels, model.labels_)), 4),
            "category_groups": groups, "group_names": {str(k): v for k, v in lw.names.items()},
            "collect_s": round(t_collect, 2), "total_s": round(time.perf_counter() - t0, 2)}
    t1 = time.perf_counter()
    warm_up(model.params_, gains=True)  # fills numba's cache before any service starts
    meta["compile_ahead_s"] = round(time.perf_counter() - t1, 2)
    (out / "train.json").write_text(json.dumps(meta, indent=2) + "\n")
    close = getattr(w, "close", None)
    if close:
        close()
    return meta


def _run(args) -> int:
    meta = train(args.out, WorldConfig(kind=args.world, data=args.data), args.seed,
                 args.trials, args.iters, args.chains)
    print(json.dumps(meta, indent=2))
    return 0
