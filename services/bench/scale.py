"""`saguri bench scale`: how the costs grow. One sweep per size parameter, each timed as the
median of a few runs, plotted log-log (one PNG per sweep) with the exponent of a least-squares
power law fitted to it (``exponent``; ``exponent_tail`` over the upper half of the sizes, where
the leading term dominates):

- IG time vs particles K (100..20,000; 20 categories, 25 bins, 200 features), uncapped, with
  its parts (the hypothetical draws, O(K V (C + N)), and the O(K^2 V) terms: the default
  category gain's, ``category_terms_ms``, and the particle gain's eq. (3) terms beside them,
  ``eq3_terms_ms``) and the planner's capped estimate (``infogain.MAX_PARTICLES``);
  ``k_squared_dominates_from`` is the smallest K where the default target's terms take longer
  than the draws; ``cap_error`` compares
  the capped estimates (caps 1024, 2048, 4096) with the full one on a recognition posterior of
  K = 10,000 particles: differences in nats and in standard errors, and whether the chosen
  action changes;
- IG time vs categories (5..200) and vs codebook size V (25..1000), at K = 1000;
- a greedy step (IG of every candidate) vs modalities (4..64), at K = 1000;
- Gibbs sweep time vs objects (17..5,000; 4 modalities x 50 features), ours and tomotopy's HDP
  on the same corpus at each size (steady state: ours from the corpus's types, tomotopy after
  10 sweeps), and the throughput ratio (ours / tomotopy, token updates per second);
- recognition time vs bag size (pseudo-features per modality, 25..1600; 4 modalities).
"""

from __future__ import annotations

import json
import math
import statistics
import time
from pathlib import Path

import numpy as np

from services.bench.load import add_load_argument, check_load, cpu_load, load_average
from services.bench.scale_gibbs import gibbs_vs_objects

HELP = "how IG, greedy step, Gibbs and recognition time grow: log-log PNGs + fitted exponents"


def add_arguments(p) -> None:
    p.add_argument("--out-dir", default="out/bench-scale", help="PNGs and scale.json go here")
    p.add_argument("--runs", type=int, default=3, help="runs per point (median)")
    p.add_argument("--out", default=None, help="also write the JSON here")
    add_load_argument(p)


def fit_exponent(x, y) -> float:
    """b of y = a x^b, least squares in log-log."""
    lx, ly = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    return float(np.polyfit(lx, ly, 1)[0])


def _median_ms(fn, runs: int, warm: bool = True) -> float:
    if warm:
        fn(0)  # compile / load, caches
    times: list[float] = []
    # fast calls run more often (up to 15 runs in 0.5 s): a steadier median on a busy host
    while len(times) < runs or (len(times) < 15 and sum(times) < 0.5):
        t = time.perf_counter()
        fn(len(times) + 1)
        times.append(time.perf_counter() - t)
    return 1000 * statistics.median(times)


def _runs_at(x, big, runs) -> int:
    return 1 if big is not None and x >= big else runs


def _sweep(name, xs, fn, runs, x_label, big=None) -> dict:
    """Median ms of fn(x, run) per x; from x >= big (seconds per call) one run, no warm-up
    (the kernels are loaded by the first point)."""
    ys = [_median_ms(lambda i, x=x: fn(x, i), _runs_at(x, big, runs), big is None or x < big)
          for x in xs]
    half = len(xs) // 2
    return {"name": name, "x_label": x_label, "x": list(xs), "ms": ys,
            "exponent": fit_exponent(xs, ys),
            "exponent_tail": fit_exponent(xs[half:], ys[half:])}


def _phi(rng, c, v):
    return np.vstack([rng.dirichlet(np.full(v, 0.3), c), np.full(v, 1 / v)])


def ig_vs_k(runs: int) -> dict:
    from shared.model.ig_kernels import category_entropies, eq3_terms, mixture_counts
    from shared.model.infogain import DEFAULT_TARGET, MAX_PARTICLES, information_gain
    rng = np.random.default_rng(1)
    phi = _phi(rng, 20, 25)
    ks = (100, 200, 500, 1000, 2000, 5000, 10000, 20000)
    parts = {k: rng.dirichlet(np.full(21, 0.3), size=k) for k in ks}
    big = 10000
    out = _sweep("ig_vs_particles", ks, lambda k, i: information_gain(
        parts[k], phi, 200, seed=i, max_particles=0), runs, "particles K", big)
    draw, terms, cat_terms = [], [], []
    for k in ks:  # the kernels alone (all particles distinct: no dedup)
        lp = np.empty((25, k), np.float32)
        draw.append(_median_ms(lambda i, k=k, lp=lp: mixture_counts(parts[k], phi, i, 200, lp),
                               runs))
        c = mixture_counts(parts[k], phi, 0, 200, lp)
        own, res, lm = np.arange(k, dtype=np.int64), np.empty(k), np.zeros(k, np.float32)
        terms.append(_median_ms(lambda i, c=c, lp=lp, own=own, res=res, lm=lm: eq3_terms(
            c, lp, lm, own, math.log(c.shape[0]), res), _runs_at(k, big, runs), k < big))
        rows = parts[k].astype(np.float32)
        w_t = np.ascontiguousarray(rows.T)
        cat_terms.append(_median_ms(lambda i, c=c, lp=lp, rows=rows, w_t=w_t, res=res, lm=lm:
                                    category_entropies(c, lp, lm, rows, w_t, res),
                                    _runs_at(k, big, runs), k < big))
    out["draw_ms"], out["eq3_terms_ms"], out["category_terms_ms"] = draw, terms, cat_terms
    out["draw_exponent"], out["eq3_terms_exponent"] = fit_exponent(ks, draw), fit_exponent(
        ks, terms)
    out["category_terms_exponent"] = fit_exponent(ks, cat_terms)
    out["ig_target"] = DEFAULT_TARGET
    default_terms = cat_terms if DEFAULT_TARGET == "category" else terms
    out["k_squared_dominates_from"] = next(
        (k for k, d, t in zip(ks, draw, default_terms, strict=True) if t > d), None)
    out["max_particles"] = MAX_PARTICLES
    out["capped_ms"] = [_median_ms(lambda i, k=k: information_gain(parts[k], phi, 200, seed=i),
                                   runs) for k in ks]
    out["cap_error"] = cap_error(big)
    return out


def cap_error(k: int, caps=(1024, 2048, 4096), seeds=(0, 1, 2)) -> dict:
    """The capped estimate against the full one on a recognition posterior of K = k particles
    (one 200-feature look at an object of category 0 of the 20-category synthetic model): for
    every cap and seed, the difference and the two standard errors, per candidate modality."""
    from services.bench.ig_timing import synthetic_model
    from shared.model.infogain import information_gains
    from shared.model.recognition import recognize
    params, rng = synthetic_model(n_mod=4, seed=6)
    look = {params.modalities[0]: rng.multinomial(200, params.phi[0][0])}
    belief = recognize(params, look, n_samples=k, seed=0)
    cands = params.modalities[1:]
    rows = []
    for seed in seeds:
        full = information_gains(belief, params, cands, seed, max_particles=0)
        for cap in caps:
            capped = information_gains(belief, params, cands, seed, max_particles=cap)
            rows += [{"cap": cap, "seed": seed, "modality": m, "full": full[m].value,
                      "full_stderr": full[m].stderr, "capped": capped[m].value,
                      "capped_stderr": capped[m].stderr} for m in cands]
    by_cap = {}
    for cap in caps:
        mine = [r for r in rows if r["cap"] == cap]
        by_cap[str(cap)] = {
            "max_abs_difference": max(abs(r["capped"] - r["full"]) for r in mine),
            "max_difference_in_capped_stderrs": max(abs(r["capped"] - r["full"])
                                                    / r["capped_stderr"] for r in mine),
            "same_choice": all(
                max(cands, key=lambda m, s=s: next(r["capped"] for r in mine
                                                   if r["seed"] == s and r["modality"] == m))
                == max(cands, key=lambda m, s=s: next(r["full"] for r in mine
                                                      if r["seed"] == s and r["modality"] == m))
                for s in seeds)}
    return {"K": k, "distinct_particles": int(len(np.unique(belief.particles, axis=0))),
            "by_cap": by_cap, "estimates": rows}


def ig_vs_categories(runs: int) -> dict:
    from shared.model.infogain import information_gain
    rng = np.random.default_rng(2)
    cs = (5, 10, 20, 50, 100, 200)
    data = {c: (rng.dirichlet(np.full(c + 1, 0.3), size=1000), _phi(rng, c, 25)) for c in cs}
    return _sweep("ig_vs_categories", cs, lambda c, i: information_gain(
        data[c][0], data[c][1], 200, seed=i), runs, "categories C (K = 1000)")


def ig_vs_codebook(runs: int) -> dict:
    from shared.model.infogain import information_gain
    rng = np.random.default_rng(3)
    vs = (25, 50, 100, 250, 500, 1000)
    parts = rng.dirichlet(np.full(21, 0.3), size=1000)
    phis = {v: _phi(rng, 20, v) for v in vs}
    return _sweep("ig_vs_codebook", vs, lambda v, i: information_gain(
        parts, phis[v], 200, seed=i), runs, "codebook size V (K = 1000)")


def greedy_vs_modalities(runs: int) -> dict:
    from services.bench.ig_timing import synthetic_model
    from shared.model.infogain import information_gains
    ms = (4, 8, 16, 32, 64)
    models = {m: synthetic_model(n_mod=m, seed=4)[0] for m in ms}
    parts = np.random.default_rng(4).dirichlet(np.full(21, 0.3), size=1000)
    return _sweep("greedy_step_vs_modalities", ms, lambda m, i: information_gains(
        parts, models[m], models[m].modalities, seed=i), runs, "candidate modalities (K = 1000)")


def recognition_vs_bag(runs: int) -> dict:
    from services.bench.ig_timing import synthetic_model
    from shared.model.params import ModelParams
    from shared.model.recognition import recognize
    base, rng = synthetic_model(n_mod=4, seed=5)
    ws = (25, 50, 100, 200, 400, 800, 1600)
    obs = {m: rng.multinomial(200, base.phi[i][0]) for i, m in enumerate(base.modalities)}

    def params(w):
        return ModelParams(base.modalities, base.phi, base.beta, base.lam, np.full(4, float(w)),
                           np.full(4, w))
    ps = {w: params(w) for w in ws}
    return _sweep("recognition_vs_bag_size", ws, lambda w, i: recognize(
        ps[w], obs, n_samples=200, n_burnin=20, seed=i), runs,
        "pseudo-features per bag (4 modalities, 220 sweeps)")


def plot(sweep: dict, path: Path) -> None:
    import matplotlib
    import matplotlib.ticker
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x, y = np.asarray(sweep["x"], float), np.asarray(sweep["ms"], float)
    fig, ax = plt.subplots(figsize=(6.4, 4.6), dpi=110)
    ours = "ours" if "tomotopy_ms" in sweep else "total"
    ax.loglog(x, y, "o-", label=f"{ours} (exponent {sweep['exponent']:.2f})")
    extra = {"draw_ms": "hypothetical draws",
             "category_terms_ms": "category-gain terms (the default)",
             "eq3_terms_ms": "eq. (3) terms (particle gain)",
             "capped_ms": "planner, capped at K = " + str(sweep.get("max_particles")),
             "tomotopy_ms": "tomotopy HDP"}
    for key, label in extra.items():
        if key in sweep:
            ax.loglog(x, sweep[key], "s--", ms=4, label=label)
    a = math.exp(np.polyfit(np.log(x), np.log(y), 1)[1])
    ax.loglog(x, a * x ** sweep["exponent"], ":", color="grey", label="fitted power law")
    ax.set_xlabel(sweep["x_label"])
    ax.set_ylabel("time per call (ms)" if "gibbs" not in sweep["name"] else "ms per sweep")
    ax.set_title(sweep["name"].replace("_", " "))
    plain = matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}")  # 2000, not 2 x 10^3
    ax.set_xticks(x)
    ys = np.concatenate([y] + [np.asarray(sweep[k], float) for k in extra if k in sweep])
    narrow = ys.max() / ys.min() < 10  # less than a decade: label 1..9, not just 1, 2, 5
    subs = tuple(range(1, 10)) if narrow else (1.0, 2.0, 5.0)
    ax.yaxis.set_major_locator(matplotlib.ticker.LogLocator(10, subs=subs))
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_formatter(plain)
        axis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


SWEEPS = (ig_vs_k, ig_vs_categories, ig_vs_codebook, greedy_vs_modalities, gibbs_vs_objects,
          recognition_vs_bag)


def run(args) -> int:
    runs = max(int(args.runs), 1)
    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    n_load = check_load(args.load)
    res: dict = {"runs": runs, "load": n_load, "load_average_before": load_average(),
                 "sweeps": {}}
    t0 = time.perf_counter()
    with cpu_load(n_load):
        for fn in SWEEPS:
            t = time.perf_counter()
            sweep = fn(runs)
            sweep["seconds"] = time.perf_counter() - t
            sweep["png"] = str(out_dir / f"{sweep['name']}.png")
            plot(sweep, Path(sweep["png"]))
            res["sweeps"][sweep["name"]] = sweep
            print(f"{sweep['name']}: exponent {sweep['exponent']:.2f} "
                  f"(tail {sweep['exponent_tail']:.2f}), {sweep['seconds']:.1f} s", flush=True)
    res["seconds"] = time.perf_counter() - t0
    res["load_average_after"] = load_average()
    text = json.dumps(res, indent=2)
    (out_dir / "scale.json").write_text(text + "\n")
    if args.out:
        Path(args.out).write_text(text + "\n")
    print(json.dumps({k: v for k, v in res.items() if k != "sweeps"}))
    return 0
