"""Dynamic time warping between planar curves: plain, batched, and phase/direction invariant.

Definitions (all distances are in units of the target's RMS radius, i.e. dimensionless):

- Normalization: N(X) = (X - mean_target) / rms_target with rms_target = sqrt(var_x + var_y)
  (population variances of the TARGET), applied to both curves.
- DTW exactly as ``tslearn.metrics.dtw``: the square root of the summed squared Euclidean
  point distances along the optimal warping path, both ends pinned, steps (1,0), (0,1), (1,1).
- Invariant DTW: for a closed candidate, the minimum over all m cyclic start shifts and both
  traversal directions; for an open candidate, the minimum over both directions.

Kernels: the plain kernel sweeps anti-diagonals (cells on one are independent, so the inner
loop vectorizes) and keeps three diagonals: O(n m) time, O(n) memory. The invariant kernel is
Maes' divide and conquer for cyclic alignment (M. Maes, "On a cyclic string-to-string
correction problem", IPL 35, 1990) carried over to DTW on the doubled grid (target rows,
candidate repeated twice along the columns): shift 0 is solved on the full grid, shift m is
its translate, and the middle shift of two solved shifts a < b is solved inside the band
[lo_a(i), hi_b(i)] between their optimal paths, recursively: O(n m log m).

Why the band is exact. Write a warping path as per-row column intervals [lo_i, hi_i]. The
row-wise max (and min) of two paths is again a path, and the two together cover exactly the
same multiset of cells as the originals, so cost(max) + cost(min) = cost(P) + cost(Q). If P_a
is optimal for shift a and Q for shift k > a, min(Q, P_a) is a path for shift a, hence costs
at least cost(P_a), hence max(Q, P_a) is an optimal path for k (symmetrically with P_b on the
right). So shift k has an optimal path Q* = min(max(Q, P_a), P_b) inside the band; the
recursion stores that clamped path (not the one backtracked), which keeps every stored path
optimal and the stored paths ordered (lo and hi both monotone in the shift), as the argument
needs at the next level. Every shift's value is therefore the exact DP optimum, and equals
the brute force (`dtw_invariant_bruteforce`) up to rounding in the order of additions on tied
paths (~1e-15 relative; in practice bit-identical).

Speed-ups that keep it exact. (1) Only "pivot" shifts 0, 17, 34, ... go through the
recursion (band DP + backtrack); the 16 shifts between two solved pivots share their band and
run as one row-order DP with one SIMD lane per shift (`_leaf_lanes`). (2) Before a small
subtree is solved, a lower bound valid for every shift in it (each such path visits the
columns common to those shifts: the sum of their minimum cell costs over the band, summed in
path order so it bounds the floating-point sums too) is compared with the best value found so
far; a subtree whose bound is strictly larger is skipped. The reversed direction starts with
the forward direction's best as its bound. Memory: O(n (n + m)) for the invariant kernel.
"""

from __future__ import annotations

from dataclasses import dataclass
from collections.abc import Sequence

import numpy as np
from numba import njit, prange, uint64

__all__ = [
    "DTWAlignment",
    "dtw",
    "dtw_align",
    "dtw_batch",
    "dtw_invariant_bruteforce",
    "dtw_shift_values",
]

_LANES = 16  # shifts solved together at the leaves of the cyclic recursion
_PRUNE_SPAN = 8  # subtrees of at most this many pivot gaps are tried against a bound
_ABANDON_EVERY = 8  # leaf DPs test for early abandoning every this many rows
_CLOSED_GAP_FACTOR = 3.0  # closed iff |last - first| <= this x median segment length


@dataclass(frozen=True)
class DTWAlignment:
    """Invariant DTW result: `value`, and the candidate order that achieves it.

    The best-matching candidate is ``c = candidate[::-1] if reversed else candidate``
    followed by ``np.roll(c, -shift, axis=0)`` (so that its first point is ``c[shift]``);
    ``dtw(target, that) == value``. `closed` says whether cyclic shifts were searched (for an
    open candidate `shift` is always 0). Unpacks as ``value, shift, reversed``.
    """

    value: float
    shift: int
    reversed: bool
    closed: bool

    def __iter__(self):
        yield self.value
        yield self.shift
        yield self.reversed


# ----------------------------------------------------------------------------------------
# validation, normalization, closedness
# ----------------------------------------------------------------------------------------

_OK, _BAD_TARGET, _BAD_CANDIDATE, _FLAT_TARGET = 0, 1, 2, 3


def _as_curve(x, name: str) -> np.ndarray:
    """(k, 2) float64 C-contiguous view-or-copy of `x` (k >= 1); raises ValueError otherwise."""
    a = np.ascontiguousarray(x, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] < 1:
        raise ValueError(f"{name} must have shape (k, 2) with k >= 1, got {np.shape(x)}")
    return a


def _raise_status(status: int, what: str = "candidate") -> None:
    if status == _BAD_TARGET:
        raise ValueError("target contains non-finite values")
    if status == _BAD_CANDIDATE:
        raise ValueError(f"{what} contains non-finite values")
    if status == _FLAT_TARGET:
        raise ValueError("target curve has zero spread (all points equal); cannot normalize")


@njit(cache=True, nogil=True)
def _all_finite(p):
    for i in range(p.shape[0]):
        if not (np.isfinite(p[i, 0]) and np.isfinite(p[i, 1])):
            return False
    return True


@njit(cache=True, nogil=True)
def _target_stats(t):
    """(mean_x, mean_y, rms) of a (n, 2) target: rms = sqrt(var_x + var_y), population."""
    n = t.shape[0]
    sx = 0.0
    sy = 0.0
    for i in range(n):
        sx += t[i, 0]
        sy += t[i, 1]
    mx = sx / n
    my = sy / n
    vx = 0.0
    vy = 0.0
    for i in range(n):
        dx = t[i, 0] - mx
        dy = t[i, 1] - my
        vx += dx * dx
        vy += dy * dy
    return mx, my, np.sqrt((vx + vy) / n)


@njit(cache=True, nogil=True)
def _normalize(p, mx, my, rms):
    """(k, 2) points -> normalized coordinates (x, y), each (k,): (p - mean) / rms."""
    k = p.shape[0]
    x = np.empty(k)
    y = np.empty(k)
    for i in range(k):
        x[i] = (p[i, 0] - mx) / rms
        y[i] = (p[i, 1] - my) / rms
    return x, y


@njit(cache=True, nogil=True)
def _prepare(t, c):
    """Validate and normalize a pair: (status, tx, ty, cx, cy), all by the target's stats."""
    e = np.empty(0)
    if not _all_finite(t):
        return _BAD_TARGET, e, e, e, e
    if not _all_finite(c):
        return _BAD_CANDIDATE, e, e, e, e
    mx, my, rms = _target_stats(t)
    if not rms > 0.0:
        return _FLAT_TARGET, e, e, e, e
    tx, ty = _normalize(t, mx, my, rms)
    cx, cy = _normalize(c, mx, my, rms)
    return _OK, tx, ty, cx, cy


@njit(cache=True, nogil=True)
def _is_closed(c):
    """Closedness of a (m, 2) curve: gap |last - first| <= 3 x median segment length."""
    m = c.shape[0]
    if m < 3:
        return False
    seg = np.empty(m - 1)
    for i in range(m - 1):
        dx = c[i + 1, 0] - c[i, 0]
        dy = c[i + 1, 1] - c[i, 1]
        seg[i] = np.sqrt(dx * dx + dy * dy)
    dx = c[m - 1, 0] - c[0, 0]
    dy = c[m - 1, 1] - c[0, 1]
    return np.sqrt(dx * dx + dy * dy) <= _CLOSED_GAP_FACTOR * np.median(seg)


@njit(cache=True, nogil=True)
def _closed_flags(flat, offsets, out):
    for k in range(out.shape[0]):
        out[k] = _is_closed(flat[offsets[k]:offsets[k + 1]])


# ----------------------------------------------------------------------------------------
# numba kernels
# ----------------------------------------------------------------------------------------


@njit(cache=True, nogil=True, inline="always")
def _min3(a, b, c):
    """min(a, b, c) as two compare-selects (vminsd/vminpd; no NaN handling needed)."""
    v = a if a < b else b
    return v if v < c else c


@njit(cache=True, nogil=True)
def _dtw_sq(tx, ty, cx, cy):
    """Squared DTW cost of the (n,) target against the (m,) candidate coordinates.

    Anti-diagonal sweep: buffer slot i + 1 of diagonal k holds D(i, k - i); slot 0 and the
    slot past the diagonal's end are +inf, so the inner loop needs no branches.
    """
    n = tx.shape[0]
    m = cx.shape[0]
    inf = np.inf
    rx = np.empty(m)
    ry = np.empty(m)
    for p in range(m):  # reversed candidate: column k - i is contiguous in i
        rx[p] = cx[m - 1 - p]
        ry[p] = cy[m - 1 - p]
    buf = np.full((3, n + 2), inf)
    dx = tx[0] - cx[0]
    dy = ty[0] - cy[0]
    buf[1, 1] = dx * dx + dy * dy
    one = uint64(1)
    c0 = 0  # diagonal k
    c1 = 1  # diagonal k - 1
    c2 = 2  # diagonal k - 2
    for k in range(1, n + m - 1):
        lo = k - m + 1
        if lo < 0:
            lo = 0
        hi = k
        if hi > n - 1:
            hi = n - 1
        d0 = buf[c0]
        d1 = buf[c1]
        d2 = buf[c2]
        ulo = uint64(lo)
        uoff = uint64(m - 1 - k + lo)
        for t in range(hi - lo + 1):
            ut = uint64(t)
            i = ulo + ut
            p = uoff + ut
            ex = tx[i] - rx[p]
            ey = ty[i] - ry[p]
            a = d1[i]  # (i-1, j)
            b = d1[i + one]  # (i, j-1)
            c = d2[i]  # (i-1, j-1)
            s = a if a < b else b
            s = s if s < c else c
            d0[i + one] = s + (ex * ex + ey * ey)
        d0[hi + 2] = inf
        tmp = c2
        c2 = c1
        c1 = c0
        c0 = tmp
    return buf[c1, n]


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
def _band_lower_bound(tx, ty, cx2, cy2, L, R, c_lo, c_hi, colmin):
    """Lower bound on the squared DTW of any path inside the band [L[i], R[i]] that visits
    every column c_lo..c_hi (and every row): the sum of those columns' minimum cell costs
    over the band (the same over rows when n > m, whichever is larger). Summed in path
    order, so it also bounds the floating-point path sums. colmin: (2m,) scratch.
    """
    n = tx.shape[0]
    m = cx2.shape[0] // 2
    inf = np.inf
    for j in range(L[0], R[n - 1] + 1):
        colmin[j] = inf
    rows_lb = 0.0
    for i in range(n):
        x0 = tx[i]
        y0 = ty[i]
        base = uint64(L[i])
        for t in range(R[i] - L[i] + 1):
            j = base + uint64(t)
            ex = x0 - cx2[j]
            ey = y0 - cy2[j]
            d = ex * ex + ey * ey
            v = colmin[j]
            colmin[j] = d if d < v else v
        if n > m:  # rows are the longer side: their bound is the tighter one
            rmin = inf
            for j in range(L[i], R[i] + 1):
                ex = x0 - cx2[j]
                ey = y0 - cy2[j]
                d = ex * ex + ey * ey
                rmin = d if d < rmin else rmin
            rows_lb += rmin
    cols_lb = 0.0
    for j in range(c_lo, c_hi + 1):
        cols_lb += colmin[j]
    return cols_lb if cols_lb > rows_lb else rows_lb


@njit(cache=True, nogil=True)
def _cyclic_values(tx, ty, cx, cy, vals, bound, prune):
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
    colmin = np.empty(W)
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
            lb = _band_lower_bound(tx, ty, cx2, cy2, L, R, b - 1, a + m, colmin)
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


@njit(cache=True, nogil=True)
def _invariant_sq(tx, ty, cx, cy, closed, out):
    """Squared invariant DTW; out[0] = value, out[1] = shift, out[2] = 1.0 if reversed."""
    m = cx.shape[0]
    rcx = cx[::-1].copy()
    rcy = cy[::-1].copy()
    if not closed:
        f = _dtw_sq(tx, ty, cx, cy)
        r = _dtw_sq(tx, ty, rcx, rcy)
        out[0] = f if f <= r else r
        out[1] = 0.0
        out[2] = 0.0 if f <= r else 1.0
        return
    vals = np.empty(m)
    best = np.inf
    prune = m > 0  # True, as a runtime value: one compiled specialization of the callee
    _cyclic_values(tx, ty, cx, cy, vals, np.inf, prune)
    for k in range(m):
        if vals[k] < best:
            best = vals[k]
            out[1] = k
            out[2] = 0.0
    _cyclic_values(tx, ty, rcx, rcy, vals, best, prune)
    for k in range(m):
        if vals[k] < best:
            best = vals[k]
            out[1] = k
            out[2] = 1.0
    out[0] = best


@njit(cache=True, nogil=True)
def _bruteforce_values(tx, ty, cx, cy, vals):
    """vals[k] = squared plain DTW against the candidate rolled by -k (one plain DP each)."""
    m = cx.shape[0]
    sx = np.empty(m)
    sy = np.empty(m)
    for k in range(m):
        for j in range(m):
            sx[j] = cx[(j + k) % m]
            sy[j] = cy[(j + k) % m]
        vals[k] = _dtw_sq(tx, ty, sx, sy)


@njit(cache=True, nogil=True, parallel=True)
def _batch(tx, ty, fx, fy, offsets, invariant, closed, out):
    """out[c] = (plain or invariant) DTW of the target against flat candidate c, the rows
    offsets[c]:offsets[c+1] of (fx, fy); closed[c] per candidate (invariant only)."""
    for c in prange(out.shape[0]):
        s = offsets[c]
        e = offsets[c + 1]
        if invariant:
            res = np.empty(3)
            _invariant_sq(tx, ty, fx[s:e], fy[s:e], closed[c], res)
            out[c] = np.sqrt(res[0])
        else:
            out[c] = np.sqrt(_dtw_sq(tx, ty, fx[s:e], fy[s:e]))


# ----------------------------------------------------------------------------------------
# public API
# ----------------------------------------------------------------------------------------


def _prepare_pair(target, candidate):
    """(c, tx, ty, cx, cy): the validated raw candidate and the normalized pair."""
    t = _as_curve(target, "target")
    c = _as_curve(candidate, "candidate")
    status, tx, ty, cx, cy = _prepare(t, c)
    _raise_status(status)
    return c, tx, ty, cx, cy


def _resolve_closed(closed, c: np.ndarray) -> bool:
    return bool(_is_closed(c)) if closed is None else bool(closed)


def dtw(target, candidate, invariant: bool = False, closed: bool | None = None) -> float:
    """DTW of (n, 2) `target` vs (m, 2) `candidate`, in target-RMS units (dimensionless).

    Both curves are normalized by the target's mean and RMS radius first. With
    ``invariant=True`` the minimum over both traversal directions and, for a closed candidate,
    over all m cyclic start shifts; `closed` (None = auto-detect: end gap <= 3 x median
    segment) only matters then.
    """
    c, tx, ty, cx, cy = _prepare_pair(target, candidate)
    if not invariant:
        return float(np.sqrt(_dtw_sq(tx, ty, cx, cy)))
    out = np.empty(3)
    _invariant_sq(tx, ty, cx, cy, _resolve_closed(closed, c), out)
    return float(np.sqrt(out[0]))


def dtw_align(target, candidate, closed: bool | None = None) -> DTWAlignment:
    """Invariant DTW of (n, 2) `target` vs (m, 2) `candidate` and the shift/direction used.

    Ties are broken towards the forward direction, then the smallest shift.
    """
    c, tx, ty, cx, cy = _prepare_pair(target, candidate)
    is_closed = _resolve_closed(closed, c)
    out = np.empty(3)
    _invariant_sq(tx, ty, cx, cy, is_closed, out)
    return DTWAlignment(float(np.sqrt(out[0])), int(out[1]), bool(out[2] > 0.5), is_closed)


def dtw_shift_values(target, candidate, reversed: bool = False) -> np.ndarray:
    """(m,) DTW of `target` vs every cyclic shift k of `candidate` (rolled by -k), via Maes.

    With ``reversed=True`` the candidate is reversed before shifting.
    """
    c, tx, ty, cx, cy = _prepare_pair(target, candidate)
    if reversed:
        cx, cy = cx[::-1].copy(), cy[::-1].copy()
    vals = np.empty(c.shape[0])
    _cyclic_values(tx, ty, cx, cy, vals, np.inf, False)
    return np.sqrt(vals)


def dtw_invariant_bruteforce(target, candidate, closed: bool | None = None) -> float:
    """Reference invariant DTW by exhaustion: one plain DP per shift and direction (testing).

    Same normalization and closedness rule as `dtw`; O(n m^2) for a closed candidate.
    """
    c, tx, ty, cx, cy = _prepare_pair(target, candidate)
    rx = cx[::-1].copy()
    ry = cy[::-1].copy()
    if not _resolve_closed(closed, c):
        return float(np.sqrt(min(_dtw_sq(tx, ty, cx, cy), _dtw_sq(tx, ty, rx, ry))))
    m = c.shape[0]
    fwd = np.empty(m)
    rev = np.empty(m)
    _bruteforce_values(tx, ty, cx, cy, fwd)
    _bruteforce_values(tx, ty, rx, ry, rev)
    return float(np.sqrt(min(fwd.min(), rev.min())))


def _pack(candidates) -> tuple[np.ndarray, np.ndarray]:
    """Candidates as (flat (M, 2) float64, offsets (N + 1,) int64)."""
    if isinstance(candidates, np.ndarray) and candidates.ndim == 3:
        arr = np.ascontiguousarray(candidates, dtype=np.float64)
        n_c, m, d = arr.shape
        if d != 2 or m < 1:
            raise ValueError(f"candidates must have shape (N, m, 2), got {arr.shape}")
        return arr.reshape(n_c * m, 2), np.arange(n_c + 1, dtype=np.int64) * m
    curves = [_as_curve(c, f"candidates[{i}]") for i, c in enumerate(candidates)]
    offsets = np.zeros(len(curves) + 1, dtype=np.int64)
    np.cumsum([c.shape[0] for c in curves], out=offsets[1:])
    flat = np.concatenate(curves, axis=0) if curves else np.empty((0, 2))
    return flat, offsets


def dtw_batch(
    target,
    candidates: np.ndarray | Sequence[np.ndarray],
    invariant: bool = False,
    closed: bool | np.ndarray | Sequence[bool] | None = None,
) -> np.ndarray:
    """(N,) float64 DTW of (n, 2) `target` vs each candidate, parallel over candidates.

    `candidates`: an (N, m, 2) array or a sequence of (m_i, 2) arrays. `closed` (only used
    with ``invariant=True``): None (auto-detect per candidate), a bool, or an (N,) bool array.
    Bit-for-bit the values of `dtw` one by one.
    """
    t = _as_curve(target, "target")
    flat, offsets = _pack(candidates)
    n_c = offsets.shape[0] - 1
    status, tx, ty, fx, fy = _prepare(t, flat)
    _raise_status(status, "candidates")
    out = np.empty(n_c)
    if n_c == 0:
        return out
    if not invariant:
        _batch(tx, ty, fx, fy, offsets, False, np.zeros(n_c, dtype=np.bool_), out)
        return out
    if closed is None:
        flags = np.empty(n_c, dtype=np.bool_)
        _closed_flags(flat, offsets, flags)
    elif np.ndim(closed) == 0:
        flags = np.full(n_c, bool(closed))
    else:
        flags = np.asarray(closed, dtype=np.bool_).reshape(-1)
        if flags.shape[0] != n_c:
            raise ValueError(f"closed has {flags.shape[0]} entries for {n_c} candidates")
    _batch(tx, ty, fx, fy, offsets, True, flags, out)
    return out
