"""dtw_path against tslearn and engine.dtw; similarity fits against an SVD Umeyama; alignment
checked by simulating the aligned joints again."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tslearn.metrics import dtw_path as tslearn_dtw_path

import engine
from engine.kinematics.topologies import get_topology
from engine.metrics.dtw import dtw_align_batch
from engine.metrics.dtw_path import band_kernel, dtw_path, path_kernel, path_scratch
from engine.synthesis.alignment import align, align_batch, fit_similarity

CRANK_ROCKER = np.array([[0, 0], [0.3, 0], [1, 0], [0.8, 0.9], [0.5, 1.2]], float)
SLIDER = np.array([[0, 0], [0.4, 0.1], [-1.0, -0.6], [2.0, -0.6], [0.9, 0.6]], float)


def _valset_mechanisms(closed: bool, k: int = 3):
    from engine.model.make_valset import load

    v = load()
    out = []
    for i in np.flatnonzero(v["closed"] == closed)[:k]:
        t = str(v["types"][v["type_idx"][i]])
        out.append((t, v["joints"][i, :get_topology(t).n_joints].astype(np.float64)))
    return out


MECHANISMS = [("RRRR", CRANK_ROCKER), ("RRRP", SLIDER)] + _valset_mechanisms(True, 2) \
    + _valset_mechanisms(False, 2)


def _similar(points, scale, angle, shift):
    c, s = np.cos(angle), np.sin(angle)
    return scale * points @ np.array([[c, s], [-s, c]]) + shift


def _candidate(mech_type, joints, steps=360):
    m = engine.simulate(mech_type, joints, steps)
    return m.coupler, m.closed


def _normalized(target, candidate):
    mean = target.mean(axis=0)
    rms = np.sqrt(((target - mean) ** 2).sum(axis=1).mean())
    return (target - mean) / rms, (candidate - mean) / rms


# ---- dtw_path -------------------------------------------------------------------------------

@pytest.mark.parametrize("n, m, seed", [(2, 1, 0), (2, 7, 1), (9, 2, 2), (30, 45, 3), (200, 360, 4)])
def test_dtw_path_matches_tslearn_and_engine(n, m, seed):
    rng = np.random.default_rng(seed)
    target = rng.normal(size=(n, 2)).cumsum(axis=0) + 3.0
    cand = rng.normal(size=(m, 2)).cumsum(axis=0)
    value, path = dtw_path(target, cand)
    ref_path, ref_value = tslearn_dtw_path(*_normalized(target, cand))
    assert value == pytest.approx(ref_value, rel=1e-12)
    assert value == pytest.approx(engine.dtw(target, cand), rel=1e-12)
    assert path.dtype == np.int64 and path.shape[1] == 2
    np.testing.assert_array_equal(path, np.array(ref_path))


@pytest.mark.parametrize("seed", range(4))
def test_dtw_path_breaks_ties_as_tslearn(seed):
    """Points on a small grid, many repeated: equal accumulated costs all along the sweep."""
    rng = np.random.default_rng(seed)
    target = rng.integers(-2, 3, size=(40, 2)).astype(float)
    target[0] = (5.0, 5.0)  # spread > 0
    cand = rng.integers(-2, 3, size=(57, 2)).astype(float)
    value, path = dtw_path(target, cand)
    ref_path, ref_value = tslearn_dtw_path(*_normalized(target, cand))
    assert value == pytest.approx(ref_value, rel=1e-12)
    np.testing.assert_array_equal(path, np.array(ref_path))


def test_path_kernel_refuses_small_buffers():
    tn, cn = np.zeros((5, 2)), np.ones((6, 2))
    with pytest.raises(ValueError, match="diag must be"):
        path_kernel(tn, cn, np.empty((5, 6)), np.empty((10, 2), np.int64))
    with pytest.raises(ValueError, match="path"):
        path_kernel(tn, cn, path_scratch(5, 6), np.empty((9, 2), np.int64))


def test_dtw_path_rejects_what_dtw_rejects():
    with pytest.raises(ValueError):
        dtw_path(np.ones((5, 2)), np.zeros((4, 2)))  # a target with zero spread
    with pytest.raises(ValueError):
        dtw_path(np.eye(2), [[np.nan, 0.0]])
    with pytest.raises(ValueError):
        dtw_path(np.eye(3), np.zeros((4, 3)))


def test_band_kernel_bounds():
    rng = np.random.default_rng(7)
    target = rng.normal(size=(60, 2)).cumsum(axis=0)
    cand = rng.normal(size=(90, 2)).cumsum(axis=0)
    tn, cn = _normalized(target, cand)
    cost = np.empty((60, 90))
    path = np.empty((149, 2), np.int64)
    full, length = path_kernel(tn, cn, path_scratch(60, 90), path)
    other = np.empty_like(path)
    wide, wide_len = band_kernel(tn, cn, path, length, 90, cost, other)
    assert wide == pytest.approx(full, rel=1e-14)
    np.testing.assert_array_equal(other[:wide_len], path[:length])
    moved = cn * 1.3 + 0.2  # another candidate: the old path's band bounds the new DTW from above
    exact, _ = path_kernel(tn, moved, path_scratch(60, 90), other)
    banded, blen = band_kernel(tn, moved, path, length, 2, cost, other)
    ti, cj = path[:length].T
    old_path_cost = ((tn[ti] - moved[cj]) ** 2).sum()
    assert exact <= banded + 1e-12 <= old_path_cost + 2e-12
    steps = np.diff(other[:blen], axis=0)
    assert set(map(tuple, steps)) <= {(0, 1), (1, 0), (1, 1)}


def _banded_reference(tn, cn, path, radius):
    """The banded DTW written out cell by cell: each row's band, every cell's three
    predecessors checked against their rows' bands, the backtrack preferring diagonal, up, left."""
    n, m = len(tn), len(cn)
    band = [[m, 0] for _ in range(n)]
    for i, j in path:
        band[i] = [min(band[i][0], j), max(band[i][1], j)]
    band = [(max(0, a - radius), min(m - 1, b + radius)) for a, b in band]
    inside = lambda i, j: i >= 0 and j >= 0 and band[i][0] <= j <= band[i][1]
    cost = {}
    for i in range(n):
        for j in range(band[i][0], band[i][1] + 1):
            d = float(((tn[i] - cn[j]) ** 2).sum())
            prev = [cost[q] for q in ((i - 1, j - 1), (i - 1, j), (i, j - 1)) if inside(*q)]
            cost[i, j] = d if i == j == 0 else min(prev) + d
    i, j, out = n - 1, m - 1, [(n - 1, m - 1)]
    while (i, j) != (0, 0):
        get = lambda q: cost[q] if inside(*q) else np.inf
        diag, up, left = get((i - 1, j - 1)), get((i - 1, j)), get((i, j - 1))
        i, j = (i - 1, j - 1) if diag <= up and diag <= left else (i - 1, j) if up <= left else (i, j - 1)
        out.append((i, j))
    return cost[n - 1, m - 1], out[::-1]


@pytest.mark.parametrize("n, m", [(7, 12), (12, 7), (13, 13), (2, 5), (6, 1), (20, 31)])
def test_band_kernel_matches_a_cell_by_cell_reference(n, m):
    rng = np.random.default_rng(n * 100 + m)
    tn, cn = _normalized(rng.normal(size=(n, 2)).cumsum(axis=0), rng.normal(size=(m, 2)).cumsum(axis=0))
    path = np.empty((n + m - 1, 2), np.int64)
    _, length = path_kernel(tn, cn * 0.8 + 0.1, path_scratch(n, m), path)  # another pair's path
    out = np.empty_like(path)
    for radius in (0, 1, 3, 40):
        sq, size = band_kernel(tn, cn, path, length, radius, np.empty((n, m)), out)
        ref_sq, ref_path = _banded_reference(tn, cn, path[:length], radius)
        assert sq == ref_sq  # the same sums in the same order
        assert [tuple(p) for p in out[:size]] == ref_path


# ---- the similarity fit ---------------------------------------------------------------------

def _umeyama(src, dst):
    """Reference: Umeyama (1991) by SVD, det fixed to +1."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    u, d, vt = np.linalg.svd(b.T @ a / len(src))
    s_fix = np.diag([1.0, np.sign(np.linalg.det(u) * np.linalg.det(vt))])
    rot = u @ s_fix @ vt
    scale = np.trace(np.diag(d) @ s_fix) / (a ** 2).sum(axis=1).mean()
    return scale, rot, mu_d - scale * rot @ mu_s


@pytest.mark.parametrize("seed", range(4))
def test_fit_similarity_matches_umeyama(seed):
    rng = np.random.default_rng(seed)
    src = rng.normal(size=(40, 2))
    dst = rng.normal(size=(40, 2)) if seed % 2 else _similar(src, 2.5, 1.1, [3.0, -1.0])
    z, tau = fit_similarity(dst, src)
    scale, rot, shift = _umeyama(src, dst)
    assert abs(z) == pytest.approx(scale, rel=1e-10)
    np.testing.assert_allclose([[z.real, -z.imag], [z.imag, z.real]], scale * rot, atol=1e-10)
    np.testing.assert_allclose(tau, shift, atol=1e-10)


# ---- alignment ------------------------------------------------------------------------------

@pytest.mark.parametrize("mech_type, joints", MECHANISMS)
@pytest.mark.parametrize("invariant, mirror", [(False, False), (True, False), (False, True)])
def test_aligned_joints_simulate_to_reported_trajectory(mech_type, joints, invariant, mirror):
    traj, closed = _candidate(mech_type, joints)
    target = engine.target_points(_similar(traj, 1.7, 0.6, [2.0, -3.0]), 200, closed)
    start = _similar(joints, 0.8, -0.4, [0.5, 0.7])  # misplaced, same mechanism
    start_traj, start_closed = _candidate(mech_type, start)
    a = align(mech_type, start, start_traj, start_closed, target, invariant=invariant, mirror=mirror)
    assert a.dtw <= a.dtw_raw
    assert a.dtw_raw == pytest.approx(engine.dtw(target, start_traj, invariant=invariant,
                                                 closed=start_closed), rel=1e-12)
    b = engine.simulate_batch(mech_type, a.joints[None])
    nv = int(b.n_valid[0])
    assert nv == a.trajectory.shape[0] and bool(b.closed[0]) == a.closed
    np.testing.assert_allclose(b.coupler[0, :nv], a.trajectory, atol=1e-9, rtol=0)
    assert engine.dtw(target, b.coupler[0, :nv], invariant=invariant, closed=a.closed) \
        == pytest.approx(a.dtw, abs=1e-9)
    if not a.mirrored:
        np.testing.assert_allclose(a.joints, a.scale * start @ np.array(
            [[np.cos(a.rotation), np.sin(a.rotation)], [-np.sin(a.rotation), np.cos(a.rotation)]])
            + a.translation, atol=1e-12)
        before, after = engine.smoothness(start_traj), engine.smoothness(a.trajectory)
        assert after.cv_s == pytest.approx(before.cv_s, rel=1e-9)
        assert after.j_hat == pytest.approx(before.j_hat, rel=1e-9)
        assert after.loss == pytest.approx(before.loss, rel=1e-9)


def test_alignment_recovers_the_true_placement():
    traj, closed = _candidate("RRRR", CRANK_ROCKER)
    target = engine.target_points(traj, 200, closed)
    floor = engine.dtw(target, traj)
    start = _similar(CRANK_ROCKER, 1.25, 0.3, [0.3, -0.2])
    start_traj, _ = _candidate("RRRR", start)
    a = align("RRRR", start, start_traj, closed, target, invariant=False, max_iter=64, tol=1e-9)
    assert a.dtw_raw > 5 * floor
    assert a.dtw < 1.5 * floor
    assert a.scale == pytest.approx(1 / 1.25, rel=0.02)
    assert a.rotation == pytest.approx(-0.3, abs=0.02)
    assert a.iterations >= 1 and not a.mirrored


@pytest.mark.parametrize("angle", [1.5, 3.0])
def test_a_placement_far_off_is_found_from_the_moment_matched_start(angle):
    """Turned by a large angle, three times too big and moved well away, the target's own
    mechanism leads the iteration from its own placement to a poor fit; the second start
    (centroid and RMS radius matched, the best quarter turn) finds a far closer one, and
    taking the lower of both never does worse than the first alone."""
    traj, closed = _candidate("RRRR", CRANK_ROCKER)
    target = engine.target_points(traj, 200, closed)
    floor = engine.dtw(target, traj)
    start = _similar(CRANK_ROCKER, 3.0, angle, [5.0, 5.0])
    start_traj, _ = _candidate("RRRR", start)
    one = align("RRRR", start, start_traj, closed, target, invariant=False, starts=0)
    both = align("RRRR", start, start_traj, closed, target, invariant=False)
    assert one.dtw > 3 * floor
    assert both.dtw < 2 * floor and both.dtw < 0.6 * one.dtw
    assert both.scale == pytest.approx(1 / 3.0, rel=0.1)
    m = engine.simulate("RRRR", both.joints)
    assert engine.dtw(target, m.coupler) == pytest.approx(both.dtw, rel=1e-9)


def test_mirror_is_found_for_a_mirrored_target():
    traj, closed = _candidate("RRRR", CRANK_ROCKER)
    mirrored = CRANK_ROCKER * [-1.0, 1.0]
    mtraj, mclosed = _candidate("RRRR", mirrored)
    target = engine.target_points(mtraj, 200, mclosed)
    plain = align("RRRR", CRANK_ROCKER, traj, closed, target, invariant=False)
    both = align("RRRR", CRANK_ROCKER, traj, closed, target, invariant=False, mirror=True)
    assert both.mirrored and both.dtw < plain.dtw
    assert both.dtw < 1.5 * engine.dtw(target, mtraj)


def test_align_batch_equals_align_one_by_one():
    items = MECHANISMS[:4]
    trajs = [_candidate(t, j) for t, j in items]
    target = engine.target_points(trajs[0][0], 200, True)
    batch = align_batch([t for t, _ in items], [j for _, j in items], [tr for tr, _ in trajs],
                        [c for _, c in trajs], target, invariant=False)
    for (t, j), (tr, c), b in zip(items, trajs, batch):
        one = align(t, j, tr, c, target, invariant=False)
        np.testing.assert_array_equal(one.joints, b.joints)
        assert one.dtw == b.dtw


def test_align_batch_from_the_scorings_shifts_equals_recomputing_them():
    """Given the scoring's invariant DTW and its (shift, reversed) pairs (what synthesize
    passes on), align_batch gives what it computes without them, bit for bit."""
    items = MECHANISMS[:4]
    trajs = [_candidate(t, j) for t, j in items]
    target = engine.target_points(trajs[1][0][::-1], 200, True)
    args = ([t for t, _ in items], [j for _, j in items], [tr for tr, _ in trajs],
            [c for _, c in trajs], target)
    vals, shifts, rev = dtw_align_batch(target, args[2], closed=np.array(args[3]))
    given = align_batch(*args, invariant=True, dtw=vals,
                        orders=[(int(k), bool(r)) for k, r in zip(shifts, rev)])
    for a, b in zip(given, align_batch(*args, invariant=True)):
        np.testing.assert_array_equal(a.joints, b.joints)
        assert (a.dtw, a.dtw_raw, a.iterations) == (b.dtw, b.dtw_raw, b.iterations)

def test_align_rejects_bad_input():
    traj, closed = _candidate("RRRR", CRANK_ROCKER)
    with pytest.raises(ValueError):
        align("RRRR", CRANK_ROCKER[:4], traj, closed, traj, invariant=False)
    with pytest.raises(ValueError):
        align_batch(["RRRR"], [CRANK_ROCKER], [], [True], traj, invariant=False)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(range(len(MECHANISMS))), st.floats(0.3, 3.0), st.floats(-np.pi, np.pi),
       st.floats(-2.0, 2.0), st.floats(-2.0, 2.0), st.integers(0, 2**16), st.booleans(),
       st.booleans())
def test_dtw_never_rises(k, scale, angle, dx, dy, seed, invariant, mirror):
    mech_type, joints = MECHANISMS[k]
    start = _similar(joints, scale, angle, [dx, dy])
    traj, closed = _candidate(mech_type, start, steps=90)
    rng = np.random.default_rng(seed)
    target = rng.normal(size=(40, 2)).cumsum(axis=0)  # any target at all
    a = align(mech_type, start, traj, closed, target, invariant=invariant, mirror=mirror, steps=90)
    assert a.dtw <= a.dtw_raw
    assert a.scale > 0.0
