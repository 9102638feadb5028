"""Per-object evaluation of action-selection policies against the final recognition state.

For one test object, every recognition result depends only on the SET of observed modalities:
`SubsetRecognizer` memoises `recognize` by that set, with a seed derived from (seed, object,
set). Greedy, lazy greedy, the random orders and the hindsight baselines therefore all see the
same posterior for the same observed set, and the final state (every modality observed) is one
fixed posterior, so KL(final || after all actions) is exactly 0 for every policy. Differences
between policies are then differences of choices, not of recognition noise.

KL per step: index s = after s actions beyond the initial modalities (s = 0: initial only).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from shared.model.episode import run_episode
from shared.model.infogain import DEFAULT_TARGET, information_gains
from shared.model.metrics import kl_divergence
from shared.model.predictive import predictive_pvalue
from shared.model.recognition import observation_counts, recognize
from shared.model.seeds import derive_seed
from shared.model.selection import order_baselines

EXHAUSTIVE_MAX_ORDERS = 5040  # 7!: above this, hindsight baselines use the greedy approximation


class SubsetRecognizer:
    """`recognize` memoised by the observed set; usable as run_episode's `recognize`."""

    def __init__(self, params, bags: Mapping[str, np.ndarray], seed: int, n_samples: int,
                 n_burnin: int, label: int | str = 0, n_chains: int = 1):
        self.params = params
        self.bags = dict(bags)
        self.seed = int(seed)
        self.label = label
        self.n_samples = int(n_samples)
        self.n_burnin = int(n_burnin)
        self.n_chains = int(n_chains)
        self.cache: dict[tuple[str, ...], object] = {}
        self._final = None

    def key(self, modalities) -> tuple[str, ...]:
        mods = set(modalities)
        return tuple(m for m in self.params.modalities if m in mods)

    def belief(self, modalities):
        key = self.key(modalities)
        if key not in self.cache:
            s = derive_seed(self.seed, "recognize", self.label, "+".join(key))
            self.cache[key] = recognize(self.params, {m: self.bags[m] for m in key},
                                        n_samples=self.n_samples, seed=s,
                                        n_burnin=self.n_burnin, n_chains=self.n_chains)
        return self.cache[key]

    def __call__(self, params, observation, n_samples=None, seed=None, **_):
        return self.belief(observation)

    @property
    def final(self):
        if self._final is None:
            self._final = self.belief(self.params.modalities)
        return self._final

    def kl(self, modalities) -> float:
        return kl_divergence(self.final.posterior, self.belief(modalities).posterior)

    def kl_path(self, initial: Sequence[str], order: Sequence[str]) -> np.ndarray:
        """KL to final after the initial set and after each prefix of `order`."""
        seen = list(initial)
        out = [self.kl(seen)]
        for m in order:
            seen.append(m)
            out.append(self.kl(seen))
        return np.array(out)


@dataclass
class ObjectResult:
    final_posterior: np.ndarray
    initial_posterior: np.ndarray
    gains: dict[str, float]                 # IG of each candidate at the initial belief
    kl_one_action: dict[str, float]         # v_only, ig_min, ig_mid, ig_max
    kl_per_step: dict[str, np.ndarray]      # policy -> (n_steps + 1,)
    orders: dict[str, tuple[str, ...]]      # greedy, lazy_greedy, best, worst, random_0, ...
    ig_evaluations: dict[str, int]          # greedy, lazy_greedy
    ig_eval_ms: list[float]
    posteriors: dict[str, np.ndarray] = field(default_factory=dict)  # greedy/random: (S+1, C+1)
    hindsight: str = "exhaustive"
    n_recognitions: int = 0
    gain_increases: tuple[int, int] = (0, 0)  # greedy: (gains above the last step's, compared)
    # KL(final || initial + m) per candidate m; exhaustive mode only (all sets recognised there)
    kl_first_action: dict[str, float] = field(default_factory=dict)
    predictive_p: dict[str, float] = field(default_factory=dict)  # of bag m at the initial belief


def gain_increases(trace) -> tuple[int, int]:
    """(how many, of how many) candidate gains of a greedy trace exceed the same candidate's
    gain at the step before: the cases where a lazy greedy's stale bound is not a bound (after
    a real observation a gain can grow; in expectation it cannot)."""
    up = n = 0
    for prev, cur in itertools.pairwise(trace.steps):
        for m, est in cur.gains.items():
            n += 1
            up += est.value > prev.gains[m].value
    return up, n


def _hindsight_greedy(rec: SubsetRecognizer, initial, remaining, sign: float):
    """Order built by choosing, at each step, the action whose observation makes the KL to the
    final state smallest (sign=+1, "best") or largest (sign=-1, "worst"), in hindsight."""
    seen, left, order = list(initial), list(remaining), []
    while left:
        kls = [sign * rec.kl([*seen, m]) for m in left]
        m = left[int(np.argmin(kls))]
        order.append(m)
        seen.append(m)
        left.remove(m)
    return tuple(order)


def _timed_gains(belief, params, candidates, seed,
                 target: str = DEFAULT_TARGET) -> tuple[dict[str, float], list[float]]:
    """IG of each candidate, one evaluation at a time (timed), same seed as greedy's step 1."""
    out, ms = {}, []
    for m in candidates:
        t0 = time.perf_counter()
        out[m] = information_gains(belief, params, [m], seed, target=target)[m].value
        ms.append(1e3 * (time.perf_counter() - t0))
    return out, ms


def predictive_checks(params, belief, bags: Mapping[str, np.ndarray], candidates, seed: int,
                      label: int | str, n_draws: int) -> dict[str, float]:
    """Posterior predictive p-value of each candidate's real bag at `belief` (how expected the
    observation was; shared.model.predictive). Empty bags are left out."""
    counts, _ = observation_counts(params, {m: bags[m] for m in candidates})
    return {m: predictive_pvalue(belief, params, m, counts[m], n_draws,
                                 derive_seed(seed, "predictive", label, m))
            for m in candidates if m in counts}


def evaluate_object(params, bags: Mapping[str, np.ndarray], initial: Sequence[str], seed: int,
                    label: int | str, n_samples: int = 1000, n_burnin: int = 50,
                    n_random_orders: int = 0, hindsight: bool = True,
                    n_chains: int = 1, predictive_draws: int = 0,
                    ig_target: str = DEFAULT_TARGET) -> ObjectResult:
    """Run greedy and lazy greedy from `initial`, and the hindsight/random baselines.

    With at most 7 remaining actions all orders are enumerated (the paper's best, worst and
    average); otherwise best/worst are greedy-in-hindsight orders on the true KL to the final
    state (`hindsight`, documented approximation) and the random average is over
    `n_random_orders` uniformly drawn orders. `predictive_draws` > 0 adds the posterior
    predictive p-value of every candidate's bag at the initial belief (`predictive_checks`).
    `ig_target`: what greedy's gains are about (``shared.model.infogain.IG_TARGETS``).
    """
    initial = tuple(initial)
    rec = SubsetRecognizer(params, bags, seed, n_samples, n_burnin, label, n_chains)
    remaining = [m for m in params.modalities if m not in initial]
    ep_seed = derive_seed(seed, "episode", label)
    kw = dict(seed=ep_seed, n_samples=n_samples, recognize=rec, track_remaining=False,
              ig_target=ig_target)
    traces = {p: run_episode(params, lambda m: bags[m], initial, policy=p, **kw)
              for p in ("greedy", "lazy_greedy")}
    kl_steps = {p: rec.kl_path(initial, t.order) for p, t in traces.items()}
    orders = {p: t.order for p, t in traces.items()}

    start = rec.belief(initial)
    gains, ms = _timed_gains(start, params, remaining, derive_seed(ep_seed, 1, "gains"),
                             ig_target)
    ranked = sorted(remaining, key=lambda m: (gains[m], -remaining.index(m)))
    one = {"v_only": rec.kl(initial), "ig_min": rec.kl([*initial, ranked[0]]),
           "ig_mid": rec.kl([*initial, ranked[len(ranked) // 2]]),
           "ig_max": rec.kl([*initial, ranked[-1]])}

    if math.factorial(len(remaining)) <= EXHAUSTIVE_MAX_ORDERS:
        base = order_baselines(remaining, lambda o: rec.kl_path(initial, o)[1:])
        z = np.array([one["v_only"]])
        kl_steps.update(best=np.concatenate([z, base.best]), worst=np.concatenate([z, base.worst]),
                        random_average=np.concatenate([z, base.random_average]))
        orders.update(best=base.best_order, worst=base.worst_order)
        mode = "exhaustive"
    else:
        rng = np.random.default_rng(derive_seed(seed, "random-orders", label))
        paths = []
        for r in range(n_random_orders):
            order = tuple(remaining[i] for i in rng.permutation(len(remaining)))
            orders[f"random_{r}"] = order
            paths.append(rec.kl_path(initial, order))
        if paths:
            kl_steps["random_average"] = np.mean(paths, axis=0)
        mode = "random_sample"
        if hindsight:
            for name, sign in (("best", 1.0), ("worst", -1.0)):
                orders[name] = _hindsight_greedy(rec, initial, remaining, sign)
                kl_steps[name] = rec.kl_path(initial, orders[name])
            mode = "hindsight_greedy"
    first = {m: rec.kl([*initial, m]) for m in remaining} if mode == "exhaustive" else {}
    checks = (predictive_checks(params, start, bags, remaining, seed, label, predictive_draws)
              if predictive_draws else {})
    posteriors = {name: np.stack([rec.belief([*initial, *o[:s]]).posterior
                                  for s in range(len(o) + 1)])
                  for name, o in orders.items() if name in ("greedy", "random_0")}
    return ObjectResult(
        final_posterior=rec.final.posterior, initial_posterior=start.posterior, gains=gains,
        kl_one_action=one, kl_per_step=kl_steps, orders=orders,
        ig_evaluations={p: t.n_ig_evaluations for p, t in traces.items()}, ig_eval_ms=ms,
        posteriors=posteriors, hindsight=mode, n_recognitions=len(rec.cache),
        gain_increases=gain_increases(traces["greedy"]),
        kl_first_action=first, predictive_p=checks)
