"""Dynamic time warping between planar curves: plain, batched, and phase/direction invariant.

Definitions (all distances are in units of the target's RMS radius, i.e. dimensionless):

- Normalization: N(X) = (X - mean_target) / rms_target with rms_target = sqrt(var_x + var_y)
  (population variances of the TARGET), applied to both curves.
- DTW exactly as ``tslearn.metrics.dtw``: the square root of the summed squared Euclidean
  point distances along the optimal warping path, both ends pinned, steps (1,0), (0,1), (1,1).
- Invariant DTW: for a closed candidate, the minimum over all m cyclic start shifts and both
  traversal directions; for an open candidate, the minimum over both directions.

Kernels: the plain kernel sweeps anti-diagonals (cells on one are independent, so the inner
loop vectorizes) and keeps three diagonals: O(n m) time, O(n) memory. The invariant kernel
(Maes' divide and conquer over the cyclic shifts, O(n m log m), exact; the proof and the
pruning are documented there) lives in `engine.metrics.dtw_invariant`. Closedness (``closed=None``) is
decided by the project's one rule, `engine.curves.geometry.is_closed`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit, uint64

from engine.curves.geometry import is_closed
from engine.metrics.dtw_invariant import _cyclic_values
from engine.runtime import run_chunks

__all__ = [
    "DTWAlignment",
    "dtw",
    "dtw_align",
    "dtw_align_batch",
    "dtw_batch",
    "dtw_invariant_bruteforce",
    "dtw_shift_values",
]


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
# validation, normalization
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


# ----------------------------------------------------------------------------------------
# numba kernels
# ----------------------------------------------------------------------------------------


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
def _nearest_start(tx, ty, cx, cy):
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
def _rolled_values(tx, ty, cx, cy, vals, bound):
    """`_cyclic_values` with pruning, solved from the shift nearest the target's start.

    The candidate is rolled so that its first full DP is the likely best shift (a tight
    bound early); vals[k] is still indexed by the shift of the unrolled candidate.
    """
    m = cx.shape[0]
    g = _nearest_start(tx, ty, cx, cy)
    sx = np.empty(m)
    sy = np.empty(m)
    for j in range(m):
        sx[j] = cx[(j + g) % m]
        sy[j] = cy[(j + g) % m]
    rolled = np.empty(m)
    _cyclic_values(tx, ty, sx, sy, rolled, bound, m > 0)  # True as a runtime value
    for k in range(m):
        vals[(k + g) % m] = rolled[k]


@njit(cache=True, nogil=True)
def _invariant_sq(tx, ty, cx, cy, closed, out):
    """Squared invariant DTW; out[0] = value, out[1] = shift, out[2] = 1.0 if reversed.

    Ties go to the forward direction, then the smallest shift (a pruned shift is strictly
    worse than the minimum, so it never hides a tie).
    """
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
    _rolled_values(tx, ty, cx, cy, vals, np.inf)
    for k in range(m):
        if vals[k] < best:
            best = vals[k]
            out[1] = k
            out[2] = 0.0
    _rolled_values(tx, ty, rcx, rcy, vals, best)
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


@njit(cache=True, nogil=True)
def _batch(tx, ty, fx, fy, offsets, invariant, closed, out):
    """out[c] = (plain or invariant) DTW of the target against flat candidate c, the rows
    offsets[c]:offsets[c+1] of (fx, fy); closed[c] per candidate (invariant only). Serial:
    `run_chunks` runs it on row ranges in threads."""
    for c in range(out.shape[0]):
        s = offsets[c]
        e = offsets[c + 1]
        if invariant:
            res = np.empty(3)
            _invariant_sq(tx, ty, fx[s:e], fy[s:e], closed[c], res)
            out[c] = np.sqrt(res[0])
        else:
            out[c] = np.sqrt(_dtw_sq(tx, ty, fx[s:e], fy[s:e]))


@njit(cache=True, nogil=True)
def _align_batch(tx, ty, fx, fy, offsets, closed, out):
    """out[c] = (invariant DTW, shift, 1.0 if reversed) of flat candidate c (`_batch`'s rows)."""
    for c in range(out.shape[0]):
        s = offsets[c]
        e = offsets[c + 1]
        res = np.empty(3)
        _invariant_sq(tx, ty, fx[s:e], fy[s:e], closed[c], res)
        out[c, 0] = np.sqrt(res[0])
        out[c, 1] = res[1]
        out[c, 2] = res[2]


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


def _auto_closed(c: np.ndarray) -> bool:
    """`engine.curves.geometry.is_closed` of a validated (m, 2) curve; a single point counts as open."""
    return c.shape[0] >= 2 and is_closed(c)


def _resolve_closed(closed, c: np.ndarray) -> bool:
    return _auto_closed(c) if closed is None else bool(closed)


def dtw(target, candidate, invariant: bool = False, closed: bool | None = None) -> float:
    """DTW of (n, 2) `target` vs (m, 2) `candidate`, in target-RMS units (dimensionless).

    Both curves are normalized by the target's mean and RMS radius first. With
    ``invariant=True`` the minimum over both traversal directions and, for a closed candidate,
    over all m cyclic start shifts; `closed` (None = auto-detect with
    `engine.curves.geometry.is_closed`) only matters then.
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
    """(N,) float64 DTW of (n, 2) `target` vs each candidate, in threads over candidates.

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
    flags = _closed_flags(closed, flat, offsets) if invariant else np.zeros(n_c, dtype=np.bool_)
    run_chunks(lambda lo, hi: _batch(tx, ty, fx, fy, offsets[lo:hi + 1], bool(invariant),
                                     flags[lo:hi], out[lo:hi]), n_c)
    return out


def _closed_flags(closed, flat, offsets) -> np.ndarray:
    """(N,) bool closedness of packed candidates: None auto-detects each, a bool is for all."""
    n_c = offsets.shape[0] - 1
    if closed is None:
        return np.array([_auto_closed(flat[offsets[k]:offsets[k + 1]]) for k in range(n_c)], dtype=np.bool_)
    if np.ndim(closed) == 0:
        return np.full(n_c, bool(closed))
    flags = np.asarray(closed, dtype=np.bool_).reshape(-1)
    if flags.shape[0] != n_c:
        raise ValueError(f"closed has {flags.shape[0]} entries for {n_c} candidates")
    return flags


def dtw_align_batch(target, candidates, closed=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`dtw_align` of every candidate in one threaded call: (values (N,) float64, shifts (N,)
    int64, reversed (N,) bool); `candidates` and `closed` as in `dtw_batch`. The values are
    bit for bit `dtw_batch(..., invariant=True)`'s."""
    t = _as_curve(target, "target")
    flat, offsets = _pack(candidates)
    n_c = offsets.shape[0] - 1
    status, tx, ty, fx, fy = _prepare(t, flat)
    _raise_status(status, "candidates")
    out = np.empty((n_c, 3))
    if n_c:
        flags = _closed_flags(closed, flat, offsets)
        run_chunks(lambda lo, hi: _align_batch(tx, ty, fx, fy, offsets[lo:hi + 1], flags[lo:hi],
                                               out[lo:hi]), n_c)
    return out[:, 0].copy(), out[:, 1].astype(np.int64), out[:, 2] > 0.5
