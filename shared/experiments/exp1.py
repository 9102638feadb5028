"""The paper's experiment 1 on its real data (shared/model/METHOD.md section 6).

Train the MHDP on training/ (no labels), then for every test/ object: observe the initial
modality (vision in the paper), and compare
  - KL(final || after initial + one action) for the actions of lowest, middle and highest IG
    at the initial belief, and for the initial modality alone (paper Fig. 3 left);
  - KL to the final state per step for greedy, lazy greedy and the hindsight best, worst and
    random-order average over all orders of the remaining actions (paper Fig. 3 right).
The final state is the posterior with every modality of the test object observed.

With `test_from="model"` the test bags are replaced by draws from the trained model
(`replicate_test`): the same experiment where the model is right by construction. Per object,
`first_action_regret` and the posterior predictive p-values of the real bags show where the
real observations depart from what the model expects.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np
from tqdm import tqdm

from shared.data.dataset import load_dataset
from shared.errors import SaguriError
from shared.experiments.evaluation import ObjectResult, evaluate_object
from shared.model.infogain import DEFAULT_TARGET, IG_TARGETS
from shared.model.metrics import adjusted_rand_index
from shared.model.mhdp import MHDP
from shared.model.predictive import draw_observation
from shared.model.recognition import observation_counts, recognize
from shared.model.seeds import derive_seed
from shared.model.weights import WeightSelection, select_modality_weights, split_bags

KL_ONE_KEYS = ("v_only", "ig_min", "ig_mid", "ig_max")
STEP_KEYS = ("greedy", "lazy_greedy", "random_average", "best", "worst")
TEST_SOURCES = ("data", "model")


class ExperimentError(SaguriError, ValueError):
    """Bad experiment settings or data unusable for the experiment."""


@dataclass(frozen=True)
class Exp1Config:
    seed: int = 0
    initial: str = "v"
    n_samples: int = 1000           # K: recognition samples = IG particles
    recognition_burnin: int = 50    # per chain
    recognition_chains: int = 1     # independent recognition chains pooled into the K particles
    mhdp: dict = field(default_factory=dict)  # overrides of MHDP's defaults
    n_features: dict | None = None  # IG observation size N^m per modality (default: the model's)
    weights_source: str | None = None  # how mhdp["modality_weights"] was chosen (for results)
    test_from: str = "data"         # "model": test bags replaced by draws from the trained model
    predictive_draws: int = 1000    # replicates per posterior predictive p-value (0: none)
    ig_target: str = DEFAULT_TARGET  # what the planner's gains are about (IG_TARGETS)

    def validate(self, modalities) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ExperimentError(f"seed: a non-negative int, got {self.seed!r}")
        if self.initial not in modalities:
            raise ExperimentError(f"initial: {self.initial!r} is not a modality of the data "
                                  f"{list(modalities)}")
        if len(modalities) < 2:
            raise ExperimentError("need at least two modalities")
        if self.ig_target not in IG_TARGETS:
            raise ExperimentError(f"ig_target: one of {IG_TARGETS}, got {self.ig_target!r}")
        if self.test_from not in TEST_SOURCES:
            raise ExperimentError(f"test_from: one of {TEST_SOURCES}, got {self.test_from!r}")
        for name in ("n_samples", "recognition_burnin", "recognition_chains",
                     "predictive_draws"):
            v = getattr(self, name)
            low = 0 if name in ("recognition_burnin", "predictive_draws") else 1
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ExperimentError(f"{name}: bad value {v!r}")
        for m, v in (self.n_features or {}).items():
            if m not in modalities:
                raise ExperimentError(f"n_features: {m!r} is not a modality of the data "
                                      f"{list(modalities)}")
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ExperimentError(f"n_features.{m}: an int >= 1, got {v!r}")


def aggregate(objects: list[ObjectResult]) -> dict:
    """Per-policy means over objects and the lazy-vs-greedy comparison."""
    steps = {k: np.mean([o.kl_per_step[k] for o in objects], axis=0).tolist()
             for k in objects[0].kl_per_step if all(k in o.kl_per_step for o in objects)}
    evals = {p: int(sum(o.ig_evaluations[p] for o in objects)) for p in ("greedy", "lazy_greedy")}
    same = [o.orders["greedy"] == o.orders["lazy_greedy"] for o in objects]
    ms = [t for o in objects for t in o.ig_eval_ms]
    return {
        "kl_after_one_action": {k: [o.kl_one_action[k] for o in objects] for k in KL_ONE_KEYS},
        "kl_after_one_action_mean": {k: float(np.mean([o.kl_one_action[k] for o in objects]))
                                     for k in KL_ONE_KEYS},
        "kl_per_step": steps,
        "kl_auc": {k: float(np.trapezoid(v)) for k, v in steps.items()},
        "ig_evaluations": evals,
        "lazy_saving": 1.0 - evals["lazy_greedy"] / evals["greedy"] if evals["greedy"] else 0.0,
        "greedy_equals_lazy": bool(all(same)),
        "greedy_equals_lazy_fraction": float(np.mean(same)),
        "gain_increases": {"increased": int(sum(o.gain_increases[0] for o in objects)),
                           "compared": int(sum(o.gain_increases[1] for o in objects))},
        "ig_eval_ms_median": float(np.median(ms)) if ms else None,
        "hindsight": sorted({o.hindsight for o in objects}),
    }


def per_object_table(objects: list[ObjectResult], modalities) -> list[dict]:
    rows = []
    for j, o in enumerate(objects):
        rows.append({"object": j + 1, "gains": o.gains,
                     "kl_first_action": o.kl_first_action, "predictive_p": o.predictive_p,
                     "orders": {k: list(v) for k, v in o.orders.items()},
                     "final_map": int(np.argmax(o.final_posterior)),
                     "final_posterior": np.round(o.final_posterior, 6).tolist(),
                     "ig_evaluations": o.ig_evaluations})
    return rows


def first_action_regret(objects: list[ObjectResult]) -> dict:
    """Where greedy's first choice loses to the best single action in hindsight: per object,
    KL(final || initial + greedy's m) - min_m KL(final || initial + m), and the predictive
    p-value of the bag greedy chose (small: the observation surprised the model). Also the mean
    KL of each fixed first action (the same m for every object): the best of those is the best
    non-adaptive choice in hindsight, against which greedy's adaptivity is measured."""
    rows = []
    for j, o in enumerate(objects):
        if not o.kl_first_action:
            continue
        g = o.orders["greedy"][0]
        best = min(o.kl_first_action, key=o.kl_first_action.get)
        rows.append({"object": j + 1, "greedy": g, "best": best,
                     "regret": o.kl_first_action[g] - o.kl_first_action[best],
                     "greedy_p": o.predictive_p.get(g)})
    regrets = [r["regret"] for r in rows]
    scored = [o.kl_first_action for o in objects if o.kl_first_action]
    fixed = {m: float(np.mean([kl[m] for kl in scored])) for m in scored[0]} if scored else {}
    return {"mean": float(np.mean(regrets)) if rows else None,
            # the same first action for every object, the best one chosen in hindsight
            "fixed_action_kl": fixed,
            "best_fixed_action": min(fixed, key=fixed.get) if fixed else None,
            "objects": sorted(rows, key=lambda r: -r["regret"])}


def replicate_test(params, test: dict[str, np.ndarray], config: Exp1Config) -> dict:
    """Test bags drawn from the trained model (shared.model.predictive.draw_observation): for
    test object j, one particle of its recognition with every real modality observed, and bags
    of the totals recognition sees. The model is then right by construction, which separates
    what the method does from how well the model fits the real observations."""
    n_obj = next(iter(test.values())).shape[0]
    out = {m: np.zeros_like(test[m]) for m in test}
    for j in range(n_obj):
        counts, _ = observation_counts(params, {m: test[m][j] for m in test})
        full = recognize(params, {m: test[m][j] for m in test}, n_samples=config.n_samples,
                         seed=derive_seed(config.seed, "replicate", j),
                         n_burnin=config.recognition_burnin, n_chains=config.recognition_chains)
        rng = np.random.default_rng(derive_seed(config.seed, "replicate-draw", j))
        bags = draw_observation(full, params, {m: int(c.sum()) for m, c in counts.items()}, rng)
        for m, bag in bags.items():
            out[m][j] = bag
    return out


def run_exp1(data_dir, config: Exp1Config | None = None, progress: bool = True) -> dict:
    """Run experiment 1 and return the results (JSON-ready dict); nothing is written."""
    config = config or Exp1Config()
    t0 = time.perf_counter()
    ds = load_dataset(data_dir)
    config.validate(ds.modalities)
    if ds.test is None:
        raise ExperimentError(f"{data_dir}: experiment 1 needs a test/ directory")
    mhdp_kw = {"random_state": derive_seed(config.seed, "mhdp") % 2**31, **config.mhdp}
    model = MHDP(**mhdp_kw).fit(ds.training)
    t_fit = time.perf_counter() - t0
    params = model.params_
    if config.n_features is not None:
        nf = [config.n_features.get(m, n) for m, n in
              zip(params.modalities, params.n_features, strict=True)]
        params = replace(params, n_features=np.array(nf, dtype=np.int64), model_id="")
    test = ds.test if config.test_from == "data" else replicate_test(params, ds.test, config)
    objects = []
    bar = tqdm(range(ds.n_objects), desc="exp1 objects", disable=not progress, leave=False)
    for j in bar:
        bags = {m: test[m][j] for m in ds.modalities}
        objects.append(evaluate_object(params, bags, [config.initial], config.seed, j,
                                       n_samples=config.n_samples,
                                       n_burnin=config.recognition_burnin,
                                       n_chains=config.recognition_chains,
                                       predictive_draws=config.predictive_draws,
                                       ig_target=config.ig_target))
    final_map = np.array([np.argmax(o.final_posterior) for o in objects])
    results = {
        "experiment": "exp1",
        "data": str(data_dir),
        "modalities": list(ds.modalities),
        "initial": [config.initial],
        "n_objects": ds.n_objects,
        "test_from": config.test_from,
        "ari": (adjusted_rand_index(ds.labels, model.labels_) if ds.labels is not None
                else None),
        "n_categories": int(model.n_categories_),
        "n_object_categories": int(model.n_object_categories_),
        "training_labels": model.labels_.tolist(),
        "test_map_all_modalities": final_map.tolist(),
        "test_accuracy_all_modalities": float(np.mean(final_map == model.labels_)),
        **aggregate(objects),
        "first_action_regret": first_action_regret(objects),
        "per_object": per_object_table(objects, ds.modalities),
        "parameters": {
            "config": asdict(config), "mhdp": model.get_params(),
            "modality_weights": dict(zip(ds.modalities, params.weights.tolist(), strict=True)),
            "n_features": dict(zip(ds.modalities, params.n_features.tolist(), strict=True)),
            "lam": params.lam, "gamma": model.gamma_,
            "weights_source": config.weights_source or (
                "config override (mhdp.modality_weights)" if "modality_weights" in config.mhdp
                else "MHDP default 'auto': every modality rescaled to the smallest median bag "
                     "size over modalities (label-free)"),
        },
        "seeds": {"base": config.seed, "mhdp_random_state": mhdp_kw["random_state"],
                  "derivation": "derive_seed(seed, 'recognize', object, set) / "
                                "derive_seed(seed, 'episode', object)"},
        "model_id": params.model_id,
        "timing_s": {"fit": t_fit, "total": time.perf_counter() - t0},
    }
    results["_objects"] = objects  # for the figures; dropped by the JSON writer
    return results


def select_weights(data_dir, progress: bool = True, **kwargs) -> WeightSelection:
    """Label-free modality weights for the data (shared.model.weights): the MHDP is fitted on
    training/ and scored on the test/ observations as unlabeled held-out bags (labels are never
    read); without test/, on a random half of the training features (split_bags)."""
    ds = load_dataset(data_dir)
    if ds.test is not None:
        return select_modality_weights(ds.training, ds.test, progress=progress, **kwargs)
    fit, held = split_bags(ds.training)
    return select_modality_weights(fit, held, progress=progress, **kwargs)
