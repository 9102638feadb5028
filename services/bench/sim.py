"""`saguri bench sim`: median wall time of each MuJoCo action and each feature extraction."""

from __future__ import annotations

import json
import statistics
import time

import numpy as np

HELP = "median wall time per sim action (physics + rendering + audio) and per feature extraction"


def add_arguments(p) -> None:
    p.add_argument("--runs", type=int, default=5, help="runs per action and object (>= 5)")
    p.add_argument("--objects", default="object01,object09,object12,object15",
                   help="comma-separated object ids")
    p.add_argument("--out", default=None, help="also write the numbers as JSON here")


def _median_ms(fn, runs: int) -> float:
    times = []
    for i in range(runs):
        t = time.perf_counter()
        fn(i)
        times.append(time.perf_counter() - t)
    return 1000 * statistics.median(times)


def run(args) -> int:
    from shared.features import extract, fit_codebooks
    from sim.mujoco.world import MujocoWorld
    runs = max(int(args.runs), 5)
    world = MujocoWorld()
    objects = args.objects.split(",")
    for oid in objects:                  # compile scenes, create renderers (one-off costs)
        world.perform(oid, "look", np.random.default_rng(0))
    result = {"gl_backend": world.backend, "runs": runs, "action_ms": {}, "worst_object_ms": {},
              "feature_ms": {}}
    samples = []
    for action in world.actions:
        per_object = {}
        for oid in objects:
            per_object[oid] = _median_ms(
                lambda i, oid=oid, action=action: samples.append(
                    world.perform(oid, action, np.random.default_rng(100 + i))), runs)
        result["action_ms"][action] = round(statistics.median(per_object.values()), 2)
        worst = max(per_object, key=per_object.get)
        result["worst_object_ms"][action] = [worst, round(per_object[worst], 2)]
    cbs = fit_codebooks([(o.modality, o.data) for o in samples], seed=0)
    for modality in world.action_modality.values():
        obs = [o for o in samples if o.modality == modality]
        result["feature_ms"][modality] = round(_median_ms(
            lambda i, obs=obs, m=modality: extract(m, obs[i % len(obs)].data, cbs), runs), 3)
    world.close()
    print(f"GL backend: {result['gl_backend']}; {runs} runs per action and object")
    for a, ms in result["action_ms"].items():
        worst, wms = result["worst_object_ms"][a]
        print(f"  action {a:<6} median {ms:8.1f} ms   (slowest object {worst}: {wms:.1f} ms)")
    for m, ms in result["feature_ms"].items():
        print(f"  features {m:<4} median {ms:8.2f} ms")
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(result, fh, indent=2)
    return 0
