"""Recognising a new object from the modalities observed so far (METHOD.md section 3).

The trained model is frozen: phi (C categories + the new-category row) and beta are fixed.
The object is a new restaurant holding only its observed features, each modality's bag
rescaled to the model's pseudo-count total like in training. With the global weights fixed,
the object's category proportions are pi ~ Dir(lam beta) over the C+1 atoms, and the sampler
alternates
  1. z | pi: every feature independently, p(k) ∝ pi_k phi^m_k(x);
  2. a block move with pi integrated out: all features of category k move at once to k or
     to a category the object does not use, p ∝ Γ(lam β + n_b)/Γ(lam β) Π phi (mixing
     between single-category explanations of the whole object). Each block is one Gibbs
     update of its label; the blocks are visited once per sweep in a uniformly random
     order. The order must not depend on the labels: the moves change the labels, and a
     label-ordered scan biases the posterior towards low-index categories;
  3. pi | z ~ Dir(lam beta + n).
Each kept sample contributes the Rao-Blackwellised particle w = (n + lam beta)/(n + lam) (the
predictive category mixture); the posterior is their mean (over one chain, or the pooled
particles of several). An empty observation gives the prior
(every particle = beta). All-zero bags count as not observed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from shared.model.errors import ModelError
from shared.model.fastrng import new_state, step, uniform
from shared.model.jit import njit
from shared.model.params import Belief, ModelParams


@njit(cache=True)
def _dirichlet(shape: np.ndarray, out: np.ndarray) -> None:
    total = 0.0
    for k in range(shape.size):
        out[k] = np.random.gamma(shape[k], 1.0)
        total += out[k]
    if total <= 0.0:  # every shape tiny: fall back to the mean
        total = shape.sum()
        out[:] = shape
    for k in range(shape.size):
        out[k] /= total


@njit(cache=True)
def _block_weights(k, nb, c, nk, lb, lg_lb, lg_tab, logphi_t, nzw, ll, cand, lp, cum):
    """Candidates of block k (k, or a category the object does not use) and the cumulative
    sum of their weights Γ(lb + nb)/Γ(lb) Π phi^c / max. Returns their number."""
    n_cat, n_words = c.shape
    n_nz = 0
    for u in range(n_words):
        if c[k, u] > 0:
            nzw[n_nz] = u
            n_nz += 1
    for kk in range(n_cat):
        if kk == k or (nk[kk] == 0 and lb[kk] > 0):
            if nb < lg_tab.shape[1]:
                if np.isnan(lg_tab[kk, nb]):
                    lg_tab[kk, nb] = math.lgamma(lb[kk] + nb) - lg_lb[kk]
                ll[kk] = lg_tab[kk, nb]
            else:
                ll[kk] = math.lgamma(lb[kk] + nb) - lg_lb[kk]
        else:
            ll[kk] = 0.0
    for i in range(n_nz):
        u = nzw[i]
        cu = c[k, u]
        for kk in range(n_cat):
            ll[kk] += cu * logphi_t[u, kk]
    nc = 0
    for kk in range(n_cat):
        if kk == k or (nk[kk] == 0 and lb[kk] > 0):
            cand[nc] = kk
            lp[nc] = ll[kk]
            nc += 1
    mx = lp[:nc].max()
    acc = 0.0
    for i in range(nc):
        acc += math.exp(lp[i] - mx)
        cum[i] = acc
    return nc


@njit(cache=True)
def recognize_kernel(seed, counts, logphi, lam, beta, n_burnin, n_samples, thin, use_blocks):
    """counts: (U,) pseudo-counts of the object's distinct words; logphi: (C+1, U).

    Costs per sweep: the (C+1)-term cumulative sums of the distinct words (vectorised over
    words), one uniform per feature (one landing in the category of largest pi, the common case,
    is counted without a search), and per used category a (C+1)-wide update per distinct word
    of its block. Counts are kept per category row (`c[k, u]`); only rows in use are cleared.
    The random streams and every value are those of the plain per-feature loop."""
    np.random.seed(seed)
    rs = new_state(seed)
    n_cat, n_words = logphi.shape
    lb = lam * beta
    n = counts.sum()
    phi = np.exp(logphi)
    logphi_t = np.ascontiguousarray(logphi.T)
    lg_lb = np.empty(n_cat)
    lp = np.empty(n_cat)
    for k in range(n_cat):
        lg_lb[k] = math.lgamma(lb[k]) if lb[k] > 0 else np.inf
        lp[k] = math.log(beta[k]) if beta[k] > 0 else -np.inf
        for u in range(n_words):
            lp[k] += counts[u] * logphi[k, u]
    mx = lp.max()
    q = np.exp(lp - mx)
    k0 = min(np.searchsorted(np.cumsum(q), uniform(rs) * q.sum()), n_cat - 1)
    c = np.zeros((n_cat, n_words), np.int64)
    nk = np.zeros(n_cat, np.int64)
    c[k0, :] = counts
    nk[k0] = n
    shape = lb + nk
    pi = np.empty(n_cat)
    _dirichlet(shape, pi)
    cum = np.empty((n_cat, n_words))
    col = np.empty(n_cat)
    bcum = np.empty(n_cat)
    # lg_tab[k, nb] = lgamma(lb_k + nb) - lgamma(lb_k), filled as needed (small bags only)
    lg_tab = np.full((n_cat, n + 1 if n_cat * (n + 1) <= 1 << 18 else 0), np.nan)
    ll = np.empty(n_cat)
    used = np.empty(n_cat, np.int64)
    cand = np.empty(n_cat, np.int64)
    nzw = np.empty(n_words, np.int64)
    whole_nc = 0
    whole_cand = np.empty(n_cat, np.int64)
    whole_cum = np.empty(n_cat)
    particles = np.empty((n_samples, n_cat))
    s = rs[0]
    n_sweeps = n_burnin + n_samples * thin
    for sweep in range(n_sweeps):
        for k in range(n_cat):
            if nk[k] > 0:
                c[k, :] = 0
                nk[k] = 0
        # Features landing in the category of largest pi (most of them, for a peaked pi) are
        # counted without a search; any choice of `top` gives the linear search's result.
        top = np.argmax(pi)
        # cum[k, u] = sum_{k' <= k} pi_k' phi_k'(u), built category by category (vectorised
        # over words; each word's sum still adds its terms in category order)
        for k in range(n_cat):
            pk = pi[k]
            if k == 0:
                for u in range(n_words):
                    cum[0, u] = pk * phi[0, u]
            else:
                for u in range(n_words):
                    cum[k, u] = cum[k - 1, u] + pk * phi[k, u]
        for u in range(n_words):
            acc = cum[n_cat - 1, u]
            # the linear search ends at `top` iff lo <= r < hi
            lo = cum[top - 1, u] if top > 0 else 0.0
            hi = cum[top, u] if top < n_cat - 1 else np.inf
            if cum[top, u] - lo >= 0.9 * acc:  # mostly `top`: a well-predicted branch
                n_top = 0
                for _ in range(counts[u]):
                    s, x = step(s)
                    r = x * acc
                    inside = (lo <= r) & (r < hi)
                    n_top += inside
                    if not inside:
                        k = 0
                        while k < n_cat - 1 and cum[k, u] <= r:
                            k += 1
                        c[k, u] += 1
                c[top, u] += n_top
            else:  # branch-free: the search's result is the number of cum[k] <= r, k < C
                for k in range(n_cat - 1):
                    col[k] = cum[k, u]
                for _ in range(counts[u]):
                    s, x = step(s)
                    r = x * acc
                    k = 0
                    for kk in range(n_cat - 1):
                        k += col[kk] <= r
                    c[k, u] += 1
        for k in range(n_cat):
            nk_k = 0
            for u in range(n_words):
                nk_k += c[k, u]
            nk[k] = nk_k
        if use_blocks:
            nu = 0
            for k in range(n_cat):
                if nk[k] > 0:
                    used[nu] = k
                    nu += 1
            # visit the blocks in a uniformly random order: an order that follows the labels
            # (which the moves change) would not leave the posterior invariant
            for t in range(nu - 1, 0, -1):
                s, x = step(s)
                i = min(int(x * (t + 1)), t)
                used[t], used[i] = used[i], used[t]
            for t in range(nu):
                k = used[t]
                nb = nk[k]
                # A block holding all the object's features (c[k] = counts) has the same
                # candidates and weights whichever k it is in: computed once, then reused.
                whole = nb == n and lb[k] > 0
                if not (whole and whole_nc > 0):
                    nc = _block_weights(k, nb, c, nk, lb, lg_lb, lg_tab, logphi_t,
                                        nzw, ll, cand, lp, bcum)
                    if whole:
                        whole_nc = nc
                        whole_cand[:nc] = cand[:nc]
                        whole_cum[:nc] = bcum[:nc]
                    wc, wcum = cand, bcum
                else:
                    nc, wc, wcum = whole_nc, whole_cand, whole_cum
                s, x = step(s)
                r = x * wcum[nc - 1]
                i = 0
                while i < nc - 1 and wcum[i] <= r:
                    i += 1
                kk = wc[i]
                if kk != k:
                    for u in range(n_words):
                        c[kk, u] = c[k, u]
                        c[k, u] = 0
                    nk[kk] = nb
                    nk[k] = 0
        for k in range(n_cat):
            shape[k] = lb[k] + nk[k]
        _dirichlet(shape, pi)
        if sweep >= n_burnin and (sweep - n_burnin) % thin == 0:
            row = (sweep - n_burnin) // thin
            for k in range(n_cat):
                particles[row, k] = (nk[k] + lb[k]) / (n + lam)
    return particles


def observation_counts(params: ModelParams, observation: Mapping[str, np.ndarray]
                       ) -> tuple[dict[str, np.ndarray], tuple[str, ...]]:
    """Validate an observation and rescale its bags to the model's pseudo-count totals.
    Returns ({modality: rescaled counts}, observed modalities in model order)."""
    from shared.model.mhdp import check_counts, rescale_counts

    if not isinstance(observation, Mapping):
        raise ModelError("observation: expected a mapping modality -> (V,) counts")
    for m in observation:
        params.index(m)  # raises on an unknown modality
    out = {}
    for mi, m in enumerate(params.modalities):
        if m not in observation:
            continue
        bag = check_counts(f"observation[{m!r}]", observation[m],
                           width=params.phi[mi].shape[1], ndim=1)
        if bag.sum() > 0:
            out[m] = rescale_counts(bag, int(round(params.weights[mi])))
    return out, tuple(out)


def recognize(params: ModelParams, observation: Mapping[str, np.ndarray], n_samples: int = 1000,
              seed: int = 0, n_burnin: int = 50, thin: int = 1, block_moves: bool = True,
              n_chains: int = 1) -> Belief:
    """Category posterior of a new object given the observed modalities' bags.

    Sweeps: `n_burnin` (default 50) discarded, then `n_samples * thin` with every `thin`-th
    kept. The default keeps all of 1000 consecutive sweeps: the K = 1000 particles the
    information gain averages over. They are autocorrelated, but each is Rao-Blackwellised and
    thinning would only add sweeps. The chain starts with all features in one category, drawn
    with probability ∝ beta_k prod phi_k(x), which is why a short burn-in suffices.

    `n_chains` > 1 pools the particles of that many independent chains (sizes differ by at
    most one; each discards `n_burnin`); chain 0 is the single chain of the same seed. On the
    paper's data (the model of ``saguri experiment exp1 --seed 0``), two seeds' posteriors
    with every modality observed differ by KL 0.0022 on average (up to 0.024) with one chain
    of 1000, as with 8 chains of 125 after 10 burn-in sweeps each, and by 0.013 (up to 0.22)
    with one chain without the block move (tests/model/test_recognition.py). Short burn-ins cost
    accuracy where vision alone is ambiguous: against 64 pooled chains (the model of
    ``--seed 1``, vision observed), one chain of 1000 is off by KL 0.006 on average, 8 chains
    of 125 after 10 burn-in sweeps each by 0.016."""
    for name, v, low in (("n_samples", n_samples, 1), ("n_burnin", n_burnin, 0),
                         ("thin", thin, 1), ("seed", seed, 0), ("n_chains", n_chains, 1)):
        if not isinstance(v, int | np.integer) or isinstance(v, bool) or v < low:
            raise ModelError(f"{name}: must be an integer >= {low}, got {v!r}")
    bags, observed = observation_counts(params, observation)
    if not observed:
        particles = np.tile(params.beta, (n_samples, 1))
        return Belief(posterior=params.beta.copy(), particles=particles, observed=())
    counts, logphi = [], []
    for mi, m in enumerate(params.modalities):
        if m in bags:
            nz = np.flatnonzero(bags[m])
            counts.append(bags[m][nz])
            logphi.append(np.log(params.phi[mi][:, nz]))
    counts = np.concatenate(counts).astype(np.int64)
    logphi = np.ascontiguousarray(np.concatenate(logphi, axis=1))
    chains = min(int(n_chains), int(n_samples))
    sizes = [n_samples // chains + (c < n_samples % chains) for c in range(chains)]
    seeds = np.random.SeedSequence(int(seed)).generate_state(chains)
    particles = np.concatenate([
        recognize_kernel(int(s), counts, logphi, float(params.lam), params.beta, int(n_burnin),
                         int(size), int(thin), bool(block_moves))
        for s, size in zip(seeds, sizes, strict=True)])
    particles /= particles.sum(axis=1, keepdims=True)
    return Belief(posterior=particles.mean(axis=0), particles=particles, observed=observed)
