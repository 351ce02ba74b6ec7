"""Nearest rows of a matrix of flattened points to each query, up to a turn within the sector
(`engine.synthesis.turning`), for the retrieval generator (`engine.synthesis.retrieval`).

Rows and queries are 64 points flattened (128 values). A row's distance to a query is
|R x - q| at the turn R within +-SECTOR_DEG that fits best. `nearest_turned_exhaustive`
finds each query's nearest rows by a fused float32 pass over every row (`turned_distances`)
and re-ranks the shortlist in float64 on the explicitly turned points. `nearest_turned`
(a query compared as it is) and `nearest_any_start` (a closed query compared at several
start points) find the same rows while computing the exact float32 distance of only a few
rows: a lower bound, cheap for every row, excludes the others (`_pruned`).

- `coefficients`: the first COEFFICIENTS orthonormal DCT-II coefficients of a row's points,
  along the 64 points, for x and y alike. The DCT acts on each coordinate and a turn on each
  point, so the two commute, and the coefficients are flattened like points: the same turned
  distance of COEFFICIENTS "points" is at most the full one (a truncated orthonormal basis).
  The control points are smooth, so a few coefficients hold nearly all of the distance: on
  the sample curves about 10-40 rows of the 60,000-140,000 of a slice pass the bound.
- `magnitudes`: the DFT magnitudes of a closed row's points, unchanged by a turn and by a roll
  of the points, so they bound the distance at every start point (Parseval, triangle
  inequality); looser, since the start point is free.

`shortlists_by_slice` runs a batch of queries, each on its own row slice, with its other forms.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from engine.synthesis.turning import best_turn, nearer, perp, query_forms, turn_points, turned_distances

__all__ = ["COEFFICIENTS", "HARMONICS", "QUERY_BLOCK", "coefficients", "magnitudes", "nearest_any_start",
           "nearest_turned", "nearest_turned_exhaustive", "shortlists_by_slice", "smallest"]

QUERY_BLOCK = 64  # queries per distance or bound matrix (bounds memory: a few 64 x N float32)
HARMONICS = 32  # DFT magnitudes per row kept for `nearest_any_start`'s bound (harmonics -15 .. 16)
COEFFICIENTS = 8  # DCT coefficients per coordinate kept for `nearest_turned`'s bound
_FIRST = 1024  # rows `nearest_any_start` compares first (the smallest bounds), at least
_SPARE = 32  # rows `nearest_turned` compares first beyond twice the shortlist


@njit(cache=True, nogil=True)
def smallest(v, k):
    """(k,) int64: the indices of the k smallest values of v (N,) (ties: the lower index),
    ascending; all N when k >= N, none when k <= 0. One pass with a max-heap of k (value, index) pairs:
    about N comparisons, where a full `np.argpartition` sorts out every element."""
    n = v.shape[0]
    if k >= n:
        return np.arange(n)
    if k <= 0:
        return np.arange(0)
    heap = np.arange(k)  # indices; heap[0] holds the largest (value, index) of those kept
    for start in range(k // 2 - 1, -1, -1):
        _sift(v, heap, start, k)
    for i in range(k, n):
        top = heap[0]
        if v[i] < v[top]:  # (v[i], i) < (v[top], top) only if v[i] < v[top]: i is later
            heap[0] = i
            _sift(v, heap, 0, k)
    return np.sort(heap)


@njit(cache=True, nogil=True, inline="always")
def _above(v, a, b):
    """Whether (v[a], a) > (v[b], b)."""
    return v[a] > v[b] or (v[a] == v[b] and a > b)


@njit(cache=True, nogil=True)
def _sift(v, heap, pos, k):
    """Restore the max-heap order of heap[:k] below pos (by `_above`)."""
    while True:
        big = pos
        for child in (2 * pos + 1, 2 * pos + 2):
            if child < k and _above(v, heap[child], heap[big]):
                big = child
        if big == pos:
            return
        heap[pos], heap[big] = heap[big], heap[pos]
        pos = big


def nearest_turned_exhaustive(x: np.ndarray, sq: np.ndarray, queries: np.ndarray, sizes) -> list[tuple]:
    """Per query: (row indices of x (k,) int64, distances (k,) float64, turns (k,) radians) of
    its sizes[q] nearest rows of x up to a turn within the sector, sorted by (distance, index).

    x: (N, 128) float32 flattened points; sq: (N,) float32 their squared norms; queries:
    (Q, 128) float64. Every row's distance is found in float32 (`turned_distances`); the
    shortlist is re-ranked with exact float64 differences of its turned rows. The reference
    `nearest_turned` must match (and the peer of `bench/bench_retrieval.py`)."""
    out = []
    perps = perp(queries)
    for b in range(0, len(queries), QUERY_BLOCK):
        block = range(b, min(b + QUERY_BLOCK, len(queries)))
        q32 = queries[b:block.stop].astype(np.float32)
        approx = np.empty((len(block), len(x)), np.float32)  # |R x - q|^2 - |q|^2
        turned_distances(q32 @ x.T, perps[b:block.stop].astype(np.float32) @ x.T, sq, approx)
        for r, q in enumerate(block):
            k = min(int(sizes[q]), len(x))
            out.append(_reranked(x, queries[q], queries[q][None], smallest(approx[r], k)))
    return out


def coefficients(x: np.ndarray) -> np.ndarray:
    """(N, 2 COEFFICIENTS) float32: the first COEFFICIENTS orthonormal DCT-II coefficients of
    each row's 64 points (x (N, 128) flattened), x and y alike, flattened like points (module
    doc): turned distances between them are at most those between the rows."""
    from scipy.fft import dct

    pts = np.asarray(x, np.float32).reshape(len(x), 64, 2)
    return np.ascontiguousarray(dct(pts, type=2, norm="ortho", axis=1)[:, :COEFFICIENTS].reshape(len(x), -1))


def _approx(x, sq, forms32, perps32, rows) -> np.ndarray:
    """(len(rows),) float32: min over the forms (S, 128) of |R x - form|^2 - |form|^2 at each
    row's best turn (`turned_distances`), for the rows `rows` of x."""
    xs = x[rows]
    a = forms32 @ xs.T
    out = np.empty_like(a)
    turned_distances(a, perps32 @ xs.T, sq[rows], out)
    return out.min(axis=0)


def _pruned(bound: np.ndarray, k: int, x, sq, forms32, perps32, margin: float, first: int) -> np.ndarray:
    """(k,) ascending row indices of x: the k rows of smallest (`_approx` to the forms, index),
    where bound (N,) is at most every row's `_approx` (to `margin`, a float32 rounding
    allowance): the `first` rows of smallest bound are compared, then every row whose bound is
    below the k-th smallest value found, and no other (none of them can be among the k)."""
    n = len(bound)
    if k >= n or k <= 0:
        return np.arange(n if k >= n else 0)
    rows = smallest(bound, max(first, k))
    approx = _approx(x, sq, forms32, perps32, rows)
    more = bound < np.partition(approx, k - 1)[k - 1] + margin
    more[rows] = False
    extra = np.flatnonzero(more)
    if len(extra):
        rows = np.concatenate([rows, extra])
        approx = np.concatenate([approx, _approx(x, sq, forms32, perps32, extra)])
        order = np.argsort(rows, kind="stable")
        rows, approx = rows[order], approx[order]
    return rows[smallest(approx, k)]


def _margin(q: np.ndarray, sq: np.ndarray) -> float:
    """The float32 rounding allowance of squared distances between q and rows of norm^2 sq."""
    return 1e-4 * (float(q @ q) + float(sq.max()))


def nearest_turned(x: np.ndarray, sq: np.ndarray, coef: np.ndarray, queries: np.ndarray, sizes) -> list[tuple]:
    """`nearest_turned_exhaustive`'s shortlists (x, sq, queries, sizes as there; coef:
    `coefficients(x)`), comparing only the rows whose coefficient bound (module doc) is below
    the sizes[q]-th distance found among the 2 sizes[q] + _SPARE rows of smallest bound."""
    out = []
    csq = np.einsum("ij,ij->i", coef, coef)
    for b in range(0, len(queries), QUERY_BLOCK):
        qs = queries[b:b + QUERY_BLOCK]
        qc = coefficients(qs).astype(np.float64)
        bound = np.empty((len(qs), len(x)), np.float32)  # |R c - c_q|^2 - |c_q|^2
        turned_distances(qc.astype(np.float32) @ coef.T, perp(qc).astype(np.float32) @ coef.T, csq, bound)
        for r, q in enumerate(qs):
            k = min(int(sizes[b + r]), len(x))
            q32, p32 = q[None].astype(np.float32), perp(q[None]).astype(np.float32)
            shift = float(qc[r] @ qc[r]) - float(q @ q)  # bound less |q|^2, as _approx's values
            part = _pruned(bound[r] + np.float32(shift), k, x, sq, q32, p32, _margin(q, sq), 2 * k + _SPARE)
            out.append(_reranked(x, q, q[None], part))
    return out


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


def _reranked(x, q, forms, part) -> tuple:
    """(part, distances, turns) sorted by (distance, index): each row of x[part] at its nearest
    form (S, 128) and best turn, the distance from its explicitly turned points (float64)."""
    if not len(part):
        return part, np.empty(0), np.empty(0)
    xs = x[part].astype(np.float64)
    s, _ = best_turn(xs @ forms.T, xs @ perp(forms).T)  # (k, S)
    f = np.argmin(np.einsum("ij,ij->i", forms, forms)[None, :] - 2.0 * s, axis=1)
    turn = np.empty(len(part))
    for form in np.unique(f):  # each form's turns as `nearest_turned_exhaustive` finds them (the same products)
        rows = np.flatnonzero(f == form)
        turn[rows] = best_turn(xs[rows] @ forms[form], xs[rows] @ perp(forms[form]))[1]
    diff = turn_points(xs.reshape(-1, 64, 2), turn).reshape(len(part), -1) - forms[f]
    d = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    order = np.lexsort((part, d))
    return part[order], d[order], turn[order]


def nearest_any_start(x: np.ndarray, sq: np.ndarray, mag: np.ndarray, queries: np.ndarray, sizes,
                      shifts) -> list[tuple]:
    """`nearest_turned_exhaustive` for closed queries compared at shifts[q] evenly spaced start points
    (`query_forms`), each row at the nearest: the same shortlists as comparing every row with
    every form, found by comparing only the rows whose bound (`magnitudes`; mag: x's) is below
    the sizes[q]-th nearest distance among the _FIRST rows of smallest bound (`_pruned`), then
    re-ranked in float64 (`_reranked`)."""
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
            part = _pruned(bound[r] - float(q @ q), k, x, sq, f32, p32, _margin(q, sq), _FIRST)
            out.append(_reranked(x, q, forms, part))
    return out


def shortlists_by_slice(x: np.ndarray, sq: np.ndarray, coef: np.ndarray, mag: np.ndarray, queries: np.ndarray,
                        keys: list, sizes: list, forms: list | None = None,
                        shifts: list | None = None) -> list[tuple]:
    """Per query q (rows of queries (Q, 128) float64): (row indices of x, distances, turns) of
    its sizes[q] nearest rows in the slice keys[q] = (lo, hi) of x (N, 128) float32 (sq (N,)
    their squared norms) up to a turn, sorted by (distance, index), by `nearest_turned` (coef:
    `coefficients(x)`). forms[q]: (V, 128) other forms of query q (`query_forms` run
    backwards), each row at the nearest of them all. shifts[q] > 1: a closed query compared
    at that many start points among closed rows (`nearest_any_start`; mag: `magnitudes` of
    the rows up to the last closed one)."""
    owners = [q for q, v in enumerate(forms or []) for _ in range(len(v))]
    shifts = [1] * len(queries) if shifts is None else [int(v) for v in shifts]
    if owners:
        more = np.concatenate([v for v in forms if len(v)])
        lists = shortlists_by_slice(x, sq, coef, mag, np.concatenate([queries, more]),
                                    keys + [keys[q] for q in owners], sizes + [sizes[q] for q in owners],
                                    None, shifts + [shifts[q] for q in owners])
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
        if any_start:
            found = nearest_any_start(x[lo:hi], sq[lo:hi], mag[lo:hi], queries[qs], want, [shifts[q] for q in qs])
        else:
            found = nearest_turned(x[lo:hi], sq[lo:hi], coef[lo:hi], queries[qs], want)
        for q, (part, d, turn) in zip(qs, found):
            out[q] = (part + lo, d, turn)
    return out
