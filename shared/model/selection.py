"""Choosing sensing actions: greedy (paper Algorithm 1), lazy greedy, hindsight baselines,
cost-aware selection under a time budget, and a stopping rule.

Ties are broken by candidate order (the first of equal gains wins) everywhere, so greedy and
lazy greedy agree whenever the stale bounds hold.

Set functions f take a tuple of modalities in the order they were added and return a float
(e.g. ``set_information_gain`` on the current belief): keeping the order lets an estimator give
the same hypothetical observations to A and to A + m (common random numbers in a marginal gain).
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from shared.model.errors import ModelError
from shared.model.infogain import GainEstimate

SetFunction = Callable[[tuple[str, ...]], float]


def _value(g: GainEstimate | float) -> float:
    return g.value if isinstance(g, GainEstimate) else float(g)


def greedy_choice(gains: Mapping[str, GainEstimate | float]) -> str:
    """argmax_m IG_m (Algorithm 1, one step); the first of equal gains wins."""
    if not gains:
        raise ModelError("gains is empty: no candidate action")
    names = list(gains)
    return max(names, key=lambda m: (_value(gains[m]), -names.index(m)))


@dataclass(frozen=True)
class LazyChoice:
    modality: str
    gains: dict[str, GainEstimate]  # evaluated at this step (fresh), in evaluation order
    n_evaluations: int


class LazyGreedy:
    """Sequential lazy greedy (Minoux 1978) over the steps of one episode.

    Every candidate keeps an upper bound on its gain: +inf before its first evaluation, then
    its last evaluated gain (stale from an earlier step). A step repeatedly takes the candidate
    with the highest key (fresh value if evaluated at this step, else the bound) and evaluates it,
    until the top is fresh: that one is chosen. In a fixed (non-adaptive) setting submodularity
    makes stale gains valid bounds, so the choice equals greedy's. Re-planning after an
    observation is adaptive: a gain can grow for a particular outcome, and estimates are noisy,
    so here the stale bound is a heuristic; ``n_evaluations`` counts what it saves.
    """

    def __init__(self) -> None:
        self.bounds: dict[str, float] = {}
        self.n_evaluations = 0

    def step(self, candidates: Sequence[str],
             evaluate: Callable[[str], GainEstimate]) -> LazyChoice:
        cands = list(candidates)
        if not cands:
            raise ModelError("candidates is empty: no candidate action")
        fresh: dict[str, GainEstimate] = {}

        def key(m: str):
            v = fresh[m].value if m in fresh else self.bounds.get(m, math.inf)
            return (v, -cands.index(m))

        while True:
            top = max(cands, key=key)
            if top in fresh:
                break
            fresh[top] = evaluate(top)
            self.bounds[top] = fresh[top].value
            self.n_evaluations += 1
        self.bounds.pop(top, None)
        return LazyChoice(top, fresh, len(fresh))


@dataclass(frozen=True)
class SetSelection:
    order: tuple[str, ...]
    values: tuple[float, ...]  # f of each prefix
    n_evaluations: int


def greedy_maximize(f: SetFunction, ground: Sequence[str], k: int) -> SetSelection:
    """Non-adaptive greedy: k times add argmax_m f(A + m) - f(A). Within (1 - 1/e) of the best
    k-set for a monotone submodular f (Nemhauser, Wolsey, Fisher 1978)."""
    chosen: list[str] = []
    values: list[float] = []
    base, evals = 0.0, 0
    for _ in range(min(k, len(ground))):
        gains = {}
        for m in ground:
            if m not in chosen:
                gains[m] = f((*chosen, m)) - base
                evals += 1
        m = greedy_choice(gains)
        chosen.append(m)
        base += gains[m]
        values.append(base)
    return SetSelection(tuple(chosen), tuple(values), evals)


def lazy_greedy_maximize(f: SetFunction, ground: Sequence[str], k: int) -> SetSelection:
    """Minoux's lazy greedy (``LazyGreedy``'s steps on a fixed set function): the same choices
    as ``greedy_maximize`` for a submodular f, fewer evaluations."""
    lazy = LazyGreedy()
    chosen: list[str] = []
    values: list[float] = []
    base = 0.0
    for _ in range(min(k, len(ground))):
        def gain(m: str, chosen=tuple(chosen), base=base) -> GainEstimate:
            return GainEstimate(f((*chosen, m)) - base, 0.0)

        c = lazy.step([m for m in ground if m not in chosen], gain)
        chosen.append(c.modality)
        base += c.gains[c.modality].value
        values.append(base)
    return SetSelection(tuple(chosen), tuple(values), lazy.n_evaluations)


@dataclass(frozen=True)
class OrderBaselines:
    best: np.ndarray            # per step: min over orders of KL (best l-set in hindsight)
    worst: np.ndarray           # per step: max over orders
    random_average: np.ndarray  # per step: mean over orders (= expectation of a random order)
    best_order: tuple[str, ...]   # order with the smallest sum of KLs
    worst_order: tuple[str, ...]  # order with the largest sum of KLs
    n_orders: int
    exhaustive: bool


def order_baselines(modalities: Sequence[str],
                    kl_of_order: Callable[[tuple[str, ...]], Sequence[float]],
                    max_orders: int = 5040, seed: int = 0) -> OrderBaselines:
    """The paper's baselines from KL-to-final per step of every action order.

    `kl_of_order(order)` returns the KL after each of the len(order) actions. All orders are
    enumerated when there are at most `max_orders` (7! = 5040); otherwise `max_orders` random
    orders drawn with `seed` stand in (``exhaustive`` False), so best/worst are then bounds from
    a sample and the random average is a Monte Carlo estimate.
    """
    mods = tuple(modalities)
    if not mods:
        raise ModelError("modalities is empty")
    if max_orders < 1:
        raise ModelError(f"max_orders must be >= 1, got {max_orders}")
    exhaustive = math.factorial(len(mods)) <= max_orders
    if exhaustive:
        orders = list(itertools.permutations(mods))
    else:
        rng = np.random.default_rng(seed)
        orders = [tuple(mods[i] for i in rng.permutation(len(mods))) for _ in range(max_orders)]
    kls = np.array([np.asarray(kl_of_order(o), dtype=np.float64) for o in orders])
    if kls.shape != (len(orders), len(mods)) or not np.all(np.isfinite(kls)):
        raise ModelError(f"kl_of_order must return {len(mods)} finite values per order")
    area = kls.sum(axis=1)
    return OrderBaselines(kls.min(axis=0), kls.max(axis=0), kls.mean(axis=0),
                          orders[int(np.argmin(area))], orders[int(np.argmax(area))],
                          len(orders), exhaustive)


@dataclass(frozen=True)
class CostAwarePlan:
    order: tuple[str, ...]
    value: float
    cost: float
    rule: str  # "ratio" (cost-benefit greedy) or "single" (best affordable single action)
    n_evaluations: int


def cost_aware_plan(f: SetFunction, candidates: Sequence[str],
                    durations: Mapping[str, float], budget: float) -> CostAwarePlan:
    """Maximise f(A) subject to sum of durations(A) <= budget (seconds).

    Cost-benefit greedy: add the affordable action with the largest marginal gain per second
    (lazily, CELF: stale ratios are upper bounds); actions that no longer fit are skipped.
    Alone this can be arbitrarily bad, so the plan is the better of it and the best single
    affordable action. For a monotone submodular f that max is within (1 - 1/e)/2 of the
    optimum (Leskovec et al., "Cost-effective outbreak detection in networks", KDD 2007 (CELF);
    Khuller, Moss, Naor 1999 for budgeted maximum coverage, where partial enumeration gives
    1 - 1/e). Zero-gain actions are never added.
    """
    cands = list(candidates)
    if not math.isfinite(budget) or budget < 0:
        raise ModelError(f"budget must be a finite number >= 0, got {budget}")
    for m in cands:
        d = durations.get(m)
        if d is None or not math.isfinite(d) or d <= 0:
            raise ModelError(f"durations[{m!r}] must be a positive number of seconds, got {d}")
    affordable = [m for m in cands if durations[m] <= budget]
    if not affordable:
        return CostAwarePlan((), 0.0, 0.0, "ratio", 0)
    evals = 0
    singles = {}
    for m in affordable:
        singles[m] = f((m,))
        evals += 1
    heap = [(-singles[m] / durations[m], i, m, 0) for i, m in enumerate(affordable)]
    heapq.heapify(heap)
    chosen: list[str] = []
    base, spent, rnd = 0.0, 0.0, 0
    while heap:
        neg, i, m, at = heapq.heappop(heap)
        if spent + durations[m] > budget:
            continue  # never fits again: spending only grows
        if at != rnd:
            gain = f((*chosen, m)) - base
            evals += 1
            heapq.heappush(heap, (-gain / durations[m], i, m, rnd))
            continue
        if -neg <= 0:
            break
        chosen.append(m)
        base += -neg * durations[m]
        spent += durations[m]
        rnd += 1
    best_single = greedy_choice(singles)
    if singles[best_single] > base:
        return CostAwarePlan((best_single,), singles[best_single], durations[best_single],
                             "single", evals)
    return CostAwarePlan(tuple(chosen), base, spent, "ratio", evals)


def should_stop(remaining: GainEstimate | float, threshold: float) -> bool:
    """Stopping rule: the expected remaining divergence to the final recognition state,
    I(z; X^{rest} | X^O), is below `threshold` (nats): further actions are not worth it."""
    if not math.isfinite(threshold) or threshold < 0:
        raise ModelError(f"threshold must be a finite number >= 0, got {threshold}")
    return _value(remaining) < threshold
