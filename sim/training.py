"""Training: collect observations with a world, fit codebooks on raw sensor data, count bags of
features; then fit and save the MHDP (`train`, ``saguri train``) or write a dataset (`collect`,
``saguri sim collect``).

`train(out, world)` writes the model directory the services load (``--set model.dir=DIR``):
    DIR/params.npz      ModelParams (shared.persist kind "mhdp-params")
    DIR/codebooks.npz   codebooks (only for worlds with raw sensors, e.g. mujoco)
    DIR/train.json      world, seeds, timings, categories found, category -> reference group

`collect(out)` writes a dataset from the MuJoCo world (the mhdp-exp1 layout plus the sim's
extras):
    training/<m>data.csv      row j = object j+1 (object01..17), counts summed over `trials`
                              observations per action
    test/objectJJ_<m>.csv     a second, independent observation of the same 17 objects
                              (the paper's meaning of "test")
    labels.csv                reference group 1..7 per training object (scoring only)
    novel/objectJJ_<m>.csv    one observation of each of the 14 unseen instances (novel01..14,
    novel/labels.csv          JJ = 01..14) and their reference groups
    codebooks.npz             the codebooks (kind "codebooks"), fitted on the training
                              observations only
    objects.csv               manifest: split, file id, object id, group, category, properties
    collect.json              seed, trials, codebook sizes, GL backend, timings

Every observation's generator is seeded by derive_seed(seed, purpose, object_id, action, trial)
(purpose "train" in `train`, the split in `collect`), so a run is reproducible and independent
of the order of work.
"""

from __future__ import annotations

import json
import sys
import time
from collections import Counter
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from tqdm import tqdm

from shared.agentconfig import CODEBOOKS_FILE, PARAMS_FILE, WorldConfig, category_names
from shared.features import extract, fit_codebooks
from shared.model.seeds import derive_seed
from sim.world import WorldError


def _check_counts(**counts) -> None:
    """Refuse, before any work, a count that is not an int >= 1."""
    for name, value in counts.items():
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise WorldError(f"{name} must be an int >= 1, got {value!r}")


def observe(world, object_ids, trials: int, seed_of: Callable[[str, str, int], int],
            bar=None) -> list[tuple[int, object]]:
    """Every action of `world`, `trials` times on each object: (row of the object in
    `object_ids`, RawObservation) pairs; `seed_of(object_id, action, trial)` seeds each one."""
    out = []
    for j, oid in enumerate(object_ids):
        for a in world.actions:
            for t in range(trials):
                out.append((j, world.perform(oid, a, np.random.default_rng(seed_of(oid, a, t)))))
                if bar is not None:
                    bar.update()
    return out


def count_bags(observations, codebooks, n_objects: int) -> dict[str, np.ndarray]:
    """modality -> (n_objects, V_m) counts: each observation's bag added to its object's row."""
    bags: dict[str, np.ndarray] = {}
    for j, o in observations:
        c = extract(o.modality, o.data, codebooks)
        bags.setdefault(o.modality, np.zeros((n_objects, c.size), np.int64))[j] += c
    return bags


@contextmanager
def _stage(what: str, progress: bool):
    """A one-step stage: a line when it starts and when it is done (a bar would sit at 0/1)."""
    t0 = time.perf_counter()
    if progress:
        print(f"train: {what} ...", file=sys.stderr, flush=True)
    yield
    if progress:
        print(f"train: {what}: done in {time.perf_counter() - t0:.1f} s", file=sys.stderr,
              flush=True)


def train(out: Path, world: WorldConfig, seed: int = 0, trials: int = 2, iters: int = 100,
          chains: int = 2, progress: bool = True) -> dict:
    """Train and save a model directory; returns the metadata written to train.json."""
    from shared.model.metrics import adjusted_rand_index
    from shared.model.mhdp import MHDP
    from shared.model.warmup import warm_up
    from sim.worlds import make_world

    _check_counts(trials=trials, iters=iters, chains=chains)
    t0 = time.perf_counter()
    lw = make_world(world, "training")
    w = lw.world
    ids = lw.object_ids()
    raw_world = world.kind == "mujoco"
    n = trials if raw_world else 1
    with tqdm(total=len(ids) * len(w.actions) * n, desc="train: collect", unit="action",
              disable=not progress) as bar:
        obs = observe(w, ids, n, lambda oid, a, t: derive_seed(seed, "train", oid, a, t), bar)
    t_collect = time.perf_counter() - t0
    codebooks = None
    if raw_world:
        with _stage(f"codebooks of {len(obs)} observations", progress):
            codebooks = fit_codebooks([(o.modality, o.data) for _, o in obs], seed=seed)
    mods = list(dict.fromkeys(w.action_modality[a] for a in w.actions))
    bags = count_bags(obs, codebooks, len(ids))
    with _stage(f"MHDP, {chains} chain(s) x {iters} sweeps over {len(ids)} objects", progress):
        model = MHDP(n_iter=iters, n_burnin=iters // 2, n_chains=chains,
                     random_state=seed).fit({m: bags[m] for m in mods})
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
    meta["category_names"] = category_names(meta, model.params_.n_categories)
    t1 = time.perf_counter()
    warm_up(model.params_, gains=True)  # fills numba's cache before any service starts
    meta["compile_ahead_s"] = round(time.perf_counter() - t1, 2)
    (out / "train.json").write_text(json.dumps(meta, indent=2) + "\n")
    close = getattr(w, "close", None)
    if close:
        close()
    return meta


def _write_objects(path: Path, rows) -> None:
    from sim.mujoco.objects import CATEGORY_NAMES

    lines = ["split,file_id,object_id,group,category,name,radius_m,height_m,mass_kg,friction,"
             "n_bells"]
    for split, fid, o in rows:
        lines.append(f"{split},{fid},{o.object_id},{o.group},{o.category},"
                     f"{CATEGORY_NAMES[o.category]},{o.radius},{o.height},{o.mass},"
                     f"{o.friction},{o.n_bells}")
    path.write_text("\n".join(lines) + "\n")


def _write_novel(root: Path, counts: dict[str, np.ndarray], labels: np.ndarray) -> None:
    (root / "novel").mkdir(parents=True, exist_ok=True)
    for m, arr in counts.items():
        for j in range(arr.shape[0]):
            row = ",".join(str(int(v)) for v in arr[j])
            (root / "novel" / f"object{j + 1:02d}_{m}.csv").write_text(row + "\n")
    (root / "novel" / "labels.csv").write_text("".join(f"{int(g)}\n" for g in labels))


def collect(out, trials: int = 3, seed: int = 0, sizes: dict[str, int] | None = None,
            progress: bool = True) -> dict:
    """Run all actions on all objects, fit codebooks, write the dataset; returns the metadata.
    `sizes`: codebook size per modality (default: each modality's registered size)."""
    from shared.contract.actions import codebook_sizes
    from shared.data.dataset import modality_order, write_dataset
    from sim.mujoco.objects import NOVEL, TRAINING
    from sim.mujoco.world import MujocoWorld

    _check_counts(trials=trials)
    out = Path(out)
    world = MujocoWorld()
    modalities = modality_order(list(world.action_modality.values()))
    sizes = dict(codebook_sizes(modalities) if sizes is None else sizes)
    if set(sizes) != set(modalities):
        world.close()
        raise WorldError(f"sizes: one codebook size for each of {', '.join(modalities)} "
                         f"needed, got {', '.join(map(repr, sizes)) or 'none'}")
    splits = (("training", TRAINING, trials), ("test", TRAINING, 1), ("novel", NOVEL, 1))
    t0 = time.perf_counter()
    raw = {}
    with tqdm(total=sum(len(objs) * n for _, objs, n in splits) * len(world.actions),
              desc="sim collect", unit="action", disable=not progress) as bar:
        for split, objs, n in splits:
            raw[split] = observe(world, [o.object_id for o in objs], n,
                                 lambda oid, a, t, s=split: derive_seed(seed, s, oid, a, t), bar)
    world.close()
    t_sim = time.perf_counter() - t0
    codebooks = fit_codebooks([(o.modality, o.data) for _, o in raw["training"]], sizes, seed)
    t_fit = time.perf_counter() - t0 - t_sim
    bags = {split: count_bags(raw[split], codebooks, len(objs)) for split, objs, _ in splits}
    labels = np.array([o.group for o in TRAINING], dtype=np.int64)
    write_dataset(out, bags["training"], bags["test"], labels)
    _write_novel(out, bags["novel"], np.array([o.group for o in NOVEL], dtype=np.int64))
    codebooks.save(out / "codebooks.npz")
    _write_objects(out / "objects.csv",
                   [("training", f"object{j + 1:02d}", o) for j, o in enumerate(TRAINING)]
                   + [("novel", f"object{j + 1:02d}", o) for j, o in enumerate(NOVEL)])
    n_actions = sum(len(v) for v in raw.values())
    meta = {"seed": seed, "trials": trials, "codebook_sizes": sizes, "gl_backend": world.backend,
            "n_actions": n_actions, "simulate_s": round(t_sim, 3),
            "fit_codebooks_s": round(t_fit, 3),
            "total_s": round(time.perf_counter() - t0, 3)}
    (out / "collect.json").write_text(json.dumps(meta, indent=2) + "\n")
    return meta
