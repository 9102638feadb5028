"""numba kernels of the multimodal HDP direct-assignment Gibbs sampler (training).

Tokens are flat arrays sorted by object, then modality, then word: `tok_mod[i]` (modality),
`tok_w[i]` (word index in the concatenated vocabulary of all modalities); object j owns tokens
obj_start[j]:obj_start[j+1]. Category slots 0..Kc-1; `act[:nact]` lists the live ones; `beta[k]`
their global weights and `beta_u[0]` the mass of all not-yet-used categories. Counts are stored
word-major (`n_wk[w, k]`, `inv[m, k]`) so one token's categories are one contiguous row. See
`shared.model.mhdp` for the model.

Speed without changing the sampler: the tokens of one (object, word) are consecutive, and
between two of them the conditional p(k) changes only in the one or two categories the previous
token left and joined, so p is updated in place instead of recomputed (and its running
cumulative sum only from the first changed entry; not at all when the token leaves the category
the previous one joined). 1 / (n + V alpha) comes from a table. The block move
(`shared.model.gibbs_blocks`) and the likelihood (`shared.model.gibbs_moves`) use tables of
lgamma(n + a) for integer counts n. Every value is computed by the same expression as a direct
evaluation, so a seed gives the same chain as the plain sampler. Hot loops index with unsigned
integers: numba adds a wrap-around of negative indices to every signed index.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from shared.model.concentration import resample_gamma, resample_lambda
from shared.model.fastrng import new_state, step
from shared.model.gibbs_blocks import block_cache, block_sweep
from shared.model.gibbs_moves import (
    joint_loglik,
    kill_slot,
    lgamma_tables,
    new_slot,
    object_words,
    sample_beta,
)
from shared.model.jit import njit


@njit(cache=True)
def _add(j, m, w, k, sign, n_jk, n_wk, n_km, n_k, inv, rec, drow):
    """One token of object j, modality m, word w in or out (sign) of category k. Indices are
    unsigned: numba adds a wrap-around of negative indices to every signed one."""
    j, m, w, k = np.uint64(j), np.uint64(m), np.uint64(w), np.uint64(k)
    n_jk[j, k] += sign
    n_wk[w, k] += sign
    n_km[k, m] += sign
    n_k[k] += sign
    inv[m, k] = rec[np.uint64(drow[m]), np.uint64(n_km[k, m])]


@njit(cache=True)
def reciprocal_tables(values, n_max):
    """Rows of 1 / (n + v), n = 0..n_max, one per distinct value: ``lgamma_tables``'s rows."""
    table, row = lgamma_tables(values, n_max)
    for m in range(values.size):
        for n in range(n_max + 1):
            table[row[m], n] = 1.0 / (n + values[m])
    return table


@njit(cache=True)
def token_sweep(tok_obj, tok_mod, tok_w, z, n_jk, n_wk, n_km, n_k, inv, act, nact,
                beta, beta_u, lam, gamma, vsz, alpha, p, cum, pos, rs, rec, drow):
    """One pass over all tokens: p(k) ∝ (n_jk + lam beta_k) f^m_k(w); new ∝ lam beta_u / V^m.
    Returns the new number of live categories (-1 if the slot capacity was exhausted).

    Within a run of tokens of one (object, word), p holds the exact conditional of the counts
    minus one token of category `kd` (the one the previous token joined): when the next token
    is in kd too, its conditional is the very same and nothing is recomputed; when it stays,
    no count changes either. The object factor n_jk + lam beta_k of the current object is kept
    per position in `act` (`obj_f`, rebuilt when the object or the live categories change,
    updated at every move), so a new word recomputes only the word factor, in the same loop
    as the cumulative sum."""
    kc = beta.size
    obj_f = np.empty(kc)
    fj = -1  # obj_f and pos hold object fj's factors for the current act (-1: stale)
    pj = -1
    pw = -1
    kd = -1
    dirty = -1  # cum[:dirty] is up to date; -1: p itself must be rebuilt
    s = rs[0]
    for i in range(tok_w.size):
        j, m, w, k = tok_obj[i], tok_mod[i], tok_w[i], z[i]
        am = alpha[m]
        held = dirty >= 0 and k == kd and j == pj and w == pw  # counts still include token i
        uj, um, uw, uk = np.uint64(j), np.uint64(m), np.uint64(w), np.uint64(k)
        if not held:
            _add(j, m, w, k, -1, n_jk, n_wk, n_km, n_k, inv, rec, drow)
            if fj == j:
                obj_f[pos[uk]] = n_jk[uj, uk] + lam * beta[uk]
            if n_k[uk] == 0:
                nact = kill_slot(k, act, nact, beta, beta_u)
                dirty = -1
                fj = -1
            if dirty < 0 or j != pj or w != pw:
                if fj != j:
                    for a in range(nact):
                        kk = np.uint64(act[a])
                        pos[kk] = a
                        obj_f[a] = n_jk[uj, kk] + lam * beta[kk]
                    fj = j
                acc = 0.0
                for a in range(nact):
                    kk = np.uint64(act[a])
                    pa = obj_f[a] * (n_wk[uw, kk] + am) * inv[um, kk]
                    p[a] = pa
                    acc += pa
                    cum[a] = acc
                p[nact] = lam * beta_u[0] / vsz[m] if nact < kc else 0.0
                cum[nact] = acc + p[nact]
                dirty = nact + 1
                pj = j
                pw = w
            else:
                if kd >= 0:
                    ukd = np.uint64(kd)
                    a = pos[ukd]
                    p[np.uint64(a)] = obj_f[np.uint64(a)] * (n_wk[uw, ukd] + am) * inv[um, ukd]
                    dirty = min(dirty, a)
                a = pos[uk]
                p[np.uint64(a)] = obj_f[np.uint64(a)] * (n_wk[uw, uk] + am) * inv[um, uk]
                dirty = min(dirty, a)
                n = nact + 1
                acc = cum[np.uint64(dirty - 1)] if dirty > 0 else 0.0
                for a in range(dirty, n):
                    acc += p[np.uint64(a)]
                    cum[np.uint64(a)] = acc
                dirty = n
        n = nact + 1
        s, x = step(s)
        u = x * cum[np.uint64(n - 1)]
        # most tokens stay: test the old category's interval before searching from 0
        a = pos[uk] if n_k[uk] > 0 else n - 1
        if not (cum[np.uint64(a)] > u and (a == 0 or cum[np.uint64(a - 1)] <= u)):
            a = 0
            while a < n - 1 and not u < cum[np.uint64(a)]:
                a += 1
        if a == nact:
            if nact >= kc:
                rs[0] = s
                return -1
            if held:
                _add(j, m, w, k, -1, n_jk, n_wk, n_km, n_k, inv, rec, drow)
            k = new_slot(n_k, act, nact, beta, beta_u, gamma)
            nact += 1
            dirty = -1
            fj = -1
        elif held:
            if act[np.uint64(a)] != k:
                _add(j, m, w, k, -1, n_jk, n_wk, n_km, n_k, inv, rec, drow)
                obj_f[pos[uk]] = n_jk[uj, uk] + lam * beta[uk]
                k = act[np.uint64(a)]
                uk = np.uint64(k)
                _add(j, m, w, k, 1, n_jk, n_wk, n_km, n_k, inv, rec, drow)
                obj_f[np.uint64(a)] = n_jk[uj, uk] + lam * beta[uk]
            z[i] = k
            kd = k
            continue
        else:
            k = act[np.uint64(a)]
        z[i] = k
        _add(j, m, w, k, 1, n_jk, n_wk, n_km, n_k, inv, rec, drow)
        if fj == j:
            uk = np.uint64(k)
            obj_f[pos[uk]] = n_jk[uj, uk] + lam * beta[uk]
        kd = k
    rs[0] = s
    return nact


class Chain(NamedTuple):
    """The best post-burn-in state of one Gibbs chain (``run_chain`` returns it as a tuple)."""

    z: np.ndarray  # category slot of every feature ([] if the slots ran out)
    beta_slots: np.ndarray
    beta_u: float
    lam: float
    gamma: float
    log_likelihood: float
    trace: np.ndarray  # joint log-likelihood per sweep
    mains: np.ndarray  # (sweeps, objects): each object's main category slot after every sweep
    states: np.ndarray  # z after every sweep (run_chain's `record`; no rows otherwise)


@njit(cache=True)
def run_chain(seed, obj_start, tok_obj, tok_mod, tok_w, word_mod, vsz, alpha, z0, kc,
              n_iter, n_burnin, lam, gamma, resample, prior, use_blocks, record=False):
    """A whole chain. `prior` = (a_gamma, b_gamma, a_lam, b_lam). Returns the state of highest
    joint log-likelihood after burn-in and the chain's record: (z, beta, beta_u, lam, gamma, ll,
    trace, mains, states); z is None-like (size 0) when the `kc` category slots did not
    suffice. `trace[it]` is the joint log-likelihood after sweep it, `mains[it, j]` object j's
    main category (the slot holding most of its features), `states[it]` all of z when `record`
    (for checking the sampler against an exact posterior; no rows otherwise)."""
    np.random.seed(seed)
    rs = new_state(seed)
    n_obj = obj_start.size - 1
    n_mod = vsz.size
    vtot = word_mod.size
    z = z0.copy()
    n_jk = np.zeros((n_obj, kc), np.int64)
    n_wk = np.zeros((vtot, kc), np.int64)
    n_km = np.zeros((kc, n_mod), np.int64)
    n_k = np.zeros(kc, np.int64)
    inv = np.zeros((n_mod, kc))
    for k in range(kc):
        for m in range(n_mod):
            inv[m, k] = 1.0 / (vsz[m] * alpha[m])
    tok_per_mod = np.zeros(n_mod, np.int64)
    for i in range(z.size):
        tok_per_mod[tok_mod[i]] += 1
    lgw, wrow = lgamma_tables(alpha, tok_per_mod.max())
    lgd, drow = lgamma_tables(vsz * alpha, tok_per_mod.max())
    rec = reciprocal_tables(vsz * alpha, tok_per_mod.max())
    for i in range(z.size):
        _add(tok_obj[i], tok_mod[i], tok_w[i], z[i], 1, n_jk, n_wk, n_km, n_k, inv, rec, drow)
    act = np.empty(kc, np.int64)
    nact = 0
    beta = np.zeros(kc)
    for k in range(kc):
        if n_k[k] > 0:
            act[nact] = k
            nact += 1
    for a in range(nact):
        beta[act[a]] = 1.0 / (nact + 1)
    beta_u = np.array([1.0 / (nact + 1)])
    p = np.empty(kc + 1)
    cum = np.empty(kc + 1)
    pos = np.zeros(kc, np.int64)
    lp = np.empty(kc + 1)
    ll_buf = np.empty(kc + 1)
    cand = np.empty(kc + 1, np.int64)
    cnt = np.zeros(vtot, np.int64)
    words = np.empty(vtot, np.int64)
    n_per_obj = obj_start[1:] - obj_start[:-1]
    blk = np.empty(max(n_per_obj.max(), 1), np.int64)
    obj_words = object_words(obj_start, tok_w, tok_mod, n_mod, vtot)
    g_cache = block_cache(kc)
    trace = np.full(n_iter, -np.inf)
    states = np.empty((n_iter if record else 0, z.size), np.int64)
    mains = np.zeros((n_iter, n_obj), np.int64)
    best_ll = -np.inf
    best = (z.copy(), beta.copy(), beta_u[0], lam, gamma)
    for it in range(n_iter):
        nact = token_sweep(tok_obj, tok_mod, tok_w, z, n_jk, n_wk, n_km, n_k, inv, act, nact,
                           beta, beta_u, lam, gamma, vsz, alpha, p, cum, pos, rs, rec, drow)
        if nact < 0:
            return np.empty(0, np.int64), beta, 0.0, lam, gamma, -np.inf, trace, mains, states
        if use_blocks:
            nact = block_sweep(obj_start, tok_mod, tok_w, word_mod, z, n_jk, n_wk, n_km, n_k,
                               inv, act, nact, beta, beta_u, lam, gamma, vsz, alpha, lgw, wrow,
                               lgd, drow, lp, ll_buf, cand, cnt, words, blk, rs, obj_words,
                               g_cache)
        m_tot = sample_beta(n_jk, act, nact, beta, beta_u, lam, gamma, rs)
        if resample:
            gamma = resample_gamma(gamma, nact, m_tot, prior[0], prior[1])
            lam = resample_lambda(lam, n_per_obj, m_tot, prior[2], prior[3], 5)
        ll = joint_loglik(n_jk, n_wk, n_km, act, nact, beta, lam, word_mod, vsz, lgw, wrow,
                          lgd, drow)
        trace[it] = ll
        for j in range(n_obj):
            top = act[0]
            for a in range(1, nact):
                if n_jk[j, act[a]] > n_jk[j, top] or (n_jk[j, act[a]] == n_jk[j, top]
                                                      and act[a] < top):
                    top = act[a]
            mains[it, j] = top
        if record:
            states[it] = z
        if it >= n_burnin and ll > best_ll:
            best_ll = ll
            best = (z.copy(), beta.copy(), beta_u[0], lam, gamma)
    return best[0], best[1], best[2], best[3], best[4], best_ll, trace, mains, states
