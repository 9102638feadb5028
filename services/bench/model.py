"""`saguri bench model`: the statistics core against tomotopy's HDP, single-threaded.

Gibbs throughput (token updates per second per core) of our MHDP sampler and of
tomotopy.HDPModel on the same corpus (synthetic: 63 objects x 20 modalities x 200 features;
and the paper's real data when present; for tomotopy the modalities share one vocabulary),
recognition of one object against tomotopy's `infer`, information-gain time per modality at
K = 100 / 1000 / 10000 particles (20 categories, 25 bins), and one 20-modality greedy step,
each with the default kernel-thread policy (as many threads as cores are free,
``shared.model.cores``), on all of numba's threads and on one thread, in turn run by run
(``services.bench.ig_timing``; ``--compare-threading`` repeats them under every threading layer
and OpenMP wait policy). ``--load N`` runs N CPU-burning processes beside it all. Every number
is the median of `--runs` (>= 5) runs; the JSON holds the load averages before and after.
tomotopy is a benchmark-only extra.

Same corpus: both samplers get the pseudo-features our sampler sees, i.e. every bag rescaled
to the modality weight (the synthetic bags already hold 200 = the weight; the real data's bags
are rescaled to {v, as, ah: 170, h: 50} for both; before, tomotopy got the raw real-data
counts, a different and larger corpus). A token update is, for us, one collapsed-Gibbs
reassignment of one pseudo-feature; the timed sweep also holds the block moves, the table
counts and beta, and the joint log-likelihood. For tomotopy it is one token of one
`train` iteration (its HDP resamples each token's table and each table's topic). Both are
steady state after 30 burn-in sweeps, one thread (our kernels are plain `njit`, no parallel
loops; tomotopy `workers=1`). Recognition: ours with its defaults (50 burn-in + 1000 kept
sweeps: the K = 1000 particles the information gain uses) and with 100 sweeps in all (20 + 80),
tomotopy `infer` with 100 iterations, on the same (rescaled) object; the two are timed
alternately, run by run, so that a drift of the machine's load hits both alike.
"""

from __future__ import annotations

import json
import statistics
import time

import numpy as np

from services.bench.ig_timing import compare_threading, ig_numbers
from services.bench.load import add_load_argument, check_load, cpu_load, load_average

HELP = "MHDP Gibbs / recognition / information-gain timings vs tomotopy HDP (single thread)"
WEIGHTS_EXP1 = {"v": 170, "as": 170, "ah": 170, "h": 50}


def add_arguments(p) -> None:
    p.add_argument("--runs", type=int, default=5, help="runs per measurement (>= 5)")
    p.add_argument("--iters", type=int, default=50, help="Gibbs sweeps per timed run")
    p.add_argument("--data", default=None, help="experiment-1 data dir (default: the shared one)")
    p.add_argument("--out", default=None, help="also write the numbers as JSON here")
    p.add_argument("--only", choices=["ig"], default=None,
                   help="run only these measurements (ig: IG and greedy step)")
    p.add_argument("--compare-threading", action="store_true",
                   help="also time IG and the greedy step under every threading layer and "
                        "OpenMP wait policy, one process each")
    add_load_argument(p)


def _median(fn, runs: int) -> float:
    times = []
    for i in range(runs):
        t = time.perf_counter()
        fn(i)
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def synthetic_corpus(seed=0, n_types=21, per_type=3, n_mod=20, vocab=25, n_feat=200):
    rng = np.random.default_rng(seed)
    theta = rng.dirichlet(np.full(vocab, 0.3), size=(n_mod, n_types))
    types = np.repeat(np.arange(n_types), per_type)
    return {f"m{m:02d}": np.stack([rng.multinomial(n_feat, theta[m, t]) for t in types])
            for m in range(n_mod)}


def pseudo_features(X, weights):
    """Every bag rescaled to its modality's weight, as our sampler sees it."""
    from shared.model.mhdp import rescale_counts
    return {m: np.stack([rescale_counts(row, int(round(w))) for row in X[m]])
            for m, w in zip(X, weights, strict=True)}


def _docs(X):
    mods = list(X)
    n_obj = next(iter(X.values())).shape[0]
    return [[f"{m}_{v}" for m in mods for v in np.repeat(np.arange(X[m].shape[1]), X[m][j])]
            for j in range(n_obj)]


def _ours_tokens_per_s(X, weights, runs, iters, block_moves=True, burnin=30):
    """Steady-state sweeps: time(burnin + iters sweeps) - time(burnin sweeps), same seed."""
    from shared.model.mhdp import MHDP

    def fit(n_iter, seed):
        return MHDP(modality_weights=weights, n_iter=n_iter, n_burnin=n_iter - 1, n_chains=1,
                    block_moves=block_moves, random_state=seed).fit(X)

    model = fit(burnin + iters, 0)  # compile / load the kernels
    n_tok = 0.0
    for m, w in zip(model.modalities_, model.params_.weights, strict=True):
        totals = X[m].sum(axis=1)
        n_tok += float(np.sum(np.where(totals > 0, w, 0)) if w > 0 else totals.sum())
    diffs = []
    for i in range(runs):
        t0 = time.perf_counter()
        fit(burnin, i)
        t1 = time.perf_counter()
        fit(burnin + iters, i)
        t2 = time.perf_counter()
        diffs.append((t2 - t1) - (t1 - t0))
    return n_tok * iters / statistics.median(diffs), model


def _tomotopy_tokens_per_s(docs, runs, iters, burnin=30):
    import tomotopy as tp
    times = []
    model = None
    for i in range(runs):
        model = tp.HDPModel(alpha=1.0, eta=1.0, gamma=1.0, seed=i, min_cf=0)
        model.optim_interval = 0
        for d in docs:
            model.add_doc(d)
        model.train(burnin, workers=1)  # the same burn-in as ours
        t = time.perf_counter()
        model.train(iters, workers=1)
        times.append(time.perf_counter() - t)
    return sum(len(d) for d in docs) * iters / statistics.median(times), model


def _recognition_vs_infer_ms(params, obs, model, doc, runs, iters=100, **kw):
    """(ours, tomotopy infer) in ms, medians of runs timed alternately so that a change of
    machine load hits both alike."""
    from shared.model.recognition import recognize
    recognize(params, obs, **kw)
    model.infer(model.make_doc(doc), iterations=iters, workers=1)
    ours, theirs = [], []
    for i in range(runs):
        t = time.perf_counter()
        recognize(params, obs, seed=i, **kw)
        ours.append(time.perf_counter() - t)
        t = time.perf_counter()
        model.infer(model.make_doc(doc), iterations=iters, workers=1)
        theirs.append(time.perf_counter() - t)
    return 1000 * statistics.median(ours), 1000 * statistics.median(theirs)


def run(args) -> int:
    runs, iters = max(int(args.runs), 5), max(int(args.iters), 2)
    n_load = check_load(getattr(args, "load", 0))
    res: dict = {"load": n_load, "load_average_before": load_average()}
    with cpu_load(n_load):
        if getattr(args, "only", None) != "ig":
            res |= _core_numbers(args, runs, iters)
        res |= {"runs": runs, **ig_numbers(runs)}
        if getattr(args, "compare_threading", False):
            res["threading_configurations"] = compare_threading(runs)
    res["load_average_after"] = load_average()
    return _report(res, args.out)


def _core_numbers(args, runs: int, iters: int) -> dict:
    from shared.data.dataset import default_data_dir, load_dataset
    X = synthetic_corpus()
    docs = _docs(X)
    res: dict = {"runs": runs, "sweeps_per_run": iters, "threads": 1,
                 "corpus": "synthetic 63 objects x 20 modalities x 200 features, 25 bins",
                 "token_update": {
                     "ours": "one collapsed-Gibbs reassignment of one pseudo-feature per sweep "
                             "(the timed sweep also holds block moves, beta, log-likelihood)",
                     "tomotopy": "one token of one HDPModel.train iteration (workers=1)"}}
    res["gibbs_tokens_per_s"], model = _ours_tokens_per_s(X, 200, runs, iters)
    res["gibbs_tokens_per_s_no_block_moves"], _ = _ours_tokens_per_s(X, 200, runs, iters, False)
    res["tomotopy_hdp_tokens_per_s"], tmodel = _tomotopy_tokens_per_s(docs, runs, iters)
    res["tomotopy_hdp_topics"] = int(tmodel.live_k)
    res["n_categories"] = model.n_categories_
    res["gibbs_ratio"] = res["gibbs_tokens_per_s"] / res["tomotopy_hdp_tokens_per_s"]
    obs = {m: X[m][0] for m in X}
    res["recognition_ms"], res["tomotopy_infer_ms"] = _recognition_vs_infer_ms(
        model.params_, obs, tmodel, docs[0], runs)
    res["recognition_ms_100_sweeps"], infer_ms = _recognition_vs_infer_ms(
        model.params_, obs, tmodel, docs[0], runs, n_burnin=20, n_samples=80)
    res["recognition_ratio"] = res["recognition_ms"] / res["tomotopy_infer_ms"]
    res["recognition_ratio_100_sweeps"] = res["recognition_ms_100_sweeps"] / infer_ms
    try:
        ds = load_dataset(args.data or default_data_dir())
        real = {}
        real["gibbs_tokens_per_s"], rmodel = _ours_tokens_per_s(ds.training, WEIGHTS_EXP1,
                                                                runs, 100)
        weights = rmodel.params_.weights
        train = pseudo_features({m: ds.training[m] for m in rmodel.modalities_}, weights)
        test = pseudo_features({m: ds.test[m] for m in rmodel.modalities_}, weights)
        real["tokens"] = int(sum(a.sum() for a in train.values()))
        real["tomotopy_hdp_tokens_per_s"], rt = _tomotopy_tokens_per_s(_docs(train), runs, 100)
        real["tomotopy_hdp_topics"] = int(rt.live_k)
        real["n_categories"] = rmodel.n_categories_
        real["gibbs_ratio"] = real["gibbs_tokens_per_s"] / real["tomotopy_hdp_tokens_per_s"]
        obs = {m: ds.test[m][0] for m in ds.modalities}
        real["recognition_ms"], real["tomotopy_infer_ms"] = _recognition_vs_infer_ms(
            rmodel.params_, obs, rt, _docs(test)[0], runs)
        real["recognition_ratio"] = real["recognition_ms"] / real["tomotopy_infer_ms"]
        res["real_data"] = real
    except (OSError, ValueError) as exc:
        res["real_data"] = f"skipped: {exc}"
    return res


def _report(res: dict, out: str | None) -> int:
    """Print the numbers; also write them to `out` (JSON) when given."""
    text = json.dumps(res, indent=2)
    print(text)
    if out:
        with open(out, "w") as fh:
            fh.write(text + "\n")
    return 0
