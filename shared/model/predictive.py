"""Posterior predictive draws and checks: the bags the trained model expects given a belief.

Recognition and information gain assume a modality's bag is N features drawn independently from
the word distribution of one category mixture of the belief (a particle): sum_c pi_c phi^m_c.
`draw_observation` draws bags exactly so, which makes a replicate object on which the model is
right by construction. `predictive_pvalue` asks the converse of a real bag: how typical is it of
those draws? The statistic is the log predictive probability of the bag's feature sequence,
log (1/K) sum_k prod_v mix_kv^x_v, on the pseudo-count scale recognition sees (bags rescaled to
the model's totals); small p-values mark observations the model did not expect.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from scipy.special import logsumexp

from shared.model.errors import ModelError
from shared.model.infogain import check_stochastic, modality_arrays


def _mixtures(particles: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """(K, V) word distribution of each particle's category mixture."""
    mix = particles @ phi
    return mix / mix.sum(axis=1, keepdims=True)


def _check_total(name: str, n) -> int:
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise ModelError(f"{name}: a bag total is an int >= 1, got {n!r}")
    return int(n)


def draw_observation(belief, params, totals: Mapping[str, int],
                     rng: np.random.Generator) -> dict[str, np.ndarray]:
    """One replicate object: a particle drawn uniformly from `belief`, then for every modality
    m of `totals` a bag of totals[m] features drawn from that particle's mixture (int64, (V^m,)).
    One particle serves every modality, so the replicate's modalities agree as the model's do."""
    parts = check_stochastic("particles", getattr(belief, "particles", belief))
    k = int(rng.integers(parts.shape[0]))
    out = {}
    for m, n in totals.items():
        phi, _ = modality_arrays(params, m)
        mix = _mixtures(parts[k:k + 1], phi)[0]
        out[m] = rng.multinomial(_check_total(f"totals[{m!r}]", n), mix).astype(np.int64)
    return out


def log_predictive(particles: np.ndarray, phi: np.ndarray, bags: np.ndarray) -> np.ndarray:
    """log (1/K) sum_k prod_v mix_kv^bag_v for each row of `bags` (R, V) -> (R,)."""
    logmix = np.log(_mixtures(particles, phi))
    return logsumexp(np.asarray(bags, dtype=np.float64) @ logmix.T, axis=1) - np.log(
        particles.shape[0])


def predictive_pvalue(belief, params, m: str, bag: np.ndarray, n_draws: int = 1000,
                      seed: int = 0) -> float:
    """Posterior predictive p-value of modality m's `bag` (already on the model's pseudo-count
    scale, see recognition.observation_counts) under `belief`: (1 + #{replicates at most as
    probable}) / (1 + n_draws), with replicates of the bag's total drawn as in
    `draw_observation`. Uniform on [0, 1] when the bag really comes from the model."""
    parts = check_stochastic("particles", getattr(belief, "particles", belief))
    phi, _ = modality_arrays(params, m)
    bag = np.asarray(bag)
    if bag.shape != (phi.shape[1],):
        raise ModelError(f"bag: shape {bag.shape}, expected ({phi.shape[1]},) for {m!r}")
    if isinstance(n_draws, bool) or not isinstance(n_draws, int) or n_draws < 1:
        raise ModelError(f"n_draws: an int >= 1, got {n_draws!r}")
    n = _check_total("bag total", int(bag.sum()))
    rng = np.random.default_rng(seed)
    mix = _mixtures(parts, phi)
    reps = rng.multinomial(n, mix[rng.integers(parts.shape[0], size=n_draws)])
    stats = log_predictive(parts, phi, np.vstack([bag[None, :], reps]))
    return float((1 + np.count_nonzero(stats[1:] <= stats[0])) / (1 + n_draws))
