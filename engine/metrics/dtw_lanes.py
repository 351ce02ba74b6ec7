"""The leaves of the exact cyclic-shift DTW (`engine.metrics.dtw_invariant`): the LANES shifts
between two solved pivot shifts, solved together in one row-order DP over their shared band,
one SIMD lane per shift (same normalization and DTW definition as `engine.metrics.dtw`)."""

from __future__ import annotations

import numpy as np
from numba import njit, uint64

from engine.metrics.dtw_band import min3

__all__ = ["LANES", "leaf_lanes"]

LANES = 16  # shifts solved together at the leaves of the cyclic recursion
_ABANDON_EVERY = 8  # the leaves test for abandoning every this many rows


@njit(cache=True, nogil=True, inline="always")
def _row_low(rows, cb, lo, hi, acc, nl):
    """The smallest cost of any lane in columns lo..hi of the `leaf_lanes` row at slot cb
    (acc: (LANES,) scratch; nl == LANES, opaque to the full unroller)."""
    NL = LANES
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
def leaf_lanes(tx, ty, cx2, cy2, a, b, L, R, rows, vals, bound):
    """vals[k] for the shifts a < k < b (at most LANES) at once, one SIMD lane per shift.

    Row-order DP over a band [L[i], R[i]] that holds an optimal path of each of those shifts
    (between the solved paths of two pivots, narrowed to their columns);
    lane l starts at (0, a + 1 + l), which alone makes it that shift's band DP (cells left
    of the start stay +inf; cells right of its end column cannot reach the end cell).
    Every _ABANDON_EVERY rows, if all of the row's costs exceed `bound` the DP stops and the
    shifts get +inf (costs never decrease along a path, in floating point too).
    cx2, cy2: (2m,) doubled candidate; rows: flat (2 * (2m + 1) * LANES,) scratch.
    """
    n = tx.shape[0]
    W = cx2.shape[0]
    m = W // 2
    NL = LANES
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
        if i % _ABANDON_EVERY == 0 and i < n - 1:
            if _row_low(rows, cb, L[i], R[i], acc, nl) > bound:
                for l in range(cnt):
                    vals[a + 1 + l] = inf
                return
    o = ((n - 1) & 1) * st
    for l in range(cnt):
        vals[a + 1 + l] = rows[o + (ks[l] + m) * NL + l]
