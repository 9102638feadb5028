"""Collect a bag-of-features dataset from the MuJoCo world (`saguri sim collect`).

Layout written to OUT (the mhdp-exp1 layout plus the sim's extras):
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
Every observation's generator is seeded by derive_seed(seed, split, object_id, action, trial),
so a collection is reproducible and independent of the order of work.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from shared.data.dataset import write_dataset
from shared.features import DEFAULT_SIZES, extract, fit_codebooks
from shared.model.seeds import derive_seed
from sim.mujoco.objects import CATEGORY_NAMES, NOVEL, TRAINING
from sim.mujoco.world import MujocoWorld

MODALITIES = ("v", "as", "ah", "h")


def observe(world, split: str, object_id: str, trial: int, seed: int) -> list:
    return [world.perform(object_id, a,
                          np.random.default_rng(derive_seed(seed, split, object_id, a, trial)))
            for a in world.actions]


def _write_objects(path: Path, rows) -> None:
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
    """Run all actions on all objects, fit codebooks, write the dataset; returns the metadata."""
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    out = Path(out)
    sizes = dict(DEFAULT_SIZES if sizes is None else sizes)
    if set(sizes) != set(MODALITIES):
        raise ValueError(f"sizes: one codebook size for each of {', '.join(MODALITIES)} needed, "
                         f"got {', '.join(map(repr, sizes)) or 'none'}")
    world = MujocoWorld()
    plan = [("training", o, t) for o in TRAINING for t in range(trials)]
    plan += [("test", o, 0) for o in TRAINING] + [("novel", o, 0) for o in NOVEL]
    t0 = time.perf_counter()
    raw: list[tuple[str, int, list]] = []
    index = {o.object_id: j for j, o in enumerate(TRAINING)} | {
        o.object_id: j for j, o in enumerate(NOVEL)}
    bar = tqdm(total=len(plan) * len(world.actions), desc="sim collect", unit="action",
               disable=not progress)
    for split, spec, trial in plan:
        raw.append((split, index[spec.object_id],
                    observe(world, split, spec.object_id, trial, seed)))
        bar.update(len(world.actions))
    bar.close()
    world.close()
    t_sim = time.perf_counter() - t0
    training_obs = [(o.modality, o.data) for split, _, obs in raw if split == "training"
                    for o in obs]
    codebooks = fit_codebooks(training_obs, sizes, seed)
    t_fit = time.perf_counter() - t0 - t_sim
    bags = {split: {m: np.zeros((n, sizes[m]), np.int64) for m in MODALITIES}
            for split, n in (("training", len(TRAINING)), ("test", len(TRAINING)),
                             ("novel", len(NOVEL)))}
    for split, j, obs in raw:
        for o in obs:
            bags[split][o.modality][j] += extract(o.modality, o.data, codebooks)
    labels = np.array([o.group for o in TRAINING], dtype=np.int64)
    write_dataset(out, bags["training"], bags["test"], labels)
    _write_novel(out, bags["novel"], np.array([o.group for o in NOVEL], dtype=np.int64))
    codebooks.save(out / "codebooks.npz")
    _write_objects(out / "objects.csv",
                   [("training", f"object{j + 1:02d}", o) for j, o in enumerate(TRAINING)]
                   + [("novel", f"object{j + 1:02d}", o) for j, o in enumerate(NOVEL)])
    meta = {"seed": seed, "trials": trials, "codebook_sizes": sizes, "gl_backend": world.backend,
            "n_actions": len(plan) * len(world.actions), "simulate_s": round(t_sim, 3),
            "fit_codebooks_s": round(t_fit, 3),
            "total_s": round(time.perf_counter() - t0, 3)}
    (out / "collect.json").write_text(json.dumps(meta, indent=2) + "\n")
    return meta
