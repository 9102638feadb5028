"""Multimodal hierarchical Dirichlet process (MHDP) categorisation, scikit-learn style.

Model (METHOD.md section 2): beta ~ GEM(gamma); theta^m_k ~ Dir(alpha^m); pi_j ~ DP(lam, beta);
every feature of every modality of object j draws a category from pi_j and a word from
theta^m_k. All modalities of an object share its category mixture: that is the coupling.

Sampler: the direct-assignment collapsed Gibbs sampler of Teh et al. (2006, section 5.3),
made multimodal. Per feature x of modality m in object j:
    p(k) ∝ (n_jk + lam beta_k) (n^m_kx + alpha^m) / (n^m_k + V^m alpha^m),
    p(new) ∝ lam beta_u / V^m   (beta_u: the mass of all unused categories);
table counts m_jk by Antoniak sampling, then beta ~ Dir(m_.1, ..., m_.K, gamma). Each sweep
adds a block move per (object, category): all of j's features of category k are relabelled at
once (the CRF dish step for the union of j's tables serving k) to k, a live category j does not
use, or a fresh one; this is what lets whole objects change category, so chains mix.
Concentrations: fixed by default (gamma = lam = 1, as in the MHDP papers). With
`resample_concentrations=True` they are resampled after every sweep with Gamma(a, b) priors
(Escobar-West; Teh et al. appendix A); on the paper's 17 objects that drives lam towards 0
(every object a single category), which then splits groups over small training differences
(ARI 0.90-1.0 instead of 1.0), hence the default. Several chains from one seed (8 x 400 sweeps,
100 of burn-in), starting with one category per object and merging through the block moves.
The fitted state: the least-squares estimate of the objects' partition over all chains'
post-burn-in samples (shared.model.partition; an object's category is the one holding most of
its features), and among the samples with that partition the one of highest joint
log-likelihood. `point_estimate="max_loglik"` keeps the sample of highest joint log-likelihood
instead; on the paper's data that varies from seed to seed (ARI 0.83-1.0), because the joint
log-likelihood follows where the objects' stray features sit, not the partition.

Modality weights: each object's bag of modality m is rescaled to w^m integer pseudo-features
(largest-remainder rounding) before sampling, as the authors' model family does (MLDA, Serket),
so no modality swamps the others by sheer feature count. Default ("auto"): every modality gets
the same total, the smallest over modalities of the median bag size; "raw" samples raw counts.
"""

from __future__ import annotations

import inspect
import json
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from shared.model.errors import ModelError
from shared.model.gibbs import Chain, run_chain
from shared.model.params import PARAM_SPEC, ModelParams
from shared.model.partition import canonical, least_squares_partition
from shared.persist import ArraySpec, ModelFileError, load_arrays, save_arrays

KIND = "mhdp"
VERSION = 1
POINT_ESTIMATES = ("least_squares", "max_loglik")


def kept_is_sweep(kept: Chain, n_burnin: int, it: int) -> bool:
    """Whether the state a chain kept (its first post-burn-in sweep of highest joint
    log-likelihood, see run_chain) is the state after sweep `it`, so that replaying the chain
    up to `it` would give the very same state."""
    return n_burnin + int(np.argmax(kept.trace[n_burnin:])) == it


def check_counts(name: str, value, width: int | None = None, ndim: int = 2) -> np.ndarray:
    """Validate a count array (finite, integer-valued, non-negative) and return it as int64."""
    arr = np.asarray(value)
    if arr.ndim != ndim or arr.dtype.kind not in "iuf" or 0 in arr.shape:
        raise ModelError(f"{name}: expected a non-empty {ndim}-D numeric count array, "
                         f"got shape {arr.shape} dtype {arr.dtype}")
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        raise ModelError(f"{name}: contains NaN or infinite values")
    if np.any(arr < 0):
        raise ModelError(f"{name}: negative counts")
    if arr.dtype.kind == "f" and not np.all(arr == np.round(arr)):
        raise ModelError(f"{name}: non-integer counts")
    if width is not None and arr.shape[-1] != width:
        raise ModelError(f"{name}: {arr.shape[-1]} bins, the model has {width}")
    return arr.astype(np.int64)


def rescale_counts(counts: np.ndarray, total: int) -> np.ndarray:
    """Rescale a bag to `total` integer pseudo-counts (largest remainder; ties to the lower
    bin). total <= 0 means raw counts; an empty bag stays empty."""
    counts = np.asarray(counts, dtype=np.int64)
    n = int(counts.sum())
    if total <= 0 or n == 0:
        return counts.copy()
    exact = counts * (total / n)
    out = np.floor(exact).astype(np.int64)
    rest = total - int(out.sum())
    if rest > 0:
        order = np.lexsort((np.arange(counts.size), -(exact - out)))
        out[order[:rest]] += 1
    return out


def _per_modality(name: str, value, modalities, default=None) -> np.ndarray:
    if isinstance(value, Mapping):
        unknown = set(value) - set(modalities)
        if unknown or set(modalities) - set(value):
            raise ModelError(f"{name}: keys {sorted(value)} must be exactly {list(modalities)}")
        vals = [value[m] for m in modalities]
    else:
        vals = [value if value is not None else default] * len(modalities)
    try:
        arr = np.array(vals, dtype=np.float64)
    except (TypeError, ValueError):
        raise ModelError(f"{name}: expected numbers, got {value!r}") from None
    return arr


class MHDP:
    """Multimodal HDP; `fit(X)` with X: {modality: (objects, bins) counts}. An all-zero row
    means the object lacks that modality."""

    def __init__(self, *, modality_weights="auto", alpha=1.0, gamma=1.0, lam=1.0,
                 resample_concentrations=False, gamma_prior=(1.0, 1.0), lam_prior=(1.0, 1.0),
                 n_iter=400, n_burnin=100, n_chains=8, block_moves=True,
                 fold_minor_categories=True, point_estimate="least_squares",
                 random_state=None):
        self.modality_weights = modality_weights
        self.alpha = alpha
        self.gamma = gamma
        self.lam = lam
        self.resample_concentrations = resample_concentrations
        self.gamma_prior = gamma_prior
        self.lam_prior = lam_prior
        self.n_iter = n_iter
        self.n_burnin = n_burnin
        self.n_chains = n_chains
        self.block_moves = block_moves
        self.fold_minor_categories = fold_minor_categories
        self.point_estimate = point_estimate
        self.random_state = random_state

    def get_params(self) -> dict:
        """The constructor's parameters by name, read from its signature (as scikit-learn's)."""
        names = inspect.signature(type(self).__init__).parameters
        return {k: getattr(self, k) for k in names if k != "self"}

    # ---- validation ------------------------------------------------------------------
    def _validate(self, X):
        for name in ("gamma", "lam"):
            v = getattr(self, name)
            if not isinstance(v, int | float) or not np.isfinite(v) or v <= 0:
                raise ModelError(f"{name}: must be a positive number, got {v!r}")
        for name in ("gamma_prior", "lam_prior"):
            v = getattr(self, name)
            if len(v) != 2 or not all(np.isfinite(x) and x > 0 for x in v):
                raise ModelError(f"{name}: expected (shape a > 0, rate b > 0), got {v!r}")
        for name, low in (("n_iter", 1), ("n_burnin", 0), ("n_chains", 1)):
            v = getattr(self, name)
            if not isinstance(v, int | np.integer) or v < low:
                raise ModelError(f"{name}: must be an integer >= {low}, got {v!r}")
        if self.point_estimate not in POINT_ESTIMATES:
            raise ModelError(f"point_estimate: one of {POINT_ESTIMATES}, "
                             f"got {self.point_estimate!r}")
        if self.n_burnin >= self.n_iter:
            raise ModelError(f"n_burnin ({self.n_burnin}) must be < n_iter ({self.n_iter})")
        if self.random_state is not None and (
                not isinstance(self.random_state, int | np.integer) or self.random_state < 0):
            raise ModelError(f"random_state: a non-negative int or None, got {self.random_state!r}")
        if not isinstance(X, Mapping) or not X:
            raise ModelError("X: expected a non-empty mapping modality -> (objects, bins) counts")
        mods = tuple(str(m) for m in X)
        data = {m: check_counts(f"X[{m!r}]", X[m]) for m in mods}
        n_obj = {a.shape[0] for a in data.values()}
        if len(n_obj) != 1:
            raise ModelError(f"X: modalities have different numbers of objects {sorted(n_obj)}")
        totals = np.stack([data[m].sum(axis=1) for m in mods], axis=1)
        empty = np.flatnonzero(totals.sum(axis=1) == 0)
        if empty.size:
            raise ModelError(f"X: object(s) {empty.tolist()} have no features in any modality")
        alpha = _per_modality("alpha", self.alpha, mods)
        if not np.all(np.isfinite(alpha)) or np.any(alpha <= 0):
            raise ModelError(f"alpha: must be positive, got {self.alpha!r}")
        return mods, data, totals, alpha

    def _weights(self, mods, totals) -> tuple[np.ndarray, np.ndarray]:
        """(weights, n_features): pseudo-count totals (0 = raw) and IG observation sizes."""
        medians = np.array([np.median(t[t > 0]) for t in totals.T])
        w = self.modality_weights
        if isinstance(w, str):
            if w == "auto":
                weights = np.full(len(mods), float(np.round(medians.min())))
            elif w == "raw":
                return np.zeros(len(mods)), np.maximum(np.round(medians), 1).astype(np.int64)
            else:
                raise ModelError(f"modality_weights: 'auto', 'raw', a number or a mapping, "
                                 f"got {w!r}")
        else:
            weights = np.round(_per_modality("modality_weights", w, mods))
        if not np.all(np.isfinite(weights)) or np.any(weights < 1):
            raise ModelError(f"modality_weights: totals must be >= 1, got {w!r}")
        return weights, weights.astype(np.int64)

    # ---- fitting ---------------------------------------------------------------------
    def fit(self, X) -> MHDP:
        mods, data, totals, alpha = self._validate(X)
        weights, n_features = self._weights(mods, totals)
        vsz = np.array([data[m].shape[1] for m in mods], dtype=np.int64)
        offsets = np.concatenate([[0], np.cumsum(vsz)])
        word_mod = np.repeat(np.arange(len(mods)), vsz).astype(np.int64)
        n_obj = totals.shape[0]
        tok_w, tok_obj, tok_mod = [], [], []
        for j in range(n_obj):
            for mi, m in enumerate(mods):
                bag = rescale_counts(data[m][j], int(weights[mi]))
                words = np.repeat(np.arange(vsz[mi]), bag) + offsets[mi]
                tok_w.append(words)
                tok_obj.append(np.full(words.size, j))
                tok_mod.append(np.full(words.size, mi))
        tok_w, tok_obj, tok_mod = (np.concatenate(a).astype(np.int64)
                                   for a in (tok_w, tok_obj, tok_mod))
        obj_start = np.searchsorted(tok_obj, np.arange(n_obj + 1)).astype(np.int64)
        prior = np.array([*self.gamma_prior, *self.lam_prior], dtype=np.float64)
        seeds = np.random.SeedSequence(self.random_state).generate_state(self.n_chains)
        slots = [max(2 * n_obj, n_obj + 32)]

        def chain(seed, n_iter, n_burnin, kc):
            while True:
                out = run_chain(int(seed), obj_start, tok_obj, tok_mod, tok_w, word_mod, vsz,
                                alpha, tok_obj.copy(), kc, n_iter, n_burnin,
                                float(self.lam), float(self.gamma),
                                bool(self.resample_concentrations), prior,
                                bool(self.block_moves))
                found = Chain(*out)
                if found.z.size:
                    return found, kc
                kc *= 2

        chains = []
        for seed in seeds:
            found, slots[0] = chain(seed, self.n_iter, self.n_burnin, slots[0])
            chains.append((found, slots[0]))
        self.chain_log_likelihoods_ = np.array([c.log_likelihood for c, _ in chains])
        self.trace_ = np.stack([c.trace for c, _ in chains])
        if self.point_estimate == "max_loglik":
            state = chains[int(np.argmax(self.chain_log_likelihoods_))][0]
        else:
            state = self._least_squares_state(chains, seeds, chain)
        self._set_state(mods, vsz, offsets, alpha, weights, n_features, tok_obj, tok_w, state.z,
                        state.beta_slots, state.beta_u, state.lam, state.gamma, n_obj)
        self.log_likelihood_ = float(state.log_likelihood)
        return self

    def _least_squares_state(self, chains, seeds, chain):
        """The sample whose object partition is the least-squares estimate over all chains'
        post-burn-in samples (shared.model.partition) and, among the samples with that
        partition, of highest joint log-likelihood: the state the chain kept if it is that one,
        else replayed from the chain's seed."""
        b = self.n_burnin
        samples = np.concatenate([c.mains[b:] for c, _ in chains])
        where = [(c, it) for c in range(len(chains)) for it in range(b, self.n_iter)]
        chosen, self.coclustering_ = least_squares_partition(samples)
        target = canonical(samples[chosen])
        same = [i for i in range(samples.shape[0]) if np.array_equal(canonical(samples[i]),
                                                                      target)]
        self.partition_probability_ = len(same) / samples.shape[0]
        c, it = where[max(same, key=lambda i: chains[where[i][0]][0].trace[where[i][1]])]
        kept, kc = chains[c]
        if kept_is_sweep(kept, b, it):
            return kept
        state, _ = chain(seeds[c], it + 1, it, kc)
        return state

    def _set_state(self, mods, vsz, offsets, alpha, weights, n_features, tok_obj, tok_w, z,
                   beta_slots, beta_u, lam, gamma, n_obj):
        slots = np.unique(z)
        n_jk = np.zeros((n_obj, slots.size), np.int64)
        zc = np.searchsorted(slots, z)
        np.add.at(n_jk, (tok_obj, zc), 1)
        # Order categories by the first object they are the main category of, then by size.
        main = np.argmax(n_jk, axis=1)
        first = np.full(slots.size, n_obj + 1.0)
        for j in range(n_obj - 1, -1, -1):
            first[main[j]] = j
        order = np.lexsort((-n_jk.sum(axis=0), first))
        n_jk = n_jk[:, order]
        zc = np.argsort(order)[zc]
        n_kw = np.zeros((slots.size, int(offsets[-1])), np.int64)
        np.add.at(n_kw, (zc, tok_w), 1)
        beta = np.append(beta_slots[slots[order]], beta_u)
        beta /= beta.sum()
        n_main = int(np.sum(first <= n_obj))
        if self.fold_minor_categories and n_main < slots.size:
            # Categories that are no object's main one (a few stray features) would be sharp,
            # data-poor word distributions that capture shifted test observations; fold them
            # into the new-category slot (their weight joins it, their features are dropped).
            beta = np.append(beta[:n_main], beta[n_main:].sum())
            n_jk, n_kw = n_jk[:, :n_main], n_kw[:n_main]
            slots = slots[:n_main]
        phi = []
        for mi in range(len(mods)):
            cnt = n_kw[:, offsets[mi]:offsets[mi + 1]] + alpha[mi]
            rows = cnt / cnt.sum(axis=1, keepdims=True)
            phi.append(np.vstack([rows, np.full((1, vsz[mi]), 1.0 / vsz[mi])]))
        self.modalities_ = tuple(mods)
        self.weights_ = weights
        self.lam_, self.gamma_ = float(lam), float(gamma)
        self.params_ = ModelParams(modalities=self.modalities_, phi=tuple(phi), beta=beta,
                                   lam=self.lam_, weights=weights, n_features=n_features)
        self.n_categories_ = int(n_jk.shape[1])
        self.category_counts_ = n_jk
        post = np.hstack([n_jk, np.zeros((n_obj, 1))]) + self.lam_ * beta
        self.object_posterior_ = post / post.sum(axis=1, keepdims=True)
        self.labels_ = np.argmax(self.object_posterior_[:, :-1], axis=1)
        self.n_object_categories_ = int(np.unique(self.labels_).size)

    # ---- persistence -----------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> Path:
        if not hasattr(self, "params_"):
            raise ModelError("MHDP.save: the model is not fitted")
        arrays = self.params_.arrays()
        arrays.update(category_counts=self.category_counts_, gamma_=np.array(self.gamma_),
                      log_likelihood=np.array(self.log_likelihood_),
                      chain_log_likelihoods=self.chain_log_likelihoods_,
                      config=np.array(json.dumps(self.get_params(), default=_jsonable)))
        return save_arrays(path, KIND, VERSION, arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> MHDP:
        spec = dict(PARAM_SPEC, category_counts=ArraySpec("i", 2), gamma_=ArraySpec("f", 0),
                    log_likelihood=ArraySpec("f", 0), chain_log_likelihoods=ArraySpec("f", 1),
                    config=ArraySpec("U", 0))
        data = load_arrays(path, KIND, VERSION, spec)
        params = ModelParams.from_arrays(data, source=str(path))
        counts = data["category_counts"]
        if counts.shape[1] != params.n_categories or np.any(counts < 0):
            raise ModelFileError(f"{path}: category_counts do not match the parameters")
        try:
            config = json.loads(str(data["config"]))
            for key in ("gamma_prior", "lam_prior"):
                config[key] = tuple(config[key])
            model = cls(**config)
        except (ValueError, TypeError) as exc:
            raise ModelFileError(f"{path}: bad config ({exc})") from exc
        model.modalities_ = params.modalities
        model.params_ = params
        model.weights_ = params.weights
        model.lam_, model.gamma_ = params.lam, float(data["gamma_"])
        model.n_categories_ = params.n_categories
        model.category_counts_ = counts
        post = np.hstack([counts, np.zeros((counts.shape[0], 1))]) + params.lam * params.beta
        model.object_posterior_ = post / post.sum(axis=1, keepdims=True)
        model.labels_ = np.argmax(model.object_posterior_[:, :-1], axis=1)
        model.n_object_categories_ = int(np.unique(model.labels_).size)
        model.log_likelihood_ = float(data["log_likelihood"])
        model.chain_log_likelihoods_ = data["chain_log_likelihoods"]
        return model


def _jsonable(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot store {obj!r} in the model config")
