"""The MHDP sampler's moves besides the token sweep and the block move (see
`shared.model.gibbs`, `shared.model.gibbs_blocks`): beta and the table counts, the joint
log-likelihood, category slots, a draw from log weights, the lgamma tables for integer counts
and the objects' word counts."""

from __future__ import annotations

import math

import numpy as np

from shared.model.fastrng import step, uniform
from shared.model.jit import njit


@njit(cache=True)
def sample_log(lp: np.ndarray, n: int, rs: np.ndarray) -> int:
    """An index drawn with weights exp(lp[:n]) (lp is overwritten)."""
    mx = lp[0]
    for i in range(1, n):
        mx = max(mx, lp[i])
    total = 0.0
    for i in range(n):
        d = lp[i] - mx
        lp[i] = math.exp(d) if d > -746.0 else 0.0  # exp is exactly 0 below -745.14
        total += lp[i]
    u = uniform(rs) * total
    acc = 0.0
    for i in range(n):
        acc += lp[i]
        if u < acc:
            return i
    return n - 1


@njit(cache=True)
def new_slot(state_nk, act, nact, beta, beta_u, gamma):
    """Open a category: the first free slot takes a Beta(1, gamma) share of beta_u."""
    slot = 0
    while state_nk[slot] > 0 or beta[slot] > 0:
        slot += 1
    b = np.random.beta(1.0, gamma)
    beta[slot] = b * beta_u[0]
    beta_u[0] -= beta[slot]
    act[nact] = slot
    return slot


@njit(cache=True)
def kill_slot(k, act, nact, beta, beta_u):
    beta_u[0] += beta[k]
    beta[k] = 0.0
    for a in range(nact):
        if act[a] == k:
            act[a] = act[nact - 1]
            break
    return nact - 1


@njit(cache=True)
def sample_beta(n_jk, act, nact, beta, beta_u, lam, gamma, rs):
    """Antoniak table counts m_jk, then beta ~ Dir(m_.k..., gamma). Returns the table total."""
    total = 0.0
    m_tot = 0
    s = rs[0]
    for a in range(nact):
        k = np.uint64(act[a])  # unsigned: no wrap-around of negative indices
        lb = lam * beta[k]
        m_k = 0
        for j in range(n_jk.shape[0]):
            for i in range(n_jk[np.uint64(j), k]):
                s, x = step(s)
                m_k += x * (lb + i) < lb
        m_tot += m_k
        beta[k] = np.random.gamma(m_k, 1.0)
        total += beta[k]
    rs[0] = s
    beta_u[0] = np.random.gamma(gamma, 1.0)
    total += beta_u[0]
    for a in range(nact):
        beta[act[a]] /= total
    beta_u[0] /= total
    return m_tot


@njit(cache=True)
def joint_loglik(n_jk, n_wk, n_km, act, nact, beta, lam, word_mod, vsz, lgw, wrow, lgd, drow):
    """log p(x | z) (Dirichlet-multinomial per category and modality) + log p(z | beta, lam)."""
    ll = 0.0
    for a in range(nact):
        k = np.uint64(act[a])  # unsigned: no wrap-around of negative indices
        for m in range(vsz.size):
            ll += lgd[drow[m], 0] - lgd[drow[m], n_km[k, m]]
        for w in range(n_wk.shape[0]):
            n = n_wk[np.uint64(w), k]
            if n > 0:
                r = wrow[word_mod[w]]
                ll += lgw[r, n] - lgw[r, 0]
    # lgamma(lam beta_k) per live category, lgamma(lam) once and lgamma(lam + n_j) for the
    # last object size met (objects often have one size): the very values, computed less often
    lg_b = np.empty(nact)
    for a in range(nact):
        lg_b[a] = math.lgamma(lam * beta[act[a]])
    lg_lam = math.lgamma(lam)
    last_n, lg_last = -1, 0.0
    for j in range(n_jk.shape[0]):
        n_j = 0
        for a in range(nact):
            k = np.uint64(act[a])
            c = n_jk[np.uint64(j), k]
            if c > 0:
                n_j += c
                ll += math.lgamma(lam * beta[k] + c) - lg_b[a]
        if n_j != last_n:
            last_n, lg_last = n_j, math.lgamma(lam + n_j)
        ll += lg_lam - lg_last
    return ll


@njit(cache=True)
def lgamma_tables(values, n_max):
    """Rows of lgamma(n + v), n = 0..n_max, one per distinct value; returns (table, row)."""
    row = np.empty(values.size, np.int64)
    first = np.empty(values.size, np.int64)
    n_rows = 0
    for m in range(values.size):
        row[m] = -1
        for r in range(n_rows):
            if values[first[r]] == values[m]:
                row[m] = r
        if row[m] < 0:
            first[n_rows] = m
            row[m] = n_rows
            n_rows += 1
    table = np.empty((n_rows, n_max + 1))
    for r in range(n_rows):
        for n in range(n_max + 1):
            table[r, n] = math.lgamma(n + values[first[r]])
    return table, row


@njit(cache=True)
def object_words(obj_start, tok_w, tok_mod, n_mod, n_words):
    """Each object's distinct words in order of first occurrence with their counts, and its
    features per modality: (words, counts, start (objects + 1), per_modality (objects, n_mod));
    object j's are words[start[j]:start[j + 1]]."""
    n_obj = obj_start.size - 1
    cnt = np.zeros(n_words, np.int64)
    ow = np.empty(tok_w.size, np.int64)
    oc = np.empty(tok_w.size, np.int64)
    ostart = np.zeros(n_obj + 1, np.int64)
    om = np.zeros((n_obj, n_mod), np.int64)
    nw = 0
    for j in range(n_obj):
        for i in range(obj_start[j], obj_start[j + 1]):
            w = tok_w[i]
            if cnt[w] == 0:
                ow[nw] = w
                nw += 1
            cnt[w] += 1
            om[j, tok_mod[i]] += 1
        for t in range(ostart[j], nw):
            oc[t] = cnt[ow[t]]
            cnt[ow[t]] = 0
        ostart[j + 1] = nw
    return ow, oc, ostart, om
