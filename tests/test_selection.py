"""Tests for engine.synthesis.selection: presets, min-max scoring, tie-break, Pareto front."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from engine.synthesis.selection import (
    PRESETS,
    Weights,
    minmax,
    pareto_front,
    pareto_mask,
    scores,
    select,
    weights_for,
)

# A small hand-made pool. minmax(dtw) = [0, .25, .5, 1], minmax(smooth) = [1, .25, .125, 0],
# so balanced scores = [.5, .25, .3125, .5] -> candidate 1.
DTW = np.array([1.0, 2.0, 3.0, 5.0])
SMOOTH = np.array([9.0, 3.0, 2.0, 1.0])


def brute_front(d: np.ndarray, s: np.ndarray) -> set[int]:
    """O(N^2) reference non-dominated set."""
    d, s = np.asarray(d), np.asarray(s)
    # dom[i, j]: i dominates j.
    le = (d[:, None] <= d[None, :]) & (s[:, None] <= s[None, :])
    lt = (d[:, None] < d[None, :]) | (s[:, None] < s[None, :])
    dominated = (le & lt).any(axis=0)
    return set(np.flatnonzero(~dominated).tolist())


# ---- strategies -------------------------------------------------------------------------

_small_ints = st.integers(min_value=0, max_value=4).map(float)
_any_float = st.floats(allow_nan=False, allow_infinity=False, width=64)
_nice_float = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)


@st.composite
def pools(draw, min_size: int = 1, max_size: int = 30):
    """(dtw, smooth) pairs of equal length, heavy on duplicates and ties."""
    n = draw(st.integers(min_value=min_size, max_value=max_size))
    elem = draw(st.sampled_from([_small_ints, _small_ints, _nice_float, _any_float]))
    d = draw(st.lists(elem, min_size=n, max_size=n))
    s = draw(st.lists(elem, min_size=n, max_size=n))
    return np.array(d, dtype=np.float64), np.array(s, dtype=np.float64)


_w_c = st.one_of(
    st.sampled_from([0.0, 1.0, 0.5]),
    st.floats(min_value=0.0, max_value=1.0, allow_nan=False),
)

# ---- presets and weights ----------------------------------------------------------------


def test_presets_values_and_read_only():
    assert dict(PRESETS) == {"curve": 1.0, "balanced": 0.5, "smooth": 0.0}
    with pytest.raises(TypeError):
        PRESETS["curve"] = 0.3  # type: ignore[index]


def test_weights_for_defaults_and_override():
    assert weights_for() == Weights(0.5, 0.5)
    assert weights_for("curve") == Weights(1.0, 0.0)
    assert weights_for("smooth") == Weights(0.0, 1.0)
    w = weights_for("curve", w_c=0.25)
    assert w.w_c == 0.25 and w.w_s == 0.75
    assert weights_for(w_c=0) == Weights(0.0, 1.0)
    assert weights_for(w_c=np.float32(1.0)) == Weights(1.0, 0.0)


def test_weights_frozen_and_validated():
    w = weights_for("balanced")
    with pytest.raises(dataclasses.FrozenInstanceError):
        w.w_c = 0.1  # type: ignore[misc]
    with pytest.raises(ValueError):
        Weights(0.3, 0.3)
    with pytest.raises(ValueError):
        Weights(1.5, -0.5)
    with pytest.raises(ValueError):
        Weights(math.nan, math.nan)


@pytest.mark.parametrize("bad", [-0.01, 1.01, math.nan, math.inf, -math.inf, "0.5", True, None])
def test_weights_for_rejects_bad_w_c(bad):
    if bad is None:  # None means "not given", which is valid
        assert weights_for(w_c=bad) == Weights(0.5, 0.5)
        return
    with pytest.raises(ValueError):
        weights_for(w_c=bad)


def test_weights_for_unknown_preset_lists_presets():
    with pytest.raises(ValueError) as info:
        weights_for("fast")
    for name in PRESETS:
        assert name in str(info.value)
    with pytest.raises(ValueError):
        weights_for("fast", w_c=0.5)  # a typo is an error even when w_c overrides
    with pytest.raises(ValueError):
        weights_for(3)  # type: ignore[arg-type]


# ---- preset selection on a hand-made pool -----------------------------------------------


def test_presets_select_expected_candidates():
    assert select(DTW, SMOOTH, weights_for("curve").w_c) == int(np.argmin(DTW)) == 0
    assert select(DTW, SMOOTH, weights_for("smooth").w_c) == int(np.argmin(SMOOTH)) == 3
    np.testing.assert_array_equal(scores(DTW, SMOOTH, 0.5), [0.5, 0.25, 0.3125, 0.5])
    assert select(DTW, SMOOTH, weights_for("balanced").w_c) == 1
    assert select(DTW, SMOOTH, weights_for("balanced")) == 1  # a Weights works too
    assert select(list(DTW), tuple(SMOOTH), 0.5) == 1


def test_minmax_and_scores_hand_values():
    np.testing.assert_array_equal(minmax(DTW), [0.0, 0.25, 0.5, 1.0])
    np.testing.assert_array_equal(minmax(SMOOTH), [1.0, 0.25, 0.125, 0.0])
    np.testing.assert_array_equal(scores(DTW, SMOOTH, 1.0), minmax(DTW))
    np.testing.assert_array_equal(scores(DTW, SMOOTH, 0.0), minmax(SMOOTH))
    out = minmax([3, 1, 2])
    assert out.dtype == np.float64 and out.shape == (3,)


# ---- constant objectives ----------------------------------------------------------------


def test_minmax_constant_and_single_is_zero_not_nan():
    np.testing.assert_array_equal(minmax([2.0, 2.0, 2.0]), [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(minmax([7.5]), [0.0])
    assert minmax([]).shape == (0,)


@pytest.mark.parametrize("w_c", [0.0, 0.3, 0.5, 1.0])
def test_constant_dtw_selection_driven_by_smoothness(w_c):
    d = np.full(5, 2.0)
    s = np.array([0.4, 0.1, 0.7, 0.2, 0.9])
    S = scores(d, s, w_c)
    assert np.all(np.isfinite(S))
    assert select(d, s, w_c) == 1


@pytest.mark.parametrize("w_c", [0.0, 0.3, 0.5, 1.0])
def test_constant_smooth_selection_driven_by_dtw(w_c):
    d = np.array([3.0, 1.0, 4.0, 1.5])
    s = np.full(4, 0.25)
    assert np.all(np.isfinite(scores(d, s, w_c)))
    assert select(d, s, w_c) == 1


def test_single_candidate():
    assert select([3.0], [4.0], 0.5) == 0
    np.testing.assert_array_equal(scores([3.0], [4.0], 0.5), [0.0])
    np.testing.assert_array_equal(pareto_front([3.0], [4.0]), [0])


def test_huge_range_does_not_overflow():
    d = np.array([-1.7e308, 0.0, 1.7e308])
    out = minmax(d)
    assert np.all(np.isfinite(out)) and out[0] == 0.0 and out[-1] == 1.0
    assert select(d, [0.0, 1.0, 2.0], 0.5) == 0


# ---- tie-break --------------------------------------------------------------------------


def test_tie_break_prefers_lower_dtw_then_smooth_then_index():
    # w_c = 1: candidates 0, 1 tie on score 0; 1 is smoother (0 is dominated by 1).
    assert select([1.0, 1.0, 2.0], [5.0, 3.0, 0.0], 1.0) == 1
    # w_c = 0: candidates 1, 2 tie on score 0; 1 has lower DTW (2 is dominated by 1).
    assert select([0.0, 1.0, 2.0], [5.0, 0.0, 0.0], 0.0) == 1
    # Symmetric balanced tie: lower DTW wins.
    assert select([1.0, 0.0], [0.0, 1.0], 0.5) == 1
    # Exact duplicates: lowest index.
    assert select([1.0, 1.0, 1.0], [2.0, 2.0, 2.0], 0.5) == 0
    assert select([5.0, 1.0, 1.0], [0.0, 2.0, 2.0], 1.0) == 1


def test_tie_tolerance_1e12():
    # Candidate 2 scores 0.5 - 5e-15: within 1e-12 of candidates 0 and 1, so the tie-break
    # (lowest DTW) picks 0. Clearly lower (by 5e-10) it wins outright.
    assert select([0.0, 1.0, 0.5], [1.0, 0.0, 0.5 - 1e-14], 0.5) == 0
    assert select([0.0, 1.0, 0.5], [1.0, 0.0, 0.5 - 1e-9], 0.5) == 2


@settings(max_examples=80, deadline=None)
@given(pool=pools(min_size=1, max_size=25), w_c=_w_c, data=st.data())
def test_selection_is_permutation_invariant_by_values(pool, w_c, data):
    d, s = pool
    perm = np.array(data.draw(st.permutations(range(len(d)))), dtype=np.int64)
    i = select(d, s, w_c)
    j = select(d[perm], s[perm], w_c)
    assert (d[i], s[i]) == (d[perm][j], s[perm][j])
    # Among exact duplicates the lowest index is chosen.
    same = np.flatnonzero((d[perm] == d[perm][j]) & (s[perm] == s[perm][j]))
    assert j == same[0]


# ---- Pareto front -----------------------------------------------------------------------


def test_pareto_front_hand_pool():
    np.testing.assert_array_equal(pareto_front(DTW, SMOOTH), [0, 1, 2, 3])
    d = [1.0, 2.0, 2.0, 0.5, 3.0, 0.5]
    s = [1.0, 0.5, 0.7, 2.0, 0.5, 2.0]
    # 2 dominated by 1; 4 dominated by 1; 3 and 5 are duplicates, both kept.
    front = pareto_front(d, s)
    assert front.dtype == np.int64
    np.testing.assert_array_equal(front, [3, 5, 0, 1])
    np.testing.assert_array_equal(pareto_mask(d, s), [True, True, False, True, False, True])
    assert pareto_front([], []).shape == (0,)
    assert pareto_mask([], []).shape == (0,)


def test_pareto_front_handles_signed_zero():
    front = pareto_front([0.0, -0.0, 1.0], [1.0, 1.0, 0.0])
    np.testing.assert_array_equal(front, [0, 1, 2])


@settings(max_examples=150, deadline=None)
@given(pool=pools(min_size=0, max_size=40))
def test_pareto_front_matches_brute_force(pool):
    d, s = pool
    front = pareto_front(d, s)
    assert front.dtype == np.int64
    assert set(front.tolist()) == brute_front(d, s)
    assert len(set(front.tolist())) == len(front)
    # Sorted by DTW, then smoothness, then index.
    keys = [(d[i], s[i], i) for i in front]
    assert keys == sorted(keys)
    mask = pareto_mask(d, s)
    assert mask.dtype == bool and mask.shape == d.shape
    np.testing.assert_array_equal(np.flatnonzero(mask), np.sort(front))


# ---- the central property ---------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(pool=pools(min_size=1, max_size=30), w_c=_w_c)
def test_selected_candidate_is_always_pareto_optimal(pool, w_c):
    d, s = pool
    i = select(d, s, w_c)
    assert 0 <= i < len(d)
    assert i in set(pareto_front(d, s).tolist())
    assert i in brute_front(d, s)
    S = scores(d, s, w_c)
    assert np.all(np.isfinite(S))
    assert S[i] <= S.min() + 1e-12


@settings(max_examples=80, deadline=None)
@given(pool=pools(min_size=1, max_size=30))
def test_minmax_range_and_monotone(pool):
    d, _ = pool
    out = minmax(d)
    assert out.shape == d.shape and out.dtype == np.float64
    assert np.all((out >= 0.0) & (out <= 1.0))
    order = np.argsort(d, kind="stable")
    assert np.all(np.diff(out[order]) >= 0.0)
    if d.max() > d.min():
        assert out[np.argmin(d)] == 0.0 and out[np.argmax(d)] == 1.0
    else:
        assert np.all(out == 0.0)


# ---- invalid inputs ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "values",
    [[1.0, math.nan], [math.inf, 0.0], [-math.inf], [[1.0, 2.0]], 3.0, ["a", "b"], [1 + 2j]],
)
def test_minmax_rejects_invalid(values):
    with pytest.raises(ValueError):
        minmax(values)


def test_invalid_pools_raise():
    with pytest.raises(ValueError):
        select([], [], 0.5)
    with pytest.raises(ValueError):
        select([1.0, 2.0], [1.0], 0.5)
    with pytest.raises(ValueError):
        scores([1.0, math.nan], [1.0, 2.0], 0.5)
    with pytest.raises(ValueError):
        pareto_front([1.0, 2.0], [1.0, math.inf])
    with pytest.raises(ValueError):
        pareto_front([1.0, 2.0], [1.0])
    with pytest.raises(ValueError):
        pareto_mask([[1.0]], [[1.0]])


@pytest.mark.parametrize("bad", [-0.1, 1.1, math.nan, math.inf, "0.5", None, False])
def test_scores_and_select_reject_bad_w_c(bad):
    with pytest.raises(ValueError):
        scores(DTW, SMOOTH, bad)
    with pytest.raises(ValueError):
        select(DTW, SMOOTH, bad)
