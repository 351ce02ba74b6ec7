"""The DTW kernels (numba): validation and normalization of a pair, the plain DP, the
invariant minimum over start shifts and directions, and their batches.

Coordinates are normalized by the target's mean and RMS radius sqrt(var_x + var_y) before any
DP (`prepare`); a status code reports a bad input (`engine.metrics.dtw` raises on it).
"""

from __future__ import annotations

import numpy as np
from numba import njit, uint64

from engine.metrics.dtw_invariant import cyclic_finish, cyclic_start, path_store, profiles, scratch, scratch_for

OK, BAD_TARGET, BAD_CANDIDATE, FLAT_TARGET = 0, 1, 2, 3  # prepare's status codes
_SWAP = 0.99  # the other direction finishes first if its whole-cycle bound is below this * v0

__all__ = ["BAD_CANDIDATE", "BAD_TARGET", "FLAT_TARGET", "OK", "align_values", "all_finite",
           "batch_values", "bruteforce_values", "dtw_sq", "invariant_into", "invariant_sq", "longest",
           "nearest_start", "normalize", "prepare", "rolled", "target_stats"]


@njit(cache=True, nogil=True)
def all_finite(p):
    for i in range(p.shape[0]):
        if not (np.isfinite(p[i, 0]) and np.isfinite(p[i, 1])):
            return False
    return True


@njit(cache=True, nogil=True)
def target_stats(t):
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
def normalize(p, mx, my, rms):
    """(k, 2) points -> normalized coordinates (x, y), each (k,): (p - mean) / rms."""
    k = p.shape[0]
    x = np.empty(k)
    y = np.empty(k)
    for i in range(k):
        x[i] = (p[i, 0] - mx) / rms
        y[i] = (p[i, 1] - my) / rms
    return x, y


@njit(cache=True, nogil=True)
def prepare(t, c):
    """Validate and normalize a pair: (status, tx, ty, cx, cy), all by the target's stats."""
    e = np.empty(0)
    if not all_finite(t):
        return BAD_TARGET, e, e, e, e
    if not all_finite(c):
        return BAD_CANDIDATE, e, e, e, e
    mx, my, rms = target_stats(t)
    if not rms > 0.0:
        return FLAT_TARGET, e, e, e, e
    tx, ty = normalize(t, mx, my, rms)
    cx, cy = normalize(c, mx, my, rms)
    return OK, tx, ty, cx, cy


# ----------------------------------------------------------------------------------------
# numba kernels
# ----------------------------------------------------------------------------------------


@njit(cache=True, nogil=True)
def dtw_sq(tx, ty, cx, cy):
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
def nearest_start(tx, ty, cx, cy):
    """Index of the (m,) candidate point nearest the target's first point: the first guess."""
    best = np.inf
    g = 0
    for j in range(cx.shape[0]):
        ex = tx[0] - cx[j]
        ey = ty[0] - cy[j]
        d = ex * ex + ey * ey
        if d < best:
            best = d
            g = j
    return g


@njit(cache=True, nogil=True)
def rolled(cx, cy, g):
    """The (m,) candidate rolled so that its point g comes first: (sx, sy)."""
    m = cx.shape[0]
    sx = np.empty(m)
    sy = np.empty(m)
    for j in range(m):
        sx[j] = cx[(j + g) % m]
        sy[j] = cy[(j + g) % m]
    return sx, sy


@njit(cache=True, nogil=True)
def invariant_sq(tx, ty, cx, cy, closed, out):
    """Squared invariant DTW; out[0] = value, out[1] = shift, out[2] = 1.0 if reversed
    (`invariant_into` with its own scratch)."""
    invariant_into(tx, ty, cx, cy, closed, out, scratch(tx.shape[0], cx.shape[0]))


@njit(cache=True, nogil=True, inline="always")
def invariant_into(tx, ty, cx, cy, closed, out, work):
    """Squared invariant DTW; out[0] = value, out[1] = shift, out[2] = 1.0 if reversed.
    work: `scratch` of this target and candidate size. Inlined into its callers (numba IR),
    so a first run compiles it once inside `align_values`, not once more on its own.

    Each direction is rolled so that its first full DP (`cyclic_start`) is at the point
    nearest the target's start (the likely best shift). Both first DPs run before either
    recursion. The direction with the smaller first value (a) finishes first, so that the
    other one prunes against its best, unless the other one's whole-cycle bound (computed
    here against a's first value, and passed on) is below _SWAP times it: then that one
    finishes first, bounded by a's first value, and a prunes against its best. Ties go to
    the forward direction, then the smallest shift (a pruned shift is strictly worse than
    the minimum, so it never hides a tie).
    """
    n = tx.shape[0]
    m = cx.shape[0]
    rcx = cx[::-1].copy()
    rcy = cy[::-1].copy()
    if not closed:
        f = dtw_sq(tx, ty, cx, cy)
        r = dtw_sq(tx, ty, rcx, rcy)
        out[0] = f if f <= r else r
        out[1] = 0.0
        out[2] = 0.0 if f <= r else 1.0
        return
    g = np.array([nearest_start(tx, ty, cx, cy), nearest_start(tx, ty, rcx, rcy)])
    fx, fy = rolled(cx, cy, g[0])
    rx, ry = rolled(rcx, rcy, g[1])
    flo, fhi = path_store(n, m)
    rlo, rhi = path_store(n, m)
    xs, ys, los, his = (fx, rx), (fy, ry), (flo, rlo), (fhi, rhi)  # by direction: one call site each
    profs = profiles(work, m)
    v0 = np.empty(2)
    for d in range(2):
        v0[d] = cyclic_start(tx, ty, xs[d], ys[d], los[d], his[d], work)
    a = 1 if v0[1] < v0[0] else 0  # the direction with the smaller first value
    vals = np.empty((2, m))
    lb = np.inf
    first = a
    best = np.inf
    for step in range(3):  # the other direction's whole-cycle bound, then the two finishes
        d = 1 - a if step == 0 else (first if step == 1 else 1 - first)
        lb0 = lb if step > 0 and d != a else -np.inf
        r = cyclic_finish(tx, ty, xs[d], ys[d], vals[d], v0[d], v0[a] if step == 0 else best, True, lb0,
                          step == 0, los[d], his[d], work, profs[d])
        if step == 0:
            lb = r
            first = 1 - a if lb < _SWAP * v0[a] else a
            best = np.inf if first == a else v0[a]
            continue
        for k in range(m):
            best = vals[d, k] if vals[d, k] < best else best
    best = np.inf
    for d in range(2):  # forward first, then by shift of the unrolled candidate
        for k in range(m):
            v = vals[d, (k - g[d]) % m]
            if v < best:
                best = v
                out[1] = k
                out[2] = float(d)
    out[0] = best


@njit(cache=True, nogil=True)
def bruteforce_values(tx, ty, cx, cy, vals):
    """vals[k] = squared plain DTW against the candidate rolled by -k (one plain DP each)."""
    for k in range(cx.shape[0]):
        sx, sy = rolled(cx, cy, k)
        vals[k] = dtw_sq(tx, ty, sx, sy)


@njit(cache=True, nogil=True)
def longest(offsets):
    """The most rows of one candidate in a flat batch (0 for none)."""
    m = 0
    for c in range(offsets.shape[0] - 1):
        m = max(m, offsets[c + 1] - offsets[c])
    return m


@njit(cache=True, nogil=True)
def batch_values(tx, ty, fx, fy, offsets, out):
    """out[c] = plain DTW of the target against flat candidate c, the rows
    offsets[c]:offsets[c+1] of (fx, fy). Serial: `run_chunks` runs it on row ranges in
    threads. (The invariant batch is `align_values`: one compiled entry point over the
    invariant kernel, not two, on a first run.)"""
    for c in range(out.shape[0]):
        out[c] = np.sqrt(dtw_sq(tx, ty, fx[offsets[c]:offsets[c + 1]], fy[offsets[c]:offsets[c + 1]]))


@njit(cache=True, nogil=True)
def align_values(tx, ty, fx, fy, offsets, closed, out):
    """out[c] = (invariant DTW, shift, 1.0 if reversed) of flat candidate c (`batch_values`'s
    rows); closed[c] per candidate. One scratch for the batch."""
    work = scratch(tx.shape[0], longest(offsets))
    res = np.empty(3)
    for c in range(out.shape[0]):
        s = offsets[c]
        e = offsets[c + 1]
        invariant_into(tx, ty, fx[s:e], fy[s:e], closed[c], res, scratch_for(work, tx.shape[0], e - s))
        out[c, 0] = np.sqrt(res[0])
        out[c, 1] = res[1]
        out[c, 2] = res[2]
