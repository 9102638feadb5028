"""The paper's experiment 2 on synthetic data (shared/model/METHOD.md section 6; generator in
shared.data.synthetic): 21 object types, 63 objects, 20 modalities, one test object that
belongs to two categories at once.

Train the MHDP on the training draw, then recognise test objects from one initial modality and
compare greedy, lazy greedy and random orders by the KL to the final state per step, and follow
the two-category object's posterior (paper Fig. 4).

Approximations (19 remaining actions: 19! orders cannot be enumerated):
  - random average: mean over `n_random_orders` uniformly drawn orders per object;
  - best / worst: greedy in hindsight on the true KL to the final state (at each step the action
    whose observed outcome brings the posterior closest to / farthest from the final state);
    a heuristic order, not the optimum over all orders. Costs one recognition per candidate and
    step, so it is run on `n_hindsight_objects` objects only and reported separately.
Objects evaluated: the two-category object plus the first object of each type, up to
`n_eval_objects` (all 63 would take several minutes on two cores).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np
from tqdm import tqdm

from shared.data.synthetic import generate_synthetic
from shared.experiments.evaluation import evaluate_object
from shared.experiments.exp1 import ExperimentError, aggregate
from shared.model.metrics import adjusted_rand_index
from shared.model.mhdp import MHDP
from shared.model.seeds import derive_seed

MHDP_DEFAULTS = {"modality_weights": 50, "n_iter": 60, "n_burnin": 30, "n_chains": 2}


@dataclass(frozen=True)
class SyntheticConfig:
    seed: int = 0
    initial: str = "m01"
    n_eval_objects: int = 22
    n_hindsight_objects: int = 3
    n_random_orders: int = 4
    n_samples: int = 300
    recognition_burnin: int = 30
    mhdp: dict = field(default_factory=dict)       # overrides of MHDP_DEFAULTS
    generator: dict = field(default_factory=dict)  # keyword arguments of generate_synthetic

    def validate(self) -> None:
        for name, low in (("seed", 0), ("n_eval_objects", 1), ("n_hindsight_objects", 0),
                          ("n_random_orders", 1), ("n_samples", 2), ("recognition_burnin", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ExperimentError(f"{name}: an int >= {low}, got {v!r}")


def _type_categories(labels: np.ndarray, types: np.ndarray, n_types: int) -> np.ndarray:
    """Model category of each object type: the most frequent MAP label of its training objects."""
    return np.array([np.bincount(labels[types == t]).argmax() for t in range(n_types)])


def _eval_rows(data, n: int) -> list[int]:
    rows = [data.confusing_object] if data.confusing_object >= 0 else []
    firsts = [int(np.flatnonzero(data.categories == t)[0])
              for t in range(int(data.categories.max()) + 1)]
    rows += [j for j in firsts if j not in rows]
    rest = [j for j in range(len(data.categories)) if j not in rows]
    return (rows + rest)[:n]


def run_synthetic(config: SyntheticConfig | None = None, progress: bool = True) -> dict:
    config = config or SyntheticConfig()
    config.validate()
    t0 = time.perf_counter()
    data = generate_synthetic(seed=config.seed, **config.generator)
    if config.initial not in data.modalities:
        raise ExperimentError(f"initial: {config.initial!r} is not one of {data.modalities}")
    mhdp_kw = {**MHDP_DEFAULTS, "random_state": derive_seed(config.seed, "mhdp") % 2**31,
               **config.mhdp}
    model = MHDP(**mhdp_kw).fit(data.training)
    t_fit = time.perf_counter() - t0
    params = model.params_
    n_types = int(data.categories.max()) + 1
    type_cat = _type_categories(model.labels_, data.categories, n_types)
    rows = _eval_rows(data, config.n_eval_objects)
    hind = set(rows[:config.n_hindsight_objects])
    objects, hindsight = [], []
    for j in tqdm(rows, desc="synthetic objects", disable=not progress, leave=False):
        bags = {m: data.test[m][j] for m in data.modalities}
        o = evaluate_object(params, bags, [config.initial], config.seed, j,
                            n_samples=config.n_samples, n_burnin=config.recognition_burnin,
                            n_random_orders=config.n_random_orders, hindsight=j in hind)
        objects.append(o)
        if j in hind:
            hindsight.append(o)
    results = {"experiment": "synthetic", "modalities": list(data.modalities),
               "initial": [config.initial], "n_objects": len(data.categories),
               "evaluated_objects": [j + 1 for j in rows]}
    agg = aggregate(objects)
    results.update(agg)
    if hindsight:
        h = {k: np.mean([o.kl_per_step[k] for o in hindsight], axis=0).tolist()
             for k in ("greedy", "random_average", "best", "worst")}
        results["kl_per_step"].update(best=h["best"], worst=h["worst"])
        results["hindsight_subset"] = {"objects": [j + 1 for j in rows if j in hind],
                                       "kl_per_step": h}
    pure = np.array([j != data.confusing_object for j in rows])
    final_map = np.array([np.argmax(o.final_posterior) for o in objects])
    ref = model.labels_[rows]
    results.update(
        ari=adjusted_rand_index(data.categories, model.labels_),
        n_categories=int(model.n_categories_),
        n_object_categories=int(model.n_object_categories_),
        test_accuracy_all_modalities=float(np.mean((final_map == ref)[pure])),
        test_accuracy_vs_type=float(np.mean((final_map == type_cat[data.categories[rows]])[pure])))
    if data.confusing_object >= 0:
        i = rows.index(data.confusing_object)
        o = objects[i]
        cats = tuple(int(type_cat[c]) for c in data.confusing_categories)
        results["confusing_object"] = {
            "object": data.confusing_object + 1, "types": list(data.confusing_categories),
            "categories": list(cats), "final_posterior": o.final_posterior.tolist(),
            "final_mass": [float(o.final_posterior[c]) for c in cats],
            "orders": {k: list(o.orders[k]) for k in ("greedy", "random_0") if k in o.orders},
            "posterior_per_step": {k: v.tolist() for k, v in o.posteriors.items()},
            "mass_per_step": {k: v[:, list(cats)].tolist() for k, v in o.posteriors.items()}}
        results["_confusing"] = (o.posteriors, cats, o.orders)
    results.update(
        parameters={"config": asdict(config), "mhdp": model.get_params(),
                    "modality_weights": params.weights.tolist(),
                    "n_features": params.n_features.tolist(), "lam": params.lam,
                    "gamma": model.gamma_,
                    "weights_source": "MHDP_DEFAULTS of this module (50 per modality) unless "
                                      "overridden in config.mhdp",
                    "approximations": "random average over n_random_orders sampled orders; "
                                      "best/worst = greedy in hindsight on the true KL, on "
                                      "n_hindsight_objects objects"},
        seeds={"base": config.seed, "generator": config.seed,
               "mhdp_random_state": mhdp_kw["random_state"]},
        model_id=params.model_id,
        timing_s={"fit": t_fit, "total": time.perf_counter() - t0})
    return results
