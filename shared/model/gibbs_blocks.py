"""The MHDP sampler's block move (see `shared.model.gibbs`): all of an object's features of
one category relabelled at once, and the cache it needs."""

from __future__ import annotations

import math

import numpy as np

from shared.model.fastrng import uniform
from shared.model.gibbs_moves import kill_slot, new_slot, sample_log
from shared.model.jit import njit


@njit(cache=True)
def block_sweep(obj_start, tok_mod, tok_w, word_mod, z, n_jk, n_wk, n_km, n_k, inv,
                act, nact, beta, beta_u, lam, gamma, vsz, alpha, lgw, wrow, lgd, drow,
                lp, ll, cand, cnt, words, blk, rs, obj_words, g_cache):
    """Relabel all of object j's features of category k at once (the CRF dish step for the
    union of j's tables serving k): among k, the live categories j does not use, and a new
    one, with weight Γ(lam β + n)/Γ(lam β) times the Dirichlet-multinomial of the block (for a
    new category, times U / β: see below). Each object's blocks are visited in a random order.
    `lgw[wrow[m], n]` = lgamma(n + alpha_m), `lgd[drow[m], n]` = lgamma(n + V_m alpha_m).
    `obj_words`: ``object_words``'s word counts of whole objects, for blocks that are one;
    `g_cache`: ``block_cache``'s work arrays."""
    ow, oc, ostart, om = obj_words
    kc = beta.size
    n_mod = vsz.size
    cnt_m = np.zeros(n_mod, np.int64)
    used = np.empty(kc, np.int64)
    b_of = np.empty(kc, np.int64)  # slot -> its block's index in `used`
    b_start = np.empty(kc + 1, np.int64)
    b_fill = np.empty(kc, np.int64)
    # lgamma(lam b + n) - lgamma(lam b) of each slot for its current b: in a table for small
    # blocks (the strays beside an object's main block), else for the slot's last n (most
    # blocks are whole objects of one size); beta changes only where a category opens or closes
    g_small, g_beta, g_lb, g_n, g_ratio = g_cache
    g_beta[:] = -1.0
    n_small = g_small.shape[1]
    w_r = np.empty(words.size, np.int64)  # per distinct word of a block: its lgw row, count
    w_c = np.empty(words.size, np.int64)
    for j in range(obj_start.size - 1):
        nu = 0
        uj = np.uint64(j)
        for a in range(nact):
            used[nu] = act[a]
            nu += n_jk[uj, np.uint64(act[a])] > 0
        # a uniformly random order of j's blocks: the slot order in `act` follows the labels,
        # which the moves change, and such a scan would not leave the posterior invariant
        for u in range(nu - 1, 0, -1):
            i = min(int(uniform(rs) * (u + 1)), u)
            used[u], used[i] = used[i], used[u]
        main = -1  # the largest block's slot, when the object has several
        if nu > 1:
            # each block's features but the largest's in feature order, in one pass over the
            # object (a move takes a block to a category the object does not use: the later
            # blocks keep the features they had when the object's turn began; the largest
            # block's are, at its turn, the object's features of its category)
            main = used[0]
            b_start[0] = 0
            for u in range(nu):
                b_of[used[u]] = u
                b_fill[u] = b_start[u]
                b_start[u + 1] = b_start[u] + n_jk[j, used[u]]
                if n_jk[j, used[u]] > n_jk[j, main]:
                    main = used[u]
            for i in range(obj_start[j], obj_start[j + 1]):
                zi = z[i]
                if zi != main:
                    b = b_of[zi]
                    blk[b_fill[b]] = i
                    b_fill[b] += 1
        for u in range(nu):
            k = used[u]
            n_blk = n_jk[j, k]
            whole = n_blk == obj_start[j + 1] - obj_start[j]
            n_words = 0
            if whole:  # the same words, counts and order as the scan below would give
                for t in range(ostart[j], ostart[j + 1]):
                    words[n_words] = ow[t]
                    cnt[ow[t]] = oc[t]
                    n_words += 1
                for m in range(n_mod):
                    cnt_m[m] = om[j, m]
            elif k == main:  # the object's counts but the other blocks': the same again, as
                for t in range(ostart[j], ostart[j + 1]):  # the tokens are sorted by word
                    cnt[ow[t]] = oc[t]
                for m in range(n_mod):
                    cnt_m[m] = om[j, m]
                for u2 in range(nu):
                    if used[u2] != main:
                        for t in range(b_start[u2], b_start[u2 + 1]):
                            cnt[tok_w[blk[t]]] -= 1
                            cnt_m[tok_mod[blk[t]]] -= 1
                for t in range(ostart[j], ostart[j + 1]):
                    words[n_words] = ow[t]
                    n_words += cnt[ow[t]] > 0
            else:
                cnt_m[:] = 0
                for t in range(b_start[u], b_start[u + 1]):
                    i = blk[t]
                    w = tok_w[i]
                    if cnt[w] == 0:
                        words[n_words] = w
                        n_words += 1
                    cnt[w] += 1
                    cnt_m[tok_mod[i]] += 1
            # take the block out
            n_jk[j, k] -= n_blk
            n_k[k] -= n_blk
            for t in range(n_words):
                n_wk[words[t], k] -= cnt[words[t]]
            for m in range(n_mod):
                if cnt_m[m] > 0:
                    n_km[k, m] -= cnt_m[m]
                    inv[m, k] = 1.0 / (n_km[k, m] + vsz[m] * alpha[m])
            nc = 0
            for a in range(nact):
                kk = act[a]
                cand[nc] = kk
                nc += kk == k or n_jk[uj, np.uint64(kk)] == 0
            fll = 0.0
            for t in range(n_words):
                w = words[t]
                w_c[t] = cnt[w]
                w_r[t] = wrow[word_mod[w]]
                fll += lgw[w_r[t], w_c[t]] - lgw[w_r[t], 0]
            # each candidate's word terms summed in word order, eight candidates at a time
            # (unsigned indices: counts are never negative, and numba then leaves out the
            # wrap-around of negative ones)
            for c0 in range(0, nc - 7, 8):
                k0, k1 = np.uint64(cand[c0]), np.uint64(cand[c0 + 1])
                k2, k3 = np.uint64(cand[c0 + 2]), np.uint64(cand[c0 + 3])
                k4, k5 = np.uint64(cand[c0 + 4]), np.uint64(cand[c0 + 5])
                k6, k7 = np.uint64(cand[c0 + 6]), np.uint64(cand[c0 + 7])
                a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = 0.0
                for t in range(n_words):
                    w = np.uint64(words[t])
                    r = np.uint64(w_r[t])
                    cw = np.uint64(w_c[t])
                    n = np.uint64(n_wk[w, k0])
                    a0 += lgw[r, n + cw] - lgw[r, n]
                    n = np.uint64(n_wk[w, k1])
                    a1 += lgw[r, n + cw] - lgw[r, n]
                    n = np.uint64(n_wk[w, k2])
                    a2 += lgw[r, n + cw] - lgw[r, n]
                    n = np.uint64(n_wk[w, k3])
                    a3 += lgw[r, n + cw] - lgw[r, n]
                    n = np.uint64(n_wk[w, k4])
                    a4 += lgw[r, n + cw] - lgw[r, n]
                    n = np.uint64(n_wk[w, k5])
                    a5 += lgw[r, n + cw] - lgw[r, n]
                    n = np.uint64(n_wk[w, k6])
                    a6 += lgw[r, n + cw] - lgw[r, n]
                    n = np.uint64(n_wk[w, k7])
                    a7 += lgw[r, n + cw] - lgw[r, n]
                ll[c0], ll[c0 + 1], ll[c0 + 2], ll[c0 + 3] = a0, a1, a2, a3
                ll[c0 + 4], ll[c0 + 5], ll[c0 + 6], ll[c0 + 7] = a4, a5, a6, a7
            for c0 in range(nc - nc % 8, nc - 3, 4):
                k0, k1 = np.uint64(cand[c0]), np.uint64(cand[c0 + 1])
                k2, k3 = np.uint64(cand[c0 + 2]), np.uint64(cand[c0 + 3])
                a0 = a1 = a2 = a3 = 0.0
                for t in range(n_words):
                    w = np.uint64(words[t])
                    r = np.uint64(w_r[t])
                    cw = np.uint64(w_c[t])
                    n = np.uint64(n_wk[w, k0])
                    a0 += lgw[r, n + cw] - lgw[r, n]
                    n = np.uint64(n_wk[w, k1])
                    a1 += lgw[r, n + cw] - lgw[r, n]
                    n = np.uint64(n_wk[w, k2])
                    a2 += lgw[r, n + cw] - lgw[r, n]
                    n = np.uint64(n_wk[w, k3])
                    a3 += lgw[r, n + cw] - lgw[r, n]
                ll[c0], ll[c0 + 1], ll[c0 + 2], ll[c0 + 3] = a0, a1, a2, a3
            for c in range(nc - nc % 4, nc):
                kk = np.uint64(cand[c])
                a0 = 0.0
                for t in range(n_words):
                    n = np.uint64(n_wk[np.uint64(words[t]), kk])
                    r = np.uint64(w_r[t])
                    a0 += lgw[r, n + np.uint64(w_c[t])] - lgw[r, n]
                ll[c] = a0
            for m in range(n_mod):
                cm = np.uint64(cnt_m[m])
                if cm > 0:
                    r = np.uint64(drow[m])
                    um = np.uint64(m)
                    for c in range(nc):
                        n = np.uint64(n_km[np.uint64(cand[c]), um])
                        ll[c] -= lgd[r, n + cm] - lgd[r, n]
                    fll -= lgd[r, cm] - lgd[r, 0]
            # A category holding no feature but the block's is a new one: its stick b U (U:
            # the mass of all categories unused once the block is out) is an auxiliary draw
            # b ~ Beta(1, gamma), and the weight of "new" is (U / (b U)) Γ(lam b U + n)/Γ(lam b U)
            # (the 1/b from the stick's Dir(0, ..., gamma) density and the Jacobian; for n = 1
            # it is the token step's lam beta_u). If k itself is such a category, its stick
            # is that auxiliary draw (Neal's algorithm 8) and no other new one is offered.
            alone = n_k[k] == 0
            for c in range(nc):
                kk = cand[c]
                if g_beta[kk] != beta[kk]:
                    g_beta[kk] = beta[kk]
                    g_lb[kk] = math.lgamma(lam * beta[kk])
                    g_small[kk, :] = np.nan
                    g_n[kk] = -1
                if n_blk < n_small:
                    g = g_small[kk, n_blk]
                    if g != g:
                        g = math.lgamma(lam * beta[kk] + n_blk) - g_lb[kk]
                        g_small[kk, n_blk] = g
                else:
                    if g_n[kk] != n_blk:
                        g_n[kk] = n_blk
                        g_ratio[kk] = math.lgamma(lam * beta[kk] + n_blk) - g_lb[kk]
                    g = g_ratio[kk]
                lp[c] = g + ll[c]
                if alone and cand[c] == k:
                    lp[c] += math.log((beta[k] + beta_u[0]) / beta[k])
            fresh = -1
            if nact < kc and not alone:
                b_new = np.random.beta(1.0, gamma) * beta_u[0]
                lb = lam * b_new
                cand[nc] = -1
                lp[nc] = (math.log(beta_u[0] / b_new) + math.lgamma(lb + n_blk)
                          - math.lgamma(lb) + fll)
                fresh = nc
                nc += 1
            c = sample_log(lp, nc, rs)
            if c == fresh:
                kk = new_slot(n_k, act, nact, beta, beta_u, gamma)
                beta_u[0] += beta[kk] - b_new
                beta[kk] = b_new
                nact += 1
            else:
                kk = cand[c]
            # put it back, in category kk
            if kk != k and whole:
                z[obj_start[j]:obj_start[j + 1]] = kk
            elif kk != k and k == main:
                for i in range(obj_start[j], obj_start[j + 1]):
                    if z[i] == k:
                        z[i] = kk
            elif kk != k:
                for t in range(b_start[u], b_start[u + 1]):
                    z[blk[t]] = kk
            n_jk[j, kk] += n_blk
            n_k[kk] += n_blk
            for t in range(n_words):
                n_wk[words[t], kk] += cnt[words[t]]
                cnt[words[t]] = 0
            for m in range(n_mod):
                if cnt_m[m] > 0:
                    n_km[kk, m] += cnt_m[m]
                    inv[m, kk] = 1.0 / (n_km[kk, m] + vsz[m] * alpha[m])
            if kk != k and n_k[k] == 0:
                nact = kill_slot(k, act, nact, beta, beta_u)
    return nact


@njit(cache=True)
def block_cache(kc, n_small=24):
    """Work arrays of ``block_sweep``'s cache of lgamma(lam b + n) - lgamma(lam b) per slot."""
    return (np.empty((kc, n_small)), np.empty(kc), np.empty(kc), np.zeros(kc, np.int64),
            np.empty(kc))
