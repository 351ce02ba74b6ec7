"""Weighted candidate selection and the Pareto front (paper Section 3.5, Algorithm 1 Phase 3).

Every candidate ``i`` of a pool of ``N`` carries two raw objectives, both minimized: its DTW
distance to the target curve ``d_i`` and its smoothness loss ``l_i``. Selection min-max
normalizes each objective over the pool and takes

    S_i = w_c * d~_i + (1 - w_c) * l~_i,        m* = argmin_i S_i,

with a deterministic tie-break (see `select`). The Pareto front is computed on the RAW
objectives (`pareto_front`).

Guarantee: for every ``w_c`` in [0, 1] the candidate `select` returns lies on
`pareto_front`. Min-max normalization and the convex combination are weakly monotone (also in
floating point, since IEEE rounding is monotone), so a candidate that dominates another never
scores higher; the set of minimum-score candidates therefore contains every dominator of each
of its members, and its lexicographic (DTW, smoothness) minimum, which the tie-break picks,
is dominated by nobody.

Pure functions over numpy arrays; no global mutable state.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from engine.options import DEFAULT_PRESET, PRESETS, check_w_c

__all__ = [
    "PRESETS",
    "DEFAULT_PRESET",
    "SCORE_TIE_TOL",
    "Weights",
    "weights_for",
    "minmax",
    "scores",
    "select",
    "pareto_front",
    "pareto_mask",
]

SCORE_TIE_TOL = 1e-12
"""Scores within this (absolute; scores lie in [0, 1]) of the minimum count as tied."""


@dataclass(frozen=True)
class Weights:
    """Convex objective weights; build one with `weights_for`.

    w_c: float in [0, 1], weight on path fidelity (normalized DTW)
    w_s: float in [0, 1], weight on smoothness (normalized L_smooth); w_c + w_s == 1 (to 1e-12)
    """

    w_c: float
    w_s: float

    def __post_init__(self) -> None:
        for name in ("w_c", "w_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise ValueError(f"{name} must be a real number, got {value!r}")
            value = float(value)
            if not math.isfinite(value) or not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be a finite number in [0, 1], got {value!r}")
            object.__setattr__(self, name, value)
        if abs(self.w_c + self.w_s - 1.0) > 1e-12:
            raise ValueError(f"w_c + w_s must equal 1, got {self.w_c} + {self.w_s}")


def weights_for(preset: str | None = None, w_c: float | None = None) -> Weights:
    """Weights for a preset name (default ``"balanced"``) or an explicit ``w_c``.

    An explicit ``w_c`` overrides the preset's value; the preset name is still validated.
    Raises ValueError for an unknown preset (the message lists the presets) and for a ``w_c``
    that is not a finite number in [0, 1].
    """
    name = DEFAULT_PRESET if preset is None else preset
    if not isinstance(name, str) or name not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose one of: {', '.join(PRESETS)}")
    value = PRESETS[name] if w_c is None else (w_c.w_c if isinstance(w_c, Weights) else check_w_c(w_c))
    return Weights(w_c=value, w_s=1.0 - value)


def _as_objective(values: object, name: str) -> np.ndarray:
    """``values`` as a finite 1-D float64 array of shape (N,), or raise ValueError."""
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a 1-D array of real numbers: {exc}") from exc
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D (N,), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return arr


def _as_pair(dtw: object, smooth: object) -> tuple[np.ndarray, np.ndarray]:
    """Both objectives as (N,) float64 arrays of one length, or raise ValueError."""
    d = _as_objective(dtw, "dtw")
    s = _as_objective(smooth, "smooth")
    if d.shape != s.shape:
        raise ValueError(f"dtw and smooth must have the same length, got {d.shape} and {s.shape}")
    return d, s


def minmax(values: object) -> np.ndarray:
    """Min-max normalize over the pool: (N,) -> (N,) float64 in [0, 1].

    ``(v - min) / (max - min)``; the minimum maps to 0 and the maximum to 1 exactly. A pool on
    which the objective is constant (max == min, a single candidate included) gives 0 for every
    candidate, never NaN. An empty pool gives an empty array. Raises ValueError for NaN/inf,
    non-numeric or non-1-D input. Weakly monotone: ``v_i <= v_j`` implies ``out_i <= out_j``.
    """
    v = _as_objective(values, "values")
    if v.size == 0:
        return np.zeros(0, dtype=np.float64)
    lo, hi = v.min(), v.max()
    if hi == lo:
        return np.zeros_like(v)
    with np.errstate(over="ignore"):
        span = hi - lo
    if not np.isfinite(span):  # finite inputs whose range overflows: halve first (exact).
        v, lo, span = v * 0.5, lo * 0.5, hi * 0.5 - lo * 0.5
    return (v - lo) / span


def scores(dtw: object, smooth: object, w_c: float | Weights) -> np.ndarray:
    """Composite scores ``S = w_c * minmax(dtw) + (1 - w_c) * minmax(smooth)``: (N,), (N,) -> (N,).

    ``w_c`` is a float in [0, 1] or a `Weights`. Raises ValueError on invalid input.
    """
    d, s = _as_pair(dtw, smooth)
    wc = (w_c.w_c if isinstance(w_c, Weights) else check_w_c(w_c))
    return wc * minmax(d) + (1.0 - wc) * minmax(s)


def select(dtw: object, smooth: object, w_c: float | Weights) -> int:
    """Index of the selected candidate: argmin of `scores` over (N,), (N,) pools.

    Tie-break (deterministic, independent of candidate order up to exact duplicates): among
    candidates whose score is within `SCORE_TIE_TOL` of the minimum, the lowest raw DTW, then
    the lowest raw smoothness, then the lowest index. The result is always on `pareto_front`.
    Raises ValueError for an empty pool or invalid input.
    """
    d, s = _as_pair(dtw, smooth)
    if d.size == 0:
        raise ValueError("cannot select from an empty candidate pool")
    S = scores(d, s, w_c)
    tied = np.flatnonzero(S <= S.min() + SCORE_TIE_TOL)
    order = np.lexsort((tied, s[tied], d[tied]))
    return int(tied[order[0]])


def pareto_front(dtw: object, smooth: object) -> np.ndarray:
    """Indices of the non-dominated candidates of the RAW objectives: (N,), (N,) -> (k,) int64.

    Both objectives are minimized; ``i`` dominates ``j`` when ``dtw_i <= dtw_j`` and
    ``smooth_i <= smooth_j`` with at least one strict. Exact duplicates do not dominate each
    other, so all copies of a non-dominated point are kept. Sorted by DTW ascending, ties by
    smoothness, then index. O(N log N): one lexsort and a vectorized sweep. An empty pool gives
    an empty array.
    """
    d, s = _as_pair(dtw, smooth)
    n = d.size
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.lexsort((np.arange(n), s, d))
    ds, ss = d[order], s[order]
    # Groups of equal DTW; sorted by smoothness within a group, so its first entry is its min.
    starts = np.flatnonzero(np.concatenate(([True], ds[1:] != ds[:-1])))
    group_min = ss[starts]
    # Best smoothness among strictly smaller DTW (earlier groups): +inf for the first group.
    prev_min = np.concatenate(([np.inf], np.minimum.accumulate(group_min)[:-1]))
    group_of = np.repeat(np.arange(starts.size), np.diff(np.append(starts, n)))
    # Non-dominated: no strictly smoother point with equal DTW, and no point with smaller DTW
    # that is at least as smooth.
    keep = (ss == group_min[group_of]) & (ss < prev_min[group_of])
    return order[keep].astype(np.int64)


def pareto_mask(dtw: object, smooth: object) -> np.ndarray:
    """Boolean membership of `pareto_front`: (N,), (N,) -> (N,) bool."""
    d, _ = _as_pair(dtw, smooth)
    mask = np.zeros(d.size, dtype=bool)
    mask[pareto_front(dtw, smooth)] = True
    return mask
