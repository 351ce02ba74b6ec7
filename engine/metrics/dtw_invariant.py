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
and run as one row-order DP with one SIMD lane per shift (`leaf_lanes`). (2) Bounds per
shift. The relaxed bound of a subtree (`engine.metrics.dtw_band.relaxed_bound`: its band DP
with the start and end free within the subtree's shifts, a superset of their paths, plus the
cheapest cost of covering the candidate columns that a path with free ends misses, which is
zero for a shift's own path; less a margin for rounding) read at each end column is a lower
bound on the one shift that ends there. The whole cycle's, computed first, bounds every
shift (prof); with the coverage term it is within a few percent of a shift's value near the
minimum and far above it elsewhere, so it leaves only a few shifts near the minimum. A
subtree whose shifts all have bounds strictly above the best value so far is skipped, one of
at most _TIGHTEN pivot gaps first gets bounds of its own (its band is narrower, its bounds
tighter), a subtree is split next to the shifts left (`_split`), and a leaf only solves the
span of its shifts left. The bound's DP only sweeps the cells that can still end within the
best value (`relaxed_bound`). Without the coverage term the free ends let a path skip much
of the candidate and the bounds are weak (about half the best value). (3) The band DPs
(`engine.metrics.dtw_band`) sweep a band of fewer than _ROW_CELLS cells by rows and a wider
one by anti-diagonals (the paths of nearby shifts mostly coincide, so most bands are a few
cells wide; a diagonal sweep pays a fixed cost on each of the n + m - 1 diagonals); both give
the same values. The invariant caller (`engine.metrics.dtw_kernels.invariant_into`) rolls
each direction so that its shift 0 starts at the candidate point nearest the target's start
and runs `cyclic_start` of both directions first. Call A the direction with the smaller
first value v0 and B the other: B's whole-cycle bound (`cyclic_finish` with `only_bound`,
against v0 of A, keeping B's bounds per shift) decides the order. If it is clearly below A's
v0, B finishes first (`cyclic_finish` with v0 of A as its bound and the bound passed in, not
computed again), then A with the best value so far; otherwise A first, then B, whose whole
cycle is skipped without another DP if its bound exceeds A's best. Both orders are exact: a
shift is only ever dropped when its bound is strictly above a value computed in one of the
directions (the bound passed in is A's v0 or the best value of the direction finished
first). Memory: O(n (n + m)) for the
invariant kernel, in one `scratch` per call (a batch shares one).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from engine.metrics.dtw_band import (
    backtrack,
    band_dp,
    band_rows,
    coverage,
    relaxed_bound,
    relaxed_bound_rows,
)
from engine.metrics.dtw_lanes import LANES, leaf_lanes

_ROW_CELLS = 8000  # bands of fewer cells are swept by rows, wider ones by anti-diagonals
_TIGHTEN = 4  # subtrees of at most this many pivot gaps get bounds of their own (narrower band)


@njit(cache=True, nogil=True)
def _doubled(cx, cy):
    """(cx2, cy2, rx, ry): the (m,) candidate repeated twice, and that reversed, all (2m,)."""
    m = cx.shape[0]
    W = 2 * m
    cx2 = np.empty(W)
    cy2 = np.empty(W)
    rx = np.empty(W)
    ry = np.empty(W)
    for p in range(m):  # no modulo in the loop: it is called once per first DP and finish
        cx2[p] = cx[p]
        cx2[p + m] = cx[p]
        cy2[p] = cy[p]
        cy2[p + m] = cy[p]
    for p in range(W):
        rx[p] = cx2[W - 1 - p]
        ry[p] = cy2[W - 1 - p]
    return cx2, cy2, rx, ry


@njit(cache=True, nogil=True)
def path_store(n, m):
    """(lo, hi): room for the paths of the pivots 0..n_piv (`cyclic_start`, `cyclic_finish`)."""
    n_piv = (m + LANES) // (LANES + 1)  # pivot(u) = min(u * (LANES + 1), m)
    return np.empty((n_piv + 1, n), dtype=np.int64), np.empty((n_piv + 1, n), dtype=np.int64)


@njit(cache=True, nogil=True, inline="always")
def _scratch_sizes(n, m):
    """Lengths of `scratch`'s arrays for an (n,) target and (m,) candidate."""
    return ((n + m) * (n + 2), _ROW_CELLS + 2 * m + n, 2 * (2 * m + 1) * LANES, 3 * (n + 2), n, 2 * m + 1,
            3 * m)


@njit(cache=True, nogil=True)
def scratch(n, m):
    """The scratch arrays of `cyclic_start` / `cyclic_finish` for an (n,) target and (m,)
    candidate, allocated once by the caller (large blocks freed and allocated again can cost
    page faults): the diagonal-major band, the packed rows of a narrow band, the leaf rows,
    the bound's diagonals, the band's row offsets, the coverage sums, the two directions'
    bounds per shift and a subtree's (`profiles`)."""
    s = _scratch_sizes(n, m)
    return (np.empty(s[0]), np.empty(s[1]), np.empty(s[2]), np.empty(s[3]), np.empty(s[4], dtype=np.int64),
            np.empty(s[5]), np.empty(s[6]))


@njit(cache=True, nogil=True)
def scratch_for(work, n, m):
    """Views of a larger `scratch` sized exactly for an (n,) target and (m,) candidate."""
    buf, rbuf, rows, diag, base, cov, prof = work
    s = _scratch_sizes(n, m)
    return buf[:s[0]], rbuf[:s[1]], rows[:s[2]], diag[:s[3]], base[:s[4]], cov[:s[5]], prof[:s[6]]


@njit(cache=True, nogil=True)
def profiles(work, m):
    """(forward, reversed, subtree): the (m,) views of `scratch` that hold each direction's
    bound per shift (`cyclic_finish`'s prof) and a subtree's own (its scratch)."""
    prof = work[6]
    return prof[:m], prof[m:2 * m], prof[2 * m:3 * m]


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
def _subtree_bound(tx, ty, cx2, cy2, rx, ry, a, b, L, R, cells, best, work, prof):
    """The relaxed bound of the shifts a < k < b in their band L, R (`cells` cells) against
    `best`, and each shift's in prof (`engine.metrics.dtw_band.relaxed_bound`, swept by rows
    below _ROW_CELLS)."""
    rows, diag, cov = work[2], work[3], work[5]
    coverage(tx, ty, cx2, cy2, a, b, L, R, cov)
    if cells < _ROW_CELLS:
        return relaxed_bound_rows(tx, ty, cx2, cy2, a, b, L, R, cov, rows, best, prof)
    return relaxed_bound(tx, ty, rx, ry, a, b, L, R, cov, diag, best, prof)


@njit(cache=True, nogil=True, inline="always")
def _lowest(prof, lo, hi):
    """min(prof[lo:hi]) (+inf when empty)."""
    low = np.inf
    for k in range(lo, hi):
        low = prof[k] if prof[k] < low else low
    return low


@njit(cache=True, nogil=True, inline="always")
def _open_span(prof, a, b, best):
    """(a2, b2): a <= a2 < b2 <= b with every shift a < k < b whose bound (prof) is at most
    best inside a2 < k < b2, as tight as that allows (the band of a < k < b holds their paths,
    narrowed to their columns it holds those of a2 < k < b2)."""
    a2 = a
    while a2 + 1 < b and prof[a2 + 1] > best:
        a2 += 1
    b2 = b
    while b2 - 1 > a2 + 1 and prof[b2 - 1] > best:
        b2 -= 1
    return a2, b2


@njit(cache=True, nogil=True, inline="always")
def _open_leaf(tx, ty, cx2, cy2, a, b, L, R, rows, vals, best, prof):
    """vals[k] for the shifts a < k < b between two solved pivots (band L, R, narrowed here):
    `leaf_lanes` over the span of those whose bound (prof) is at most best (`_open_span`), +inf
    for the others (each strictly above best)."""
    n = tx.shape[0]
    m = cx2.shape[0] // 2
    a2, b2 = _open_span(prof, a, b, best)
    for k in range(a + 1, b):
        vals[k] = np.inf
    for i in range(n):
        L[i] = max(L[i], a2 + 1)
        R[i] = min(R[i], b2 + m - 2)
    leaf_lanes(tx, ty, cx2, cy2, a2, b2, L, R, rows, vals, best)


@njit(cache=True, nogil=True, inline="always")
def _split(prof, ua, ub, m, best):
    """The pivot that splits the subtree of pivots ua < ub: the left end of the first pivot
    gap holding a shift whose bound (prof) is at most best, unless that is ua; else the right
    end of the last such gap, unless that is ub; else the middle pivot. The pivots thus go
    next to the shifts that can still be the minimum, and the rest is skipped whole."""
    G = LANES + 1
    first = -1
    last = -1
    for u in range(ua, ub):
        if _lowest(prof, min(u * G, m) + 1, min((u + 1) * G, m)) <= best:
            first = u if first < 0 else first
            last = u
    if first > ua:
        return first
    if 0 <= last < ub - 1:
        return last + 1
    return (ua + ub) // 2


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
    cyclic_finish(tx, ty, cx, cy, vals, v0, bound, prune, -np.inf, False, lo, hi, work, profiles(work, cx.shape[0])[0])


@njit(cache=True, nogil=True)
def cyclic_finish(tx, ty, cx, cy, vals, v0, bound, prune, lb0, only_bound, lo, hi, work, prof):
    """vals[k] = squared DTW of the target against the candidate rolled by -k, k < m, given
    shift 0's value v0 and the paths lo, hi of `cyclic_start` (work: `scratch`).

    Maes' divide and conquer on the doubled grid (module docstring) over "pivot" shifts
    u * (LANES + 1); the LANES shifts between two solved pivots go through `leaf_lanes`.
    With `prune`, the whole cycle's relaxed bound comes first, with a bound for each shift in
    prof ((m,); kept for the caller); then a subtree whose shifts all have bounds above
    min(bound, best value so far) is skipped and its shifts get +inf (exact for the minimum: a
    skipped shift is strictly worse than one computed or than `bound`), and a subtree is split
    next to the shifts that are left (`_split`). lb0: the whole cycle's bound if the caller
    has it (prof then holds its bounds per shift), else -inf. With `only_bound` (and
    `prune`), returns just that whole-cycle bound (+inf once it exceeds `bound`; vals
    untouched but vals[0]), else -inf.
    """
    n = tx.shape[0]
    m = cx.shape[0]
    G = LANES + 1
    cx2, cy2, rx, ry = _doubled(cx, cy)
    n_piv = lo.shape[0] - 1
    rows = work[2]
    L = np.empty(n, dtype=np.int64)
    R = np.empty(n, dtype=np.int64)
    tight = profiles(work, m)[2]
    vals[0] = v0
    best = v0 if v0 < bound else bound
    sa = np.empty(n_piv + 2, dtype=np.int64)  # each split leaves one more pending subtree
    sb = np.empty(n_piv + 2, dtype=np.int64)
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
        if prune:
            whole = ua == 0 and ub == n_piv  # the whole cycle: a bound for every shift, first
            lb = lb0 if whole else -np.inf
            if (lb0 == -np.inf) if whole else (ub - ua <= _TIGHTEN and _lowest(prof, a + 1, b) <= best):
                lb = _subtree_bound(tx, ty, cx2, cy2, rx, ry, a, b, L, R, cells, best, work, prof if whole else tight)
                if not whole:  # a subtree's band is narrower: its bounds are tighter where they are larger
                    for k in range(a + 1, b):
                        prof[k] = tight[k] if tight[k] > prof[k] else prof[k]
            if only_bound:
                return lb
            if (lb if whole else _lowest(prof, a + 1, b)) > best:
                for k in range(a + 1, b):
                    vals[k] = np.inf
                continue
        if ub - ua == 1:
            if prune:
                _open_leaf(tx, ty, cx2, cy2, a, b, L, R, rows, vals, best, prof)
            else:
                leaf_lanes(tx, ty, cx2, cy2, a, b, L, R, rows, vals, np.inf)
            for k in range(a + 1, b):
                if vals[k] < best:
                    best = vals[k]
            continue
        uk = _split(prof, ua, ub, m, best) if prune else (ua + ub) // 2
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
