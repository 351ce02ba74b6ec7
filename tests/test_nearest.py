"""engine.synthesis.nearest: the bounds (coefficients, magnitudes) against dense scans, the
pruned searches against the exhaustive one, and the k-smallest selection."""

from __future__ import annotations

import numpy as np
import pytest

from engine.synthesis import nearest
from engine.synthesis.nearest import (
    coefficients,
    magnitudes,
    nearest_any_start,
    nearest_turned,
    nearest_turned_exhaustive,
    smallest,
)
from engine.synthesis.turning import SECTOR_DEG, nearer, query_forms, turn_points


def _closed_rows(rng, n):
    """(n, 128) float32: control points of smooth closed curves (a few harmonics, random
    phases and sizes), flattened."""
    t = np.linspace(0.0, 2 * np.pi, 64, endpoint=False)
    z = np.zeros((n, 64), complex)
    for h in (-3, -2, -1, 1, 2, 3):
        z += (rng.normal(size=(n, 1)) + 1j * rng.normal(size=(n, 1))) / abs(h) ** 1.5 * np.exp(1j * h * t)
    return np.stack([z.real, z.imag], axis=-1).reshape(n, 128).astype(np.float32)


def _open_rows(rng, n):
    """(n, 128) float32: control points of smooth open strokes (low-order polynomials)."""
    u = np.linspace(-1.0, 1.0, 64)[None, :, None]
    c = rng.normal(size=(n, 1, 2, 4)) / np.arange(1, 5) ** 1.5
    pts = sum(c[..., d] * u ** d for d in range(4))
    return pts.reshape(n, 128).astype(np.float32)


def test_coefficients_bound_the_turned_distance():
    """The turned distance between `coefficients` (the sector's turns) is at most the one
    between the rows, on a dense scan of the sector, and a turn of the points turns the
    coefficients alike."""
    rng = np.random.default_rng(5)
    x = np.concatenate([_closed_rows(rng, 20), _open_rows(rng, 20)]).astype(np.float64)
    q = np.concatenate([_closed_rows(rng, 1), _open_rows(rng, 1)]).astype(np.float64)
    cx, cq = coefficients(x).astype(np.float64), coefficients(q).astype(np.float64)
    turned = turn_points(x[:1].reshape(1, 64, 2), np.array([0.4])).reshape(1, -1)
    assert np.allclose(coefficients(turned)[0], turn_points(cx[:1].reshape(1, -1, 2), np.array([0.4])).ravel(),
                       atol=1e-5)
    angles = np.radians(np.linspace(-SECTOR_DEG, SECTOR_DEG, 451))
    for j in range(2):
        for i in range(len(x)):
            full = [((turn_points(x[i].reshape(1, 64, 2), np.array([a])).ravel() - q[j]) ** 2).sum() for a in angles]
            part = [((turn_points(cx[i].reshape(1, -1, 2), np.array([a])).ravel() - cq[j]) ** 2).sum()
                    for a in angles]
            assert min(part) <= min(full) + 1e-6 and np.all(np.array(part) <= np.array(full) + 1e-6)


@pytest.mark.parametrize("spare", [0, 32])
def test_nearest_turned_equals_the_exhaustive_search(monkeypatch, spare):
    """The pruned search (its first pass cut to twice the shortlist, so that the second pass
    runs too) gives the exhaustive search's shortlists, closed and open rows alike: the same
    rows, distances and turns to 1e-12; a row itself is found first at distance 0."""
    monkeypatch.setattr(nearest, "_SPARE", spare)
    rng = np.random.default_rng(13)
    for rows in (_closed_rows, _open_rows):
        x = rows(rng, 3000)
        sq = np.einsum("ij,ij->i", x, x)
        queries = np.concatenate([rows(rng, 3), x[[17, 400]] * 1.01, x[[9]]]).astype(np.float64)
        sizes = [1, 12, 60, 5, 30, 3, 0]
        queries = np.concatenate([queries, queries[:1]])
        got = nearest_turned(x, sq, coefficients(x), queries, sizes)
        want = nearest_turned_exhaustive(x, sq, queries, sizes)
        for (gi, gd, gt), (wi, wd, wt) in zip(got, want):
            assert gi.tolist() == wi.tolist()
            assert np.allclose(gd, wd, rtol=0, atol=1e-12) and np.allclose(gt, wt, rtol=0, atol=1e-12)
        assert got[5][0][0] == 9 and got[5][1][0] == 0.0


def test_magnitudes_bound_the_distance_at_every_start_and_turn():
    """sum((|X| - |Q|)^2) / 64 over `magnitudes` is unchanged by rolling and turning a row and
    at most its distance to the query at every start point and turn (a dense scan of both)."""
    rng = np.random.default_rng(7)
    x = _closed_rows(rng, 40).astype(np.float64)
    q = _closed_rows(rng, 1)[0].astype(np.float64)
    mx, mq = magnitudes(x).astype(np.float64), magnitudes(q[None]).astype(np.float64)[0]
    pts = x[3].reshape(64, 2)
    moved = turn_points(np.roll(pts, -11, axis=0)[None], np.array([0.7]))[0].reshape(1, -1)
    assert np.allclose(magnitudes(moved)[0], mx[3], rtol=1e-5, atol=1e-5)
    bound = ((mx - mq) ** 2).sum(1) / 64.0
    angles = np.linspace(-np.pi, np.pi, 721)
    for i in range(len(x)):
        rolled = np.stack([np.roll(x[i].reshape(64, 2), -k, axis=0) for k in range(64)])  # (64, 64, 2)
        d2 = [((turn_points(rolled, np.full(64, a)).reshape(64, -1) - q) ** 2).sum(1).min() for a in angles]
        assert bound[i] <= min(d2) + 1e-9


@pytest.mark.parametrize("first", [8, 4096])
def test_nearest_any_start_equals_comparing_every_form(monkeypatch, first):
    """The any-start search (its first pass cut to `first` rows, so that the second pass runs
    too) gives the shortlists of comparing every row with each of the query's S rolled forms
    (`nearest_turned_exhaustive` per form, merged by `nearer`): the same rows, distances to 1e-12."""
    monkeypatch.setattr(nearest, "_FIRST", first)
    rng = np.random.default_rng(11)
    x = _closed_rows(rng, 3000)
    sq = np.einsum("ij,ij->i", x, x)
    mag = magnitudes(x)
    queries = np.concatenate([_closed_rows(rng, 3), x[[5, 77]] * 1.01]).astype(np.float64)
    queries[3] = np.roll(queries[3].reshape(64, 2), -20, axis=0).ravel()  # an entry started elsewhere
    sizes, shifts = [1, 12, 40, 5, 30], [64, 64, 16, 64, 4]
    got = nearest_any_start(x, sq, mag, queries, sizes, shifts)
    for q, (idx, d, turn) in enumerate(got):
        forms = np.concatenate([queries[q][None], query_forms(queries[q], True, False, shifts[q])])
        want = nearer(nearest_turned_exhaustive(x, sq, forms, [sizes[q]] * len(forms)), sizes[q])
        assert idx.tolist() == want[0].tolist()
        assert np.allclose(d, want[1], rtol=0, atol=1e-12) and np.allclose(turn, want[2], rtol=0, atol=1e-12)
    assert got[3][0][0] == 5 and got[3][1][0] < 0.02 * np.sqrt(sq[5])


def test_smallest_is_the_k_smallest_by_value_then_index():
    """smallest(v, k): the k smallest (value, index) pairs' indices, ascending, with ties at
    the k-th value broken by the lower index; every index when k >= N."""
    rng = np.random.default_rng(3)
    for n, k in ((1, 1), (10, 1), (10, 3), (10, 10), (10, 25), (2000, 9), (2000, 1024)):
        v = rng.normal(size=n).astype(np.float32)
        v[::7] = v[n // 2]  # many ties
        want = np.sort(np.lexsort((np.arange(n), v))[:k])
        assert smallest(v, k).tolist() == want.tolist()
    v = np.array([3.0, 1.0, 2.0, 1.0, 1.0], np.float32)
    assert smallest(v, 2).tolist() == [1, 3] and smallest(v, 4).tolist() == [1, 2, 3, 4]
    assert smallest(v, 0).tolist() == [] and smallest(v[:0], 3).tolist() == []
