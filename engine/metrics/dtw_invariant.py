"""Exact cyclic-shift DTW kernels: Maes' divide and conquer on the doubled grid.

Used by `engine.metrics.dtw` for the invariant DTW of a closed candidate (same normalization and DTW
definition as there; all inputs are normalized coordinates). `cyclic_values` computes the
squared DTW of the target against every cyclic shift of the candidate.

The kernel is Maes' divide and conquer for cyclic alignment (M. Maes, "On a cyclic
string-to-string correction problem", IPL 35, 1990) carried over to DTW on the doubled grid
(target rows, candidate repeated twice along the columns): shift 0 is solved on the full grid,
shift m is its translate, and the middle shift of two solved shifts a < b is solved inside
the band [lo_a(i), hi_b(i)] between their optimal paths, recursively: O(n m log m).

Why the band is exact. Write a warping path as per-row column intervals [lo_i, hi_i]. The
row-wise max (and min) of two paths is again a path, and the two together cover exactly the
same multiset of cells as the originals, so cost(max) + cost(min) = cost(P) + cost(Q). If P_a
is optimal for shift a and Q for shift k > a, min(Q, P_a) is a path for shift a, hence costs
at least cost(P_a), hence max(Q, P_a) is an optimal path for k (symmetrically with P_b on the
right). So shift k has an optimal path Q* = min(max(Q, P_a), P_b) inside the band; the
recursion stores that clamped path (not the one backtracked), which keeps every stored path
optimal and the stored paths ordered (lo and hi both monotone in the shift), as the argument
needs at the next level. Every shift's value is therefore the exact DP optimum, and equals
the brute force (`engine.metrics.dtw.dtw_invariant_bruteforce`) up to rounding in the order of
additions on tied paths (~1e-15 relative; in practice bit-identical).

Speed-ups that keep it exact. (1) Only "pivot" shifts 0, 17, 34, ... go through the
recursion (band DP + backtrack); the 16 shifts between two solved pivots share their band and
run as one row-order DP with one SIMD lane per shift (`_leaf_lanes`). (2) Before a small
subtree is solved, `_relaxed_lower_bound` (its band DP with the start and end free within the
subtree's shifts: a superset of their paths, summed in the same order, so it bounds the
floating-point values too) is compared with the best value found so far; a subtree whose
bound is strictly larger is skipped. The caller (`engine.dtw`) solves each direction from the
shift nearest the target's start point, and the reversed direction starts with the forward
direction's best as its bound. Memory: O(n (n + m)) for the invariant kernel.
"""

from __future__ import annotations

import numpy as np
from numba import njit, uint64

_LANES = 16  # shifts solved together at the leaves of the cyclic recursion
_PRUNE_SPAN = 8  # subtrees of at most this many pivot gaps are tried against a bound
_ABANDON_EVERY = 8  # leaf DPs test for early abandoning every this many rows


@njit(cache=True, nogil=True, inline="always")
def _min3(a, b, c):
    """min(a, b, c) as two compare-selects (vminsd/vminpd; no NaN handling needed)."""
    v = a if a < b else b
    return v if v < c else c


@njit(cache=True, nogil=True)
def _band_dp(tx, ty, rx, ry, s, L, R, buf):
    """Squared DTW of shift `s` on the doubled grid restricted to columns [L[i], R[i]].

    rx, ry: (2m,) doubled candidate, reversed (rx[p] = x of column 2m - 1 - p).
    L, R: (n,) nondecreasing band bounds with L[0] == s and R[n-1] == s + m - 1.
    buf: flat ((n + m) * (n + 2),) scratch; on return D(i, j) on the band is at
    buf[(i + j - s + 1) * (n + 2) + i + 1] (diagonal-major, slot 0 and the slot past each
    diagonal's end hold +inf).
    """
    n = tx.shape[0]
    W = rx.shape[0]
    m = W // 2
    nd = n + m - 1
    inf = np.inf
    st = uint64(n + 2)
    one = uint64(1)
    for i in range(n + 2):
        buf[i] = inf
    # diagonal 0: the start cell (0, s)
    ex = tx[0] - rx[W - 1 - s]
    ey = ty[0] - ry[W - 1 - s]
    buf[st] = inf
    buf[st + one] = ex * ex + ey * ey
    buf[st + uint64(2)] = inf
    ilo = 0
    ihi = 0
    for q in range(1, nd):
        k = s + q
        while R[ilo] + ilo < k:
            ilo += 1
        while ihi + 1 < n and L[ihi + 1] + ihi + 1 <= k:
            ihi += 1
        b0 = uint64(q + 1) * st + uint64(ilo)  # slot of cell ilo - 1 on diagonal q
        b1 = b0 - st
        b2 = b1 - st
        p0 = uint64(W - 1 - k + ilo)
        t0 = uint64(ilo)
        for t in range(ihi - ilo + 1):
            ut = uint64(t)
            ex = tx[t0 + ut] - rx[p0 + ut]
            ey = ty[t0 + ut] - ry[p0 + ut]
            a = buf[b1 + ut]  # (i-1, j)
            b = buf[b1 + ut + one]  # (i, j-1)
            c = buf[b2 + ut]  # (i-1, j-1)
            v = a if a < b else b
            v = v if v < c else c
            buf[b0 + ut + one] = v + (ex * ex + ey * ey)
        buf[b0] = inf
        buf[b0 + uint64(ihi - ilo + 2)] = inf
    return buf[uint64(nd) * st + uint64(n)]


@njit(cache=True, nogil=True)
def _backtrack(buf, s, L, R, lo, hi):
    """Row intervals lo[i]..hi[i] of one optimal path of `_band_dp`'s last call."""
    n = L.shape[0]
    st = n + 2
    inf = np.inf
    i = n - 1
    j = R[n - 1]
    lo[i] = j
    hi[i] = j
    while i > 0:
        # slot of (i, j) is (i + j - s + 1) * st + i + 1
        base = (i + j - s) * st + i  # slot of (i-1, j) and (i, j-1) minus their offsets
        vd = buf[base - st] if L[i - 1] <= j - 1 <= R[i - 1] else inf  # (i-1, j-1)
        vu = buf[base] if j <= R[i - 1] else inf  # (i-1, j)
        vl = buf[base + 1] if j - 1 >= L[i] else inf  # (i, j-1)
        if vd <= vu and vd <= vl:
            i -= 1
            j -= 1
            hi[i] = j
        elif vu <= vl:
            i -= 1
            hi[i] = j
        else:
            j -= 1
        lo[i] = j
    lo[0] = s


@njit(cache=True, nogil=True)
def _leaf_lanes(tx, ty, cx2, cy2, a, b, L, R, rows, vals, bound):
    """vals[k] for the shifts a < k < b (at most _LANES) at once, one SIMD lane per shift.

    Row-order DP over the band [L[i], R[i]] between the solved paths of shifts a and b;
    lane l starts at (0, a + 1 + l), which alone makes it that shift's band DP (cells left
    of the start stay +inf; cells right of its end column cannot reach the end cell).
    Every _ABANDON_EVERY rows, if all of the row's costs exceed `bound` the DP stops and the
    shifts get +inf (costs never decrease along a path, in floating point too).
    cx2, cy2: (2m,) doubled candidate; rows: flat (2 * (2m + 1) * _LANES,) scratch.
    """
    n = tx.shape[0]
    W = cx2.shape[0]
    m = W // 2
    NL = _LANES
    uNL = uint64(NL)
    st = (W + 1) * NL  # one row
    inf = np.inf
    cnt = b - a - 1
    ks = np.empty(NL, dtype=np.int64)
    acc = np.empty(NL)
    nl = rows.shape[0] // (2 * (W + 1))  # == NL, but opaque to the full unroller
    for l in range(NL):
        ks[l] = a + 1 + l if l < cnt else b - 1
    # row 0 (slot of column j in row r: r * st + (j + 1) * NL, lanes innermost)
    x0 = tx[0]
    y0 = ty[0]
    for l in range(NL):
        rows[L[0] * NL + l] = inf  # column L[0] - 1
    for j in range(L[0], R[0] + 1):
        ex = x0 - cx2[j]
        ey = y0 - cy2[j]
        d = ex * ex + ey * ey
        o = uint64((j + 1) * NL)
        for l in range(NL):
            ul = uint64(l)
            left = 0.0 if ks[l] == j else rows[o - uNL + ul]
            rows[o + ul] = left + d
    for i in range(1, n):
        pb = ((i - 1) & 1) * st  # row i - 1
        cb = (i & 1) * st
        for j in range(R[i - 1] + 1, R[i] + 1):  # read above the previous row's band
            o = pb + (j + 1) * NL
            for l in range(NL):
                rows[o + l] = inf
        o = pb + L[i - 1] * NL  # column L[i-1] - 1
        for l in range(NL):
            rows[o + l] = inf
        o = cb + L[i] * NL  # column L[i] - 1 of this row
        for l in range(NL):
            rows[o + l] = inf
        x0 = tx[i]
        y0 = ty[i]
        for j in range(L[i], R[i] + 1):
            ex = x0 - cx2[j]
            ey = y0 - cy2[j]
            d = ex * ex + ey * ey
            po = uint64(pb + (j + 1) * NL)
            go = po - uNL
            co = uint64(cb + (j + 1) * NL)
            fo = co - uNL
            for l in range(nl):  # runtime trip count: left to the loop vectorizer
                ul = uint64(l)
                rows[co + ul] = _min3(rows[po + ul], rows[go + ul], rows[fo + ul]) + d
        if i % _ABANDON_EVERY == 0 and i < n - 1:
            for l in range(NL):
                acc[l] = inf
            for j in range(L[i], R[i] + 1):
                co = uint64(cb + (j + 1) * NL)
                for l in range(nl):
                    ul = uint64(l)
                    v = rows[co + ul]
                    w = acc[ul]
                    acc[ul] = v if v < w else w
            low = inf
            for l in range(NL):
                low = acc[l] if acc[l] < low else low
            if low > bound:
                for l in range(cnt):
                    vals[a + 1 + l] = inf
                return
    o = ((n - 1) & 1) * st
    for l in range(cnt):
        vals[a + 1 + l] = rows[o + (ks[l] + m) * NL + l]


@njit(cache=True, nogil=True)
def _relaxed_lower_bound(tx, ty, rx, ry, a, b, L, R, diag, bound):
    """Lower bound on the squared DTW of every shift a < k < b, or +inf once it exceeds `bound`.

    The band DP over [L[i], R[i]] with the start free in columns a + 1 .. b - 1 of row 0 and
    the end free in columns a + m .. b + m - 2 of row n - 1: the minimum over a superset of
    each shift's paths, with the same additions (rounding is monotone), so it is at most
    every shift's computed value. Swept by anti-diagonals like `_band_dp` (the inner loop
    vectorizes; only three diagonals are kept). Every _ABANDON_EVERY diagonals past the last
    start cell and before the first end cell, it stops with +inf if two consecutive
    diagonals (which every path crosses) exceed `bound` (costs never decrease along a path).
    rx, ry: (2m,) doubled candidate, reversed; diag: (3 * (n + 2),) scratch.
    """
    n = tx.shape[0]
    W = rx.shape[0]
    m = W // 2
    inf = np.inf
    st = uint64(n + 2)
    one = uint64(1)
    for i in range(3 * (n + 2)):
        diag[i] = inf
    e_lo = max(a + m, L[n - 1])
    e_hi = min(b + m - 2, R[n - 1])
    lb = inf
    ilo = 0
    ihi = 0
    c0 = uint64(0)  # this diagonal, the previous one, the one before
    c1 = uint64(1)
    c2 = uint64(2)
    for k in range(L[0], n + e_hi):
        while R[ilo] + ilo < k:
            ilo += 1
        while ihi + 1 < n and L[ihi + 1] + ihi + 1 <= k:
            ihi += 1
        b0 = c0 * st + uint64(ilo)  # slot of cell ilo - 1 on this diagonal
        b1 = c1 * st + uint64(ilo)
        b2 = c2 * st + uint64(ilo)
        p0 = uint64(W - 1 - k + ilo)
        t0 = uint64(ilo)
        for t in range(ihi - ilo + 1):
            ut = uint64(t)
            ex = tx[t0 + ut] - rx[p0 + ut]
            ey = ty[t0 + ut] - ry[p0 + ut]
            diag[b0 + ut + one] = _min3(diag[b1 + ut], diag[b1 + ut + one], diag[b2 + ut]) + (
                ex * ex + ey * ey
            )
        diag[b0] = inf
        diag[b0 + uint64(ihi - ilo + 2)] = inf
        if ilo == 0 and k < b:  # a free start cell (0, k)
            ex = tx[0] - rx[W - 1 - k]
            ey = ty[0] - ry[W - 1 - k]
            diag[b0 + one] = ex * ex + ey * ey
        if ihi == n - 1 and k >= n - 1 + e_lo:  # a free end cell (n - 1, k - n + 1)
            v = diag[c0 * st + uint64(n)]
            lb = v if v < lb else lb
        elif k >= b and k < n - 1 + e_lo and (k - b) % _ABANDON_EVERY == 0:
            low = inf
            for i in range(max(ilo - 1, 0), ihi + 1):
                v = diag[c0 * st + uint64(i + 1)]
                w = diag[c1 * st + uint64(i + 1)]
                v = v if v < w else w
                low = v if v < low else low
            if low > bound:
                return inf
        tmp = c2
        c2 = c1
        c1 = c0
        c0 = tmp
    return lb


@njit(cache=True, nogil=True)
def cyclic_values(tx, ty, cx, cy, vals, bound, prune):
    """vals[k] = squared DTW of the target against the candidate rolled by -k, k < m.

    Maes' divide and conquer on the doubled grid (module docstring) over "pivot" shifts
    u * (_LANES + 1); the _LANES shifts between two solved pivots go through `_leaf_lanes`.
    With `prune`, a subtree of at most _PRUNE_SPAN pivot gaps whose band lower bound
    exceeds min(bound, best value so far) is skipped and its shifts get +inf: exact for
    the minimum (a skipped shift is strictly worse than one computed).
    """
    n = tx.shape[0]
    m = cx.shape[0]
    W = 2 * m
    G = _LANES + 1
    rx = np.empty(W)
    ry = np.empty(W)
    cx2 = np.empty(W)
    cy2 = np.empty(W)
    for p in range(W):
        cx2[p] = cx[p % m]
        cy2[p] = cy[p % m]
        jj = (W - 1 - p) % m
        rx[p] = cx[jj]
        ry[p] = cy[jj]
    n_piv = (m + G - 1) // G  # pivots 0..n_piv, pivot(u) = min(u * G, m)
    buf = np.empty((n + m) * (n + 2))
    rows = np.empty(2 * (W + 1) * _LANES)
    diag = np.empty(3 * (n + 2))
    lo = np.empty((n_piv + 1, n), dtype=np.int64)
    hi = np.empty((n_piv + 1, n), dtype=np.int64)
    L = np.zeros(n, dtype=np.int64)
    R = np.full(n, m - 1, dtype=np.int64)
    vals[0] = _band_dp(tx, ty, rx, ry, L[0], L, R, buf)  # L[0] == 0: not a literal
    best = vals[0] if vals[0] < bound else bound
    _backtrack(buf, 0, L, R, lo[0], hi[0])
    for i in range(n):
        lo[n_piv, i] = lo[0, i] + m
        hi[n_piv, i] = hi[0, i] + m
    sa = np.empty(128, dtype=np.int64)
    sb = np.empty(128, dtype=np.int64)
    sa[0] = 0
    sb[0] = n_piv
    top = 1
    while top > 0:
        top -= 1
        ua = sa[top]
        ub = sb[top]
        a = min(ua * G, m)
        b = min(ub * G, m)
        if b - a < 2:
            continue
        for i in range(n):  # the band of every shift strictly between a and b
            la = lo[ua, i]
            rb = hi[ub, i]
            L[i] = la if la > a + 1 else a + 1
            R[i] = rb if rb < b + m - 2 else b + m - 2
        if prune and ub - ua <= _PRUNE_SPAN:
            lb = _relaxed_lower_bound(tx, ty, rx, ry, a, b, L, R, diag, best)
            if lb > best:
                for k in range(a + 1, b):
                    vals[k] = np.inf
                continue
        if ub - ua == 1:
            _leaf_lanes(tx, ty, cx2, cy2, a, b, L, R, rows, vals, best if prune else np.inf)
            for k in range(a + 1, b):
                if vals[k] < best:
                    best = vals[k]
            continue
        uk = (ua + ub) // 2
        k = uk * G
        for i in range(n):
            if L[i] < k:
                L[i] = k
            if R[i] > k + m - 1:
                R[i] = k + m - 1
        vals[k] = _band_dp(tx, ty, rx, ry, k, L, R, buf)
        if vals[k] < best:
            best = vals[k]
        _backtrack(buf, k, L, R, lo[uk], hi[uk])
        for i in range(n):  # clamp between the neighbours: keeps the stored paths ordered
            v = lo[uk, i]
            if v < lo[ua, i]:
                v = lo[ua, i]
            if v > lo[ub, i]:
                v = lo[ub, i]
            lo[uk, i] = v
            v = hi[uk, i]
            if v < hi[ua, i]:
                v = hi[ua, i]
            if v > hi[ub, i]:
                v = hi[ub, i]
            hi[uk, i] = v
        # the more promising half (smaller value at its outer end) is popped first
        ea = vals[a]
        eb = vals[b] if b < m else vals[0]
        if ea <= eb:
            sa[top] = uk
            sb[top] = ub
            sa[top + 1] = ua
            sb[top + 1] = uk
        else:
            sa[top] = ua
            sb[top] = uk
            sa[top + 1] = uk
            sb[top + 1] = ub
        top += 2
