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
recursion (band DP + backtrack); the 16 shifts between two solved pivots share their band
and run as one row-order DP with one SIMD lane per shift (`_leaf_lanes`). (2) Before a
subtree is solved, its relaxed bound (`engine.metrics.dtw_band.relaxed_bound`: its band DP
with the start and end free within the subtree's shifts, a superset of their paths, plus the
cheapest cost of covering the candidate columns that a path with free ends misses, which is
zero for a shift's own path; less a margin for rounding) is compared with the best value
found so far, and a subtree whose bound is strictly larger is skipped. Without the coverage
term the free ends let a path skip much of the candidate and the bound of a wide subtree is
weak (about half the best value); with it the bound of the whole cycle is within a few
percent of the direction's minimum. Subtrees of at most _PRUNE_SPAN pivot gaps are tested,
and every subtree, the whole cycle first, when the bound passed in (the other direction's
best so far) is below the direction's first value. (3) The band DPs (`engine.metrics.dtw_band`)
sweep a band of fewer than _ROW_CELLS cells by rows and a wider one by anti-diagonals (the
paths of nearby shifts mostly coincide, so most bands are a few cells wide; a diagonal sweep
pays a fixed cost on each of the n + m - 1 diagonals); both give the same values. The
invariant caller (`engine.metrics.dtw_kernels.invariant_into`) rolls each direction so that
its shift 0 starts at the candidate point nearest the target's start and runs `cyclic_start`
of both directions first. Call A the direction with the smaller first value v0 and B the
other: B's whole-cycle bound (`cyclic_finish` with `only_bound`, against v0 of A) decides
the order. If it is clearly below A's v0, B finishes first (`cyclic_finish` with v0 of A
as its bound and the bound passed in, not computed again), then A with the best value so
far; otherwise A first, then B, whose whole cycle is skipped without another DP if its
bound exceeds A's best. Both orders are exact: a shift is only ever dropped when its bound
is strictly above a value computed in one of the directions (the bound passed in is A's v0
or the best value of the direction finished first). Memory: O(n (n + m)) for the
invariant kernel, in one `scratch` per call (a batch shares one).
"""

from __future__ import annotations

import numpy as np
from numba import njit, uint64

from engine.metrics.dtw_band import (
    ABANDON_EVERY,
    backtrack,
    band_dp,
    band_rows,
    coverage,
    min3,
    relaxed_bound,
    relaxed_bound_rows,
)

_LANES = 16  # shifts solved together at the leaves of the cyclic recursion
_PRUNE_SPAN = 8  # subtrees of at most this many pivot gaps are tried against a bound
_ROW_CELLS = 4000  # bands of fewer cells are swept by rows, wider ones by anti-diagonals


@njit(cache=True, nogil=True, inline="always")
def _row_low(rows, cb, lo, hi, acc, nl):
    """The smallest cost of any lane in columns lo..hi of the `_leaf_lanes` row at slot cb
    (acc: (_LANES,) scratch; nl == _LANES, opaque to the full unroller)."""
    NL = _LANES
    for l in range(NL):
        acc[l] = np.inf
    for j in range(lo, hi + 1):
        co = uint64(cb + (j + 1) * NL)
        for l in range(nl):
            ul = uint64(l)
            v = rows[co + ul]
            w = acc[ul]
            acc[ul] = v if v < w else w
    low = np.inf
    for l in range(NL):
        low = acc[l] if acc[l] < low else low
    return low


@njit(cache=True, nogil=True)
def _leaf_lanes(tx, ty, cx2, cy2, a, b, L, R, rows, vals, bound):
    """vals[k] for the shifts a < k < b (at most _LANES) at once, one SIMD lane per shift.

    Row-order DP over the band [L[i], R[i]] between the solved paths of shifts a and b;
    lane l starts at (0, a + 1 + l), which alone makes it that shift's band DP (cells left
    of the start stay +inf; cells right of its end column cannot reach the end cell).
    Every ABANDON_EVERY rows, if all of the row's costs exceed `bound` the DP stops and the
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
                rows[co + ul] = min3(rows[po + ul], rows[go + ul], rows[fo + ul]) + d
        if i % ABANDON_EVERY == 0 and i < n - 1:
            if _row_low(rows, cb, L[i], R[i], acc, nl) > bound:
                for l in range(cnt):
                    vals[a + 1 + l] = inf
                return
    o = ((n - 1) & 1) * st
    for l in range(cnt):
        vals[a + 1 + l] = rows[o + (ks[l] + m) * NL + l]


@njit(cache=True, nogil=True)
def _doubled(cx, cy):
    """(cx2, cy2, rx, ry): the (m,) candidate repeated twice, and that reversed, all (2m,)."""
    m = cx.shape[0]
    W = 2 * m
    cx2 = np.empty(W)
    cy2 = np.empty(W)
    rx = np.empty(W)
    ry = np.empty(W)
    for p in range(W):
        cx2[p] = cx[p % m]
        cy2[p] = cy[p % m]
        rx[p] = cx[(W - 1 - p) % m]
        ry[p] = cy[(W - 1 - p) % m]
    return cx2, cy2, rx, ry


@njit(cache=True, nogil=True)
def path_store(n, m):
    """(lo, hi): room for the paths of the pivots 0..n_piv (`cyclic_start`, `cyclic_finish`)."""
    n_piv = (m + _LANES) // (_LANES + 1)  # pivot(u) = min(u * (_LANES + 1), m)
    return np.empty((n_piv + 1, n), dtype=np.int64), np.empty((n_piv + 1, n), dtype=np.int64)


@njit(cache=True, nogil=True, inline="always")
def _scratch_sizes(n, m):
    """Lengths of `scratch`'s arrays for an (n,) target and (m,) candidate."""
    return ((n + m) * (n + 2), _ROW_CELLS + 2 * m + n, 2 * (2 * m + 1) * _LANES, 3 * (n + 2), n, 2 * m + 1)


@njit(cache=True, nogil=True)
def scratch(n, m):
    """The scratch arrays of `cyclic_start` / `cyclic_finish` for an (n,) target and (m,)
    candidate, allocated once by the caller (large blocks freed and allocated again can cost
    page faults): the diagonal-major band, the packed rows of a narrow band, the leaf rows,
    the bound's diagonals, the band's row offsets, the coverage sums."""
    s = _scratch_sizes(n, m)
    return (np.empty(s[0]), np.empty(s[1]), np.empty(s[2]), np.empty(s[3]), np.empty(s[4], dtype=np.int64),
            np.empty(s[5]))


@njit(cache=True, nogil=True)
def scratch_for(work, n, m):
    """Views of a larger `scratch` sized exactly for an (n,) target and (m,) candidate."""
    buf, rbuf, rows, diag, base, cov = work
    s = _scratch_sizes(n, m)
    return buf[:s[0]], rbuf[:s[1]], rows[:s[2]], diag[:s[3]], base[:s[4]], cov[:s[5]]


@njit(cache=True, nogil=True)
def cyclic_start(tx, ty, cx, cy, lo, hi, work):
    """Squared DTW of shift 0 on the full grid; stores its path and the path's translate by
    m (the last pivot) in `path_store`'s lo, hi. work: `scratch`."""
    n = tx.shape[0]
    m = cx.shape[0]
    rx, ry = _doubled(cx, cy)[2:]
    buf = work[0]
    L = np.zeros(n, dtype=np.int64)
    R = np.full(n, m - 1, dtype=np.int64)
    base = work[4]
    v = band_dp(tx, ty, rx, ry, L[0], L, R, buf, base)  # L[0] == 0: not a literal
    backtrack(buf, base, n + 2, L, R, lo[0], hi[0])
    for i in range(n):
        lo[-1, i] = lo[0, i] + m
        hi[-1, i] = hi[0, i] + m
    return v


@njit(cache=True, nogil=True, inline="always")
def _band_between(lo, hi, ua, ub, a, b, m, L, R):
    """L, R = the band of every shift strictly between pivots a = ua * G and b = ub * G
    (the stored paths of ua and ub, clamped to those shifts' columns); returns its cells."""
    cells = 0
    for i in range(L.shape[0]):
        la = lo[ua, i]
        rb = hi[ub, i]
        L[i] = la if la > a + 1 else a + 1
        R[i] = rb if rb < b + m - 2 else b + m - 2
        cells += R[i] - L[i] + 1
    return cells


@njit(cache=True, nogil=True, inline="always")
def _subtree_bound(tx, ty, cx2, cy2, rx, ry, a, b, L, R, cells, best, work):
    """The relaxed bound of the shifts a < k < b in their band L, R (`cells` cells) against
    `best` (`engine.metrics.dtw_band.relaxed_bound`, swept by rows below _ROW_CELLS)."""
    rows, diag, cov = work[2], work[3], work[5]
    coverage(tx, ty, cx2, cy2, a, b, L, R, cov)
    if cells < _ROW_CELLS:
        return relaxed_bound_rows(tx, ty, cx2, cy2, a, b, L, R, cov, rows, best)
    return relaxed_bound(tx, ty, rx, ry, a, b, L, R, cov, diag, best)


@njit(cache=True, nogil=True, inline="always")
def _solve_pivot(tx, ty, cx2, cy2, rx, ry, ua, uk, ub, k, L, R, lo, hi, work):
    """Squared DTW of pivot shift k = uk * G inside the band L, R of pivots ua < uk < ub
    (narrowed here to shift k's columns); stores its optimal path, clamped between the
    neighbours' (which keeps the stored paths ordered), as lo[uk], hi[uk]."""
    n = tx.shape[0]
    m = cx2.shape[0] // 2
    buf, rbuf, base = work[0], work[1], work[4]
    cells = 0
    for i in range(n):
        if L[i] < k:
            L[i] = k
        if R[i] > k + m - 1:
            R[i] = k + m - 1
        cells += R[i] - L[i] + 1
    if cells < _ROW_CELLS:
        v = band_rows(tx, ty, cx2, cy2, L, R, rbuf, base)
        backtrack(rbuf, base, 1, L, R, lo[uk], hi[uk])
    else:
        v = band_dp(tx, ty, rx, ry, k, L, R, buf, base)
        backtrack(buf, base, n + 2, L, R, lo[uk], hi[uk])
    for i in range(n):
        lo[uk, i] = min(max(lo[uk, i], lo[ua, i]), lo[ub, i])
        hi[uk, i] = min(max(hi[uk, i], hi[ua, i]), hi[ub, i])
    return v


@njit(cache=True, nogil=True)
def cyclic_values(tx, ty, cx, cy, vals, bound, prune):
    """vals[k] = squared DTW of the target against the candidate rolled by -k, k < m:
    `cyclic_start`, then `cyclic_finish`."""
    lo, hi = path_store(tx.shape[0], cx.shape[0])
    work = scratch(tx.shape[0], cx.shape[0])
    v0 = cyclic_start(tx, ty, cx, cy, lo, hi, work)
    cyclic_finish(tx, ty, cx, cy, vals, v0, bound, prune, -np.inf, False, lo, hi, work)


@njit(cache=True, nogil=True)
def cyclic_finish(tx, ty, cx, cy, vals, v0, bound, prune, lb0, only_bound, lo, hi, work):
    """vals[k] = squared DTW of the target against the candidate rolled by -k, k < m, given
    shift 0's value v0 and the paths lo, hi of `cyclic_start` (work: `scratch`).

    Maes' divide and conquer on the doubled grid (module docstring) over "pivot" shifts
    u * (_LANES + 1); the _LANES shifts between two solved pivots go through `_leaf_lanes`.
    With `prune`, a subtree of at most _PRUNE_SPAN pivot gaps whose band lower bound
    exceeds min(bound, best value so far) is skipped and its shifts get +inf: exact for
    the minimum (a skipped shift is strictly worse than one computed or than `bound`).
    lb0: the whole cycle's bound if the caller has it (used instead of computing it again),
    else -inf. With `only_bound` (and `prune`), returns just that whole-cycle bound (+inf
    once it exceeds `bound`; vals untouched but vals[0]), else -inf.
    """
    n = tx.shape[0]
    m = cx.shape[0]
    G = _LANES + 1
    cx2, cy2, rx, ry = _doubled(cx, cy)
    n_piv = lo.shape[0] - 1
    rows = work[2]
    L = np.empty(n, dtype=np.int64)
    R = np.empty(n, dtype=np.int64)
    vals[0] = v0
    best = v0 if v0 < bound else bound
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
        cells = _band_between(lo, hi, ua, ub, a, b, m, L, R)
        lb = -np.inf
        if prune and ua == 0 and ub == n_piv and lb0 > -np.inf:  # the whole cycle's, passed in
            lb = lb0
        elif prune and (ub - ua <= _PRUNE_SPAN or bound < v0 or only_bound):  # any span vs the other direction
            lb = _subtree_bound(tx, ty, cx2, cy2, rx, ry, a, b, L, R, cells, best, work)
        if only_bound:
            return lb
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
        vals[k] = _solve_pivot(tx, ty, cx2, cy2, rx, ry, ua, uk, ub, k, L, R, lo, hi, work)
        if vals[k] < best:
            best = vals[k]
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
    return -np.inf
