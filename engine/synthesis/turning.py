"""Turning planar point sets about the origin to match another: the closed-form best rotation
within a sector, used by the retrieval generator (`engine.synthesis.retrieval`) to compare an
entry's control points with a query up to a turn.

For flattened points x, q (128 values: x0, y0, x1, y1, ...), |R(t) x - q|^2 = |x|^2 + |q|^2 -
2 (a cos t + b sin t) with a = x.q and b = x.perp(q); its minimum over |t| <= SECTOR_DEG is at
t = atan2(b, a) when that lies in the sector, else at the nearer end (`best_turn`). The
sector test |b| <= a tan(SECTOR_DEG) holds for sectors up to 90 degrees only.

`turned_distances` is the fused float32 pass of that formula over a distance matrix; `nearer`
merges shortlists of one query; `query_forms` gives the other forms a query is compared in
(run backwards, started elsewhere). The searches that use them are `engine.synthesis.nearest`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["SECTOR_DEG", "best_turn", "check_shifts", "nearer", "perp", "query_forms", "turn_points",
           "turned_distances"]

SECTOR_DEG = 22.5  # half the affine grid's 45-degree rotation step: its 8 rotations tile every turn


def best_turn(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(s, t): the largest a cos t + b sin t over |t| <= SECTOR_DEG, and that t (radians),
    elementwise (a = x.q, b = x.perp(q), any equal shapes): R(t) x is then closest to q."""
    phi = math.radians(SECTOR_DEG)
    inside = (a > 0) & (np.abs(b) <= a * math.tan(phi))
    s = np.where(inside, np.hypot(a, b), a * math.cos(phi) + np.abs(b) * math.sin(phi))
    return s, np.where(inside, np.arctan2(b, a), np.sign(b) * phi)


@njit(cache=True, nogil=True)
def turned_distances(a, b, sq, out):
    """out[q, e] = sq[e] - 2 s[q, e], s as `best_turn`'s for a = A[q, e], b = B[q, e]:
    |R x_e - q|^2 - |q|^2 at the entry's best turn, for a float32 distance matrix (one fused
    pass; `best_turn` gives the angles of a shortlist). a, b, out: (Q, N); sq: (N,)."""
    phi = np.pi * SECTOR_DEG / 180.0
    c = np.float32(np.cos(phi))
    s = np.float32(np.sin(phi))
    t = np.float32(np.tan(phi))
    two = np.float32(2.0)
    for q in range(a.shape[0]):
        for e in range(a.shape[1]):
            x = a[q, e]
            y = abs(b[q, e])
            v = np.sqrt(x * x + y * y) if y <= x * t else x * c + y * s
            out[q, e] = sq[e] - two * v


def perp(q: np.ndarray) -> np.ndarray:
    """(..., 128) flattened points (x, y) -> (y, -x) per point: b = x.q_perp (`best_turn`)."""
    p = np.empty_like(q)
    p[..., 0::2] = q[..., 1::2]
    p[..., 1::2] = -q[..., 0::2]
    return p


def turn_points(p: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Points (k, ..., 2) each turned by its angle (k,) about the origin (NaN stays NaN)."""
    c = np.cos(angle).reshape((-1,) + (1,) * (p.ndim - 2))
    s = np.sin(angle).reshape(c.shape)
    return np.stack([c * p[..., 0] - s * p[..., 1], s * p[..., 0] + c * p[..., 1]], axis=-1)


def nearer(lists: list, size: int) -> tuple:
    """Shortlists (indices, distances, turns) of one query merged: each index once, at the
    nearest of its distances (ties: the earlier list's), sorted by (distance, index), `size`
    at most."""
    idx, dist, turn = (np.concatenate(parts) for parts in zip(*lists))
    order = np.lexsort((np.arange(len(idx)), idx, dist))
    _, first = np.unique(idx[order], return_index=True)
    keep = order[np.sort(first)][:size]
    return idx[keep], dist[keep], turn[keep]


def check_shifts(start_shifts, n_curves: int) -> np.ndarray:
    """start_shifts (int, or one per curve) as (n_curves,) int64; ValueError unless each is a
    positive divisor of 64 (the number of control points)."""
    shifts = np.broadcast_to(np.asarray(start_shifts), (n_curves,))
    if not np.issubdtype(shifts.dtype, np.integer) or np.any(shifts < 1) or np.any(64 % shifts):
        raise ValueError(f"start_shifts must be divisors of 64 (1, 2, 4, ..., 64), got {start_shifts!r}")
    return shifts.astype(np.int64)


def query_forms(q: np.ndarray, closed: bool, backwards: bool, shifts: int) -> np.ndarray:
    """(V, 128): the other forms of a query q (128,: 64 control points, flattened) to compare:
    an open one run backwards (with `backwards`: its control points reversed), a closed one
    started at shifts - 1 more evenly spaced points (its periodic control points rolled by
    multiples of 64 / shifts). V = 0 when there are none."""
    pts = q.reshape(64, 2)
    if not closed:
        return pts[::-1].reshape(1, -1) if backwards else np.empty((0, q.size))
    if shifts == 1:
        return np.empty((0, q.size))
    order = (np.arange(64)[None, :] + (64 // shifts) * np.arange(1, shifts)[:, None]) % 64  # rolled by -k 64/S
    return pts[order].reshape(shifts - 1, -1)
