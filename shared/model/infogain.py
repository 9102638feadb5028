"""Information gain of sensing actions: Monte Carlo estimates in the manner of paper eq. (3).

Model. The recognition state z of the object is represented by K posterior particles; particle
k gives the object's predictive category mixture w_k (a row of ``Belief.particles``). Under
particle k, one feature of modality m is drawn from

    p_k^m(v) = sum_c w_kc phi^m_cv,

and a hypothetical observation X^m is N^m = ``params.n_features[m]`` iid features, i.e.
X^m | k ~ Multinomial(N^m, p_k^m). This is a documented approximation: the features of one
hypothetical bag do not update the object's tables (the exact predictive is a Polya urn).
With the particle uniform over the K particles,

    IG_m = I(k; X^m) ~ (1/K) sum_k [ log P(X^[k] | k) - log (1/K) sum_k' P(X^[k] | k') ],

with one hypothetical observation X^[k] drawn per particle (K joint samples): the gain about
the particle (target "particle"). The default target, "category", is the gain about the
category c of a feature of the object, P(c | k) = w_kc, whose posterior E[w | X] recognition
reports and the KL to the final state scores (METHOD.md section 4):

    IG_m = I(c; X^m) ~ H(mean_k w_k) - (1/K) sum_i H(c | X^[i]),
    P(c | X^[i]) = sum_k' P(X^[i] | k') w_k'c / sum_k' P(X^[i] | k'),

from the same draws and the same log-likelihoods P(X^[i] | k'). Multinomial
coefficients cancel, so log P(X | k') = sum_v x_v log p_k'^m(v): a (K, V) @ (V, K) product fused
with a log-sum-exp over its rows in one numba kernel (``shared.model.ig_kernels``), in float32
(log p floored at 1e-30; the float32 error of an estimate is ~1e-5 nats, far below its Monte
Carlo error). The standard error is std(terms) / sqrt(K) (the terms share the denominator, so
this is the usual approximation). The estimator is consistent and, for
finite K, biased; ``shared.model.exact`` computes the exact value on small cases.

Common random numbers. Features are drawn by inverse CDF from uniforms. For a given seed,
slot i of a joint observation gives particle k the splitmix64 stream seeded by hashing
(``derive_seed(seed, "uniforms", i)``, k); its first N^m uniforms are the features of X^m[k].
The streams are regenerated on each call (cheaper than storing and sorting them), and every
single-modality gain uses slot 0, so all candidate actions of one decision see the same
uniforms (two modalities with identical feature distributions get identical estimates;
near-ties are not decided by noise). In a joint set the modalities take slots 0, 1, ... in the
order given, so they are conditionally independent given k.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from shared.model.cores import kernel_threads
from shared.model.errors import ModelError
from shared.model.ig_kernels import (
    EDGE_COUNT_MAX_BINS,
    category_entropies,
    eq3_terms,
    log_transposed,
    mixture_counts,
)
from shared.model.ig_kernels import mixture as _mixture
from shared.model.seeds import derive_seed

_ROW_TOL = 1e-6
# What an information gain is about (METHOD.md section 4): "category", the category c of a
# feature of the object, whose posterior P(c | X) = E[w | X] is what recognition reports and
# what the KL to the final state scores; or "particle", the particle k itself (paper eq. 3).
IG_TARGETS = ("category", "particle")
DEFAULT_TARGET = "category"


@dataclass(frozen=True)
class GainEstimate:
    value: float
    stderr: float


def check_stochastic(name: str, a, ndim: int = 2) -> np.ndarray:
    """`a` as a float64 array of `ndim` dims, finite, >= 0, rows summing to 1 (ValueError)."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != ndim:
        raise ModelError(f"{name} must be {ndim}-D, got shape {arr.shape}")
    if arr.size == 0:
        raise ModelError(f"{name} is empty (shape {arr.shape})")
    if not np.all(np.isfinite(arr)):
        raise ModelError(f"{name} contains NaN or infinite values")
    if np.any(arr < 0):
        raise ModelError(f"{name} contains negative values")
    sums = arr.sum(axis=-1)
    if np.any(np.abs(sums - 1.0) > _ROW_TOL):
        bad = int(np.argmax(np.abs(sums - 1.0)))
        raise ModelError(f"{name} rows must sum to 1 (row {bad} sums to {sums.flat[bad]!r})")
    # numba compiles the kernels once more for read-only arrays (those decoded from a message
    # are): a copy keeps every call on the kernels compiled ahead (``compile_ahead``)
    return arr if arr.flags.writeable and arr.flags.c_contiguous else np.array(arr, order="C")


def check_n_features(name: str, n) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or int(n) < 1:
        raise ModelError(f"{name} must be an int >= 1, got {n!r}")
    return int(n)


def _check_phi(name: str, phi, n_cat: int) -> np.ndarray:
    phi = check_stochastic(name, phi)
    if phi.shape[0] != n_cat:
        raise ModelError(
            f"{name} has {phi.shape[0]} rows but particles have {n_cat} columns (C+1)")
    return phi


@functools.lru_cache(maxsize=64)  # every candidate of a decision asks for the same one
def _stream_base(seed: int, slot: int) -> int:
    """The seed of slot `slot`'s uniform streams (particle k's stream hashes it with k)."""
    return derive_seed(int(seed), "uniforms", slot)


@functools.lru_cache(maxsize=16)
def _projection(n: int) -> np.ndarray:
    return np.random.default_rng(0x5A6).random(n)


def _distinct_rows(particles: np.ndarray, proj: np.ndarray):
    """(distinct rows, row -> distinct index, multiplicities); keyed by a fixed random
    projection `proj` of the rows (1-D unique is ~10x cheaper than np.unique(axis=0)), then
    verified exactly."""
    _, first, own, mult = np.unique(proj, return_index=True, return_inverse=True,
                                    return_counts=True)
    uniq = particles[first]
    if not np.array_equal(uniq[own], particles):  # a projection collision: exact fallback
        uniq, own, mult = np.unique(particles, axis=0, return_inverse=True, return_counts=True)
    return uniq, own.ravel(), mult


def _distinct(particles: np.ndarray):
    # Recognition particles repeat (integer table counts): the denominator only needs each
    # distinct particle once, weighted by its multiplicity (the same estimate, less work).
    k = particles.shape[0]
    identity = particles, np.arange(k, dtype=np.int64), np.zeros(k, dtype=np.float32)
    proj = particles @ _projection(particles.shape[1])
    # A plain unique first (no inverse, no counts: ~3x cheaper) settles the common all-distinct
    # case; only repeated particles pay for the full one in _distinct_rows.
    if len(np.unique(proj)) > 0.8 * k:  # mostly distinct: not worth it (and needs no check)
        return identity
    uniq, own, mult = _distinct_rows(particles, proj)
    if len(uniq) > 0.8 * k:
        return identity
    return uniq, own.astype(np.int64), np.log(mult).astype(np.float32)


def _draw_work(k: int, n_cols: int, v: int, n: int) -> int:
    """Inner-loop operations of ``mixture_counts``: the mixtures, then the counts (per edge
    for small codebooks, through a guide table for large ones)."""
    return k * (v * n_cols + (v * n if v <= EDGE_COUNT_MAX_BINS else n + 2 * v))


def check_target(target) -> str:
    if target not in IG_TARGETS:
        raise ModelError(f"target must be one of {IG_TARGETS}, got {target!r}")
    return target


def _entropy(p: np.ndarray) -> float:
    p = p[p > 0]
    return float(-(p * np.log(p)).sum())


def _category_rows(uniq: np.ndarray, particles: np.ndarray):
    """What the category gain needs of a particle set, the same for every candidate: the
    distinct rows as float32 (D, C+1) and transposed (C+1, D), and the prior entropy H(c)."""
    w_rows = np.ascontiguousarray(uniq, dtype=np.float32)
    return w_rows, np.ascontiguousarray(w_rows.T), _entropy(particles.mean(axis=0))


def _joint_gain(particles: np.ndarray, phis: Sequence[np.ndarray], ns: Sequence[int],
                seed: int, distinct=None, target: str = DEFAULT_TARGET,
                rows=None) -> GainEstimate:
    """The gain of the joint observation of `phis` (modality i uses uniform slot i): eq. (3)
    for target "particle"; for "category", H(c) - (1/K) sum_i H(c | X^[i]) with the posterior
    after hypothetical observation i the particles reweighted by its likelihood (the same
    draws and log-likelihood rows as eq. 3). `distinct` / `rows`: ``_distinct`` /
    ``_category_rows`` of the particles, when the caller has them."""
    k = particles.shape[0]
    uniq, own, log_mult = _distinct(particles) if distinct is None else distinct
    if len(uniq) == 1:
        return GainEstimate(0.0, 0.0)  # one state: nothing to learn (exactly, not up to rounding)
    counts, logps = [], []
    n_cols = particles.shape[1]
    for slot, (phi, n) in enumerate(zip(phis, ns, strict=True)):
        # all particles distinct: the log table comes with the draw, in the same pass
        v = phi.shape[1]
        lp = np.empty((v, k) if uniq is particles else (0, 0), dtype=np.float32)
        with kernel_threads(_draw_work(k, n_cols, v, n)):
            counts.append(mixture_counts(particles, phi, _stream_base(seed, slot), n, lp))
        if uniq is not particles:
            with kernel_threads(len(uniq) * v * n_cols):
                lp = log_transposed(_mixture(uniq, phi))
        logps.append(lp)
    # log-likelihoods add over modalities: stack the codebooks of a joint observation
    c = counts[0] if len(counts) == 1 else np.hstack(counts)
    lp = logps[0] if len(logps) == 1 else np.vstack(logps)
    terms = np.empty(k)
    if target == "category":
        w_rows, w_t, prior_entropy = _category_rows(uniq, particles) if rows is None else rows
        with kernel_threads(k * lp.shape[1] * (lp.shape[0] + w_rows.shape[1])):
            category_entropies(c, lp, log_mult, w_rows, w_t, terms)
        terms = prior_entropy - terms
    else:
        with kernel_threads(k * lp.shape[0] * lp.shape[1]):
            eq3_terms(c, lp, log_mult, own, math.log(k), terms)
    stderr = float(terms.std(ddof=1) / math.sqrt(k)) if k > 1 else float("inf")
    return GainEstimate(float(terms.mean()), stderr)


def information_gain(particles, phi_m, n_features, seed: int,
                     max_particles: int | None = None,
                     target: str = DEFAULT_TARGET) -> GainEstimate:
    """IG of one modality about `target` (IG_TARGETS). particles (K, C+1), phi_m (C+1, V),
    N^m features; beyond `max_particles` particles on a subsample (``capped``)."""
    check_target(target)
    particles = _particles_of(particles, seed, max_particles)
    phi = _check_phi("phi_m", phi_m, particles.shape[1])
    n = check_n_features("n_features", n_features)
    return _joint_gain(particles, [phi], [n], seed, target=target)


# Above this many particles an estimate uses a seeded uniform subsample of this many. Eq. (3)
# costs O(K D V) (D distinct particles, up to K), the hypothetical draws O(K V (C + N)): the
# K D term dominates from K ~ 1000 (``saguri bench scale``). Capped, the cost stops growing;
# the estimate is eq. (3) at K = MAX_PARTICLES on particles of the same posterior, with the
# standard error of MAX_PARTICLES terms. Measured on a 10,000-particle recognition posterior
# (bench scale, ``cap_error``): within 0.03 nats and 1.5 standard errors of the full estimate,
# the same action chosen.
MAX_PARTICLES = 2048


def _particles_of(belief_or_particles, seed: int = 0, max_particles: int | None = None):
    parts = getattr(belief_or_particles, "particles", belief_or_particles)
    return capped(check_stochastic("particles", parts), seed, max_particles)


def capped(particles: np.ndarray, seed: int, max_particles: int | None = None) -> np.ndarray:
    """`particles` or, beyond `max_particles` (None: MAX_PARTICLES; 0: no cap) rows, the rows
    of a uniform subsample without replacement drawn from `seed` (in their original order,
    the same for every candidate of one decision: common random numbers hold)."""
    cap = MAX_PARTICLES if max_particles is None else max_particles
    if isinstance(cap, bool) or not isinstance(cap, (int, np.integer)) or cap < 0 or cap == 1:
        raise ModelError(f"max_particles must be 0 (no cap) or an int >= 2, got {cap!r}")
    k = particles.shape[0]
    if cap == 0 or k <= cap:
        return particles
    rng = np.random.default_rng(derive_seed(int(seed), "particle-cap"))
    return particles[np.sort(rng.choice(k, int(cap), replace=False))]


def modality_arrays(params, m: str) -> tuple[np.ndarray, int]:
    """(phi^m as float64 (C+1, V^m), N^m) of modality m; an unknown name is refused."""
    mods = tuple(params.modalities)
    if m not in mods:
        raise ModelError(f"unknown modality {m!r}; model has {mods}")
    i = mods.index(m)
    return np.asarray(params.phi[i], dtype=np.float64), int(np.asarray(params.n_features)[i])


def _arrays_for(particles, params, modalities: Iterable[str]):
    phis, ns = [], []
    for m in modalities:
        phi, n = modality_arrays(params, m)
        phis.append(_check_phi(f"phi[{m!r}]", phi, particles.shape[1]))
        ns.append(check_n_features(f"n_features[{m!r}]", n))
    return phis, ns


def information_gains(belief_or_particles, params, candidates: Iterable[str],
                      seed: int, max_particles: int | None = None,
                      target: str = DEFAULT_TARGET) -> dict[str, GainEstimate]:
    """IG_m for every candidate modality, with common random numbers across candidates."""
    check_target(target)
    particles = _particles_of(belief_or_particles, seed, max_particles)
    cands = list(candidates)
    if len(set(cands)) != len(cands):
        raise ModelError(f"candidates contain duplicates: {cands}")
    phis, ns = _arrays_for(particles, params, cands)
    if not cands:
        return {}
    distinct = _distinct(particles)
    rows = _category_rows(distinct[0], particles) if target == "category" else None
    return {m: _joint_gain(particles, [phi], [n], seed, distinct, target, rows)
            for m, phi, n in zip(cands, phis, ns, strict=True)}


def set_information_gain(belief_or_particles, params, modalities: Iterable[str],
                         seed: int, max_particles: int | None = None,
                         target: str = DEFAULT_TARGET) -> GainEstimate:
    """Joint I(z; X^A) for the set A of `modalities` (log-likelihoods add over modalities)."""
    check_target(target)
    particles = _particles_of(belief_or_particles, seed, max_particles)
    mods = list(modalities)
    if len(set(mods)) != len(mods):
        raise ModelError(f"modalities contain duplicates: {mods}")
    if not mods:
        return GainEstimate(0.0, 0.0)
    phis, ns = _arrays_for(particles, params, mods)
    return _joint_gain(particles, phis, ns, seed, target=target)


def remaining_divergence(belief, params, seed: int, observed: Iterable[str] | None = None,
                         max_particles: int | None = None,
                         target: str = DEFAULT_TARGET) -> GainEstimate:
    """I(z; X^{M \\ O} | X^O): the expected KL from the current posterior to the final one
    (all modalities observed). O defaults to ``belief.observed``. 0 when nothing is left."""
    obs = set(belief.observed if observed is None else observed)
    unknown = obs - set(params.modalities)
    if unknown:
        raise ModelError(f"observed contains unknown modalities {sorted(unknown)}")
    rest = [m for m in params.modalities if m not in obs]
    return set_information_gain(belief, params, rest, seed, max_particles, target)


def compile_ahead() -> None:
    """Compile (or load from numba's cache) every kernel an estimate can take, on the array
    types live calls pass: all-distinct and repeated particles, one modality and a joint set,
    small and large codebooks. A service calls it before it declares itself ready, so that
    its first decision costs what the others do."""
    rng = np.random.default_rng(0)
    phis = [rng.dirichlet(np.ones(v), size=3) for v in (4, EDGE_COUNT_MAX_BINS + 1)]
    distinct = rng.dirichlet(np.ones(3), size=6)
    repeated = distinct[[0, 0, 0, 0, 1, 1]]
    for parts in (distinct, repeated):
        for target in IG_TARGETS:
            for phi in phis:
                _joint_gain(parts, [phi], [5], 0, target=target)
            _joint_gain(parts, phis, [5, 5], 0, target=target)
