"""engine.metrics.dtw: equality with tslearn, batch forms, closedness (the exact invariant DTW is in
tests/test_dtw_invariant.py)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapes import closed_curve

from engine.curves.geometry import is_closed
from engine.metrics.dtw import (
    dtw,
    dtw_align,
    dtw_batch,
    dtw_invariant_bruteforce,
)

tslearn_metrics = pytest.importorskip("tslearn.metrics")

FAST = settings(max_examples=25, deadline=None)


def _normalized(target, curve):
    mean = target.mean(axis=0)
    rms = np.sqrt(target.var(axis=0).sum())
    return (curve - mean) / rms



# ---------------------------------------------------------------- plain DTW vs tslearn


@pytest.mark.parametrize("n, m", [(200, 360), (50, 73), (73, 50), (200, 200), (2, 9), (9, 1), (31, 2)])
def test_matches_tslearn_on_random_curves(n, m):
    rng = np.random.default_rng(n * 1000 + m)
    for _ in range(3):
        t = rng.normal(size=(n, 2)) * rng.uniform(0.1, 10)
        c = rng.normal(size=(m, 2)) * rng.uniform(0.1, 10) + rng.normal(size=2)
        ref = tslearn_metrics.dtw(_normalized(t, t), _normalized(t, c))
        assert dtw(t, c) == pytest.approx(ref, abs=1e-9, rel=0)


def test_matches_tslearn_on_smooth_curves():
    rng = np.random.default_rng(7)
    t = closed_curve(rng, 200)
    c = closed_curve(rng, 360, noise=0.01)
    ref = tslearn_metrics.dtw(_normalized(t, t), _normalized(t, c))
    assert abs(dtw(t, c) - ref) <= 1e-9


def test_normalization_uses_target_mean_and_rms():
    rng = np.random.default_rng(3)
    t = rng.normal(size=(40, 2))
    c = rng.normal(size=(55, 2))
    base = dtw(t, c)
    # a similarity applied to both curves leaves the normalized DTW unchanged
    ang = 0.7
    rot = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    t2 = 3.5 * t @ rot.T + [10.0, -4.0]
    c2 = 3.5 * c @ rot.T + [10.0, -4.0]
    assert dtw(t2, c2) == pytest.approx(base, rel=1e-12)
    # ... while the distance is in target-RMS units
    raw = tslearn_metrics.dtw(t, c)
    assert dtw(t, c) == pytest.approx(raw / np.sqrt(t.var(axis=0).sum()), rel=1e-12)


def test_single_point_curves_and_validation():
    t = np.array([[0.0, 0.0], [1.0, 0.0]])
    assert dtw(t, [[0.5, 0.0]]) == pytest.approx(np.sqrt(2 * 0.5**2) / 0.5)
    with pytest.raises(ValueError, match="zero spread"):
        dtw([[1.0, 1.0], [1.0, 1.0]], t)
    with pytest.raises(ValueError, match="shape"):
        dtw(np.zeros((5, 3)), t)
    with pytest.raises(ValueError, match="non-finite"):
        dtw(t, [[np.nan, 0.0]])
    with pytest.raises(ValueError, match="shape"):
        dtw(t, np.zeros((0, 2)))


@FAST
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 40), m=st.integers(1, 40))
def test_zero_on_identical_and_non_negative(seed, n, m):
    rng = np.random.default_rng(seed)
    t = rng.normal(size=(n, 2))
    c = rng.normal(size=(m, 2))
    assert dtw(t, t) == 0.0
    assert dtw(t, t, invariant=True, closed=True) == 0.0
    assert dtw(t, c) >= 0.0
    assert dtw(t, c, invariant=True) >= 0.0


# ---------------------------------------------------------------- batch forms


def test_batch_equals_pairwise_array_and_list():
    rng = np.random.default_rng(11)
    t = closed_curve(rng, 60)
    arr = np.stack([closed_curve(rng, 50, noise=0.05) for _ in range(7)])
    out = dtw_batch(t, arr)
    assert out.shape == (7,) and out.dtype == np.float64
    np.testing.assert_array_equal(out, [dtw(t, c) for c in arr])
    ragged = [closed_curve(rng, m, noise=0.02) for m in (5, 80, 33, 1, 61)]
    np.testing.assert_array_equal(dtw_batch(t, ragged), [dtw(t, c) for c in ragged])
    assert dtw_batch(t, []).shape == (0,)


def test_batch_invariant_closed_flags():
    rng = np.random.default_rng(12)
    t = closed_curve(rng, 40)
    cands = [closed_curve(rng, m, noise=0.02) for m in (30, 45, 20)]
    cands.append(cands[0][:15])  # an open arc
    auto = dtw_batch(t, cands, invariant=True)
    np.testing.assert_array_equal(auto, [dtw(t, c, invariant=True) for c in cands])
    flags = np.array([True, False, True, True])
    np.testing.assert_array_equal(
        dtw_batch(t, cands, invariant=True, closed=flags),
        [dtw(t, c, invariant=True, closed=f) for c, f in zip(cands, flags)],
    )
    np.testing.assert_array_equal(
        dtw_batch(t, cands, invariant=True, closed=False),
        [dtw(t, c, invariant=True, closed=False) for c in cands],
    )
    arr = np.stack([closed_curve(rng, 36, noise=0.05) for _ in range(5)])
    np.testing.assert_array_equal(
        dtw_batch(t, arr, invariant=True), [dtw(t, c, invariant=True) for c in arr]
    )
    with pytest.raises(ValueError, match="entries"):
        dtw_batch(t, cands, invariant=True, closed=[True, False])


# ---------------------------------------------------------------- closedness


def _closedness_cases():
    rng = np.random.default_rng(5)
    loop = closed_curve(rng, 100)
    th = np.linspace(0, np.pi, 50)
    ring = 2 * np.pi * np.arange(98) / 100  # a circle missing 2 of 100 samples: gap ~ 3 spacings
    return {
        "loop": loop,  # no repeated start point
        "loop_repeated_start": closed_curve(rng, 100, endpoint=True),
        "half_circle": np.c_[np.cos(th), np.sin(th)],
        "two_points": loop[:2],
        "open_arc": loop[:60],
        "gap_3_spacings": np.c_[np.cos(ring), np.sin(ring)],  # the former 3x-median rule: closed
    }


def test_closedness_detection_is_curves_is_closed():
    # closed=None decides closedness with the project's one rule, engine.curves.geometry.is_closed
    cases = _closedness_cases()
    expect = {"loop": True, "loop_repeated_start": True, "half_circle": False,
              "two_points": False, "open_arc": False, "gap_3_spacings": False}
    assert {k: is_closed(c) for k, c in cases.items()} == expect
    rng = np.random.default_rng(6)
    t = closed_curve(rng, 50)
    for name, c in cases.items():
        res = dtw_align(t, c)
        assert res.closed == is_closed(c), name
        assert tuple(res) == tuple(dtw_align(t, c, closed=is_closed(c))), name
        assert dtw(t, c, invariant=True) == dtw(t, c, invariant=True, closed=is_closed(c)), name
        assert dtw_invariant_bruteforce(t, c) == dtw_invariant_bruteforce(
            t, c, closed=is_closed(c)), name
    cands = list(cases.values())
    np.testing.assert_array_equal(
        dtw_batch(t, cands, invariant=True),
        dtw_batch(t, cands, invariant=True, closed=[is_closed(c) for c in cands]),
    )
    # a single point has no closedness of its own (is_closed needs 2 points): treated as open
    assert not dtw_align(t, [[0.1, 0.2]]).closed
