"""`saguri bench scale`'s Gibbs sweep: our sampler's steady-state sweep time against
tomotopy's HDP on the same corpus, at 17..5,000 objects.

Both on one thread (our chain kernel is serial, tomotopy trains with ``workers=1``), the same
sweeps timed, in turn run by run (a change of the machine's load hits both), medians of at
least 5 runs. Steady state: ours from the corpus's types, tomotopy after 30 sweeps (its topic
count still grows after 10, and a sweep's cost grows with it). Each time is taken both on the
wall clock (``ms``, ``ratio``) and as the process's CPU time (``cpu_ms``, ``cpu_ratio``), which
a descheduling on a shared machine does not inflate."""

from __future__ import annotations

import math
import statistics
import time

import numpy as np

TOMOTOPY_BURNIN = 30


def _scale_corpus(n: int, n_mod=4, vocab=25, n_feat=50, n_types=21):
    """n objects of n_types types (object j has type j mod n_types), every bag n_feat features:
    the pseudo-features at weight n_feat are the bags themselves."""
    rng = np.random.default_rng(n)
    theta = rng.dirichlet(np.full(vocab, 0.3), size=(n_mod, n_types))
    types = np.arange(n) % n_types
    return {f"m{m}": np.stack([rng.multinomial(n_feat, theta[m, t]) for t in types])
            for m in range(n_mod)}, types


def _ours_sweep_s(X, types, sweeps: int, burnin: int = 3):
    """run -> seconds per steady-state sweep of our sampler's chain kernel (token sweep,
    block moves, beta, joint log-likelihood: what ``MHDP.fit`` runs per sweep), started from
    the corpus's types so that no initial transient is timed: time(burnin + sweeps) -
    time(burnin)."""
    from shared.model.gibbs import run_chain
    mods = list(X)
    n_obj, vsz = len(types), np.array([X[m].shape[1] for m in mods], np.int64)
    offsets = np.concatenate([[0], np.cumsum(vsz)])
    tok_w, tok_obj, tok_mod = [], [], []
    for j in range(n_obj):
        for mi, m in enumerate(mods):
            words = np.repeat(np.arange(vsz[mi]), X[m][j]) + offsets[mi]
            tok_w.append(words)
            tok_obj.append(np.full(words.size, j))
            tok_mod.append(np.full(words.size, mi))
    tok_w, tok_obj, tok_mod = (np.concatenate(a).astype(np.int64)
                               for a in (tok_w, tok_obj, tok_mod))
    obj_start = np.searchsorted(tok_obj, np.arange(n_obj + 1)).astype(np.int64)
    word_mod = np.repeat(np.arange(len(mods)), vsz).astype(np.int64)
    alpha, prior = np.ones(len(mods)), np.ones(4)
    z0 = types[tok_obj].astype(np.int64)

    def chain(n_iter, seed):
        return run_chain(seed, obj_start, tok_obj, tok_mod, tok_w, word_mod, vsz, alpha, z0,
                         max(2 * n_obj, n_obj + 32), n_iter, n_iter - 1, 1.0, 1.0, False,
                         prior, True)

    def timed(i):
        """(wall, CPU) seconds per sweep of run i."""
        t0, c0 = time.perf_counter(), time.process_time()
        chain(burnin, i)
        t1, c1 = time.perf_counter(), time.process_time()
        chain(burnin + sweeps, i)
        t2, c2 = time.perf_counter(), time.process_time()
        return ((t2 - t1) - (t1 - t0)) / sweeps, ((c2 - c1) - (c1 - c0)) / sweeps

    chain(burnin + 1, 0)  # compile / load
    return timed


def _tomotopy_sweep_s(docs, sweeps: int, seed: int, burnin: int = TOMOTOPY_BURNIN):
    """(wall, CPU) seconds per sweep of tomotopy's HDP (same priors as ours: alpha = eta =
    gamma = 1, no hyper-parameter optimisation) after `burnin` sweeps, on one thread."""
    import tomotopy as tp
    model = tp.HDPModel(alpha=1.0, eta=1.0, gamma=1.0, seed=seed, min_cf=0)
    model.optim_interval = 0
    for d in docs:
        model.add_doc(d)
    model.train(burnin, workers=1)
    t0, c0 = time.perf_counter(), time.process_time()
    model.train(sweeps, workers=1)
    t1, c1 = time.perf_counter(), time.process_time()
    return (t1 - t0) / sweeps, (c1 - c0) / sweeps, int(model.live_k)


def gibbs_vs_objects(runs: int) -> dict:
    from services.bench.model import _docs
    from services.bench.scale import fit_exponent
    ns = (17, 50, 150, 500, 1500, 5000)
    runs = max(runs, 5)
    ours, theirs, ours_cpu, theirs_cpu, topics, tokens = [], [], [], [], [], []
    for n in ns:
        X, types = _scale_corpus(n)
        tokens.append(n * 4 * 50)
        sweeps = max(3, math.ceil(1e6 / tokens[-1]))  # >= ~0.1 s of sweeps per run
        ours_run, docs = _ours_sweep_s(X, types, sweeps), _docs(X)
        a, b = [], []
        for i in range(runs):  # in turn, so that a change of the machine's load hits both
            a.append(ours_run(i))
            b.append(_tomotopy_sweep_s(docs, sweeps, i))
        ours.append(statistics.median(x[0] for x in a))
        ours_cpu.append(statistics.median(x[1] for x in a))
        theirs.append(statistics.median(x[0] for x in b))
        theirs_cpu.append(statistics.median(x[1] for x in b))
        topics.append(int(statistics.median(x[2] for x in b)))
    sweep_ms = [1000 * t for t in ours]
    tomo_ms = [1000 * t for t in theirs]
    half = len(ns) // 2
    return {"name": "gibbs_sweep_vs_objects", "x_label": "objects (4 modalities x 50 features)",
            "x": list(ns), "ms": sweep_ms, "tomotopy_ms": tomo_ms,
            "cpu_ms": [1000 * t for t in ours_cpu],
            "tomotopy_cpu_ms": [1000 * t for t in theirs_cpu],
            "threads": 1, "runs": runs, "tomotopy_burnin": TOMOTOPY_BURNIN,
            "tomotopy_topics": topics,
            "tokens_per_s": [n / t for n, t in zip(tokens, ours, strict=True)],
            "tomotopy_tokens_per_s": [n / t for n, t in zip(tokens, theirs, strict=True)],
            "ratio": [b / a for a, b in zip(ours, theirs, strict=True)],
            "cpu_ratio": [b / a for a, b in zip(ours_cpu, theirs_cpu, strict=True)],
            "exponent": fit_exponent(ns, sweep_ms),
            "exponent_tail": fit_exponent(ns[half:], sweep_ms[half:]),
            "tomotopy_exponent": fit_exponent(ns, tomo_ms)}
