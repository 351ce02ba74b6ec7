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

from engine.curves.geometry import closed_flags
from engine.metrics.dtw_invariant import cyclic_values
from engine.metrics.dtw_kernels import (
    BAD_CANDIDATE,
    BAD_TARGET,
    FLAT_TARGET,
    align_values,
    batch_values,
    bruteforce_values,
    dtw_sq,
    invariant_sq,
    prepare,
)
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



def _as_curve(x, name: str) -> np.ndarray:
    """(k, 2) float64 C-contiguous view-or-copy of `x` (k >= 1); raises ValueError otherwise."""
    a = np.ascontiguousarray(x, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] < 1:
        raise ValueError(f"{name} must have shape (k, 2) with k >= 1, got {np.shape(x)}")
    return a


def _raise_status(status: int, what: str = "candidate") -> None:
    if status == BAD_TARGET:
        raise ValueError("target contains non-finite values")
    if status == BAD_CANDIDATE:
        raise ValueError(f"{what} contains non-finite values")
    if status == FLAT_TARGET:
        raise ValueError("target curve has zero spread (all points equal); cannot normalize")


# ----------------------------------------------------------------------------------------
# public API
# ----------------------------------------------------------------------------------------


def _prepare_pair(target, candidate):
    """(c, tx, ty, cx, cy): the validated raw candidate and the normalized pair."""
    t = _as_curve(target, "target")
    c = _as_curve(candidate, "candidate")
    status, tx, ty, cx, cy = prepare(t, c)
    _raise_status(status)
    return c, tx, ty, cx, cy


def _auto_closed(c: np.ndarray) -> bool:
    """`engine.curves.geometry.is_closed` of a validated (m, 2) curve (`closed_flags`, compiled);
    a single point counts as open."""
    return bool(closed_flags(c, np.array([0, c.shape[0]]))[0])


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
        return float(np.sqrt(dtw_sq(tx, ty, cx, cy)))
    out = np.empty(3)
    invariant_sq(tx, ty, cx, cy, _resolve_closed(closed, c), out)
    return float(np.sqrt(out[0]))


def dtw_align(target, candidate, closed: bool | None = None) -> DTWAlignment:
    """Invariant DTW of (n, 2) `target` vs (m, 2) `candidate` and the shift/direction used.

    Ties are broken towards the forward direction, then the smallest shift.
    """
    c, tx, ty, cx, cy = _prepare_pair(target, candidate)
    is_closed = _resolve_closed(closed, c)
    out = np.empty(3)
    invariant_sq(tx, ty, cx, cy, is_closed, out)
    return DTWAlignment(float(np.sqrt(out[0])), int(out[1]), bool(out[2] > 0.5), is_closed)


def dtw_shift_values(target, candidate, reversed: bool = False) -> np.ndarray:
    """(m,) DTW of `target` vs every cyclic shift k of `candidate` (rolled by -k), via Maes.

    With ``reversed=True`` the candidate is reversed before shifting.
    """
    c, tx, ty, cx, cy = _prepare_pair(target, candidate)
    if reversed:
        cx, cy = cx[::-1].copy(), cy[::-1].copy()
    vals = np.empty(c.shape[0])
    cyclic_values(tx, ty, cx, cy, vals, np.inf, False)
    return np.sqrt(vals)


def dtw_invariant_bruteforce(target, candidate, closed: bool | None = None) -> float:
    """Reference invariant DTW by exhaustion: one plain DP per shift and direction (testing).

    Same normalization and closedness rule as `dtw`; O(n m^2) for a closed candidate.
    """
    c, tx, ty, cx, cy = _prepare_pair(target, candidate)
    rx = cx[::-1].copy()
    ry = cy[::-1].copy()
    if not _resolve_closed(closed, c):
        return float(np.sqrt(min(dtw_sq(tx, ty, cx, cy), dtw_sq(tx, ty, rx, ry))))
    m = c.shape[0]
    fwd = np.empty(m)
    rev = np.empty(m)
    bruteforce_values(tx, ty, cx, cy, fwd)
    bruteforce_values(tx, ty, rx, ry, rev)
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
    status, tx, ty, fx, fy = prepare(t, flat)
    _raise_status(status, "candidates")
    out = np.empty(n_c)
    if n_c == 0:
        return out
    if invariant:
        return _align_rows(tx, ty, fx, fy, flat, offsets, closed)[:, 0].copy()
    run_chunks(lambda lo, hi: batch_values(tx, ty, fx, fy, offsets[lo:hi + 1], out[lo:hi]), n_c)
    return out


def _align_rows(tx, ty, fx, fy, flat, offsets, closed) -> np.ndarray:
    """(N, 3) (invariant DTW, shift, 1.0 if reversed) of the packed, normalized candidates, in
    threads (`align_values`); closed as in `dtw_batch`."""
    n_c = offsets.shape[0] - 1
    flags = _closed_flags(closed, flat, offsets)
    rows = np.empty((n_c, 3))
    run_chunks(lambda lo, hi: align_values(tx, ty, fx, fy, offsets[lo:hi + 1], flags[lo:hi],
                                           rows[lo:hi]), n_c)
    return rows


def _closed_flags(closed, flat, offsets) -> np.ndarray:
    """(N,) bool closedness of packed candidates: None auto-detects each, a bool is for all."""
    n_c = offsets.shape[0] - 1
    if closed is None:
        return closed_flags(flat, offsets)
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
    status, tx, ty, fx, fy = prepare(t, flat)
    _raise_status(status, "candidates")
    out = _align_rows(tx, ty, fx, fy, flat, offsets, closed) if n_c else np.empty((0, 3))
    return out[:, 0].copy(), out[:, 1].astype(np.int64), out[:, 2] > 0.5
