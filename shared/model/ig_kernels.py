"""numba kernels of the information-gain estimator (``shared.model.infogain``).

Hypothetical observations are drawn as per-bin counts by inverse CDF: counts[k, v] =
#{i < n : cdf[k, v-1] <= u[k, i] < cdf[k, v]}. Two kernels give bit-identical counts:
``counts_linear`` bins each uniform (no preparation), ``counts_sorted`` walks uniforms that are
sorted per particle (O(n + V) per particle; the sort is shared by every candidate modality that
uses the same uniforms). ``eq3_terms`` evaluates the eq. (3) terms in float32 without
materialising the (K, D) log-likelihood matrix.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# p = 0 would give 0 * log 0 = nan; a floor of 1e-30 also keeps float32 sums precise
LOG_FLOOR = 1e-30
_EXP_FLOOR = np.float32(-80.0)  # exp(-80) ~ 2e-35: negligible next to the row maximum's 1
_LOG2E = np.float32(1.4426950408889634)
_LN2 = np.float32(0.6931471805599453)


@njit(cache=True, fastmath=True)
def mixture(w, phi):
    """w @ phi without BLAS: a threaded BLAS spins on tiny products and slows the kernel."""
    k, c_count = w.shape
    v = phi.shape[1]
    p = np.zeros((k, v))
    for i in range(k):
        for c in range(c_count):
            wc = w[i, c]
            if wc != 0.0:
                for j in range(v):
                    p[i, j] += wc * phi[c, j]
    return p


@njit(cache=True)
def log_transposed(p):
    """float32 log(max(p, floor)).T, contiguous (V, K)."""
    k, v = p.shape
    out = np.empty((v, k), dtype=np.float32)
    for i in range(k):
        for a in range(v):
            out[a, i] = np.float32(math.log(max(p[i, a], LOG_FLOOR)))
    return out


@njit(cache=True)
def counts_linear(cdf, u, n):
    """Counts of the first n rows of the feature-major uniforms u (>= n, K); cdf[k, -1] = inf.
    Particle blocks of 64 keep the cdf and count rows of a block in L1 while u streams."""
    k_count, v_count = cdf.shape
    counts = np.zeros((k_count, v_count), dtype=np.float32)
    for k0 in range(0, k_count, 64):
        k1 = min(k0 + 64, k_count)
        for i in range(n):
            ui = u[i]
            for k in range(k0, k1):
                x = ui[k]
                c = cdf[k]
                b = 0
                for v in range(v_count - 1):  # branch-free linear count (vectorised over v)
                    b += c[v] <= x
                counts[k, b] += 1.0
    return counts


@njit(cache=True)
def counts_sorted(cdf, s):
    """Counts of the uniforms s (K, n), each row sorted ascending; cdf[k, -1] must be inf."""
    k_count, v_count = cdf.shape
    n = s.shape[1]
    counts = np.empty((k_count, v_count), dtype=np.float32)
    for k in range(k_count):
        c = cdf[k]
        sk = s[k]
        j = 0
        prev = 0
        for v in range(v_count - 1):
            cv = c[v]
            while j < n and sk[j] < cv:
                j += 1
            counts[k, v] = j - prev
            prev = j
        counts[k, v_count - 1] = n - prev
    return counts


@njit(cache=True, fastmath=True)
def _sum_exp(row, mx, tmp, bits):
    """sum_j exp(row[j] - mx) in float32: exp by 2^n * poly(z), |z| <= ln2/2 (rel. err ~1e-7),
    written so that LLVM vectorises it (libm exp does not vectorise here)."""
    n = row.shape[0]
    for j in range(n):
        x = row[j] - mx
        if x < _EXP_FLOOR:
            x = _EXP_FLOOR
        y = x * _LOG2E
        nf = np.floor(y + np.float32(0.5))
        z = (y - nf) * _LN2
        tmp[j] = np.float32(1.0) + z * (np.float32(1.0) + z * (np.float32(0.5) + z * (
            np.float32(1.0 / 6) + z * (np.float32(1.0 / 24) + z * (
                np.float32(1.0 / 120) + z * np.float32(1.0 / 720))))))
        bits[j] = (np.int32(nf) + 127) << 23  # the float32 2^nf
    scale = bits.view(np.float32)
    s = np.float32(0.0)
    for j in range(n):
        s += tmp[j] * scale[j]
    return s


@njit(cache=True, fastmath=True)
def _row_pair(counts, i0, i1, logp_t, log_mult, r0, r1):
    """r0, r1 = log_mult + counts[i0 | i1] @ logp_t. Four codebook rows per pass and two output
    rows at once: each loaded log p feeds two FMAs and each stored row value four (the plain
    one-row form is bound by its stores)."""
    v = counts.shape[1]
    d = logp_t.shape[1]
    v4 = v - v % 4
    r0[:] = log_mult
    r1[:] = log_mult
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


@njit(cache=True, fastmath=True)
def eq3_terms(counts, logp_t, log_mult, own, log_k, out):
    """out[i] = L[i, own[i]] - log((1/K) sum_u mult_u exp L[i, u]) with L = counts @ logp_t,
    u over the distinct particles (multiplicity mult_u), two rows at a time in L1."""
    k = counts.shape[0]
    d = logp_t.shape[1]
    r0 = np.empty(d, dtype=np.float32)
    r1 = np.empty(d, dtype=np.float32)
    tmp = np.empty(d, dtype=np.float32)
    bits = np.empty(d, dtype=np.int32)
    for i in range(0, k, 2):
        i1 = min(i + 1, k - 1)  # odd K: the last row is evaluated twice
        _row_pair(counts, i, i1, logp_t, log_mult, r0, r1)
        out[i] = _row_term(r0, own[i], log_mult, log_k, tmp, bits)
        out[i1] = _row_term(r1, own[i1], log_mult, log_k, tmp, bits)
