"""Target-curve geometry: arc length, resampling, closed-curve detection, the paper's cubic
B-spline representation (K = 64 control points), normalization and rigid motions.

A user's curve arrives from `load_curve` (re-exported from `engine.curves.io`) as (n, 2)
float64 points in user units. `target_points` turns it into the DTW target: the curve is
resampled evenly by arc length, fitted by linear least squares with a cubic B-spline of K
control points parameterized by normalized arc length (periodic for closed curves, clamped for
open ones) and the spline is evaluated at n parameter values. `normalization(target)` then
gives the similarity map that another module applies to both curves before DTW.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass

import numpy as np
from numba import njit

from engine.curves.io import CurveError, load_curve

__all__ = [
    "Affine", "CurveError", "Normalization", "arc_length", "bspline_knots", "bspline_matrix",
    "closed_flags", "eval_bspline", "fit_bspline", "is_closed", "load_curve", "normalization",
    "resample_arclength", "target_points",
]

K_CTRL = 64  # control points of the target B-spline (the paper's K)
FIT_SAMPLES = 640  # arc-length samples a B-spline is fitted to (at least 4 per control point)
CLOSED_GAP_SEGMENTS = 2.0  # a closing gap of up to this many sample spacings looks closed ...
CLOSED_GAP_FRACTION = 0.02  # ... or one of up to this fraction of the length ...
CLOSED_GAP_MAX = 0.25  # ... but never one over this fraction of the length


def as_points(points, name: str = "points") -> np.ndarray:
    """Validate (n, 2) finite points, n >= 2 -> (n, 2) float64 array."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 2:
        raise ValueError(f"{name} must have shape (n, 2) with n >= 2, got {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError(f"{name} must be finite")
    return p


def arc_length(points) -> np.ndarray:
    """points: (n, 2) -> (n,) float64 cumulative arc length along the polyline, from 0."""
    p = as_points(points)
    return np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))))


def resample_arclength(points, n: int, closed: bool = False) -> np.ndarray:
    """points: (m, 2) polyline -> (n, 2) points evenly spaced along it by arc length.

    Open: n >= 2 points on [0, L], both ends included. Closed: the closing segment (last point
    back to the first) is part of the curve and the n points lie at L * i / n, i = 0..n-1, on
    [0, L) without repeating the start.
    """
    p = as_points(points)
    n = operator.index(n)
    if n < (1 if closed else 2):
        raise ValueError(f"n must be >= {1 if closed else 2}, got {n}")
    if closed:
        p = np.vstack([p, p[:1]])
    s = arc_length(p)
    if not s[-1] > 0:
        raise ValueError("curve has zero length")
    keep = np.concatenate(([True], np.diff(s) > 0))  # drop zero-length segments ...
    if not keep[-1]:  # ... but keep the exact end point
        keep[np.flatnonzero(keep)[-1]], keep[-1] = False, True
    s, p = s[keep], p[keep]
    q = s[-1] * np.arange(n) / n if closed else np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(q, s, p[:, 0]), np.interp(q, s, p[:, 1])])


def is_closed(points) -> bool:
    """points: (n, 2) -> whether the curve is closed (its end returns to its start).

    The gap g from the last point to the first is compared with the open length L and the
    sample spacing h = max(median, first, last segment length): closed iff
    g <= 0.25 L and (g <= 2 h or g <= 0.02 L). So a repeated endpoint, or a gap like one more
    sample, is closed even for coarse input (an 8-point ellipse), while a densely sampled
    340-degree arc (g = 5.9% of L, ~12 samples) is open.
    """
    p = as_points(points)
    seg = np.hypot(*np.diff(p, axis=0).T)
    length = seg.sum()
    if not length > 0:
        return False
    gap = math.hypot(*(p[-1] - p[0]))
    if not gap <= CLOSED_GAP_MAX * length:
        return False
    if gap <= CLOSED_GAP_FRACTION * length:
        return True
    moving = seg[seg > 0]
    if gap <= CLOSED_GAP_SEGMENTS * max(moving[0], moving[-1]):  # h is at least that: no median needed
        return True
    h = max(np.median(moving), moving[0], moving[-1])
    return bool(gap <= CLOSED_GAP_SEGMENTS * h)


def closed_flags(flat: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """`is_closed` of each of N packed curves, flat[offsets[c]:offsets[c + 1]], (N,) bool (a
    curve of fewer than 2 points is open); flat: (P, 2) finite float64 points.

    One compiled pass (`_closed_codes`, O(P)) decides every curve whose answer no rounding can
    change; the few within 1e-9 (relative) of one of the rule's thresholds go to `is_closed`
    itself, so the answers are `is_closed`'s exactly."""
    flat = np.ascontiguousarray(flat, dtype=np.float64)
    offsets = np.asarray(offsets, dtype=np.int64)
    codes = np.empty(offsets.shape[0] - 1, dtype=np.int8)
    _closed_codes(flat, offsets, codes)
    for c in np.flatnonzero(codes == _NEAR):
        codes[c] = is_closed(flat[offsets[c]:offsets[c + 1]])
    return codes.astype(bool)


_NEAR = 2  # `_closed_codes`: the answer is left to `is_closed` (a threshold within rounding)
_TOL = 1e-9  # relative margin of `_closed_codes` around each threshold (rounding is ~1e-13)


@njit(cache=True, nogil=True, inline="always")
def _side(x, limit):
    """1 if x <= limit by more than the margin, 0 if x > limit by more, else _NEAR."""
    if x <= limit * (1.0 - _TOL):
        return 1
    return 0 if x > limit * (1.0 + _TOL) else _NEAR


@njit(cache=True, nogil=True)
def _closed_codes(flat, offsets, codes):
    """codes[c] = 1 (closed), 0 (open) or _NEAR for packed curve c: `is_closed`'s tests in its
    order, each decided here only outside the margin _TOL of its threshold."""
    longest = 1
    for c in range(codes.shape[0]):
        longest = max(longest, offsets[c + 1] - offsets[c])
    seg = np.empty(longest)
    for c in range(codes.shape[0]):
        s, e = offsets[c], offsets[c + 1]
        codes[c] = 0
        if e - s < 2:
            continue
        length = 0.0
        first = -1.0
        last = 0.0
        moving = 0
        for i in range(s, e - 1):
            dx = flat[i + 1, 0] - flat[i, 0]
            dy = flat[i + 1, 1] - flat[i, 1]
            d = math.sqrt(dx * dx + dy * dy)  # hypot's value to an ulp or two, well within _TOL
            length += d
            if d > 0:
                first = d if first < 0 else first
                last = d
                seg[moving] = d
                moving += 1
        if not 1e-100 < length < 1e100:  # still 0 or no longer exact squares: `is_closed` decides
            codes[c] = _NEAR
            continue
        dx = flat[e - 1, 0] - flat[s, 0]
        dy = flat[e - 1, 1] - flat[s, 1]
        gap = math.sqrt(dx * dx + dy * dy)
        code = _side(gap, CLOSED_GAP_MAX * length)
        if code == 1:
            code = _side(gap, CLOSED_GAP_FRACTION * length)
            if code == 0:
                code = _side(gap, CLOSED_GAP_SEGMENTS * max(first, last))
                if code == 0:
                    h = max(np.median(seg[:moving]), first, last)
                    code = _side(gap, CLOSED_GAP_SEGMENTS * h)
        codes[c] = code


def bspline_knots(k: int = K_CTRL, closed: bool = False) -> np.ndarray:
    """-> knot vector of the cubic B-spline with k control points, float64, parameter units.

    Open: (k + 4,) clamped, 4 zeros, k - 4 uniform interior knots, 4 ones. Closed: (k + 7,)
    uniform knots (j - 3) / k, j = 0..k+6, on which scipy's `BSpline` with coefficients
    ``ctrl[j % k]`` (k + 3 of them) and ``extrapolate='periodic'`` is the periodic spline.
    """
    k = operator.index(k)
    if k < 4:
        raise ValueError(f"a cubic B-spline needs k >= 4 control points, got {k}")
    if closed:
        return (np.arange(k + 7) - 3.0) / k
    return np.concatenate([np.zeros(3), np.linspace(0.0, 1.0, k - 2), np.ones(3)])


def _basis(u: np.ndarray, k: int, closed: bool) -> tuple[np.ndarray, np.ndarray]:
    """u: (m,) -> ((m, 4) nonzero cubic basis values, (m, 4) their control-point indices).

    Cox-de Boor (Piegl & Tiller A2.2), vectorized over u. Closed: u is taken modulo 1.
    """
    t = bspline_knots(k, closed)
    u = np.asarray(u, dtype=np.float64).reshape(-1)
    if closed:
        u = np.mod(u, 1.0)
    elif u.size and (u.min() < 0 or u.max() > 1):
        raise ValueError("open B-spline parameters must lie in [0, 1]")
    span = np.clip(np.searchsorted(t, u, side="right") - 1, 3, k - 1 if not closed else k + 2)
    m = len(u)
    nb = np.zeros((m, 4))
    nb[:, 0] = 1.0
    left, right = np.empty((m, 4)), np.empty((m, 4))
    for j in range(1, 4):
        left[:, j] = u - t[span + 1 - j]
        right[:, j] = t[span + j] - u
        saved = np.zeros(m)
        for r in range(j):
            tmp = nb[:, r] / (right[:, r + 1] + left[:, j - r])
            nb[:, r] = saved + right[:, r + 1] * tmp
            saved = left[:, j - r] * tmp
        nb[:, j] = saved
    idx = span[:, None] - 3 + np.arange(4)
    return nb, (idx % k if closed else idx)


def bspline_matrix(u, k: int = K_CTRL, closed: bool = False) -> np.ndarray:
    """u: (m,) parameters -> (m, k) float64 cubic B-spline basis (design) matrix; rows sum to 1."""
    nb, idx = _basis(u, k, closed)
    a = np.zeros((len(nb), k))
    a[np.arange(len(nb))[:, None], idx] = nb  # the 4 indices of a row are distinct (k >= 4)
    return a


def fit_bspline(points, k: int = K_CTRL, closed: bool | None = None) -> np.ndarray:
    """points: (n, 2) curve -> (k, 2) float64 control points of its least-squares cubic B-spline.

    The curve is first resampled evenly by arc length (FIT_SAMPLES points, so irregular input
    sampling does not bias the fit); sample i gets parameter u_i = its normalized arc length:
    i / (m - 1) on [0, 1] for an open (clamped) spline, i / m on [0, 1) for a closed (periodic,
    uniform) one. ``closed=None`` detects closedness with `is_closed`.
    """
    p = as_points(points)
    k = operator.index(k)
    if closed is None:
        closed = is_closed(p)
    m = max(FIT_SAMPLES, 4 * k)
    q = resample_arclength(p, m, closed)
    u = np.arange(m) / m if closed else np.linspace(0.0, 1.0, m)
    ctrl, *_ = np.linalg.lstsq(bspline_matrix(u, k, closed), q, rcond=None)
    return ctrl


def eval_bspline(ctrl, n: int = 200, closed: bool = False) -> np.ndarray:
    """ctrl: (k, 2) control points -> (n, 2) float64 spline points.

    Closed: at u = i / n, i = 0..n-1 (no repeated start); open: at u = linspace(0, 1, n).
    """
    c = np.asarray(ctrl, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != 2:
        raise ValueError(f"ctrl must have shape (k, 2), got {c.shape}")
    n = operator.index(n)
    u = np.arange(n) / n if closed else np.linspace(0.0, 1.0, n)
    nb, idx = _basis(u, len(c), closed)
    return np.einsum("mr,mrd->md", nb, c[idx])


def target_points(points, n: int = 200, closed: bool | None = None) -> np.ndarray:
    """points: (m, 2) user curve -> (n, 2) DTW target: its K = 64 B-spline fit at n points."""
    p = as_points(points)
    if closed is None:
        closed = is_closed(p)
    return eval_bspline(fit_bspline(p, K_CTRL, closed), n, closed)


def _frozen_vec(v, name: str) -> np.ndarray:
    a = np.array(v, dtype=np.float64).reshape(-1)
    if a.shape != (2,) or not np.isfinite(a).all():
        raise ValueError(f"{name} must be 2 finite numbers, got {v!r}")
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class Normalization:
    """Map to the target's unit frame: apply(p) = (p - mean) / rms.

    mean: (2,) float64 read-only, the target's centroid, user units
    rms: float > 0, the target's RMS radius sqrt(var_x + var_y), user units
    """

    mean: np.ndarray
    rms: float

    def __post_init__(self):
        object.__setattr__(self, "mean", _frozen_vec(self.mean, "mean"))
        rms = float(self.rms)
        if not (math.isfinite(rms) and rms > 0):
            raise ValueError(f"rms must be finite and > 0, got {self.rms!r}")
        object.__setattr__(self, "rms", rms)

    def apply(self, points) -> np.ndarray:
        """points: (..., 2) user units -> (..., 2) normalized units."""
        return (np.asarray(points, dtype=np.float64) - self.mean) / self.rms

    def invert(self, points) -> np.ndarray:
        """points: (..., 2) normalized units -> (..., 2) user units."""
        return np.asarray(points, dtype=np.float64) * self.rms + self.mean

    def __eq__(self, other):
        if not isinstance(other, Normalization):
            return NotImplemented
        return self.rms == other.rms and bool(np.array_equal(self.mean, other.mean))

    def __hash__(self):
        return hash((tuple(self.mean.tolist()), self.rms))


def normalization(target) -> Normalization:
    """target: (n, 2) -> Normalization with its centroid and rms = sqrt(var_x + var_y) (ddof 0)."""
    p = as_points(target, "target")
    rms = math.sqrt(float(np.sum(p.var(axis=0))))
    if not rms > 0:
        raise ValueError("target has zero spread; cannot normalize")
    return Normalization(p.mean(axis=0), rms)


@dataclass(frozen=True)
class Affine:
    """Rigid motion apply(p) = R(theta) p + t.

    theta: float, rotation angle in radians, counterclockwise
    t: (2,) float64 read-only, translation, in the units of the points it moves
    """

    theta: float
    t: np.ndarray

    def __post_init__(self):
        theta = float(self.theta)
        if not math.isfinite(theta):
            raise ValueError(f"theta must be finite, got {self.theta!r}")
        object.__setattr__(self, "theta", theta)
        object.__setattr__(self, "t", _frozen_vec(self.t, "t"))

    @property
    def rotation(self) -> np.ndarray:
        """(2, 2) float64 rotation matrix R(theta)."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        return np.array([[c, -s], [s, c]])

    def apply(self, points) -> np.ndarray:
        """points: (..., 2) -> (..., 2) R(theta) p + t."""
        return np.asarray(points, dtype=np.float64) @ self.rotation.T + self.t

    def invert(self, points) -> np.ndarray:
        """points: (..., 2) -> (..., 2) R(theta)^T (p - t), the inverse of `apply`."""
        return (np.asarray(points, dtype=np.float64) - self.t) @ self.rotation

    def __eq__(self, other):
        if not isinstance(other, Affine):
            return NotImplemented
        return self.theta == other.theta and bool(np.array_equal(self.t, other.t))

    def __hash__(self):
        return hash((self.theta, tuple(self.t.tolist())))
