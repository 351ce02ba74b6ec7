"""engine.metrics.smoothness: the paper's smoothness loss (Eqs. 1-4), SPARC / jerk peers, speed metric,
transmission angle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from engine.metrics.smoothness import (
    Smoothness,
    SmoothnessBatch,
    dimensionless_jerk,
    log_dimensionless_jerk,
    smoothness,
    smoothness_batch,
    smoothness_loss,
    sparc,
    speed_metric,
    speed_profile,
    transmission_angle,
)

PROPS = settings(max_examples=40, deadline=None)
REL = 1e-9


def _close(a, b, rel=REL):
    return math.isclose(a, b, rel_tol=rel, abs_tol=1e-13)


def _reference(p, alpha):
    """Eqs. 1-4 written out term by term."""
    v = [p[t + 1] - p[t] for t in range(len(p) - 1)]
    a = [v[t + 1] - v[t] for t in range(len(v) - 1)]
    j = [a[t + 1] - a[t] for t in range(len(a) - 1)]
    s = np.array([math.hypot(*x) for x in v])
    s_bar = s.sum() / len(s)
    cv = math.sqrt(((s - s_bar) ** 2).sum() / len(s)) / s_bar
    jh = math.sqrt(sum(x @ x for x in j) / len(j)) / s_bar
    return cv, jh, alpha * cv + (1 - alpha) * jh


def _random_trajectory(seed, T):
    """A smooth closed-ish path plus a random walk: jerk well above rounding noise."""
    rng = np.random.default_rng(seed)
    th = np.linspace(0, 2 * np.pi, T)
    p = np.c_[np.cos(th) + 0.3 * np.cos(3 * th + rng.uniform(0, 6)), np.sin(2 * th)]
    return p + np.cumsum(rng.normal(scale=0.05, size=(T, 2)), axis=0)


# ---------------------------------------------------------------- Eqs. 1-4


def test_hand_computed_values():
    # x = t^3, t = 0..4: v = 1, 7, 19, 37; a = 6, 12, 18; j = 6, 6
    p = np.c_[np.arange(5.0) ** 3, np.zeros(5)]
    res = smoothness(p, alpha=0.25)
    s = np.array([1.0, 7.0, 19.0, 37.0])
    assert isinstance(res, Smoothness) and res.alpha == 0.25
    assert res.cv_s == pytest.approx(np.sqrt(189.0) / 16.0, rel=1e-14)  # population std
    assert res.cv_s == pytest.approx(s.std(ddof=0) / s.mean(), rel=1e-14)
    assert res.j_hat == pytest.approx(6.0 / 16.0, rel=1e-14)
    assert res.loss == pytest.approx(0.25 * res.cv_s + 0.75 * res.j_hat, rel=1e-14)
    # speeds 1, 2, 3, 4 along a line: constant acceleration, zero jerk
    q = np.c_[[0.0, 1.0, 3.0, 6.0, 10.0], [0.0] * 5]
    r = smoothness(q)
    assert r.cv_s == pytest.approx(np.sqrt(1.25) / 2.5) and r.j_hat == 0.0


def test_circle_at_constant_speed():
    T = 100
    th = np.linspace(0, 2 * np.pi, T)
    p = 3.0 * np.c_[np.cos(th), np.sin(th)]
    res = smoothness(p)
    h = 2 * np.pi / (T - 1)
    assert res.cv_s < 1e-12
    # |third difference| / |first difference| = (2 sin(h/2))^2 on a circle
    assert res.j_hat == pytest.approx(4 * np.sin(h / 2) ** 2, rel=1e-10)


def test_matches_term_by_term_reference_and_no_wraparound():
    rng = np.random.default_rng(0)
    for T in (4, 5, 17, 200):
        p = rng.normal(size=(T, 2))
        cv, jh, loss = _reference(p, 0.3)
        res = smoothness(p, 0.3)
        assert _close(res.cv_s, cv, 1e-12) and _close(res.j_hat, jh, 1e-12)
        assert _close(res.loss, loss, 1e-12)
    # a closed loop: the closing step p_T -> p_1 is not a finite difference
    loop = _random_trajectory(1, 60)
    wrapped = np.vstack([loop, loop[:1]])
    assert smoothness(loop).cv_s != smoothness(wrapped).cv_s
    cv, jh, _ = _reference(loop, 0.5)
    assert _close(smoothness(loop).cv_s, cv, 1e-12) and _close(smoothness(loop).j_hat, jh, 1e-12)


def test_alpha_extremes_and_loss_helper():
    p = _random_trajectory(2, 50)
    r0, r1 = smoothness(p, 0.0), smoothness(p, 1.0)
    assert r0.loss == r0.j_hat and r1.loss == r1.cv_s
    assert smoothness_loss(r0.cv_s, r0.j_hat, 0.7) == pytest.approx(0.7 * r0.cv_s + 0.3 * r0.j_hat)
    arr = smoothness_loss(np.array([1.0, 2.0]), np.array([3.0, 5.0]), 0.5)
    np.testing.assert_allclose(arr, [2.0, 3.5])
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="alpha"):
            smoothness(p, bad)
        with pytest.raises(ValueError, match="alpha"):
            smoothness_loss(1.0, 1.0, bad)


def test_validation():
    with pytest.raises(ValueError, match="at least 4"):
        smoothness(np.zeros((3, 2)) + np.arange(3)[:, None])
    with pytest.raises(ValueError, match="zero mean speed"):
        smoothness(np.ones((10, 2)))
    with pytest.raises(ValueError, match="shape"):
        smoothness(np.zeros((10, 3)))
    with pytest.raises(ValueError, match="non-finite"):
        smoothness(np.array([[0, 0], [1, 0], [np.nan, 0], [3, 0]], dtype=float))


def test_batch_matches_single():
    arr = np.stack([_random_trajectory(s, 80) for s in range(112)])
    batch = smoothness_batch(arr, alpha=0.4)
    assert isinstance(batch, SmoothnessBatch) and batch.cv_s.shape == (112,)
    singles = [smoothness(p, 0.4) for p in arr]
    np.testing.assert_allclose(batch.cv_s, [s.cv_s for s in singles], rtol=1e-13)
    np.testing.assert_allclose(batch.j_hat, [s.j_hat for s in singles], rtol=1e-13)
    np.testing.assert_allclose(batch.loss, [s.loss for s in singles], rtol=1e-13)
    with pytest.raises(ValueError):
        batch.loss[0] = 1.0  # read-only
    ragged = [_random_trajectory(s, T) for s, T in enumerate((4, 90, 37, 90, 200))]
    rb = smoothness_batch(ragged)
    np.testing.assert_allclose(rb.loss, [smoothness(p).loss for p in ragged], rtol=1e-13)
    np.testing.assert_allclose(
        smoothness_loss(rb.cv_s, rb.j_hat, 0.9), [smoothness(p, 0.9).loss for p in ragged],
        rtol=1e-13,
    )
    bad = ragged + [np.ones((10, 2))]
    with pytest.raises(ValueError, match=r"\[5\]"):
        smoothness_batch(bad)
    with pytest.raises(ValueError):
        smoothness_batch(np.zeros((3, 3, 2)))


# ---------------------------------------------------------------- invariances (hypothesis)


@PROPS
@given(seed=st.integers(0, 2**32 - 1), T=st.integers(4, 300),
       scale=st.floats(1e-3, 1e3), angle=st.floats(-math.pi, math.pi),
       offset=st.tuples(st.floats(-5, 5), st.floats(-5, 5)), alpha=st.floats(0, 1))
def test_similarity_invariance(seed, T, scale, angle, offset, alpha):
    p = _random_trajectory(seed, T)
    base = smoothness(p, alpha)
    c, s = math.cos(angle), math.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    for q in (scale * p, p + offset, p @ rot.T, scale * (p @ rot.T) + scale * np.array(offset)):
        r = smoothness(q, alpha)
        assert _close(r.cv_s, base.cv_s) and _close(r.j_hat, base.j_hat)
        assert _close(r.loss, base.loss)


@PROPS
@given(seed=st.integers(0, 2**32 - 1), T=st.integers(8, 120), c=st.floats(0.01, 100.0),
       unit=st.sampled_from([1.0, 1e-3, 60.0]))
def test_retiming_invariance(seed, T, c, unit):
    """p(t) sampled at t_k and p(c t) sampled at t_k / c trace the same points: same values;
    so does any change of the time unit (the metric never sees the sample times)."""
    rng = np.random.default_rng(seed)
    coef = rng.normal(size=(3, 4))

    def motion(t):
        h = np.arange(1, 4)[:, None]
        x = (coef[:, :1] * np.cos(h * t) + coef[:, 1:2] * np.sin(h * t)).sum(0)
        y = (coef[:, 2:3] * np.cos(h * t) + coef[:, 3:4] * np.sin(h * t)).sum(0)
        return np.c_[x, y]

    t_k = np.linspace(0.0, 2 * np.pi, T) * unit
    p = motion(t_k / unit)
    faster = motion(c * (t_k / unit / c))  # p(c t) at t_k / c
    a, b = smoothness(p), smoothness(faster)
    assert _close(a.cv_s, b.cv_s) and _close(a.j_hat, b.j_hat) and _close(a.loss, b.loss)


# ---------------------------------------------------------------- speed profile / metric


def test_speed_profile_and_metric():
    q = np.c_[[0.0, 1.0, 3.0, 6.0, 10.0], [0.0] * 5]
    np.testing.assert_allclose(speed_profile(q), np.array([1, 2, 3, 4]) / 2.5)
    assert speed_metric(q) == pytest.approx(2.5 / 4.0)
    th = np.linspace(0, 2 * np.pi, 50)
    circle = np.c_[np.cos(th), np.sin(th)]
    assert speed_metric(circle) == pytest.approx(1.0, abs=1e-12)
    p = _random_trajectory(5, 70)
    prof = speed_profile(p)
    assert prof.shape == (69,) and prof.mean() == pytest.approx(1.0)
    with pytest.raises(ValueError, match="zero mean speed"):
        speed_metric(np.zeros((5, 2)))


# ---------------------------------------------------------------- SPARC / jerk peers


def test_published_doctest_values():
    t = np.arange(-1, 1, 0.01)
    move = np.exp(-5 * t**2)
    value, (f, mf), (f_sel, mf_sel) = sparc(move, 100.0)
    assert round(value, 5) == -1.41403
    assert round(dimensionless_jerk(move, 100.0), 5) == -335.74684
    assert round(log_dimensionless_jerk(move, 100.0), 5) == -5.81636
    assert f.shape == mf.shape == (2 ** (8 + 4),) and mf.max() == 1.0
    assert f_sel[-1] <= 10.0 and mf_sel.min() >= 0.05


def test_sparc_properties():
    t = np.arange(-1, 1, 0.01)
    smooth = np.exp(-5 * t**2)
    rough = smooth * (1 + 0.3 * np.sin(2 * np.pi * 6 * t))
    assert sparc(rough, 100.0)[0] < sparc(smooth, 100.0)[0] < 0.0
    assert sparc(3.0 * smooth, 100.0)[0] == pytest.approx(sparc(smooth, 100.0)[0], rel=1e-12)
    assert log_dimensionless_jerk(rough, 100.0) < log_dimensionless_jerk(smooth, 100.0)
    with pytest.raises(ValueError):
        sparc(np.zeros(50), 100.0)
    with pytest.raises(ValueError):
        sparc(smooth, 0.0)
    with pytest.raises(ValueError):
        dimensionless_jerk(np.zeros(50), 100.0)


# ---------------------------------------------------------------- transmission angle


def test_transmission_angle_hand_computed():
    # step 0: coupler 3->1 = (-2, -2), follower 3->2 = (0, -3): 45 degrees
    # step 1: coupler 3->1 = (-4, 0), follower 3->2 = (0, -1): 90 degrees
    # step 2: coupler 3->1 = (1, 0), follower 3->2 = (cos 150, sin 150): 150 -> folded to 30
    poses = np.zeros((3, 5, 2))
    poses[0, :4] = [(0, 0), (0, 1), (2, 0), (2, 3)]
    poses[1, :4] = [(0, 0), (0, 1), (4, 0), (4, 1)]
    ang = np.radians(150.0)
    poses[2, :4] = [(0, 0), (1, 0), (np.cos(ang), np.sin(ang)), (0, 0)]
    poses[:, 4] = 99.0  # the coupler point plays no part
    assert transmission_angle(poses[:1]) == pytest.approx(45.0)
    assert transmission_angle(poses[1:2]) == pytest.approx(90.0)
    assert transmission_angle(poses[2:]) == pytest.approx(30.0)
    assert transmission_angle(poses) == pytest.approx(30.0)
    # the obtuse reading of step 0 (follower pointing the other way) folds to the same 45
    flipped = poses[:1].copy()
    flipped[0, 2] = (2, 6)
    assert transmission_angle(flipped) == pytest.approx(45.0)


def test_transmission_angle_validation():
    with pytest.raises(ValueError, match="shape"):
        transmission_angle(np.zeros((4, 3, 2)))
    degenerate = np.zeros((1, 5, 2))
    degenerate[0, 2] = (1, 0)
    with pytest.raises(ValueError, match="zero length"):
        transmission_angle(degenerate)
