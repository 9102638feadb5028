"""Label-free choice of the MHDP modality weights (pseudo-count totals, METHOD.md section 2).

Criterion: held-out cross-modal predictive log-likelihood. For weights w the MHDP is fitted on
the training bags (no labels). For every held-out object (a second, unlabeled observation of
the objects, e.g. the test/ split) and every modality m it has, the object is recognised from
its *other* modalities with the model frozen, and the real held-out bag x^m is scored under the
predictive word distribution  p^m = posterior @ phi^m:

    score(w) = mean over (object, m) of  (x^m . log p^m) / sum(x^m)

(mean log-likelihood per feature, so modalities with many features do not dominate the
average). Weights that make one modality swamp the others, or that make the categories too
sharp or too vague, predict the missing modality worse. The in-sample version (scoring the
training bags themselves) always prefers larger weights (overfitting), so held-out bags are
required; `split_bags` makes a held-out part out of the training bags when no second
observation exists.

Search: per-modality coordinate ascent on a log-spaced grid, starting from the MHDP default
("auto") weights; every configuration is fitted with the same seeds (common random numbers),
scored once and cached; a modality moves only on a strict improvement; at most `max_passes`
passes, stopping early after a pass without a change. Then the `refine_top` best
configurations met are scored on `refine_seeds` too, and the best mean over all seeds wins.
Deterministic for given seeds.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from shared.model.errors import ModelError
from shared.model.mhdp import MHDP, check_counts
from shared.model.recognition import recognize
from shared.model.seeds import derive_seed

DEFAULT_GRID = (10, 20, 30, 50, 100, 170, 300)
# One seed is not enough: fit-to-fit noise of the score (~0.02 nats on the paper's data) is as
# large as the differences between neighbouring configurations. The search runs on the mean of
# 3 seeds; the best few configurations it met are then re-scored on 9 more (racing): on the
# paper's data the 3-seed means of the top configurations differ by less than their noise
# (over 10 seeds the standard error of a mean is 0.003-0.009 nats), so the search alone ends
# on whichever configuration had lucky seeds.
DEFAULT_SEEDS = (0, 1, 2)
REFINE_TOP = 4
REFINE_SEEDS = tuple(range(3, 12))
# MHDP settings used while scoring candidates (cheaper than the defaults: 2 chains x 100 sweeps);
# the final model is fitted with the caller's own settings.
SELECTION_MHDP = {"n_iter": 100, "n_burnin": 50, "n_chains": 2}
CRITERION = "held-out cross-modal predictive log-likelihood per feature (labels unused)"


class WeightSelectionError(ModelError):
    """Unusable input for the modality-weight selection."""


@dataclass(frozen=True)
class WeightSelection:
    weights: dict[str, int]          # the chosen pseudo-count total per modality
    score: float                     # its mean score over seeds
    table: list[dict] = field(default_factory=list)  # every evaluated config, in order
    start: dict[str, int] = field(default_factory=dict)
    n_passes: int = 0
    settings: dict = field(default_factory=dict)
    refined: list[dict] = field(default_factory=list)  # the re-scored finalists, best first

    def to_json(self) -> dict:
        return {"criterion": CRITERION, "weights": dict(self.weights), "score": self.score,
                "start": dict(self.start), "n_passes": self.n_passes,
                "settings": dict(self.settings), "refined": list(self.refined),
                "table": list(self.table)}


def _check_bags(name: str, X, modalities=None) -> dict[str, np.ndarray]:
    if not isinstance(X, Mapping) or not X:
        raise WeightSelectionError(f"{name}: expected a non-empty mapping modality -> counts")
    if modalities is not None and list(X) != list(modalities):
        raise WeightSelectionError(f"{name}: modalities {list(X)} differ from the training "
                                   f"modalities {list(modalities)}")
    try:
        data = {str(m): check_counts(f"{name}[{m!r}]", X[m]) for m in X}
    except ValueError as exc:
        raise WeightSelectionError(str(exc)) from None
    if len({a.shape[0] for a in data.values()}) != 1:
        raise WeightSelectionError(f"{name}: modalities have different numbers of objects")
    return data


def _check_ints(name: str, values, low: int) -> tuple[int, ...]:
    try:
        vals = tuple(values)
    except TypeError:
        raise WeightSelectionError(f"{name}: expected a sequence of integers, "
                                   f"got {values!r}") from None
    if not vals or any(isinstance(v, bool) or not isinstance(v, int | np.integer) or v < low
                       for v in vals):
        raise WeightSelectionError(f"{name}: expected a non-empty sequence of integers "
                                   f">= {low}, got {values!r}")
    if len(set(vals)) != len(vals):
        raise WeightSelectionError(f"{name}: duplicate values in {values!r}")
    return tuple(int(v) for v in vals)


def auto_weights(training: Mapping[str, np.ndarray]) -> dict[str, int]:
    """The MHDP default ("auto"): every modality at the smallest median non-empty bag size."""
    medians = [np.median(s[s > 0]) for s in (np.asarray(a).sum(axis=1) for a in
                                             training.values())]
    total = int(np.round(min(medians)))
    return {m: total for m in training}


def split_bags(X: Mapping[str, np.ndarray], fraction: float = 0.5, seed: int = 0
               ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Split every bag's features at random into (fit part, held-out part), the held-out part
    holding about `fraction` of them (binomial thinning): a held-out observation of the same
    objects for when no second observation exists."""
    data = _check_bags("X", X)
    if not 0.0 < fraction < 1.0:
        raise WeightSelectionError(f"fraction: must be in (0, 1), got {fraction!r}")
    rng = np.random.default_rng(derive_seed(seed, "split_bags"))
    held = {m: rng.binomial(a, fraction) for m, a in data.items()}
    fit = {m: data[m] - held[m] for m in data}
    return fit, held


def crossmodal_score(params, heldout: Mapping[str, np.ndarray], n_samples: int = 200,
                     seed: int = 0) -> float:
    """Mean over held-out (object, modality) of the per-feature log-likelihood of the bag
    under the prediction from the object's other modalities. Terms whose bag is empty or whose
    other modalities are all empty are skipped."""
    terms = []
    n_obj = next(iter(heldout.values())).shape[0]
    for j in range(n_obj):
        for mi, m in enumerate(params.modalities):
            x = heldout[m][j]
            rest = {o: heldout[o][j] for o in params.modalities if o != m and heldout[o][j].any()}
            if not x.any() or not rest:
                continue
            belief = recognize(params, rest, n_samples=n_samples,
                               seed=derive_seed(seed, "crossmodal", j, m) % 2**31)
            pred = belief.posterior @ params.phi[mi]
            terms.append(float(x @ np.log(pred)) / float(x.sum()))
    if not terms:
        raise WeightSelectionError("heldout: no object has a non-empty bag in two modalities")
    return float(np.mean(terms))


def select_modality_weights(training: Mapping[str, np.ndarray],
                            heldout: Mapping[str, np.ndarray],
                            grid: Sequence[int] = DEFAULT_GRID,
                            seeds: Sequence[int] = DEFAULT_SEEDS, n_samples: int = 200,
                            progress: bool = True,
                            mhdp_params: Mapping | None = None, max_passes: int = 2,
                            refine_top: int = REFINE_TOP,
                            refine_seeds: Sequence[int] = REFINE_SEEDS) -> WeightSelection:
    """Choose per-modality weights maximising the held-out cross-modal predictive likelihood.

    training, heldout: {modality: (objects, bins) counts} with the same modalities and widths
    (heldout may hold other objects, or the same objects observed again; `split_bags` makes
    one from the training bags). heldout is required: in-sample scores favour ever larger
    weights. grid: candidate totals (the start weights are added per modality). seeds: MHDP
    fit / recognition seeds, the score is their mean. mhdp_params: MHDP settings while scoring
    (default SELECTION_MHDP; `modality_weights` and `random_state` are set here). refine_top,
    refine_seeds: how many of the best configurations met are re-scored, on which further
    seeds (disjoint from `seeds`; refine_top = 0 keeps the search's own best).
    """
    train = _check_bags("training", training)
    held = _check_bags("heldout", heldout, modalities=list(train))
    mods = list(train)
    if len(mods) < 2:
        raise WeightSelectionError("training: the cross-modal criterion needs >= 2 modalities")
    for m in mods:
        if held[m].shape[1] != train[m].shape[1]:
            raise WeightSelectionError(f"heldout[{m!r}]: {held[m].shape[1]} bins, training "
                                       f"has {train[m].shape[1]}")
    grid = tuple(sorted(_check_ints("grid", grid, 1)))
    seeds = _check_ints("seeds", seeds, 0)
    if isinstance(n_samples, bool) or not isinstance(n_samples, int | np.integer) \
            or n_samples < 1:
        raise WeightSelectionError(f"n_samples: an integer >= 1, got {n_samples!r}")
    if isinstance(max_passes, bool) or not isinstance(max_passes, int) or max_passes < 1:
        raise WeightSelectionError(f"max_passes: an integer >= 1, got {max_passes!r}")
    if isinstance(refine_top, bool) or not isinstance(refine_top, int) or refine_top < 0:
        raise WeightSelectionError(f"refine_top: an integer >= 0, got {refine_top!r}")
    refine_seeds = _check_ints("refine_seeds", refine_seeds, 0) if refine_top else ()
    if set(refine_seeds) & set(seeds):
        raise WeightSelectionError(f"refine_seeds: must differ from seeds {list(seeds)}, "
                                   f"got {list(refine_seeds)}")
    fit_kw = dict(SELECTION_MHDP if mhdp_params is None else mhdp_params)
    for key in ("modality_weights", "random_state"):
        if key in fit_kw:
            raise WeightSelectionError(f"mhdp_params: {key!r} is set by the selection")

    cache: dict[tuple[int, ...], float] = {}
    table: list[dict] = []
    bar = tqdm(desc="weight selection", unit="config", disable=not progress, leave=False)

    def seed_score(w: tuple[int, ...], s: int) -> float:
        model = MHDP(modality_weights=dict(zip(mods, w, strict=True)),
                     random_state=derive_seed(s, "weights-fit") % 2**31, **fit_kw).fit(train)
        return crossmodal_score(model.params_, held, n_samples=n_samples, seed=s)

    def score(w: tuple[int, ...]) -> float:
        if w not in cache:
            weights = dict(zip(mods, w, strict=True))
            per_seed = [seed_score(w, s) for s in seeds]
            cache[w] = float(np.mean(per_seed))
            table.append({"weights": weights, "score": cache[w], "seed_scores": per_seed})
            bar.update(1)
            bar.set_postfix(best=f"{max(cache.values()):.4f}")
        return cache[w]

    start = auto_weights(train)
    current = tuple(start[m] for m in mods)
    best = score(current)
    n_passes = 0
    try:
        for _ in range(max_passes):
            n_passes += 1
            changed = False
            for i in range(len(mods)):
                chosen = current
                for value in sorted(set(grid) | {current[i]}):
                    cand = current[:i] + (value,) + current[i + 1:]
                    s = score(cand)
                    if s > best:
                        best, chosen = s, cand
                if chosen != current:
                    current, changed = chosen, True
            if not changed:
                break
        refined = []
        finalists = sorted(cache, key=lambda w: -cache[w])[:refine_top]
        for w in finalists:
            first = next(r["seed_scores"] for r in table if r["weights"] == dict(
                zip(mods, w, strict=True)))
            per_seed = first + [seed_score(w, s) for s in refine_seeds]
            bar.update(1)
            refined.append({"weights": dict(zip(mods, w, strict=True)),
                            "score": float(np.mean(per_seed)),
                            "standard_error": float(np.std(per_seed, ddof=1)
                                                    / np.sqrt(len(per_seed))),
                            "seed_scores": per_seed})
        refined.sort(key=lambda r: -r["score"])  # stable: ties keep the search's order
        if refined:
            current = tuple(refined[0]["weights"][m] for m in mods)
            best = refined[0]["score"]
    finally:
        bar.close()
    return WeightSelection(
        weights=dict(zip(mods, current, strict=True)), score=best, table=table,
        start=start, n_passes=n_passes,
        settings={"grid": list(grid), "seeds": list(seeds), "n_samples": int(n_samples),
                  "mhdp": fit_kw, "max_passes": max_passes, "refine_top": refine_top,
                  "refine_seeds": list(refine_seeds)},
        refined=refined)
