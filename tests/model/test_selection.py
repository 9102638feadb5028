"""Action selection: greedy vs lazy greedy, hindsight baselines, cost-aware plan, stopping."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from shared.model.exact import exact_set_function
from shared.model.infogain import GainEstimate
from shared.model.selection import (
    LazyGreedy,
    cost_aware_plan,
    greedy_choice,
    greedy_maximize,
    lazy_greedy_maximize,
    order_baselines,
    should_stop,
)

NAMES = tuple("abcdefgh")


def _exact_f(seed, n_mod=5):
    rng = np.random.default_rng(seed)
    w = rng.dirichlet(np.full(4, 0.5), size=6)
    phis = [rng.dirichlet(np.full(3, 0.5), size=4) for _ in range(n_mod)]
    g = exact_set_function(w, phis, [2] * n_mod)
    names = NAMES[:n_mod]
    return (lambda seq: g({names.index(m) for m in seq})), names


def test_greedy_choice_argmax_and_first_of_ties():
    gains = {"a": GainEstimate(0.2, 0.01), "b": GainEstimate(0.5, 0.01),
             "c": GainEstimate(0.5, 0.01)}
    assert greedy_choice(gains) == "b"
    assert greedy_choice({"x": 1.0, "y": 3.0}) == "y"
    with pytest.raises(ValueError, match="gains is empty"):
        greedy_choice({})


@pytest.mark.parametrize("seed", range(5))
def test_lazy_greedy_makes_greedy_choices_with_fewer_evaluations(seed):
    f, names = _exact_f(seed)
    g = greedy_maximize(f, names, 5)
    lazy = lazy_greedy_maximize(f, names, 5)
    assert lazy.order == g.order
    assert lazy.values == pytest.approx(g.values)
    assert g.n_evaluations == 5 + 4 + 3 + 2 + 1
    assert lazy.n_evaluations < g.n_evaluations


def test_greedy_is_within_1_minus_1_over_e_of_best_set():
    for seed in range(5):
        f, names = _exact_f(seed)
        for k in (1, 2, 3):
            best = max(f(c) for c in itertools.combinations(names, k))
            assert greedy_maximize(f, names, k).values[-1] >= (1 - 1 / math.e) * best - 1e-12


def test_sequential_lazy_greedy_on_fixed_submodular_gains():
    f, names = _exact_f(7, n_mod=6)
    lazy = LazyGreedy()
    chosen: list[str] = []
    greedy_evals = 0
    for _ in range(len(names)):
        cands = [m for m in names if m not in chosen]
        gains = {m: f((*chosen, m)) - f(tuple(chosen)) for m in cands}
        greedy_evals += len(cands)
        step = lazy.step(cands, lambda m, g=gains: GainEstimate(g[m], 0.0))
        assert step.modality == greedy_choice(gains)
        assert step.n_evaluations == len(step.gains)
        chosen.append(step.modality)
    assert lazy.n_evaluations <= greedy_evals


def test_sequential_lazy_greedy_saves_evaluations_on_modular_gains():
    values = {m: float(i) for i, m in enumerate(NAMES)}
    lazy = LazyGreedy()
    cands = list(NAMES)
    counts = []
    while cands:
        step = lazy.step(cands, lambda m: GainEstimate(values[m], 0.0))
        assert step.modality == max(cands, key=values.get)
        counts.append(step.n_evaluations)
        cands.remove(step.modality)
    assert counts == [8, 1, 1, 1, 1, 1, 1, 1]


def test_order_baselines_exhaustive_and_sampled():
    gain = {"a": 0.5, "b": 0.3, "c": 0.1}

    def kl(order):  # KL to final falls by each action's gain
        out, left = [], sum(gain.values())
        for m in order:
            left -= gain[m]
            out.append(left)
        return out

    b = order_baselines(("a", "b", "c"), kl)
    assert b.exhaustive and b.n_orders == 6
    assert b.best_order == ("a", "b", "c") and b.worst_order == ("c", "b", "a")
    assert b.best == pytest.approx([0.4, 0.1, 0.0])
    assert b.worst == pytest.approx([0.8, 0.5, 0.0])
    assert b.random_average == pytest.approx([0.9 - 0.3, 0.9 - 0.6, 0.0])
    assert np.all(b.best <= b.random_average) and np.all(b.random_average <= b.worst)

    gain.update({m: 0.05 for m in "defgh"})
    s = order_baselines(tuple(gain), kl, max_orders=200, seed=1)
    assert not s.exhaustive and s.n_orders == 200
    assert np.all(s.best <= s.random_average + 1e-12)
    with pytest.raises(ValueError, match="finite values"):
        order_baselines(("a", "b"), lambda o: [0.0])


def test_cost_aware_takes_best_single_when_ratio_greedy_is_poor():
    value = {"cheap": 2.0, "big": 10.0}
    f = lambda seq: sum(value[m] for m in seq)  # noqa: E731
    plan = cost_aware_plan(f, ["cheap", "big"], {"cheap": 1.0, "big": 10.0}, budget=10.0)
    assert plan.rule == "single" and plan.order == ("big",) and plan.value == 10.0
    plan = cost_aware_plan(f, ["cheap", "big"], {"cheap": 1.0, "big": 10.0}, budget=11.0)
    assert plan.rule == "ratio" and plan.order == ("cheap", "big") and plan.cost == 11.0
    assert cost_aware_plan(f, ["big"], {"big": 10.0}, budget=5.0).order == ()


def test_cost_aware_guarantee_against_brute_force():
    rng = np.random.default_rng(0)
    worst_ratio = 1.0
    for seed in range(6):
        f, names = _exact_f(seed)
        durations = {m: float(rng.uniform(0.5, 3.0)) for m in names}
        for budget in (1.0, 2.5, 4.0, 6.0):
            plan = cost_aware_plan(f, names, durations, budget)
            assert plan.cost <= budget + 1e-12
            assert plan.value == pytest.approx(f(plan.order))
            best = max(f(c) for r in range(len(names) + 1)
                       for c in itertools.combinations(names, r)
                       if sum(durations[m] for m in c) <= budget)
            if best > 0:
                worst_ratio = min(worst_ratio, plan.value / best)
    assert worst_ratio >= (1 - 1 / math.e) / 2


def test_cost_aware_rejects_bad_inputs():
    f = lambda seq: float(len(seq))  # noqa: E731
    with pytest.raises(ValueError, match="budget"):
        cost_aware_plan(f, ["a"], {"a": 1.0}, budget=-1.0)
    with pytest.raises(ValueError, match=r"durations\['b'\]"):
        cost_aware_plan(f, ["a", "b"], {"a": 1.0}, budget=3.0)
    with pytest.raises(ValueError, match=r"durations\['a'\]"):
        cost_aware_plan(f, ["a"], {"a": 0.0}, budget=3.0)


def test_stopping_rule():
    assert should_stop(GainEstimate(0.01, 0.001), 0.05)
    assert not should_stop(GainEstimate(0.2, 0.001), 0.05)
    assert should_stop(0.0, 0.0) is False
    with pytest.raises(ValueError, match="threshold"):
        should_stop(0.1, -1.0)
