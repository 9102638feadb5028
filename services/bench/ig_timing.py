"""IG and greedy-step timings of `saguri bench model`: the default kernel-thread policy against
all of numba's threads and one thread, run by run in turn (so that a change of the machine's
load hits every column alike), and the same under other threading configurations, each in a
process of its own (a threading layer is chosen once per process)."""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time

import numpy as np

# (name, environment) of the threading configurations compared by --compare-threading
CONFIGS = (
    ("omp-passive", {"NUMBA_THREADING_LAYER": "omp", "OMP_WAIT_POLICY": "passive"}),
    ("omp-active", {"NUMBA_THREADING_LAYER": "omp", "OMP_WAIT_POLICY": "active"}),
    ("workqueue", {"NUMBA_THREADING_LAYER": "workqueue"}),
    # the tbb wheel puts libtbb in the environment's lib/, which the loader does not search
    ("tbb", {"NUMBA_THREADING_LAYER": "tbb",
             "LD_LIBRARY_PATH": ":".join(filter(None, (os.path.join(sys.prefix, "lib"),
                                                       os.environ.get("LD_LIBRARY_PATH"))))}),
)
POLICIES = (("", "auto"), ("_all_threads", "all"), ("_1_thread", 1))
K_VALUES = (100, 1000, 10000)


def synthetic_model(n_cat=20, vocab=25, n_mod=20, seed=1):
    from shared.model.params import ModelParams
    rng = np.random.default_rng(seed)
    mods = tuple(f"m{m:02d}" for m in range(n_mod))
    phi = tuple(np.vstack([rng.dirichlet(np.full(vocab, 0.3), n_cat),
                           np.full(vocab, 1 / vocab)]) for _ in mods)
    beta = np.append(rng.dirichlet(np.ones(n_cat)) * 0.99, 0.01)
    return ModelParams(mods, phi, beta, 1.0, np.full(n_mod, 200.0), np.full(n_mod, 200)), rng


def ig_numbers(runs: int) -> dict:
    """IG ms per modality by K and one 20-modality greedy step (20 categories, 25 bins), for
    the default policy (``auto``: threads = free cores), ``all`` numba threads and one. K
    above ``MAX_PARTICLES`` is estimated on that many, as the planner does."""
    import numba

    from shared.model import cores
    from shared.model.infogain import (
        DEFAULT_TARGET,
        MAX_PARTICLES,
        information_gain,
        information_gains,
    )
    params, rng = synthetic_model()
    phi, mods, n_mod = params.phi, params.modalities, len(params.modalities)
    parts = {k: rng.dirichlet(np.full(params.n_categories + 1, 0.3), size=k) for k in K_VALUES}
    # a call takes milliseconds and the machine's noise is ~10 %: more runs, a steadier median
    ig_runs, step_runs = max(runs, 21), max(runs, 11)
    cases = {str(k): (lambda i, p=p: information_gain(p, phi[i % n_mod], 200, seed=i),
                      ig_runs if k <= 1000 else runs) for k, p in parts.items()}
    cases["step"] = (lambda i: information_gains(parts[1000], params, mods, seed=i), step_runs)
    # the same K = 1000 estimate about the particle (paper eq. 3 read literally), for comparison
    cases["1000_particle"] = (lambda i: information_gain(parts[1000], phi[i % n_mod], 200, seed=i,
                                                         target="particle"), ig_runs)
    before = cores.policy()
    times: dict = {}
    try:
        for name, (fn, n_runs) in cases.items():
            fn(0)  # compile / load
            t = {suffix: [] for suffix, _ in POLICIES}
            for i in range(n_runs):
                # the order rotates: no column always runs right after another
                for suffix, pol in POLICIES[i % 3:] + POLICIES[:i % 3]:
                    cores.set_policy(pol)
                    t0 = time.perf_counter()
                    fn(i)
                    t[suffix].append(time.perf_counter() - t0)
            times[name] = {s: 1000 * statistics.median(v) for s, v in t.items()}
    finally:
        cores.set_policy(before)
    out = {"ig_threads": numba.get_num_threads(), "threading_layer": numba.threading_layer(),
           "max_particles": MAX_PARTICLES, "ig_target": DEFAULT_TARGET,
           "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY", ""),
           "kernel_thread_policy": str(before), "ig_runs": ig_runs, "greedy_step_runs": step_runs}
    for suffix, _ in POLICIES:
        out["ig_ms" + suffix] = {k: times[k][suffix] for k in map(str, K_VALUES)}
        out["greedy_step_ms_20" + suffix] = times["step"][suffix]
        out["ig_ms_particle_target" + suffix] = {"1000": times["1000_particle"][suffix]}
    out["ig_1000_vs_1_thread"] = times["1000"][""] / times["1000"]["_1_thread"]
    out["greedy_step_vs_1_thread"] = times["step"][""] / times["step"]["_1_thread"]
    return out


def compare_threading(runs: int) -> dict:
    """``ig_numbers`` under every threading configuration of CONFIGS, one process each (the
    caller's --load keeps running beside them); a layer that does not load is reported."""
    res = {}
    for name, env in CONFIGS:
        code = ("import json, sys; from services.bench.ig_timing import ig_numbers; "
                f"print(json.dumps(ig_numbers({int(runs)})))")
        p = subprocess.run([sys.executable, "-c", code], env={**os.environ, **env},
                           capture_output=True,                           text=True)
        if p.returncode != 0:
            tail = (p.stderr.strip().splitlines() or ["no output"])[-1]
            res[name] = f"unavailable: {tail}"
            continue
        res[name] = json.loads(p.stdout.strip().splitlines()[-1])
    return res
