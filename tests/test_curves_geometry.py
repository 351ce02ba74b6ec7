"""Tests of engine.curves.geometry: curve geometry, the B-spline target against scipy, normalization
and rigid motions."""

from __future__ import annotations

import math
from dataclasses import FrozenInstanceError

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy.interpolate import BSpline, make_lsq_spline

from engine.curves import geometry
from engine.curves.geometry import (
    FIT_SAMPLES,
    Affine,
    Normalization,
    arc_length,
    bspline_knots,
    bspline_matrix,
    closed_flags,
    eval_bspline,
    fit_bspline,
    is_closed,
    normalization,
    resample_arclength,
    target_points,
)

FAST = settings(max_examples=30, deadline=None)
finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)


def ellipse(n=100, a=2.0, b=1.0, repeat=False):
    t = np.linspace(0, 2 * np.pi, n + 1 if repeat else n, endpoint=repeat)
    return np.column_stack([a * np.cos(t), b * np.sin(t)])


def arc(degrees, n=200, r=1.0):
    t = np.radians(np.linspace(0, degrees, n))
    return np.column_stack([r * np.cos(t), r * np.sin(t)])


def figure_eight(n=200):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([np.sin(t), np.sin(t) * np.cos(t)])


# ---------------------------------------------------------------- geometry


def test_arc_length_and_resample_open():
    pts = np.array([[0, 0], [3, 0], [3, 4]], float)
    np.testing.assert_allclose(arc_length(pts), [0, 3, 7])
    r = resample_arclength(pts, 8)
    np.testing.assert_allclose(r[[0, -1]], pts[[0, -1]])
    np.testing.assert_allclose(r[3], [3, 0])
    np.testing.assert_allclose(np.diff(arc_length(r)), 1.0)


def test_resample_closed():
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    r = resample_arclength(sq, 8, closed=True)
    want = [[0, 0], [0.5, 0], [1, 0], [1, 0.5], [1, 1], [0.5, 1], [0, 1], [0, 0.5]]
    np.testing.assert_allclose(r, want)
    r2 = resample_arclength(np.vstack([sq, sq[:1]]), 8, closed=True)  # repeated endpoint: same
    np.testing.assert_allclose(r2, r)


@FAST
@given(pts=hnp.arrays(np.float64, st.tuples(st.integers(2, 30), st.just(2)), elements=finite),
       n=st.integers(2, 50), closed=st.booleans())
def test_resample_property(pts, n, closed):
    total = arc_length(np.vstack([pts, pts[:1]]) if closed else pts)[-1]
    if not total > 1e-3:
        return
    r = resample_arclength(pts, n, closed)
    assert r.shape == (n, 2)
    np.testing.assert_allclose(r[0], pts[0])
    if not closed:
        np.testing.assert_allclose(r[-1], pts[-1])
    # consecutive samples are never farther apart (as the crow flies) than the arc step
    step = total / (n if closed else n - 1)
    assert np.all(np.hypot(*np.diff(r, axis=0).T) <= step * (1 + 1e-9) + 1e-9)


@pytest.mark.parametrize(
    "name, pts, closed",
    [
        ("ellipse", ellipse(), True),
        ("ellipse, endpoint repeated", ellipse(repeat=True), True),
        ("coarse ellipse", ellipse(9), True),
        ("figure eight", figure_eight(), True),
        ("irregular closed", ellipse(400)[np.r_[0:150, 160:300, 330:390]], True),
        ("half circle", arc(180), False),
        ("340-degree arc", arc(340), False),
        ("340-degree arc, dense", arc(340, 2000), False),
        ("line", np.column_stack([np.linspace(0, 1, 50), np.zeros(50)]), False),
        ("line back and forth", np.column_stack([np.abs(np.linspace(-1, 1, 49)), np.zeros(49)]), True),
    ],
)
def test_is_closed(name, pts, closed):
    assert is_closed(pts) is closed



@settings(deadline=None)  # the first example may compile the closedness kernel (numba)
@given(st.integers(2, 40), st.integers(1, 6), st.floats(0.5, 7.0), st.booleans(),
       st.integers(0, 2 ** 31 - 1))
def test_closed_flags_equal_is_closed_row_by_row(m, count, turn, stalls, seed):
    """The compiled rule gives is_closed's answer for every curve: arcs of any turn, with
    repeated points (zero-length segments) and curves that do not move at all."""
    rng = np.random.default_rng(seed)
    curves = []
    for _ in range(count):
        t = np.sort(rng.uniform(0.0, turn, m)) if rng.random() < 0.5 else np.linspace(0.0, turn, m)
        c = np.column_stack([np.cos(t), np.sin(t)]) * rng.uniform(0.1, 10.0) + rng.normal(size=2)
        if stalls:
            c[rng.integers(0, m, 2)] = c[rng.integers(0, m)]
        if rng.random() < 0.1:
            c[:] = c[0]
        curves.append(c)
    got = closed_flags(np.vstack(curves), np.arange(count + 1) * m)
    assert got.dtype == bool and got.tolist() == [is_closed(c) for c in curves]


def _u_shape(g, steps=1, top_steps=1):
    """(0,0) -> (0,1) -> (g,1) -> (g,0): the upright sides in `steps` equal segments, the top
    in `top_steps`; length 2 + g, gap g."""
    side = np.linspace(0.0, 1.0, steps + 1)
    top = np.linspace(0.0, g, top_steps + 1)
    return np.vstack([np.c_[0 * side, side], np.c_[top[1:], 0 * top[1:] + 1], np.c_[0 * side[1:] + g, 1 - side[1:]]])


def test_closed_flags_leave_curves_at_a_threshold_to_is_closed():
    """Curves whose gap sits at one of the rule's thresholds (within rounding) are decided by
    `is_closed` itself; so are curves that do not move and curves at extreme scales."""
    at_max = _u_shape(2.0 / 3.0)  # gap = 0.25 L
    at_fraction = _u_shape(0.04 / 0.98)  # gap = 0.02 L
    at_spacing = _u_shape(0.1, steps=20, top_steps=2)  # gap = 2 h (h = 0.05) = 0.048 L
    curves = [at_max, at_fraction, at_spacing]
    for c in list(curves):  # the gap moved by one part in 1e11 either way: each side of each threshold
        for f in (1.0 - 1e-11, 1.0 + 1e-11):
            moved = c.copy()
            moved[-1, 0] = c[-1, 0] * f
            curves.append(moved)
    curves += [np.zeros((5, 2)), np.ones((3, 2)), _u_shape(0.5) * 1e120, _u_shape(0.01) * 1e-120,
               np.array([[0.0, 0.0]])]
    offsets = np.cumsum([0] + [len(c) for c in curves])
    flat = np.vstack(curves)
    codes = np.empty(len(curves), dtype=np.int8)
    geometry._closed_codes(flat, offsets, codes)
    assert (codes[:3] == geometry._NEAR).all()  # left to is_closed: each is at a threshold
    got = closed_flags(flat, offsets)
    assert got.tolist() == [len(c) >= 2 and is_closed(c) for c in curves]
    assert got[:3].tolist() == [is_closed(c) for c in curves[:3]]


def test_knots_follow_the_spec():
    k = 64
    t = bspline_knots(k)
    interior = np.linspace(0, 1, k - 2)[1:-1]
    np.testing.assert_array_equal(t, np.r_[[0.0] * 4, interior, [1.0] * 4])
    assert len(t) == k + 4
    np.testing.assert_allclose(np.diff(bspline_knots(k, closed=True)), 1 / k)


def open_curve():
    t = np.linspace(0, 1, 137) ** 1.7  # irregular sampling
    return np.column_stack([np.cos(3 * t) + t, np.sin(5 * t)])


@pytest.mark.parametrize("k", [4, 9, 64])
def test_open_fit_matches_scipy(k):
    pts = open_curve()
    q = resample_arclength(pts, FIT_SAMPLES)
    u = np.linspace(0, 1, FIT_SAMPLES)
    t = bspline_knots(k)
    ref = make_lsq_spline(u, q, t, k=3)
    ctrl = fit_bspline(pts, k, closed=False)
    assert ctrl.shape == (k, 2)
    np.testing.assert_allclose(ctrl, ref.c, atol=1e-9, rtol=0)
    # evaluation against scipy.interpolate.BSpline
    ours = eval_bspline(ctrl, 301)
    np.testing.assert_allclose(ours, BSpline(t, ctrl, 3)(np.linspace(0, 1, 301)), atol=1e-12)
    design = BSpline.design_matrix(u, t, 3).toarray()
    np.testing.assert_allclose(bspline_matrix(u, k), design, atol=1e-12)


@pytest.mark.parametrize("k", [4, 7, 64])
def test_periodic_fit_matches_scipy(k):
    pts = figure_eight(333) + [0.3, -2]
    ctrl = fit_bspline(pts, k, closed=True)
    t = bspline_knots(k, closed=True)
    spl = BSpline(t, np.vstack([ctrl, ctrl[:3]]), 3, extrapolate="periodic")
    n = 257
    ours = eval_bspline(ctrl, n, closed=True)
    np.testing.assert_allclose(ours, spl(np.arange(n) / n), atol=1e-9, rtol=0)
    # the fit itself: least squares on scipy's design matrix with wrapped columns
    u = np.arange(FIT_SAMPLES) / FIT_SAMPLES
    a = BSpline.design_matrix(u, t, 3).toarray()
    a[:, :3] += a[:, k:]
    ref, *_ = np.linalg.lstsq(a[:, :k], resample_arclength(pts, FIT_SAMPLES, closed=True), rcond=None)
    np.testing.assert_allclose(ctrl, ref, atol=1e-9, rtol=0)


@FAST
@given(u=hnp.arrays(np.float64, st.integers(1, 30), elements=st.floats(0, 1)),
       k=st.integers(4, 80), closed=st.booleans())
def test_basis_partition_of_unity(u, k, closed):
    if closed:
        u = u[u < 1]
    a = bspline_matrix(u, k, closed)
    assert a.shape == (len(u), k) and np.all(a >= -1e-15)
    np.testing.assert_allclose(a.sum(axis=1), 1.0, atol=1e-12)


def test_target_of_circle_lies_on_circle():
    t = np.linspace(0, 2 * np.pi, 1000, endpoint=False)
    r = 3.5
    circle = np.column_stack([r * np.cos(t), r * np.sin(t)]) + [10, -4]
    tp = target_points(circle)
    assert tp.shape == (200, 2)
    np.testing.assert_allclose(np.hypot(*(tp - [10, -4]).T), r, atol=1e-4)
    # evenly spread in angle: one sample per 1.8 degrees, no repeated start
    ang = np.unwrap(np.arctan2(*(tp - [10, -4])[:, ::-1].T))
    np.testing.assert_allclose(np.abs(np.diff(ang)), 2 * np.pi / 200, rtol=1e-3)


def test_target_ignores_irregular_sampling():
    dense = ellipse(2000)
    rng = np.random.default_rng(0)
    sparse = dense[np.sort(rng.choice(2000, 300, replace=False))]
    sparse = np.roll(sparse, -np.argmin(np.hypot(*(sparse - dense[0]).T)), axis=0)
    a, b = target_points(dense), target_points(sparse)
    assert np.abs(np.hypot(*(a - b).T)).max() < 0.05  # sparse chords: a small shift only


def test_target_of_open_arc():
    pts = arc(180, 500, r=2.0)
    tp = target_points(pts, 150)
    assert tp.shape == (150, 2) and not is_closed(tp)
    np.testing.assert_allclose(np.hypot(*tp.T), 2.0, atol=1e-4)
    np.testing.assert_allclose(tp[[0, -1]], pts[[0, -1]], atol=1e-4)


def test_geometry_rejects_bad_input():
    for bad in (np.zeros((5, 3)), np.zeros(4), [[0, 0]], [[0, 0], [np.nan, 1]]):
        with pytest.raises(ValueError):
            resample_arclength(bad, 10)
    with pytest.raises(ValueError):
        resample_arclength(np.zeros((5, 2)), 10)
    with pytest.raises(ValueError):
        fit_bspline(open_curve(), k=3)
    with pytest.raises(ValueError):
        bspline_matrix([1.5], 8)


# ---------------------------------------------------------------- normalization and rigid motions


def test_normalized_target_has_zero_mean_unit_rms():
    tp = target_points(ellipse(300, 5, 2) + [7, 8])
    norm = normalization(tp)
    z = norm.apply(tp)
    np.testing.assert_allclose(z.mean(axis=0), 0, atol=1e-12)
    assert math.isclose(math.sqrt(np.sum(z.var(axis=0))), 1.0, rel_tol=1e-12)
    assert math.isclose(norm.rms, math.sqrt(tp[:, 0].var() + tp[:, 1].var()), rel_tol=1e-12)
    np.testing.assert_allclose(norm.invert(z), tp, atol=1e-12)


def test_dataclasses_are_frozen_and_hashable():
    n = Normalization([1, 2], 3)
    a = Affine(0.5, [1, 2])
    with pytest.raises(FrozenInstanceError):
        n.rms = 2.0
    with pytest.raises(FrozenInstanceError):
        a.theta = 1.0
    with pytest.raises(ValueError):
        n.mean[0] = 5  # the array is read-only too
    assert n == Normalization(np.array([1.0, 2.0]), 3.0) and hash(n) == hash(Normalization((1, 2), 3))
    assert a == Affine(0.5, (1, 2)) and a != Affine(0.5, (1, 3)) and len({a, Affine(0.5, [1, 2])}) == 1
    with pytest.raises(ValueError):
        Normalization([0, 0], 0)
    with pytest.raises(ValueError):
        Affine(0.0, [1, 2, 3])


@FAST
@given(pts=hnp.arrays(np.float64, st.tuples(st.integers(2, 20), st.just(2)), elements=finite),
       mean=st.tuples(finite, finite), rms=st.floats(1e-3, 1e4))
def test_normalization_roundtrip(pts, mean, rms):
    n = Normalization(mean, rms)
    scale = 1 + np.abs(pts).max()
    np.testing.assert_allclose(n.invert(n.apply(pts)), pts, rtol=1e-9, atol=1e-9 * scale)


@FAST
@given(pts=hnp.arrays(np.float64, st.tuples(st.integers(2, 20), st.just(2)),
                     elements=st.floats(-1e3, 1e3)),
       theta=st.floats(-10, 10), tx=st.floats(-1e3, 1e3), ty=st.floats(-1e3, 1e3))
def test_affine_roundtrip_and_isometry(pts, theta, tx, ty):
    a = Affine(theta, (tx, ty))
    moved = a.apply(pts)
    np.testing.assert_allclose(a.invert(moved), pts, atol=1e-9)
    np.testing.assert_allclose(a.apply(a.invert(pts)), pts, atol=1e-9)
    d0 = np.hypot(*(pts[:, None] - pts[None]).transpose(2, 0, 1))
    d1 = np.hypot(*(moved[:, None] - moved[None]).transpose(2, 0, 1))
    np.testing.assert_allclose(d1, d0, atol=1e-9)
    np.testing.assert_allclose(a.apply(pts[0]), a.rotation @ pts[0] + [tx, ty], atol=1e-9)


def test_affine_quarter_turn():
    a = Affine(math.pi / 2, (1, 0))
    np.testing.assert_allclose(a.apply([[1, 0], [0, 1]]), [[1, 1], [0, 0]], atol=1e-15)
