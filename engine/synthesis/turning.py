"""Turning planar point sets about the origin to match another: the closed-form best rotation
within a sector, used by the retrieval generator (`engine.synthesis.retrieval`) to compare an
entry's control points with a query up to a turn.

For flattened points x, q (128 values: x0, y0, x1, y1, ...), |R(t) x - q|^2 = |x|^2 + |q|^2 -
2 (a cos t + b sin t) with a = x.q and b = x.perp(q); its minimum over |t| <= SECTOR_DEG is at
t = atan2(b, a) when that lies in the sector, else at the nearer end (`best_turn`). The
sector test |b| <= a tan(SECTOR_DEG) holds for sectors up to 90 degrees only.

`nearest_turned` finds the nearest rows of a matrix to each query up to a turn (a fused
float32 pass over every row, then the shortlist re-ranked in float64 on the explicitly turned
points); `nearer` merges two such shortlists of one query; `query_forms` gives the other
forms a query is compared in (run backwards, started elsewhere); `shortlists_by_slice` runs
a batch of queries, each on its own row slice and with its other forms.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["HARMONICS", "QUERY_BLOCK", "SECTOR_DEG", "best_turn", "check_shifts", "magnitudes", "nearer",
           "nearest_any_start", "nearest_turned", "perp", "query_forms", "shortlists_by_slice", "turn_points",
           "turned_distances"]

SECTOR_DEG = 22.5  # half the affine grid's 45-degree rotation step: its 8 rotations tile every turn
QUERY_BLOCK = 64  # queries per distance matrix of `nearest_turned` (bounds memory: a few 64 x N float32)
HARMONICS = 32  # DFT magnitudes per row kept for `nearest_any_start`'s bound (harmonics -15 .. 16)
_FIRST = 1024  # rows `nearest_any_start` compares first (the smallest bounds), at least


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


def nearest_turned(x: np.ndarray, sq: np.ndarray, queries: np.ndarray, sizes) -> list[tuple]:
    """Per query: (row indices of x (k,) int64, distances (k,) float64, turns (k,) radians) of
    its sizes[q] nearest rows of x up to a turn within the sector, sorted by (distance, index).

    x: (N, 128) float32 flattened points; sq: (N,) float32 their squared norms; queries:
    (Q, 128) float64. Every row's distance is found in float32 (`turned_distances`); the
    shortlist is re-ranked with exact float64 differences of its turned rows."""
    out = []
    perps = perp(queries)
    for b in range(0, len(queries), QUERY_BLOCK):
        block = range(b, min(b + QUERY_BLOCK, len(queries)))
        q32 = queries[b:block.stop].astype(np.float32)
        approx = np.empty((len(block), len(x)), np.float32)  # |R x - q|^2 - |q|^2
        turned_distances(q32 @ x.T, perps[b:block.stop].astype(np.float32) @ x.T, sq, approx)
        for r, q in enumerate(block):
            k = min(int(sizes[q]), len(x))
            part = np.argpartition(approx[r], k - 1)[:k] if k < len(x) else np.arange(len(x))
            xs = x[part].astype(np.float64)
            _, turn = best_turn(xs @ queries[q], xs @ perps[q])
            diff = turn_points(xs.reshape(-1, 64, 2), turn).reshape(len(part), -1) - queries[q][None, :]
            d = np.sqrt(np.einsum("ij,ij->i", diff, diff))
            order = np.lexsort((part, d))
            out.append((part[order], d[order], turn[order]))
    return out


def nearer(lists: list, size: int) -> tuple:
    """Shortlists (indices, distances, turns) of one query merged: each index once, at the
    nearest of its distances (ties: the earlier list's), sorted by (distance, index), `size`
    at most."""
    idx, dist, turn = (np.concatenate(parts) for parts in zip(*lists))
    order = np.lexsort((np.arange(len(idx)), idx, dist))
    _, first = np.unique(idx[order], return_index=True)
    keep = order[np.sort(first)][:size]
    return idx[keep], dist[keep], turn[keep]


def magnitudes(x: np.ndarray, block: int = 16384) -> np.ndarray:
    """(N, HARMONICS) float32: |DFT| of each row's 64 points (x (N, 128) flattened, read as
    complex x + iy) at harmonics 0 .. 16 and -15 .. -1. Unchanged by a turn of the points and
    by a roll of their order, so (`nearest_any_start`) sum((|X| - |Q|)^2) / 64 is at most
    |R x_rolled - q|^2 for every turn R and start point (Parseval, triangle inequality)."""
    keep = np.r_[0:HARMONICS // 2 + 1, 64 - HARMONICS // 2 + 1:64]
    out = np.empty((len(x), HARMONICS), np.float32)
    for b in range(0, len(x), block):
        z = x[b:b + block, 0::2].astype(np.float64) + 1j * x[b:b + block, 1::2]
        out[b:b + block] = np.abs(np.fft.fft(z, axis=1))[:, keep]
    return out


def _rolled(q: np.ndarray, shifts: int) -> np.ndarray:
    """(shifts, 128): q (128,) started at `shifts` evenly spaced points, q itself first."""
    return np.concatenate([q[None], query_forms(q, True, False, shifts)])


def _any_start_approx(x, sq, forms32, perps32, rows) -> np.ndarray:
    """(len(rows),) float32: min over the forms (S, 128) of |R x - form|^2 - |q|^2 at each row's
    best turn (`turned_distances`), for the rows `rows` of x."""
    xs = x[rows]
    a = forms32 @ xs.T
    out = np.empty_like(a)
    turned_distances(a, perps32 @ xs.T, sq[rows], out)
    return out.min(axis=0)


def _reranked(x, q, forms, part) -> tuple:
    """(part, distances, turns) sorted by (distance, index): each row of x[part] at its nearest
    form (S, 128) and best turn, the distance from its explicitly turned points (float64)."""
    xs = x[part].astype(np.float64)
    s, _ = best_turn(xs @ forms.T, xs @ perp(forms).T)  # (k, S)
    f = np.argmin(np.einsum("ij,ij->i", forms, forms)[None, :] - 2.0 * s, axis=1)
    turn = np.empty(len(part))
    for form in np.unique(f):  # each form's turns as `nearest_turned` finds them (the same products)
        rows = np.flatnonzero(f == form)
        turn[rows] = best_turn(xs[rows] @ forms[form], xs[rows] @ perp(forms[form]))[1]
    diff = turn_points(xs.reshape(-1, 64, 2), turn).reshape(len(part), -1) - forms[f]
    d = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    order = np.lexsort((part, d))
    return part[order], d[order], turn[order]


def nearest_any_start(x: np.ndarray, sq: np.ndarray, mag: np.ndarray, queries: np.ndarray, sizes,
                      shifts) -> list[tuple]:
    """`nearest_turned` for closed queries compared at shifts[q] evenly spaced start points
    (`query_forms`), each row at the nearest: the same shortlists as comparing every row with
    every form, found by comparing only the rows whose bound (`magnitudes`; mag: x's) is below
    the sizes[q]-th nearest distance among the _FIRST rows of smallest bound (float32, with a
    margin for its rounding), then re-ranked in float64 (`_reranked`)."""
    out = []
    msq = np.einsum("ij,ij->i", mag, mag)
    for b in range(0, len(queries), QUERY_BLOCK):
        qs = queries[b:b + QUERY_BLOCK]
        qm = magnitudes(qs)
        bound = (msq[None, :] + np.einsum("ij,ij->i", qm, qm)[:, None] - 2.0 * (qm @ mag.T)) / 64.0
        for r, q in enumerate(qs):
            k = min(int(sizes[b + r]), len(x))
            forms = _rolled(q, int(shifts[b + r]))
            f32, p32 = forms.astype(np.float32), perp(forms).astype(np.float32)
            first = np.argpartition(bound[r], _FIRST - 1)[:_FIRST] if _FIRST < len(x) else np.arange(len(x))
            approx = _any_start_approx(x, sq, f32, p32, first)
            kth = np.partition(approx, k - 1)[k - 1] + float(q @ q) if k <= len(first) else np.inf
            more = bound[r] < kth + 1e-4 * (float(q @ q) + float(sq.max()))
            more[first] = False
            rows = np.concatenate([first, np.flatnonzero(more)])
            approx = np.concatenate([approx, _any_start_approx(x, sq, f32, p32, rows[len(first):])])
            part = rows[np.argpartition(approx, k - 1)[:k]] if k < len(rows) else rows
            out.append(_reranked(x, q, forms, part))
    return out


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


def shortlists_by_slice(x: np.ndarray, sq: np.ndarray, queries: np.ndarray, keys: list, sizes: list,
                        forms: list | None = None, shifts: list | None = None,
                        mag: np.ndarray | None = None) -> list[tuple]:
    """Per query q (rows of queries (Q, 128) float64): (row indices of x, distances, turns) of
    its sizes[q] nearest rows in the slice keys[q] = (lo, hi) of x (N, 128) float32 (sq (N,)
    their squared norms) up to a turn, sorted by (distance, index). forms[q]: (V, 128) other
    forms of query q (`query_forms` run backwards), each row at the nearest of them all.
    shifts[q] > 1: a closed query compared at that many start points (`nearest_any_start`,
    mag: `magnitudes(x)`)."""
    owners = [q for q, v in enumerate(forms or []) for _ in range(len(v))]
    shifts = [1] * len(queries) if shifts is None else [int(v) for v in shifts]
    if owners:
        more = np.concatenate([v for v in forms if len(v)])
        lists = shortlists_by_slice(x, sq, np.concatenate([queries, more]), keys + [keys[q] for q in owners],
                                    sizes + [sizes[q] for q in owners], None,
                                    shifts + [shifts[q] for q in owners], mag)
        others: dict[int, list] = {}
        for q, other in zip(owners, lists[len(queries):]):
            others.setdefault(q, []).append(other)
        return [nearer([lists[q], *others[q]], sizes[q]) if q in others else lists[q] for q in range(len(queries))]
    out = [None] * len(queries)
    by_slice: dict[tuple[int, int, bool], list[int]] = {}
    for q, key in enumerate(keys):
        by_slice.setdefault((*key, shifts[q] > 1), []).append(q)
    for (lo, hi, any_start), qs in by_slice.items():
        want = [sizes[q] for q in qs]
        found = (nearest_any_start(x[lo:hi], sq[lo:hi], mag[lo:hi], queries[qs], want, [shifts[q] for q in qs])
                 if any_start else nearest_turned(x[lo:hi], sq[lo:hi], queries[qs], want))
        for q, (part, d, turn) in zip(qs, found):
            out[q] = (part + lo, d, turn)
    return out
