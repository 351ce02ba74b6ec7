"""The optimal warping path of plain DTW: `dtw_path(target, candidate) -> (value, path)`.

Same definition and normalization as `engine.metrics.dtw` (plain mode): both curves are normalized by
the TARGET's mean and RMS radius sqrt(var_x + var_y); the value is the square root of the
summed squared Euclidean point distances along the optimal warping path, both ends pinned,
steps (1, 0), (0, 1), (1, 1). The path is recovered by backtracking the full accumulated-cost
matrix (kept one anti-diagonal per row, as the sweep computes it) from (n - 1, m - 1) to
(0, 0), preferring the diagonal, then (i - 1, j), then (i, j - 1) on ties (tslearn's order),
so it is tslearn's `dtw_path` path.

The numba kernel `path_kernel` works on preallocated buffers so that batch callers
(`engine.synthesis.alignment`) reuse one cost matrix per thread.
"""

from __future__ import annotations

import numpy as np
from numba import njit, uint64

from engine.metrics.dtw_band import diagonal_step

__all__ = ["band_kernel", "dtw_path", "normalized_pair", "path_kernel", "path_scratch"]


def normalized_pair(target, candidate) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(tn (n, 2), cn (m, 2), mean (2,), rms): both curves as (X - mean) / rms of the target.

    target: (n, 2), candidate: (m, 2) finite float, user units. Raises ValueError for a wrong
    shape, non-finite values or a target with zero spread (as `engine.metrics.dtw` does).
    """
    t = np.ascontiguousarray(target, dtype=np.float64)
    c = np.ascontiguousarray(candidate, dtype=np.float64)
    for name, a, given in (("target", t, target), ("candidate", c, candidate)):
        if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] < 1:
            raise ValueError(f"{name} must have shape (k, 2) with k >= 1, got {np.shape(given)}")
        if not np.isfinite(a).all():
            raise ValueError(f"{name} contains non-finite values")
    mean = t.mean(axis=0)
    rms = float(np.sqrt(((t - mean) ** 2).sum(axis=1).mean()))
    if not rms > 0.0:
        raise ValueError("target curve has zero spread (all points equal); cannot normalize")
    return (t - mean) / rms, (c - mean) / rms, mean, rms


def path_scratch(n: int, m: int) -> np.ndarray:
    """The accumulated-cost scratch `path_kernel` needs for an (n, 2) vs (m, 2) pair (or any
    smaller one): (n + m, n + 2) float64."""
    return np.empty((n + m, n + 2))


@njit(cache=True, nogil=True)
def path_kernel(tn, cn, diag, path):
    """Squared DTW of (n, 2) `tn` vs (m, 2) `cn` (already normalized) and its warping path.

    diag: (>= n + m, >= n + 2) float64 scratch (`path_scratch`): the accumulated cost D(i, j)
    is left in diag[i + j + 1, i + 1], one anti-diagonal per row, row 0 and each diagonal's
    slots before and after it +inf, so the sweep (as `engine.metrics.dtw_kernels.dtw_sq`'s)
    needs no branches and vectorizes; the values are those of the row-by-row recurrence, bit
    for bit. path: (>= n + m - 1, 2) int64 output, rows [0, L) are the index pairs (i, j) from
    (0, 0) to (n - 1, m - 1). Returns (squared cost, L). Raises ValueError for scratch or
    path buffers too small for the pair.
    """
    n = tn.shape[0]
    m = cn.shape[0]
    if diag.shape[0] < n + m or diag.shape[1] < n + 2 or path.shape[0] < n + m - 1:
        raise ValueError("path_kernel: diag must be (>= n + m, >= n + 2), path (>= n + m - 1, 2)")
    inf = np.inf
    tx = np.empty(n)
    ty = np.empty(n)
    for i in range(n):
        tx[i] = tn[i, 0]
        ty[i] = tn[i, 1]
    rx = np.empty(m)
    ry = np.empty(m)
    for p in range(m):  # reversed candidate: column k - i is contiguous in i
        rx[p] = cn[m - 1 - p, 0]
        ry[p] = cn[m - 1 - p, 1]
    w = diag.shape[1]
    flat = diag.reshape(-1)
    for s in range(n + 2):
        flat[s] = inf
    dx = tx[0] - rx[m - 1]
    dy = ty[0] - ry[m - 1]
    flat[w] = inf
    flat[w + 1] = dx * dx + dy * dy
    flat[w + 2] = inf
    uw = uint64(w)
    for k in range(1, n + m - 1):
        lo = max(0, k - m + 1)
        b0 = uint64(k + 1) * uw + uint64(lo)  # the slot of cell lo - 1 on diagonal k (row k + 1)
        diagonal_step(tx, ty, rx, ry, flat, b0, b0 - uw, b0 - uw - uw, k, lo, min(k, n - 1))
    i = n - 1
    j = m - 1
    length = 0
    while True:
        path[length, 0] = i
        path[length, 1] = j
        length += 1
        if i == 0 and j == 0:
            break
        if i == 0:
            j -= 1
        elif j == 0:
            i -= 1
        else:
            k = i + j
            up = diag[k, i]  # D(i-1, j)
            left = diag[k, i + 1]  # D(i, j-1)
            dg = diag[k - 1, i]  # D(i-1, j-1)
            if dg <= up and dg <= left:
                i -= 1
                j -= 1
            elif up <= left:
                i -= 1
            else:
                j -= 1
    for k in range(length // 2):  # backtracked from the end: reverse in place
        a0 = path[k, 0]
        a1 = path[k, 1]
        path[k, 0] = path[length - 1 - k, 0]
        path[k, 1] = path[length - 1 - k, 1]
        path[length - 1 - k, 0] = a0
        path[length - 1 - k, 1] = a1
    return diag[n + m - 1, n], length


@njit(cache=True, nogil=True)
def band_kernel(tn, cn, path, length, radius, cost, out_path):
    """Squared cost and path of the best warping path within `radius` columns of a given one.

    tn (n, 2), cn (m, 2) normalized; path (>= length, 2) a warping path of the same pair
    (rows [0, length)); the band of row i is [min j - radius, max j + radius] over the path's
    pairs in that row. The given path lies in the band, so the result never exceeds its cost
    (it bounds the unconstrained DTW from above). cost: (>= n, >= m) scratch; out_path as in
    `path_kernel` (may not alias `path`). Returns (squared cost, L).
    """
    n = tn.shape[0]
    m = cn.shape[0]
    lo = np.full(n, m, dtype=np.int64)
    hi = np.zeros(n, dtype=np.int64)
    for k in range(length):
        i = path[k, 0]
        j = path[k, 1]
        lo[i] = min(lo[i], j)
        hi[i] = max(hi[i], j)
    for i in range(n):
        lo[i] = max(0, lo[i] - radius)
        hi[i] = min(m - 1, hi[i] + radius)
    inf = np.inf
    # The bands only move right (lo, hi non-decreasing: the path is monotone). Row i reads row
    # i - 1 from `above`, padded with inf where that row has no cell: above[j + 1] = D(i-1, j),
    # and D(-1, -1) = 0 starts the path (D(0, 0) = d).
    above = np.full(m + 2, inf)
    above[0] = 0.0
    row = np.full(m + 2, inf)
    for i in range(n):
        tx = tn[i, 0]
        ty = tn[i, 1]
        left = inf
        for j in range(lo[i], hi[i] + 1):
            dx = tx - cn[j, 0]
            dy = ty - cn[j, 1]
            d = dx * dx + dy * dy
            c = min(min(above[j], above[j + 1]), left) + d  # D(i-1, j-1), D(i-1, j), D(i, j-1)
            cost[i, j] = c
            row[j + 1] = c
            left = c
        if i + 1 < n:  # the next row reads [lo[i+1] - 1, hi[i+1]]: inf outside this band
            row[lo[i]] = inf
            for j in range(hi[i] + 1, hi[i + 1] + 1):
                row[j + 1] = inf
        above, row = row, above
    i = n - 1
    j = m - 1
    size = 0
    while True:
        out_path[size, 0] = i
        out_path[size, 1] = j
        size += 1
        if i == 0 and j == 0:
            break
        diag = cost[i - 1, j - 1] if i > 0 and j > 0 and lo[i - 1] <= j - 1 <= hi[i - 1] else inf
        up = cost[i - 1, j] if i > 0 and lo[i - 1] <= j <= hi[i - 1] else inf
        left = cost[i, j - 1] if j > lo[i] else inf
        if diag <= up and diag <= left and i > 0 and j > 0:
            i -= 1
            j -= 1
        elif up <= left and i > 0:
            i -= 1
        else:
            j -= 1
    for k in range(size // 2):
        a0 = out_path[k, 0]
        a1 = out_path[k, 1]
        out_path[k, 0] = out_path[size - 1 - k, 0]
        out_path[k, 1] = out_path[size - 1 - k, 1]
        out_path[size - 1 - k, 0] = a0
        out_path[size - 1 - k, 1] = a1
    return cost[n - 1, m - 1], size


def dtw_path(target, candidate) -> tuple[float, np.ndarray]:
    """Plain DTW of (n, 2) `target` vs (m, 2) `candidate` and its optimal warping path.

    Returns (value, path): value in target-RMS units, equal to
    ``engine.dtw(target, candidate)``; path (L, 2) int64 index pairs (i into target, j into
    candidate), from (0, 0) to (n - 1, m - 1), each step one of (1, 0), (0, 1), (1, 1).
    """
    tn, cn, _, _ = normalized_pair(target, candidate)
    n, m = tn.shape[0], cn.shape[0]
    path = np.empty((n + m - 1, 2), dtype=np.int64)
    sq, length = path_kernel(tn, cn, path_scratch(n, m), path)
    return float(np.sqrt(sq)), path[:length].copy()
