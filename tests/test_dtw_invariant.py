"""engine.metrics.dtw: the exact invariant (cyclic) DTW against brute force, its band sweeps, ties
and properties, on random and coupler curves."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapes import closed_curve

from engine.metrics.dtw import (
    DTWAlignment,
    dtw,
    dtw_align,
    dtw_align_batch,
    dtw_batch,
    dtw_invariant_bruteforce,
    dtw_shift_values,
)

FAST = settings(max_examples=25, deadline=None)


def _shift_values_bruteforce(target, cand):
    return np.array([dtw(target, np.roll(cand, -k, axis=0)) for k in range(len(cand))])



# ---------------------------------------------------------------- invariant DTW: exactness


def _exactness_cases():
    rng = np.random.default_rng(2024)
    cases = []
    for m in (1, 2, 3, 5, 16, 17, 18, 19, 34, 35, 36, 52, 69, 100, 137):
        for kind in range(3):
            n = int(rng.integers(2, 60))
            t = closed_curve(rng, n) if kind != 1 else rng.normal(size=(n, 2))
            noise = (0.0, 0.05, 0.5)[kind]
            c = closed_curve(rng, m, noise=noise)
            if kind == 2:  # quantized coordinates: many exactly tied costs and paths
                c = np.round(c * 2) / 2
                t = np.round(t * 2) / 2 + 0.25 * (rng.random((n, 2)) < 0.5)
            cases.append((t, c))
    return cases


def test_invariant_equals_bruteforce_many_curves():
    for t, c in _exactness_cases():
        if t.var(axis=0).sum() == 0:
            continue
        fast = dtw(t, c, invariant=True, closed=True)
        slow = dtw_invariant_bruteforce(t, c, closed=True)
        assert abs(fast - slow) <= 1e-12, (len(t), len(c), fast, slow)


def test_every_shift_value_equals_bruteforce():
    rng = np.random.default_rng(99)
    for n, m, noise in [(30, 41, 0.0), (25, 77, 0.1), (12, 36, 1.0), (40, 18, 0.02)]:
        t = closed_curve(rng, n)
        c = closed_curve(rng, m, noise=noise)
        for rev in (False, True):
            cc = c[::-1] if rev else c
            np.testing.assert_allclose(
                dtw_shift_values(t, c, reversed=rev),
                _shift_values_bruteforce(t, cc), rtol=0, atol=1e-12,
            )


def test_invariant_equals_bruteforce_paper_size():
    rng = np.random.default_rng(4)
    t = closed_curve(rng, 200)
    for c in (
        closed_curve(rng, 360, noise=0.01),
        1.05 * np.roll(closed_curve(np.random.default_rng(4), 360), 123, axis=0)[::-1],
    ):
        assert abs(dtw(t, c, invariant=True) - dtw_invariant_bruteforce(t, c)) <= 1e-12


def test_invariant_equals_bruteforce_on_independent_smooth_pairs():
    # unrelated random shapes: many shifts and both directions come close, so the bounds per
    # shift and the narrow bands of the subtrees (anti-diagonals without cells) all matter
    bad = []
    for seed in range(24):
        rng = np.random.default_rng(seed)
        t, c = closed_curve(rng, 120, noise=0.01), closed_curve(rng, 200, noise=0.01)
        fast, slow = dtw(t, c, invariant=True), dtw_invariant_bruteforce(t, c)
        if abs(fast - slow) > 1e-12 * slow:
            bad.append((seed, fast, slow))
    assert not bad


def test_bounds_per_shift_are_below_every_shift():
    """The relaxed bound of the whole cycle and of subtrees of pivots, read per shift (prof), is
    at most that shift's exact value, in the bands the recursion uses (between the solved
    paths of two pivots), swept by rows and by anti-diagonals alike."""
    from engine.metrics import dtw_band as B
    from engine.metrics import dtw_invariant as inv
    from engine.metrics import dtw_kernels as ker

    rng = np.random.default_rng(5)
    g = inv.LANES + 1
    for n, m, noise in [(60, 110, 0.01), (45, 140, 0.2)]:
        t, c = closed_curve(rng, n), closed_curve(rng, m, noise=noise)
        _, tx, ty, cx, cy = ker.prepare(t, c)
        for x, y in ((cx, cy), (cx[::-1].copy(), cy[::-1].copy())):
            exact = np.empty(m)
            ker.bruteforce_values(tx, ty, x, y, exact)
            lo, hi = inv.path_store(n, m)
            work = inv.scratch(n, m)
            vals = np.empty(m)
            v0 = inv.cyclic_start(tx, ty, x, y, lo, hi, work)
            inv.cyclic_finish(tx, ty, x, y, vals, v0, np.inf, False, -np.inf, False, lo, hi, work, np.empty(m))
            cx2, cy2, rx, ry = inv._doubled(x, y)
            n_piv = lo.shape[0] - 1
            L, R = np.empty(n, np.int64), np.empty(n, np.int64)
            for ua in range(n_piv):
                for ub in range(ua + 1, n_piv + 1):
                    a, b = min(ua * g, m), min(ub * g, m)
                    if b - a < 2:
                        continue
                    inv._band_between(lo, hi, ua, ub, a, b, m, L, R)
                    C = np.empty(2 * m + 1)
                    B.coverage(tx, ty, cx2, cy2, a, b, L, R, C)
                    for bound in (np.inf, 1.02 * exact[a + 1:b].min()):
                        p_d, p_r = np.empty(m), np.empty(m)
                        B.relaxed_bound(tx, ty, rx, ry, a, b, L, R, C, np.empty(3 * (n + 2)), bound, p_d)
                        B.relaxed_bound_rows(tx, ty, cx2, cy2, a, b, L, R, C, np.empty(2 * (2 * m + 1)), bound, p_r)
                        np.testing.assert_array_equal(p_d[a + 1:b], p_r[a + 1:b])
                        below = exact[a + 1:b] <= bound  # a shift above the bound may get +inf
                        assert (p_d[a + 1:b][below] <= exact[a + 1:b][below]).all(), (ua, ub, bound)
                        above = p_d[a + 1:b][~below]
                        assert ((above <= exact[a + 1:b][~below]) | (above == np.inf)).all()


def test_open_candidate_is_min_over_directions():
    rng = np.random.default_rng(8)
    t = rng.normal(size=(30, 2))
    c = rng.normal(size=(25, 2))
    expect = min(dtw(t, c), dtw(t, c[::-1]))
    assert dtw(t, c, invariant=True, closed=False) == expect
    assert dtw_invariant_bruteforce(t, c, closed=False) == expect


def test_align_reproduces_value():
    rng = np.random.default_rng(21)
    t = closed_curve(rng, 80)
    c = np.roll(closed_curve(np.random.default_rng(21), 120)[::-1], 37, axis=0)
    res = dtw_align(t, c)
    assert isinstance(res, DTWAlignment) and res.closed and res.reversed
    value, shift, rev = res
    cc = c[::-1] if rev else c
    assert dtw(t, np.roll(cc, -shift, axis=0)) == pytest.approx(value, abs=1e-12)
    assert value == pytest.approx(dtw(t, c, invariant=True), abs=0)
    open_res = dtw_align(t, c[:40], closed=False)
    assert open_res.shift == 0 and not open_res.closed


def _random_path(rng, n, s, m):
    """Per-row column intervals (lo, hi) of a random monotone path (0, s) -> (n - 1, s + m - 1),
    with diagonal steps (which leave an anti-diagonal of a narrow band without cells)."""
    n_diag = int(rng.integers(0, min(n, m)))
    steps = rng.permutation(np.r_[np.zeros(n - 1 - n_diag, int), np.ones(m - 1 - n_diag, int),
                                  np.full(n_diag, 2)])  # 0: down, 1: right, 2: diagonal
    lo = np.empty(n, np.int64)
    hi = np.empty(n, np.int64)
    i, j = 0, s
    lo[0] = s
    for step in steps:
        if step == 1:
            j += 1
        else:
            hi[i] = j
            i += 1
            j += step // 2
            lo[i] = j
    hi[i] = j
    return lo, hi


@pytest.mark.parametrize("n, m", [(30, 41), (12, 5), (40, 90), (2, 3)])
def test_band_sweeps_by_rows_and_diagonals_agree(n, m):
    """The row and anti-diagonal sweeps of a band DP (and of the relaxed bound) give the
    same values, and the same backtracked path."""
    from engine.metrics import dtw_band as B

    rng = np.random.default_rng(n * m)
    tx, ty = rng.normal(size=(2, n))
    cx2, cy2 = np.tile(rng.normal(size=(2, m)), 2)
    rx, ry = cx2[::-1].copy(), cy2[::-1].copy()
    for s in (0, 1, m - 1):
        p_lo, p_hi = _random_path(rng, n, s, m)
        q_lo, q_hi = _random_path(rng, n, s, m)
        L, R = np.minimum(p_lo, q_lo), np.maximum(p_hi, q_hi)
        dbuf, dbase = np.empty((n + m) * (n + 2)), np.empty(n, np.int64)
        rbuf, rbase = np.full(int((R - L + 1).sum()) + 2 * m + n, np.nan), np.empty(n, np.int64)
        v_d = B.band_dp(tx, ty, rx, ry, s, L, R, dbuf, dbase)
        v_r = B.band_rows(tx, ty, cx2, cy2, L, R, rbuf, rbase)
        assert v_d == v_r
        paths = [np.empty((2, n), np.int64) for _ in range(2)]
        B.backtrack(dbuf, dbase, n + 2, L, R, *paths[0])
        B.backtrack(rbuf, rbase, 1, L, R, *paths[1])
        np.testing.assert_array_equal(paths[0], paths[1])
        a, b = s - 1, min(s + 5, m)  # the subtree a < k < b of shifts, b <= m
        C = np.empty(2 * m + 1)
        B.coverage(tx, ty, cx2, cy2, a, b, L, R, C)
        exact = None
        for bound in (np.inf, 0.5 * v_d, 2 * v_d):  # a finite bound may abandon: +inf
            p_d, p_r = np.full(m, np.nan), np.full(m, np.nan)
            lb_d = B.relaxed_bound(tx, ty, rx, ry, a, b, L, R, C, np.empty(3 * (n + 2)), bound, p_d)
            lb_r = B.relaxed_bound_rows(tx, ty, cx2, cy2, a, b, L, R, C, np.empty(2 * (2 * m + 1)), bound, p_r)
            exact = lb_d if exact is None else exact
            assert lb_d == lb_r
            assert exact <= v_d and lb_d == exact or (exact > bound and lb_d == np.inf)
            # the bound per shift: its minimum is the bound; +inf where the end is missed or above
            # `bound` (all +inf when the call returns +inf); the two sweeps agree
            np.testing.assert_array_equal(p_d, p_r)
            assert np.isnan(p_d[: a + 1]).all() and np.isnan(p_d[b:]).all()
            ends = np.arange(a + 1, b) + m - 1  # each shift's end column
            inside = (ends >= max(L[-1], a + m)) & (ends <= R[-1])
            assert (p_d[a + 1:b][~inside] == np.inf).all()
            assert p_d[a + 1:b].min() == lb_d


def test_ragged_invariant_batch_shares_scratch():
    """A batch reuses one scratch sized for its longest candidate: ragged sizes (tiny m,
    m != 360, reversed near-copies that the reverse direction wins) give the per-pair and
    brute-force values and alignments."""
    rng = np.random.default_rng(13)
    t = closed_curve(rng, 50)
    base = closed_curve(np.random.default_rng(13), 100)
    cands = [closed_curve(rng, m, noise=0.02) for m in (1, 2, 3, 7, 97, 130)]
    cands += [1.03 * np.roll(base, 41, axis=0)[::-1], np.roll(base, 7, axis=0) + 0.01]
    flags = np.ones(len(cands), bool)
    batch = dtw_batch(t, cands, invariant=True, closed=flags)
    np.testing.assert_array_equal(batch, [dtw(t, c, invariant=True, closed=True) for c in cands])
    for c, v in zip(cands, batch):
        assert abs(v - dtw_invariant_bruteforce(t, c, closed=True)) <= 1e-12
    values, shifts, revs = dtw_align_batch(t, cands, closed=flags)
    np.testing.assert_array_equal(values, batch)
    assert list(revs[-2:]) == [True, False]
    for c, v, k, r in zip(cands, values, shifts, revs):
        a = dtw_align(t, c, closed=True)
        assert (a.value, a.shift, a.reversed) == (v, k, r)


def test_align_tie_goes_forward_then_smallest_shift():
    """An out-and-back candidate whose reversal is a roll of it: both directions reach the
    same minimum, and the alignment is the forward direction's smallest minimizing shift."""
    rng = np.random.default_rng(5)
    th = np.linspace(0, 2.5, 31)
    q = np.c_[np.cos(th), np.sin(2 * th)] + 0.1 * rng.normal(size=(31, 2))
    c = np.r_[q, q[-2:0:-1]]
    assert np.array_equal(c[::-1], np.roll(c, -1, axis=0))
    t = c[::2] + 0.05 * rng.normal(size=(30, 2))
    value, shift, rev = dtw_align(t, c, closed=True)
    fwd = _shift_values_bruteforce(t, c)
    assert not rev and value == pytest.approx(fwd.min(), rel=1e-12)
    assert shift == int(np.flatnonzero(fwd <= fwd.min() * (1 + 1e-12))[0])


# ---------------------------------------------------------------- invariant DTW: properties


@FAST
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 40), m=st.integers(3, 60),
       noise=st.sampled_from([0.0, 0.03, 0.3]))
def test_invariant_at_most_plain(seed, n, m, noise):
    rng = np.random.default_rng(seed)
    t = closed_curve(rng, n)
    c = closed_curve(rng, m, noise=noise)
    assert dtw(t, c, invariant=True) <= dtw(t, c)
    assert dtw(t, c, invariant=True, closed=True) <= dtw(t, c, invariant=True, closed=False)


@FAST
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 40), m=st.integers(3, 60),
       shift=st.integers(0, 10**6), rev=st.booleans(), noise=st.sampled_from([0.0, 0.05]))
def test_invariant_under_shift_and_reversal(seed, n, m, shift, rev, noise):
    rng = np.random.default_rng(seed)
    t = closed_curve(rng, n)
    c = closed_curve(rng, m, noise=noise)
    moved = np.roll(c[::-1] if rev else c, shift % m, axis=0)
    base = dtw(t, c, invariant=True, closed=True)
    assert dtw(t, moved, invariant=True, closed=True) == pytest.approx(base, abs=1e-12)
    # a closed curve against its own shifted / reversed copy
    assert dtw(c, moved, invariant=True, closed=True) == 0.0


# ---------------------------------------------------------------- invariant DTW: coupler curves


def _coupler_curves(seed, count, steps):
    """(k, steps, 2) closed coupler curves of perturbed crank-rocker four-bars (k <= count)."""
    from engine import simulate_batch

    rng = np.random.default_rng(seed)
    base = np.array([[0, 0], [0.3, 0], [1, 0], [0.8, 0.9], [0.5, 1.2]], float)
    joints = base + 0.08 * rng.normal(size=(count, 5, 2))
    res = simulate_batch("RRRR", joints, steps=steps)
    keep = res.closed & (res.n_valid == steps)
    return res.coupler[keep]


def test_invariant_equals_bruteforce_on_coupler_curves():
    # pool-like candidates (near matches and poor ones), the paper's size and m != 360
    curves = _coupler_curves(31, 12, 360)
    target = curves[0][::2][:200] + 0.01
    short = _coupler_curves(32, 6, 97)
    cases = [(target, c) for c in curves[1:7]]
    cases += [(target, np.roll(curves[0], 141, axis=0)[::-1] * 1.02)]
    cases += [(target[::3], c) for c in short[:4]]
    for t, c in cases:
        fast = dtw(t, c, invariant=True)
        slow = dtw_invariant_bruteforce(t, c)
        assert fast == pytest.approx(slow, rel=1e-9, abs=0), (len(t), len(c))
        value, shift, rev = dtw_align(t, c)
        cc = c[::-1] if rev else c
        assert dtw(t, np.roll(cc, -shift, axis=0)) == pytest.approx(value, rel=1e-12)
    batch = dtw_batch(target, curves[1:7], invariant=True)
    np.testing.assert_array_equal(batch, [dtw(target, c, invariant=True) for c in curves[1:7]])
    arc = curves[1][40:250]  # an open candidate: both directions only
    assert dtw(target, arc, invariant=True) == min(dtw(target, arc), dtw(target, arc[::-1]))
    assert dtw_invariant_bruteforce(target, arc) == dtw(target, arc, invariant=True)


def _takes_other_direction_first(t, c):
    """Whether `invariant_into` finishes the direction with the larger first value first."""
    from engine.metrics import dtw_invariant as inv
    from engine.metrics import dtw_kernels as ker

    _, tx, ty, cx, cy = ker.prepare(t, c)
    n, m = len(tx), len(cx)
    work = inv.scratch(n, m)
    dirs = []
    for x, y in ((cx, cy), (cx[::-1].copy(), cy[::-1].copy())):
        sx, sy = ker.rolled(x, y, ker.nearest_start(tx, ty, x, y))
        lo, hi = inv.path_store(n, m)
        dirs.append((inv.cyclic_start(tx, ty, sx, sy, lo, hi, work), sx, sy, lo, hi))
    a = 1 if dirs[1][0] < dirs[0][0] else 0
    _, sx, sy, lo, hi = dirs[1 - a]
    vals = np.empty(m)
    lb = inv.cyclic_finish(tx, ty, sx, sy, vals, dirs[1 - a][0], dirs[a][0], True, -np.inf, True, lo, hi, work,
                           np.empty(m))
    return lb < ker._SWAP * dirs[a][0]


def test_other_direction_first_is_exact():
    # pairs where the direction with the larger first value finishes first (bounded by the
    # other's first value, its whole-cycle bound passed in): value, shift and direction
    rng = np.random.default_rng(77)
    swapped = 0
    for _ in range(60):
        n, m = int(rng.integers(20, 70)), int(rng.integers(30, 120))
        t = closed_curve(rng, n, noise=0.02)
        c = closed_curve(rng, m, noise=float(rng.choice([0.0, 0.05, 0.3])))
        kind = rng.integers(3)
        if kind == 1:  # a reversed near-copy: the reversed direction wins
            c = 1.03 * np.roll(t[np.linspace(0, n - 1, m).astype(int)], int(rng.integers(m)), axis=0)[::-1]
            c = c + 0.05 * rng.normal(size=c.shape)
        elif kind == 2:  # flat loops: both directions nearly tie
            th = np.linspace(0, 2 * np.pi, n, endpoint=False)
            t = np.c_[np.cos(th), 0.05 * np.sin(th)] + 0.02 * rng.normal(size=(n, 2))
            th = np.linspace(0, 2 * np.pi, m, endpoint=False) + rng.random()
            c = np.c_[np.cos(th), 0.05 * np.sin(th)] + 0.02 * rng.normal(size=(m, 2))
        swapped += _takes_other_direction_first(t, c)
        value, shift, rev = dtw_align(t, c, closed=True)
        slow = [_shift_values_bruteforce(t, c), _shift_values_bruteforce(t, c[::-1])]
        best = min(slow[0].min(), slow[1].min())
        assert value == pytest.approx(best, rel=1e-12, abs=1e-15)
        assert slow[int(rev)][shift] == pytest.approx(best, rel=1e-12, abs=1e-15)
    assert swapped >= 3
