"""engine.synthesis.turning: the closed-form best turn within the sector against a dense scan,
the fused float32 distances, merging two shortlists; and the control-point identities the
retrieval's either-direction and any-start matching rest on."""

from __future__ import annotations

import math

import numpy as np
import pytest

import engine
from engine.synthesis.turning import SECTOR_DEG, best_turn, check_shifts, nearer, query_forms, turned_distances


def test_best_turn_against_a_scan_and_the_fused_kernel():
    """best_turn's value and angle are the largest a cos t + b sin t over the sector on a
    dense scan of t (every quadrant of (a, b)); turned_distances (float32) equals
    sq - 2 s from it."""
    rng = np.random.default_rng(4)
    a, b = rng.normal(size=(2, 400)) * rng.uniform(0.1, 10.0, size=400)
    s, t = best_turn(a, b)
    phi = math.radians(SECTOR_DEG)
    scan = np.linspace(-phi, phi, 20001)
    f = a[:, None] * np.cos(scan) + b[:, None] * np.sin(scan)
    assert np.all(np.abs(t) <= phi + 1e-15)
    assert np.allclose(s, f.max(1), rtol=1e-7, atol=1e-9)
    assert np.allclose(a * np.cos(t) + b * np.sin(t), s, rtol=1e-12, atol=1e-12)
    sq = rng.uniform(0.0, 50.0, size=400)
    out = np.empty((1, 400), np.float32)
    turned_distances(a[None].astype(np.float32), b[None].astype(np.float32), sq.astype(np.float32), out)
    assert np.allclose(out[0], sq - 2.0 * s, rtol=1e-5, atol=1e-4)


def test_reversed_fit_is_the_fit_reversed():
    """The control points of an open curve run backwards are its control points reversed
    (what `either_direction` compares): the clamped uniform B-spline is symmetric."""
    u = np.linspace(0.0, 1.0, 173) ** 1.3  # uneven sampling
    pts = np.column_stack([np.cos(3 * u) + u, np.sin(5 * u) * (1 + u)])
    fwd = engine.fit_bspline(pts, 64, closed=False)
    back = engine.fit_bspline(pts[::-1], 64, closed=False)
    assert np.allclose(back, fwd[::-1], rtol=0, atol=1e-12)


def test_nearer_keeps_each_index_once_at_its_nearer_distance():
    """nearer: the union of shortlists, each index at the smallest of its distances (and
    that list's turn; ties: the earlier list's), sorted by (distance, index), cut to size."""
    a = (np.array([5, 2, 9]), np.array([0.1, 0.3, 0.3]), np.array([0.01, 0.02, 0.03]))
    b = (np.array([2, 7, 5]), np.array([0.2, 0.3, 0.4]), np.array([-0.1, -0.2, -0.3]))
    idx, d, t = nearer([a, b], 10)
    assert idx.tolist() == [5, 2, 7, 9] and d.tolist() == [0.1, 0.2, 0.3, 0.3]
    assert t.tolist() == [0.01, -0.1, -0.2, 0.03]
    idx, d, t = nearer([a, (np.array([5]), np.array([0.1]), np.array([9.0]))], 2)
    assert idx.tolist() == [5, 2] and t.tolist() == [0.01, 0.02]


def test_a_closed_fit_started_elsewhere_is_the_fit_rolled():
    """The periodic fit of a closed curve started a quarter of its length later is its
    control points rolled by 16 (what `query_forms` compares at other start points)."""
    from engine.curves.geometry import resample_arclength

    t = np.linspace(0.0, 2 * np.pi, 400, endpoint=False)
    curve = np.column_stack([np.cos(t) + 0.4 * np.cos(2 * t), np.sin(t) + 0.2 * np.sin(3 * t)])
    dense = resample_arclength(curve, 20000, closed=True)
    fwd = engine.fit_bspline(dense, 64, closed=True)
    later = engine.fit_bspline(np.roll(dense, -5000, axis=0), 64, closed=True)
    assert np.allclose(later, np.roll(fwd, -16, axis=0), rtol=0, atol=1e-4)  # 0.14 one point off


def test_query_forms_and_start_shift_checks():
    q = np.arange(128.0)
    pts = q.reshape(64, 2)
    four = query_forms(q, True, True, 4)
    assert four.shape == (3, 128)
    for k in range(3):
        assert np.array_equal(four[k].reshape(64, 2), np.roll(pts, -16 * (k + 1), axis=0))
    assert query_forms(q, True, True, 1).shape == (0, 128)
    assert np.array_equal(query_forms(q, False, True, 64), pts[::-1].reshape(1, -1))
    assert query_forms(q, False, False, 64).shape == (0, 128)
    assert check_shifts([1, 64, 8], 3).tolist() == [1, 64, 8] and check_shifts(2, 2).tolist() == [2, 2]
    for bad in (0, 3, 128, 1.5, -4):
        with pytest.raises(ValueError, match="divisors of 64"):
            check_shifts(bad, 2)
