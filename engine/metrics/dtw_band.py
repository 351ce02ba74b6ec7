"""Band DP kernels of the exact cyclic-shift DTW (`engine.metrics.dtw_invariant`).

A band is a column interval [L[i], R[i]] per target row of the doubled grid (target rows,
candidate repeated twice along the columns), both nondecreasing. `band_dp` solves one shift
inside a band by anti-diagonals (vectorized along each diagonal; a fixed cost per diagonal)
and `band_rows` by rows (no per-diagonal cost, but a serial dependency along each row: the
cheaper one on narrow bands); both keep the whole band for `backtrack`. `relaxed_bound` and
`relaxed_bound_rows` are the same two sweeps of the subtree lower bound (start and end free,
plus the `coverage` term, read at each end as a bound per shift), keeping two or three lines
only. The caller picks the sweep by the band's cell count; the values are identical (every
cell is min(three neighbours) + distance, whatever the order).
"""

from __future__ import annotations

import numpy as np
from numba import njit, uint64

__all__ = ["backtrack", "band_dp", "band_rows", "coverage", "diagonal_step", "min3", "relaxed_bound",
           "relaxed_bound_rows", "slack"]


@njit(cache=True, nogil=True, inline="always")
def min3(a, b, c):
    """min(a, b, c) as two compare-selects (vminsd/vminpd; no NaN handling needed)."""
    v = a if a < b else b
    return v if v < c else c


@njit(cache=True, nogil=True, inline="always")
def _diagonal_rows(L, R, k, ilo, ihi):
    """(ilo, ihi): the first and last target rows of the band on anti-diagonal i + j = k,
    advanced from the previous diagonal's (both only grow)."""
    n = L.shape[0]
    while R[ilo] + ilo < k:
        ilo += 1
    while ihi + 1 < n and L[ihi + 1] + ihi + 1 <= k:
        ihi += 1
    return ilo, ihi


@njit(cache=True, nogil=True, inline="always")
def diagonal_step(tx, ty, rx, ry, buf, b0, b1, b2, k, ilo, ihi):
    """The band cells ilo..ihi of anti-diagonal i + j = k: D = min(three neighbours) +
    distance into slots b0 + 1 .., the slots either side +inf. b0, b1, b2 (uint64): the slot
    of cell ilo - 1 on this diagonal and the two before; rx, ry: the reversed doubled
    candidate (column k - i is contiguous in i)."""
    one = uint64(1)
    p0 = uint64(rx.shape[0] - 1 - k + ilo)
    t0 = uint64(ilo)
    for t in range(ihi - ilo + 1):
        ut = uint64(t)
        ex = tx[t0 + ut] - rx[p0 + ut]
        ey = ty[t0 + ut] - ry[p0 + ut]
        buf[b0 + ut + one] = min3(buf[b1 + ut], buf[b1 + ut + one], buf[b2 + ut]) + (ex * ex + ey * ey)
    buf[b0] = np.inf
    buf[b0 + uint64(ihi - ilo + 2)] = np.inf


@njit(cache=True, nogil=True)
def band_dp(tx, ty, rx, ry, s, L, R, buf, base):
    """Squared DTW of shift `s` on the doubled grid restricted to columns [L[i], R[i]].

    rx, ry: (2m,) doubled candidate, reversed (rx[p] = x of column 2m - 1 - p).
    L, R: (n,) nondecreasing band bounds with L[0] == s and R[n-1] == s + m - 1.
    buf: flat ((n + m) * (n + 2),) scratch; on return D(i, j) on the band is at
    buf[(i + j - s + 1) * (n + 2) + i + 1] = buf[base[i] + j * (n + 2)] (diagonal-major,
    slot 0 and the slot past each diagonal's end hold +inf).
    """
    n = tx.shape[0]
    W = rx.shape[0]
    m = W // 2
    nd = n + m - 1
    inf = np.inf
    st = uint64(n + 2)
    one = uint64(1)
    for i in range(n):
        base[i] = (1 - s) * (n + 2) + i * (n + 3) + 1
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
        ilo, ihi = _diagonal_rows(L, R, k, ilo, ihi)
        b0 = uint64(q + 1) * st + uint64(ilo)  # slot of cell ilo - 1 on diagonal q
        diagonal_step(tx, ty, rx, ry, buf, b0, b0 - st, b0 - st - st, k, ilo, ihi)
    return buf[uint64(nd) * st + uint64(n)]


@njit(cache=True, nogil=True)
def band_rows(tx, ty, cx2, cy2, L, R, buf, base):
    """`band_dp` swept by rows: no per-diagonal overhead, so cheaper on narrow bands (the
    left neighbour is a serial dependency). Same values. cx2, cy2: (2m,) doubled candidate.

    Rows are packed: row i holds columns L[i] - 1 (+inf) .. R[i + 1] (the part past R[i] is
    +inf for the next row to read), so buf needs cells + 2m + n slots. On return D(i, j) on
    the band is at buf[base[i] + j].
    """
    n = tx.shape[0]
    inf = np.inf
    off = 0
    for i in range(n):
        base[i] = off + 1 - L[i]
        off += (R[i + 1] if i + 1 < n else R[i]) - L[i] + 2
    buf[base[0] + L[0] - 1] = inf
    v = 0.0
    for j in range(L[0], R[0] + 1):  # row 0 from the start cell (0, L[0])
        ex = tx[0] - cx2[j]
        ey = ty[0] - cy2[j]
        v = v + (ex * ex + ey * ey)
        buf[base[0] + j] = v
    for i in range(1, n):
        p = uint64(base[i - 1] + L[i])  # slot of (i - 1, L[i])
        c = uint64(base[i] + L[i])
        for j in range(R[i - 1] + 1, R[i] + 1):  # read above the previous row's band
            buf[base[i - 1] + j] = inf
        buf[c - uint64(1)] = inf
        x0 = tx[i]
        y0 = ty[i]
        v = inf  # the left neighbour, kept in a register along the row
        cj = uint64(L[i])
        for t in range(R[i] - L[i] + 1):
            ut = uint64(t)
            ex = x0 - cx2[cj + ut]
            ey = y0 - cy2[cj + ut]
            v = min3(buf[p + ut], buf[p + ut - uint64(1)], v) + (ex * ex + ey * ey)
            buf[c + ut] = v
    return buf[base[n - 1] + R[n - 1]]


@njit(cache=True, nogil=True)
def backtrack(buf, base, B, L, R, lo, hi):
    """Row intervals lo[i]..hi[i] of one optimal path of a band DP whose D(i, j) is at
    buf[base[i] + j * B] (`band_dp`: B = n + 2; `band_rows`: B = 1), last call."""
    n = L.shape[0]
    inf = np.inf
    i = n - 1
    j = R[n - 1]
    lo[i] = j
    hi[i] = j
    while i > 0:
        o = base[i] + j * B  # slot of (i, j)
        u = base[i - 1] + j * B  # slot of (i - 1, j)
        vd = buf[u - B] if L[i - 1] <= j - 1 <= R[i - 1] else inf  # (i-1, j-1)
        vu = buf[u] if j <= R[i - 1] else inf  # (i-1, j)
        vl = buf[o - B] if j - 1 >= L[i] else inf  # (i, j-1)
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
    lo[0] = L[0]


@njit(cache=True, nogil=True)
def coverage(tx, ty, cx2, cy2, a, b, L, R, C):
    """The coverage term of the relaxed bounds of the shifts a < k < b: C[x] for
    a + m < x < b + m is the sum over the columns a + m < c < x of the band's cheapest cell
    in column c (0 for a column outside the band). A path of the relaxed DP from column s to
    column e misses (or adds) exactly the columns between e + 1 and s + m - 1, all inside
    that window; only differences C[s + m] - C[e + 1] are used. C: (2m + 1,)."""
    m = cx2.shape[0] // 2
    w0 = a + m + 1
    w1 = b + m - 2
    inf = np.inf
    for x in range(w0, w1 + 2):
        C[x] = inf
    for i in range(tx.shape[0]):
        if R[i] < w0:
            continue
        x0 = tx[i]
        y0 = ty[i]
        j0 = max(L[i], w0)
        uj = uint64(j0)
        one = uint64(1)
        for t in range(min(R[i], w1) + 1 - j0):  # unsigned offsets: no wraparound check, vectorizes
            ut = uint64(t)
            ex = x0 - cx2[uj + ut]
            ey = y0 - cy2[uj + ut]
            d = ex * ex + ey * ey
            c = C[uj + ut + one]
            C[uj + ut + one] = (d if d < c else c) + 0.0  # a plain store, not a masked one (slow on AMD)
    C[w0] = 0.0
    for x in range(w0, w1 + 1):
        C[x + 1] = C[x] + (C[x + 1] if C[x + 1] < inf else 0.0)


@njit(cache=True, nogil=True, inline="always")
def slack(total, v):
    """A margin above the rounding error of a relaxed bound of value v whose coverage terms
    sum to at most `total` (that error is about 1e-13 relative to total + v): subtracted, it
    keeps the bound at most every shift's computed value."""
    return 1e-10 * (total + abs(v))


@njit(cache=True, nogil=True, inline="always")
def _live_limit(total, bound):
    """The largest cost, less the coverage still to be credited (which never decreases along a
    path: each column's own cell costs at least the band's cheapest cell of it), of a
    relaxed-bound cell that can still lead to an end within `bound`: c with
    c - 2 slack(total, c) <= bound, i.e. bound plus twice the rounding margin of `slack`
    (rounded up; +inf for an infinite bound). Bounds are never negative."""
    return (bound + 2e-10 * total) / (1.0 - 2e-10) * (1.0 + 1e-15)


@njit(cache=True, nogil=True, inline="always")
def _credit(C, j, w0):
    """The coverage credit C[j + 1] of column j (0 left of the window, where C is not set)."""
    return C[j + 1] if j + 1 > w0 else 0.0


@njit(cache=True, nogil=True)
def relaxed_bound(tx, ty, rx, ry, a, b, L, R, C, diag, bound, prof):
    """Lower bound on the squared DTW of every shift a < k < b, or +inf once it exceeds `bound`;
    prof[k] for a < k < b: a lower bound on shift k alone (the ends restricted to its own).

    The band DP over [L[i], R[i]] with the start free in columns a + 1 .. b - 1 of row 0 and
    the end free in columns a + m .. b + m - 2 of row n - 1 (a superset of each shift's
    paths), plus a coverage term: a path from column s to column e pays
    C[s + m] - C[e + 1] (`coverage`), the band's cheapest cells of the columns it misses out
    of the m that a shift's path covers (zero for a shift's own path: s = k, e = k + m - 1).
    Without it the free ends let a path skip much of the candidate. The minimum is at most
    every shift's value; the rounding of the extra terms is covered by `slack`. The same DP
    read at one end e gives prof[e - m + 1]: the paths ending where shift e - m + 1 ends (its
    own among them), whatever their start, so a lower bound on that shift alone.

    Swept by anti-diagonals like `band_dp` (the inner loop vectorizes; three diagonals are
    kept), each diagonal only between its first and last live cells (`_live_limit`: a cell whose
    cost less the coverage still to be credited exceeds `bound` leads to no end within it;
    a live cell's cheapest neighbour is live, so the live cells of a diagonal lie within one
    row of the live ones of the two before, and every value at most `bound` is computed
    exactly). An end that no live path reaches gets prof +inf, and the call returns +inf,
    every prof +inf, once no live cell is left: each then exceeds `bound`.
    rx, ry: (2m,) doubled candidate, reversed; diag: (3 * (n + 2),) scratch; prof: (m,).
    """
    n = tx.shape[0]
    W = rx.shape[0]
    m = W // 2
    inf = np.inf
    st = uint64(n + 2)
    one = uint64(1)
    total = C[b + m - 1]
    w0 = a + m + 1
    limit = _live_limit(total, bound)
    for i in range(3 * (n + 2)):
        diag[i] = inf
    for k in range(a + 1, b):
        prof[k] = inf  # an end that no live path reaches
    e_lo = max(a + m, L[n - 1])
    e_hi = min(b + m - 2, R[n - 1])
    lb = inf
    ilo = 0
    ihi = 0
    lo1 = n  # first and last live rows of the previous diagonal and the one before (none: n, -1)
    hi1 = -1
    lo2 = n
    hi2 = -1
    top = 0  # the last row computed on the previous diagonal
    c0 = uint64(0)  # this diagonal, the previous one, the one before
    c1 = uint64(1)
    c2 = uint64(2)
    for k in range(L[0], n + e_hi):
        ilo, ihi = _diagonal_rows(L, R, k, ilo, ihi)
        if k >= b and lo1 == n and lo2 == n:  # no live cell on the last two diagonals, no start to come
            break
        lo = ilo if k < b else max(ilo, min(lo1, lo2 + 1))
        hi = min(ihi, max(hi1, hi2) + 1, top + 1) if k > L[0] else ihi  # lo > hi: nothing (a diagonal step)
        b0 = c0 * st + uint64(lo)  # slot of cell lo - 1 on this diagonal
        diagonal_step(tx, ty, rx, ry, diag, b0, c1 * st + uint64(lo), c2 * st + uint64(lo), k, lo, hi)
        if lo == 0 and k < b:  # a free start cell (0, k)
            ex = tx[0] - rx[W - 1 - k]
            ey = ty[0] - ry[W - 1 - k]
            v = C[k + m] + (ex * ex + ey * ey)
            w = diag[b0 + one]
            diag[b0 + one] = v if v < w else w
        top = hi
        live_lo = lo
        while live_lo <= hi and not diag[c0 * st + uint64(live_lo + 1)] - _credit(C, k - live_lo, w0) <= limit:
            live_lo += 1
        live_hi = hi
        while live_hi >= live_lo and not diag[c0 * st + uint64(live_hi + 1)] - _credit(C, k - live_hi, w0) <= limit:
            live_hi -= 1
        if live_lo > live_hi:
            live_lo = n
            live_hi = -1
        lo2, hi2, lo1, hi1 = lo1, hi1, live_lo, live_hi
        if live_hi == n - 1 and k >= n - 1 + e_lo:  # a live free end cell (n - 1, k - n + 1)
            v = diag[c0 * st + uint64(n)] - C[k - n + 2]
            lb = v if v < lb else lb
            prof[k - n + 2 - m] = v - slack(total, v)
        tmp = c2
        c2 = c1
        c1 = c0
        c0 = tmp
    return lb - slack(total, lb) if lb < inf else inf  # +inf: every prof is still +inf


@njit(cache=True, nogil=True)
def relaxed_bound_rows(tx, ty, cx2, cy2, a, b, L, R, C, rows, bound, prof):
    """`relaxed_bound` swept by rows (the same value and prof); every cell is computed, and it
    stops with +inf as soon as a whole row holds no live cell (`_live_limit`). cx2, cy2: (2m,)
    doubled candidate; rows: flat (2 * (2m + 1),) scratch; prof: (m,).
    """
    n = tx.shape[0]
    W = cx2.shape[0]
    m = W // 2
    st = W + 1  # one row; column j of row r is slot r * st + j + 1
    inf = np.inf
    total = C[b + m - 1]
    w0 = a + m + 1
    limit = _live_limit(total, bound)
    for k in range(a + 1, b):
        prof[k] = inf  # an end that no live path reaches
    rows[L[0]] = inf
    low = inf
    v = inf
    for j in range(L[0], R[0] + 1):
        ex = tx[0] - cx2[j]
        ey = ty[0] - cy2[j]
        if j < b:  # a free start cell (0, j)
            v = v if v < C[j + m] else C[j + m]
        v = v + (ex * ex + ey * ey)
        rows[j + 1] = v
        c = v - _credit(C, j, w0)
        low = c if c < low else low
    if not low <= limit:
        return inf
    for i in range(1, n):
        pb = ((i - 1) & 1) * st
        cb = (i & 1) * st
        for j in range(R[i - 1] + 1, R[i] + 1):  # read above the previous row's band
            rows[pb + j + 1] = inf
        rows[pb + L[i - 1]] = inf
        rows[cb + L[i]] = inf
        x0 = tx[i]
        y0 = ty[i]
        low = inf
        v = inf  # the left neighbour, kept in a register along the row
        base = uint64(L[i])
        up = uint64(pb) + base  # slot of column j - 1 in the previous row
        cur = uint64(cb) + base + uint64(1)
        for t in range(R[i] - L[i] + 1):
            ut = uint64(t)
            ex = x0 - cx2[base + ut]
            ey = y0 - cy2[base + ut]
            v = min3(rows[up + ut + uint64(1)], rows[up + ut], v) + (ex * ex + ey * ey)
            rows[cur + ut] = v
            c = v - _credit(C, L[i] + t, w0)
            low = c if c < low else low
        if not low <= limit:
            return inf
    o = ((n - 1) & 1) * st
    lb = inf
    for j in range(max(a + m, L[n - 1]), min(b + m - 2, R[n - 1]) + 1):
        v = rows[o + j + 1] - C[j + 1]
        if v <= limit:
            lb = v if v < lb else lb
            prof[j - m + 1] = v - slack(total, v)
    return lb - slack(total, lb) if lb < inf else inf  # +inf: every prof is still +inf
