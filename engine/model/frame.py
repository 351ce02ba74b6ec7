"""The canonical frame of a coupler curve and the model's curve input: its B-spline fit, batched.

Canonical frame of a curve C (m, 2): subtract its mean, divide by its rms radius
r = sqrt(var_x + var_y) (ddof 0), i.e. `engine.curves.geometry.normalization`, both taken over the curve
resampled evenly by arc length (FIT_M points), so that the frame is the same however the curve
is sampled. A mechanism's joints are
mapped by the same transform, so the tokens (`engine.model.tokens`) describe the mechanism in
units of its own curve.

The encoder reads the K = 64 control points of the cubic B-spline fitted to the canonical
curve, exactly as `engine.curves.geometry.fit_bspline` does (arc-length resampling to FIT_M = 640
points, then least squares: periodic for closed curves, clamped for open ones), here for a
batch: a numba kernel resamples every curve and applies the precomputed pseudo-inverse of the
basis matrix (`fit_operators`, in factored form) to it.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numba import njit

from engine.curves.geometry import (
    FIT_SAMPLES,
    K_CTRL,
    Normalization,
    bspline_matrix,
    is_closed,
    normalization,
    resample_arclength,
)

FIT_M = max(FIT_SAMPLES, 4 * K_CTRL)  # arc-length samples per fit, as in fit_bspline


def canonical_frame(curve, closed: bool | None = None) -> Normalization:
    """curve: (m, 2) points (NaN rows, e.g. padding, dropped) -> its Normalization.

    Mean and rms radius are those of the curve resampled evenly by arc length (FIT_M points;
    closed None: `engine.curves.geometry.is_closed`), so the frame does not depend on the sampling.
    """
    c = np.asarray(curve, dtype=np.float64)
    c = c[np.isfinite(c).all(axis=1)]
    if closed is None:
        closed = is_closed(c)
    return normalization(resample_arclength(c, FIT_M, closed=bool(closed)))


def to_canonical(norm: Normalization, points) -> np.ndarray:
    """points (..., 2) in the curve's units -> (..., 2) canonical units (NaN stays NaN)."""
    return norm.apply(points)


def from_canonical(norm: Normalization, points) -> np.ndarray:
    """points (..., 2) canonical units -> (..., 2) in the curve's units."""
    return norm.invert(points)


def _csr(mat: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows of a dense matrix as CSR (ptr, idx, val), exact zeros left out."""
    rows, cols = np.nonzero(mat)
    ptr = np.searchsorted(rows, np.arange(mat.shape[0] + 1)).astype(np.int64)
    return ptr, cols.astype(np.int64), mat[rows, cols].astype(np.float64)


@lru_cache(maxsize=4)
def fit_operators(closed: bool, k: int = K_CTRL) -> tuple[np.ndarray, ...]:
    """The least-squares fit at the FIT_M parameters (i / m closed, linspace(0, 1, m) open),
    precomputed: pinv(A) = (A^T A)^-1 A^T for the basis matrix A = bspline_matrix(u, k,
    closed), kept factored: A^T (about 40 nonzeros a row), the Cholesky factor L of the banded
    (periodic-banded when closed) A^T A = L L^T and L^T, each as CSR rows (ptr, idx, val).
    Applying A^T sparsely and two triangular solves costs about a tenth of the dense (k, m)
    pseudo-inverse. Read-only arrays."""
    m = FIT_M
    u = np.arange(m) / m if closed else np.linspace(0.0, 1.0, m)
    a = bspline_matrix(u, k, closed)
    chol = np.linalg.cholesky(a.T @ a)
    ops = (*_csr(np.ascontiguousarray(a.T)), *_csr(chol), *_csr(np.ascontiguousarray(chol.T)))
    for arr in ops:
        arr.setflags(write=False)
    return ops


def _dense(ptr, idx, val, shape) -> np.ndarray:
    out = np.zeros(shape)
    rows = np.repeat(np.arange(shape[0]), np.diff(ptr))
    out[rows, idx] = val
    return out


def pseudo_inverse(closed: bool, k: int = K_CTRL) -> np.ndarray:
    """(k, FIT_M) dense least-squares pseudo-inverse of the fit's basis matrix, for reference:
    the control points of a resampled curve q (FIT_M, 2) are pseudo_inverse(closed) @ q."""
    ops = fit_operators(closed, k)
    at = _dense(*ops[0:3], (k, FIT_M))
    chol = _dense(*ops[3:6], (k, k))
    return np.linalg.solve(chol.T, np.linalg.solve(chol, at))


@njit(cache=True, nogil=True)
def resample_into(pts, nv, closed, out):
    """Resample the polyline pts[:nv] ((T, 2), any layout) evenly by arc length into out
    (m, 2): `engine.curves.geometry.resample_arclength(pts[:nv], m, closed)`. Returns its length."""
    m = out.shape[0]
    npt = nv + 1 if closed else nv
    ks = np.empty(npt)
    kx = np.empty(npt)
    ky = np.empty(npt)
    ks[0], kx[0], ky[0] = 0.0, pts[0, 0], pts[0, 1]
    nk = 1
    s = 0.0
    for i in range(1, npt):
        j = i if i < nv else 0
        dx, dy = pts[j, 0] - pts[i - 1, 0], pts[j, 1] - pts[i - 1, 1]
        s_new = s + math.sqrt(dx * dx + dy * dy)
        if s_new > s:  # drop zero-length segments ...
            ks[nk], kx[nk], ky[nk] = s_new, pts[j, 0], pts[j, 1]
            nk += 1
        elif i == npt - 1:  # ... but keep the exact end point
            kx[nk - 1], ky[nk - 1] = pts[j, 0], pts[j, 1]
            if nk == 1:
                ks[0] = s_new
        s = s_new
    total = ks[nk - 1]
    step = total / (m - 1) if (not closed and m > 1) else 0.0
    k = 0
    kc = -1  # the segment whose slopes sx, sy are computed (once per segment, not per point)
    sx = sy = 0.0
    for q in range(m):
        if closed:
            x = total * q / m
        else:
            x = total if q == m - 1 else q * step
        if x >= total or nk == 1:
            out[q, 0], out[q, 1] = kx[nk - 1], ky[nk - 1]
            continue
        while ks[k + 1] <= x:
            k += 1
        if k != kc:
            d = ks[k + 1] - ks[k]
            sx, sy, kc = (kx[k + 1] - kx[k]) / d, (ky[k + 1] - ky[k]) / d, k
        w = x - ks[k]
        out[q, 0] = sx * w + kx[k]
        out[q, 1] = sy * w + ky[k]
    return total


@njit(cache=True, nogil=True)
def _apply_fit(q, ops, out):
    """out (k, 2) = pinv(A) q for resampled points q (FIT_M, 2); ops = fit_operators(...)."""
    aptr, aidx, aval, lptr, lidx, lval, uptr, uidx, uval = ops
    k = out.shape[0]
    b = np.empty((k, 2))
    for i in range(k):  # A^T q
        x = 0.0
        y = 0.0
        for p in range(aptr[i], aptr[i + 1]):
            x += aval[p] * q[aidx[p], 0]
            y += aval[p] * q[aidx[p], 1]
        b[i, 0], b[i, 1] = x, y
    for i in range(k):  # L y = b (the diagonal is each row's last entry)
        x, y = b[i, 0], b[i, 1]
        end = lptr[i + 1] - 1
        for p in range(lptr[i], end):
            x -= lval[p] * b[lidx[p], 0]
            y -= lval[p] * b[lidx[p], 1]
        b[i, 0], b[i, 1] = x / lval[end], y / lval[end]
    for i in range(k - 1, -1, -1):  # L^T c = y (the diagonal is each row's first entry)
        x, y = b[i, 0], b[i, 1]
        start = uptr[i]
        for p in range(start + 1, uptr[i + 1]):
            x -= uval[p] * out[uidx[p], 0]
            y -= uval[p] * out[uidx[p], 1]
        out[i, 0], out[i, 1] = x / uval[start], y / uval[start]


@njit(cache=True, nogil=True)
def fit_into(pts, nv, closed, ops, out):
    """Control points (k, 2) into out of the B-spline fit of pts[:nv], as
    `engine.curves.geometry.fit_bspline(pts[:nv], k, closed)`; ops = fit_operators(closed)."""
    q = np.empty((FIT_M, 2))
    resample_into(pts, nv, closed, q)
    _apply_fit(q, ops, out)


@njit(cache=True, nogil=True)
def _resample_many(curves, n_valid, closed, out):
    for i in range(curves.shape[0]):
        resample_into(curves[i], n_valid[i], closed[i], out[i])


@njit(cache=True, nogil=True)
def _fit_many(curves, n_valid, closed, ops_closed, ops_open, out):
    for i in range(curves.shape[0]):
        if closed[i]:
            fit_into(curves[i], n_valid[i], True, ops_closed, out[i])
        else:
            fit_into(curves[i], n_valid[i], False, ops_open, out[i])


def _check(curves, n_valid, closed):
    c = np.ascontiguousarray(curves, dtype=np.float64)
    nv = np.asarray(n_valid, dtype=np.int64).reshape(-1)
    if c.ndim != 3 or c.shape[2] != 2 or len(nv) != c.shape[0]:
        raise ValueError(f"curves must be (B, T, 2) with n_valid (B,), got {c.shape}, {nv.shape}")
    if np.any((nv < 2) | (nv > c.shape[1])):
        raise ValueError("every curve needs 2 <= n_valid <= T points")
    if not np.isfinite(c[np.arange(c.shape[1])[None, :] < nv[:, None]]).all():
        raise ValueError("curve points must be finite")
    return c, nv, np.broadcast_to(np.asarray(closed, dtype=np.bool_), nv.shape).copy()


def resample_batch(curves, n_valid, closed, m: int = FIT_M) -> np.ndarray:
    """curves (B, T, 2) float64 (rows past n_valid ignored), n_valid (B,), closed (B,) ->
    (B, m, 2) float64, each `engine.curves.geometry.resample_arclength(curves[i, :n_valid[i]], m,
    closed[i])` (a curve of zero length gives its end point repeated)."""
    c, nv, cl = _check(curves, n_valid, closed)
    out = np.empty((c.shape[0], m, 2))
    _resample_many(c, nv, cl, out)
    return out


def fit_batch(curves, n_valid, closed) -> np.ndarray:
    """curves (B, T, 2), n_valid (B,), closed (B,) -> (B, 64, 2) float64 control points, each
    equal to `engine.curves.geometry.fit_bspline(curves[i, :n_valid[i]], 64, closed[i])`."""
    c, nv, cl = _check(curves, n_valid, closed)
    out = np.empty((c.shape[0], K_CTRL, 2))
    _fit_many(c, nv, cl, fit_operators(True), fit_operators(False), out)
    return out


def _rotate(points, c, s, shift):
    """points (B, ..., 2), c, s (B,), shift (B, 2) -> R points + shift."""
    shape = (-1,) + (1,) * (points.ndim - 2)
    c, s = c.reshape(shape), s.reshape(shape)
    x, y = points[..., 0], points[..., 1]
    return np.stack([c * x - s * y, s * x + c * y], axis=-1) + shift.reshape(shape + (2,))


def augment(ctrl, joints, rng: np.random.Generator, max_shift: float = 0.3, *,
            limit: float = 3.9, tries: int = 4, return_transform: bool = False):
    """A random rigid motion per sample of the canonical frame, applied to its control points
    and its joints: rotation by a uniform angle about the origin, then a translation uniform
    in [-max_shift, max_shift] per axis.

    ctrl: (B, K, 2) (or (K, 2)); joints: (B, J, 2) (or (J, 2)), NaN padding stays NaN.
    The joints must stay in the token range: a motion that would move a joint (or the crank
    vector, joint 1 - joint 0) outside [-limit, limit] is redrawn (`tries` draws in all, taken
    from rng up front), and a sample
    with no good draw is left unmoved. Returns (ctrl, joints) in their input dtypes (plus
    theta (B,) and shift (B, 2) with return_transform: p -> R(theta) p + shift); the fit is
    linear and rigid-equivariant, so the new ctrl is the fit of the moved curve. Recompute the
    tokens with `engine.model.tokens.encode_batch`.
    """
    ctrl_a, joints_a = np.asarray(ctrl), np.asarray(joints)
    single = ctrl_a.ndim == 2
    c64 = np.asarray(ctrl_a, dtype=np.float64)[None] if single else np.asarray(ctrl_a, np.float64)
    j64 = np.asarray(joints_a, dtype=np.float64)[None] if single else np.asarray(joints_a, np.float64)
    b = c64.shape[0]
    theta = rng.uniform(0.0, 2.0 * np.pi, (tries, b))
    shift = rng.uniform(-max_shift, max_shift, (tries, b, 2))
    cos, sin = np.cos(theta), np.sin(theta)
    chosen = np.full(b, -1)
    for t in range(tries):
        moved = _rotate(j64, cos[t], sin[t], shift[t])
        crank = moved[:, 1] - moved[:, 0]
        good = (~np.any(np.abs(moved) > limit, axis=(1, 2)) & ~np.any(np.abs(crank) > limit, axis=1)
                & (chosen < 0))  # NaN compares False
        chosen[good] = t
    pick = np.maximum(chosen, 0)
    idx = np.arange(b)
    th, c, s, sh = theta[pick, idx], cos[pick, idx], sin[pick, idx], shift[pick, idx]
    none = chosen < 0
    th[none], c[none], s[none], sh[none] = 0.0, 1.0, 0.0, 0.0
    new_ctrl = _rotate(c64, c, s, sh).astype(ctrl_a.dtype, copy=False)
    new_joints = _rotate(j64, c, s, sh).astype(joints_a.dtype, copy=False)
    out = (new_ctrl, new_joints, th, sh)
    if single:
        out = (new_ctrl[0], new_joints[0], th[0], sh[0])
    return out if return_transform else out[:2]
