"""numba kernels of the information-gain estimator (``shared.model.infogain``).

Hypothetical observations are drawn as per-bin counts by inverse CDF: counts[k, v] =
#{i < n : cdf[k, v-1] <= u[k, i] < cdf[k, v]}, where u[k] is particle k's own splitmix64 stream
(``mixture_counts``: regenerated on every call, so common random numbers cost no memory and no
cache). ``eq3_terms`` evaluates the eq. (3) terms in float32 without materialising the (K, D)
log-likelihood matrix.
"""

from __future__ import annotations

import math

import numpy as np

from shared.model.fastrng import GOLDEN, mix64
from shared.model.jit import njit, prange

# p = 0 would give 0 * log 0 = nan; a floor of 1e-30 also keeps float32 sums precise
LOG_FLOOR = 1e-30
_EXP_FLOOR = np.float32(-80.0)  # exp(-80) ~ 2e-35: negligible next to the row maximum's 1
_LOG2E = np.float32(1.4426950408889634)
_LN2 = np.float32(0.6931471805599453)


@njit(cache=True, fastmath=True)
def _mixture_row(w_row, phi, out):
    """out = w_row @ phi, skipping zero weights."""
    out[:] = 0.0
    for c in range(w_row.shape[0]):
        wc = w_row[c]
        if wc != 0.0:
            for j in range(out.shape[0]):
                out[j] += wc * phi[c, j]


@njit(cache=True, parallel=True)
def mixture(w, phi):
    """w @ phi without BLAS: a threaded BLAS spins on tiny products and slows the kernel."""
    p = np.empty((w.shape[0], phi.shape[1]))
    for i in prange(w.shape[0]):
        _mixture_row(w[i], phi, p[i])
    return p


@njit(cache=True, parallel=True)
def log_transposed(p):
    """float32 log(max(p, floor)).T, contiguous (V, K)."""
    k, v = p.shape
    out = np.empty((v, k), dtype=np.float32)
    for i in prange(k):
        for a in range(v):
            out[a, i] = np.float32(math.log(max(p[i, a], LOG_FLOOR)))
    return out


_U24 = np.float32(2.0 ** -24)
_S40 = np.uint64(40)
EDGE_COUNT_MAX_BINS = 64  # up to this codebook size, count per edge; above, a guide table
_PARTICLE_BLOCK = 64  # particles per parallel task


@njit(cache=True)
def stream_uniforms(base, k, out):
    """Fill out with the float32 uniforms (multiples of 2^-24) of particle k's stream."""
    s = mix64(np.uint64(base) ^ mix64(np.uint64(k + 1)))
    for i in range(out.shape[0]):
        s = s + GOLDEN
        out[i] = np.float32(np.int32(mix64(s) >> _S40)) * _U24


# The cdf rows end in inf: no "no-infs" fast-math flag here. Reassociating the float32 sums of
# 0/1 is exact (they are integers below 2^24) and lets them vectorise.
_FASTMATH_WITH_INFS = {"reassoc", "nsz", "contract"}
_ONE = np.float32(1.0)
_ZERO = np.float32(0.0)


@njit(cache=True, fastmath=_FASTMATH_WITH_INFS)
def _particle_counts(c, u, guide, out):
    """out = the bins of the uniforms u under the cdf row c (out zeroed by the caller)."""
    v_count = c.shape[0]
    n = u.shape[0]
    if v_count <= EDGE_COUNT_MAX_BINS:
        # four edges per pass over u: four independent sums (one edge at a time is bound by
        # its single sum's add latency; this takes 0.6 of its time at 25 bins, 200 features)
        edges = v_count - 1
        e4 = edges - edges % 4
        below_prev = _ZERO
        for v in range(0, e4, 4):
            c0, c1, c2, c3 = c[v], c[v + 1], c[v + 2], c[v + 3]
            b0 = b1 = b2 = b3 = _ZERO
            for i in range(n):
                x = u[i]
                b0 += _ONE if x < c0 else _ZERO
                b1 += _ONE if x < c1 else _ZERO
                b2 += _ONE if x < c2 else _ZERO
                b3 += _ONE if x < c3 else _ZERO
            out[v] = b0 - below_prev
            out[v + 1] = b1 - b0
            out[v + 2] = b2 - b1
            out[v + 3] = b3 - b2
            below_prev = b3
        for v in range(e4, edges):
            cv = c[v]
            below = _ZERO
            for i in range(n):
                below += _ONE if u[i] < cv else _ZERO
            out[v] = below - below_prev
            below_prev = below
        out[v_count - 1] = n - below_prev
    else:
        g = guide.shape[0]
        v = 0
        for b in range(g):  # guide[b]: the bin of b / g, a lower bound for its bucket
            while np.float64(c[v]) * g <= b:  # exact: no rounding of b / g
                v += 1
            guide[b] = v
        for i in range(n):
            x = u[i]
            v = guide[int(x * g)]
            while c[v] <= x:
                v += 1
            out[v] += 1.0


@njit(cache=True, fastmath=_FASTMATH_WITH_INFS, parallel=True)
def mixture_counts(w, phi, base, n, logp_t):
    """(K, V) float32 counts of n hypothetical features per particle, p = mixture(w, phi):
    feature i of particle k falls in the bin v with cdf[v-1] <= u < cdf[v], cdf the float32
    cumulative sums of p[k] (summed in float64, the last set to inf so that no rounding pushes a
    uniform past the last bin) and u the i-th value of ``stream_uniforms(base, k)``. The
    streams are regenerated, never stored: the same (base, k) gives every call the same
    uniforms (the common random numbers). Small codebooks count, per bin edge, the uniforms
    below it (branch-free, vectorised); large ones place each uniform through a guide table
    (O(n + V) per particle). Also fills logp_t (V, K) with log_transposed(p) unless it is
    empty. Blocks of particles run on numba's threads; particle k's counts depend only on
    (base, k, p[k])."""
    k_count = w.shape[0]
    v_count = phi.shape[1]
    want_log = logp_t.shape[0] > 0
    counts = np.zeros((k_count, v_count), dtype=np.float32)
    n_blocks = (k_count + _PARTICLE_BLOCK - 1) // _PARTICLE_BLOCK
    for blk in prange(n_blocks):
        u = np.empty(n, dtype=np.float32)
        guide = np.empty(2 * v_count, dtype=np.int64)
        p = np.empty(v_count)
        cdf = np.empty(v_count, dtype=np.float32)
        for k in range(blk * _PARTICLE_BLOCK, min(k_count, (blk + 1) * _PARTICLE_BLOCK)):
            _mixture_row(w[k], phi, p)
            acc = 0.0
            for j in range(v_count - 1):
                acc += p[j]
                cdf[j] = np.float32(acc)
            cdf[v_count - 1] = np.inf
            if want_log:
                for j in range(v_count):
                    logp_t[j, k] = np.float32(math.log(max(p[j], LOG_FLOOR)))
            stream_uniforms(base, k, u)
            _particle_counts(cdf, u, guide, counts[k])
    return counts


# The exp and the category sums take no contraction into FMAs: with it, a kernel compiled afresh
# and the same kernel loaded from numba's cache gave sums different in the last bits
# (tests/model/test_jit_cache.py). Reassociation alone lets the sums vectorise.
_REASSOC = {"reassoc"}


@njit(cache=True)
def _exp_rows(x, n, mx, out, bits):
    """out[:n] = exp(x[:n] - mx) in float32 (floored at exp(-80)): 2^k * poly(z), |z| <= ln2/2
    (degree 5: rel. err < (ln2/2)^6 / 720 = 2.4e-6, so a log-sum is off by < 2.4e-6 nats),
    written so that LLVM vectorises it (libm exp does not vectorise here; an elementwise loop
    needs no fast-math flag)."""
    for j in range(n):
        y = x[j] - mx
        if y < _EXP_FLOOR:
            y = _EXP_FLOOR
        y = y * _LOG2E
        nf = np.floor(y + np.float32(0.5))
        z = (y - nf) * _LN2
        out[j] = np.float32(1.0) + z * (np.float32(1.0) + z * (np.float32(0.5) + z * (
            np.float32(1.0 / 6) + z * (np.float32(1.0 / 24) + z * np.float32(1.0 / 120)))))
        bits[j] = (np.int32(nf) + 127) << 23  # the float32 2^nf
    scale = bits.view(np.float32)
    for j in range(n):
        out[j] *= scale[j]


@njit(cache=True, fastmath=_REASSOC)
def _total(e, n):
    t = np.float32(0.0)
    for j in range(n):
        t += e[j]
    return t


@njit(cache=True)
def _sum_exp(row, mx, tmp, bits):
    """sum_j exp(row[j] - mx) in float32 (``_exp_rows``)."""
    _exp_rows(row, row.shape[0], mx, tmp, bits)
    return _total(tmp, row.shape[0])


@njit(cache=True, fastmath=True)
def _row_pair(counts, i0, i1, logp_t, log_mult, r0, r1):
    """r0, r1 = log_mult + counts[i0 | i1] @ logp_t. Four codebook rows per pass and two output
    rows at once: each loaded log p feeds two FMAs and each stored row value four (the plain
    one-row form is bound by its stores). The rows start from log_mult by a loop: the slice
    assignment ``r0[:] = log_mult`` made the whole of eq3_terms 1.19x slower."""
    v = counts.shape[1]
    d = logp_t.shape[1]
    v4 = v - v % 4
    for j in range(d):
        r0[j] = log_mult[j]
        r1[j] = log_mult[j]
    for a in range(0, v4, 4):
        c0, c1, c2, c3 = counts[i0, a], counts[i0, a + 1], counts[i0, a + 2], counts[i0, a + 3]
        e0, e1, e2, e3 = counts[i1, a], counts[i1, a + 1], counts[i1, a + 2], counts[i1, a + 3]
        l0, l1, l2, l3 = logp_t[a], logp_t[a + 1], logp_t[a + 2], logp_t[a + 3]
        for j in range(d):
            x0, x1, x2, x3 = l0[j], l1[j], l2[j], l3[j]
            r0[j] += c0 * x0 + c1 * x1 + c2 * x2 + c3 * x3
            r1[j] += e0 * x0 + e1 * x1 + e2 * x2 + e3 * x3
    for a in range(v4, v):
        c0, e0, l0 = counts[i0, a], counts[i1, a], logp_t[a]
        for j in range(d):
            r0[j] += c0 * l0[j]
            r1[j] += e0 * l0[j]


@njit(cache=True, fastmath=True)
def _row_max(row):
    """max(row); eight running maxima, so that LLVM vectorises it (one does not)."""
    d = row.shape[0]
    d8 = d - d % 8
    b0 = b1 = b2 = b3 = b4 = b5 = b6 = b7 = row[0]
    for j in range(0, d8, 8):
        b0, b1, b2, b3 = max(b0, row[j]), max(b1, row[j + 1]), max(b2, row[j + 2]), max(
            b3, row[j + 3])
        b4, b5, b6, b7 = max(b4, row[j + 4]), max(b5, row[j + 5]), max(b6, row[j + 6]), max(
            b7, row[j + 7])
    mx = max(max(max(b0, b1), max(b2, b3)), max(max(b4, b5), max(b6, b7)))
    for j in range(d8, d):
        mx = max(mx, row[j])
    return mx


@njit(cache=True, fastmath=True)
def _row_term(row, own_j, log_mult, log_k, tmp, bits):
    mx = _row_max(row)
    s = _sum_exp(row, mx, tmp, bits)
    return (row[own_j] - log_mult[own_j]) - (mx + math.log(s) - log_k)


_ROW_BLOCK = 32  # rows per parallel task (even: rows go in pairs)


@njit(cache=True, fastmath=True, parallel=True)
def eq3_terms(counts, logp_t, log_mult, own, log_k, out):
    """out[i] = L[i, own[i]] - log((1/K) sum_u mult_u exp L[i, u]) with L = counts @ logp_t,
    u over the distinct particles (multiplicity mult_u), two rows at a time in L1; blocks of
    rows run on numba's threads (every row's arithmetic is the same for any thread count)."""
    k = counts.shape[0]
    d = logp_t.shape[1]
    n_blocks = (k + _ROW_BLOCK - 1) // _ROW_BLOCK
    for blk in prange(n_blocks):
        r0 = np.empty(d, dtype=np.float32)
        r1 = np.empty(d, dtype=np.float32)
        tmp = np.empty(d, dtype=np.float32)
        bits = np.empty(d, dtype=np.int32)
        for i in range(blk * _ROW_BLOCK, min(k, (blk + 1) * _ROW_BLOCK), 2):
            i1 = min(i + 1, k - 1)  # odd K: the last row is evaluated twice
            _row_pair(counts, i, i1, logp_t, log_mult, r0, r1)
            out[i] = _row_term(r0, own[i], log_mult, log_k, tmp, bits)
            out[i1] = _row_term(r1, own[i1], log_mult, log_k, tmp, bits)


# A hypothetical observation of many features is far more likely under a few particles than the
# rest: particles more than 25 nats below the row's largest carry together under D * 1.4e-11 of
# the posterior's mass, below the float32 rounding of the log-likelihoods themselves. Where
# fewer than a quarter of the D particles are within that, the posterior is summed over those
# alone (``_sparse_entropy``); otherwise over all (``_dense_entropies``).
_NEGLIGIBLE_NATS = np.float32(25.0)


@njit(cache=True, fastmath=_REASSOC)
def _n_heavy(row, lim):
    n = 0
    for j in range(row.shape[0]):
        n += 1 if row[j] > lim else 0
    return n


@njit(cache=True)
def _sparse_entropy(row, mx, w_rows, idx, vals, e, bits, post):
    """The category posterior's entropy over the particles within _NEGLIGIBLE_NATS of the
    largest: gathered with their log-likelihoods first (branch-free: a branch per particle
    costs twice as much), exp on the gathered values, masses summed in float64 (idx, vals, e,
    bits, post: scratch)."""
    lim = mx - _NEGLIGIBLE_NATS
    n = 0
    for j in range(row.shape[0]):
        x = row[j]
        idx[n] = j
        vals[n] = x
        n += 1 if x > lim else 0
    _exp_rows(vals, n, mx, e, bits)
    post[:] = 0.0
    total = 0.0
    for t in range(n):
        et = np.float64(e[t])
        total += et
        wu = w_rows[idx[t]]
        for c in range(post.shape[0]):
            post[c] += et * wu[c]
    h = 0.0
    for c in range(post.shape[0]):
        h += _neg_plogp(post[c], total)
    return h


@njit(cache=True, fastmath=_REASSOC)
def _dense_entropies(e0, t0, e1, t1, w_t):
    """Entropies of the category posteriors sum_u e[u] w_u / t of two rows of particle weights
    e0, e1 (totals t0, t1; w_t the (C+1, D) transposed particle rows): four categories of both
    rows per pass, so that each loaded particle row feeds two products. Each row's sums are
    the same whatever the other row holds (one row alone: pass it twice)."""
    d = e0.shape[0]
    h0 = h1 = 0.0
    n_cat = w_t.shape[0]
    c4 = n_cat - n_cat % 4
    for c in range(0, c4, 4):
        w0, w1, w2, w3 = w_t[c], w_t[c + 1], w_t[c + 2], w_t[c + 3]
        a0 = a1 = a2 = a3 = b0 = b1 = b2 = b3 = np.float32(0.0)
        for j in range(d):
            x, y = e0[j], e1[j]
            v0, v1, v2, v3 = w0[j], w1[j], w2[j], w3[j]
            a0 += x * v0
            a1 += x * v1
            a2 += x * v2
            a3 += x * v3
            b0 += y * v0
            b1 += y * v1
            b2 += y * v2
            b3 += y * v3
        h0 += _neg_plogp(a0, t0) + _neg_plogp(a1, t0) + _neg_plogp(a2, t0) + \
            _neg_plogp(a3, t0)
        h1 += _neg_plogp(b0, t1) + _neg_plogp(b1, t1) + _neg_plogp(b2, t1) + \
            _neg_plogp(b3, t1)
    for c in range(c4, n_cat):
        wc = w_t[c]
        a0 = b0 = np.float32(0.0)
        for j in range(d):
            a0 += e0[j] * wc[j]
            b0 += e1[j] * wc[j]
        h0 += _neg_plogp(a0, t0)
        h1 += _neg_plogp(b0, t1)
    return h0, h1


@njit(cache=True)
def _neg_plogp(mass, total):
    p = np.float64(mass) / np.float64(total)
    return -p * math.log(p) if p > 0.0 else 0.0


@njit(cache=True)
def _pair_entropies(r0, r1, w_rows, w_t, idx, vals, e0, e1, bits, post):
    """H(c | X) of the two log-likelihood rows r0, r1: each sparse or dense (see
    _NEGLIGIBLE_NATS); two dense rows share one pass over the particle rows (the rest:
    scratch)."""
    d = r0.shape[0]
    mx0, mx1 = _row_max(r0), _row_max(r1)
    dense0 = 4 * _n_heavy(r0, mx0 - _NEGLIGIBLE_NATS) >= d
    dense1 = 4 * _n_heavy(r1, mx1 - _NEGLIGIBLE_NATS) >= d
    if dense0 and dense1:
        _exp_rows(r0, d, mx0, e0, bits)
        _exp_rows(r1, d, mx1, e1, bits)
        return _dense_entropies(e0, _total(e0, d), e1, _total(e1, d), w_t)
    h0 = 0.0 if dense0 else _sparse_entropy(r0, mx0, w_rows, idx, vals, e0, bits, post)
    h1 = 0.0 if dense1 else _sparse_entropy(r1, mx1, w_rows, idx, vals, e1, bits, post)
    if dense0 or dense1:  # one dense row: passed as both (its sums ignore the other row)
        row, mx = (r0, mx0) if dense0 else (r1, mx1)
        _exp_rows(row, d, mx, e0, bits)
        t = _total(e0, d)
        h = _dense_entropies(e0, t, e0, t, w_t)[0]
        h0, h1 = (h, h1) if dense0 else (h0, h)
    return h0, h1


@njit(cache=True, fastmath=True, parallel=True)
def category_entropies(counts, logp_t, log_mult, w_rows, w_t, out):
    """out[i] = H(c | X^[i]): the entropy of the category posterior after hypothetical
    observation i, sum_u mult_u exp(L[i, u]) w_u / sum_u mult_u exp(L[i, u]) with L = counts @
    logp_t over the distinct particles u (w_rows: their rows (D, C+1), w_t the same transposed,
    float32 (C+1, D)). Same row blocks as ``eq3_terms``; every row's arithmetic is the same for
    any thread count."""
    k = counts.shape[0]
    d = logp_t.shape[1]
    n_blocks = (k + _ROW_BLOCK - 1) // _ROW_BLOCK
    for blk in prange(n_blocks):
        r0 = np.empty(d, dtype=np.float32)
        r1 = np.empty(d, dtype=np.float32)
        e0 = np.empty(d, dtype=np.float32)
        e1 = np.empty(d, dtype=np.float32)
        vals = np.empty(d, dtype=np.float32)
        bits = np.empty(d, dtype=np.int32)
        idx = np.empty(d, dtype=np.int64)
        post = np.empty(w_t.shape[0])
        for i in range(blk * _ROW_BLOCK, min(k, (blk + 1) * _ROW_BLOCK), 2):
            i1 = min(i + 1, k - 1)
            _row_pair(counts, i, i1, logp_t, log_mult, r0, r1)
            out[i], out[i1] = _pair_entropies(r0, r1, w_rows, w_t, idx, vals, e0, e1, bits,
                                              post)
