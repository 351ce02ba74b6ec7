"""refine / refine_screened: never worse than the start, checked by simulating the result again."""

from __future__ import annotations

import numpy as np
import pytest

import engine
import engine.synthesis.refinement as refinement
from engine.synthesis.refinement import refine, refine_screened

CRANK_ROCKER = np.array([[0, 0], [0.3, 0], [1, 0], [0.8, 0.9], [0.5, 1.2]], float)


def _target(joints=CRANK_ROCKER, mech_type="RRRR"):
    m = engine.simulate(mech_type, joints)
    return engine.target_points(m.coupler, 200, m.closed)


def _perturbed(seed, amount=0.04):
    return CRANK_ROCKER + np.random.default_rng(seed).normal(scale=amount, size=CRANK_ROCKER.shape)


def _check_reported(r, target, invariant, alpha=0.5):
    m = engine.simulate(r.mech_type, r.joints)
    np.testing.assert_allclose(m.coupler, r.trajectory, atol=1e-12, rtol=0)
    assert m.closed == r.closed
    assert engine.dtw(target, m.coupler, invariant=invariant, closed=m.closed) == pytest.approx(r.dtw, rel=1e-12)
    sm = engine.smoothness(m.coupler, alpha)
    assert (sm.cv_s, sm.j_hat, sm.loss) == pytest.approx((r.cv_s, r.j_hat, r.l_smooth), rel=1e-12)


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("invariant", [False, True])
def test_refine_approaches_the_own_mechanism(seed, invariant):
    target = _target()
    start = _perturbed(seed)
    r = refine("RRRR", start, target, invariant=invariant)
    _check_reported(r, target, invariant)
    assert r.improved and r.rounds >= 1
    assert r.dtw <= r.start_dtw
    assert r.dtw < 0.5 * r.start_dtw
    assert r.score == pytest.approx(r.dtw)  # w_s = 0, default ranges: the score is the DTW


def test_balanced_refinement_lowers_its_own_score():
    target = _target()
    start = _perturbed(3, 0.06)
    kw = dict(invariant=False, w_c=0.5, w_s=0.5, dtw_range=(0.2, 2.0), loss_range=(0.1, 1.0))
    r = refine("RRRR", start, target, **kw)
    _check_reported(r, target, False)
    assert r.improved and r.score < r.start_score
    expected = 0.5 * (r.dtw - 0.2) / 2.0 + 0.5 * (r.l_smooth - 0.1) / 1.0
    assert r.score == pytest.approx(expected, rel=1e-12)


def test_balanced_refinement_never_raises_the_dtw():
    """Where the score weighs DTW (w_c > 0) a round must lower it too: the target's own
    mechanism, whose score smoothness alone could still lower (a pool where L_smooth spans
    little), stays as it is, and a start near it comes closer; with w_c = 0 only L_smooth
    counts and the DTW may rise."""
    target = _target()
    kw = dict(invariant=False, dtw_range=(0.0, 10.0), loss_range=(0.0, 0.2))
    own = refine("RRRR", CRANK_ROCKER, target, w_c=0.5, w_s=0.5, **kw)
    assert not own.improved and own.dtw == own.start_dtw
    np.testing.assert_array_equal(own.joints, CRANK_ROCKER)
    # the settings this case was found with (16 rounds of 12, no halved steps): there rounds on
    # the path alone go on where a balanced one is refused (2.25 without them); with the
    # defaults (24 of 16) its first round lands where both are refused, at 2.26
    near = refine("RRRR", _perturbed(3, 0.02), target, w_c=0.5, w_s=0.5, max_rounds=16, max_nfev=12,
                  backtrack=0, **kw)
    _check_reported(near, target, False)
    assert near.improved and near.dtw < near.start_dtw and near.score < near.start_score
    assert near.dtw < 1.0
    smooth = refine("RRRR", CRANK_ROCKER, target, w_c=0.0, w_s=1.0, **kw)
    assert smooth.improved and smooth.l_smooth < own.l_smooth and smooth.dtw > own.dtw


def test_never_worse_and_turns_as_before_on_a_foreign_target():
    rng = np.random.default_rng(5)
    target = rng.normal(size=(200, 2)).cumsum(axis=0)  # no mechanism draws this
    start = engine.simulate("RRRR", CRANK_ROCKER)
    for w_c in (1.0, 0.5, 0.0):
        r = refine("RRRR", CRANK_ROCKER, target, invariant=False, w_c=w_c, w_s=1 - w_c)
        assert r.score <= r.start_score
        assert r.trajectory.shape[0] == start.n_valid and r.closed == start.closed
        step = np.hypot(*np.diff(r.trajectory, axis=0).T).max()
        assert step <= refinement.MAX_STEP_RATIO * np.hypot(*np.diff(start.coupler, axis=0).T).max()
        if not r.improved:
            np.testing.assert_array_equal(r.joints, CRANK_ROCKER)


def test_a_motion_between_locks_may_move_its_locks():
    rocking = CRANK_ROCKER.copy()
    rocking[1] = [0.8 * np.cos(0.3), 0.8 * np.sin(0.3)]  # a crank too long to turn: it rocks
    own = engine.simulate("RRRR", rocking)
    assert not own.closed
    target = engine.target_points(own.coupler, 200, False)
    start = rocking + np.random.default_rng(1).normal(scale=0.04, size=rocking.shape)
    n_start = engine.simulate("RRRR", start).coupler.shape[0]
    fixed = refine("RRRR", start, target, invariant=False, free_ends=False)
    free = refine("RRRR", start, target, invariant=False)  # free_ends, the default
    assert fixed.trajectory.shape[0] == n_start  # the locks' pose counts held
    assert free.trajectory.shape[0] != n_start and not free.closed  # the locks moved
    _check_reported(free, target, False)
    assert free.dtw < 0.5 * min(fixed.dtw, free.start_dtw)


def test_one_simulate_batch_call_per_jacobian(monkeypatch):
    calls = []
    real = refinement.simulate_batch

    def counting(mech_type, joints, steps=360, **kw):
        calls.append(len(joints))
        return real(mech_type, joints, steps, **kw)

    monkeypatch.setattr(refinement, "simulate_batch", counting)
    refine("RRRR", _perturbed(0), _target(), invariant=False, max_rounds=1)
    n_vars = CRANK_ROCKER.size
    # a Jacobian: its n_vars perturbations at once, the point itself being least_squares' last
    # evaluation (n_vars + 1 rows when it is not)
    assert n_vars in calls
    assert set(calls) <= {1, n_vars, n_vars + 1}


def test_screened_refinement_goes_on_with_the_best_after_one_round():
    target = _target()
    joints = [_perturbed(2, 0.1), _perturbed(0), CRANK_ROCKER[:4], _perturbed(1), _perturbed(4, 0.08)]
    types = ["RRRR"] * len(joints)
    kw = dict(invariant=False, w_c=1.0, w_s=0.0, dtw_range=(0.0, 1.0), loss_range=(0.0, 1.0))
    after_one = {i: refine("RRRR", j, target, max_rounds=1, **kw).score
                 for i, j in enumerate(joints) if i != 2}  # start 2 is invalid: passed over
    out = list(refine_screened(types, joints, target, keep=2, **kw))
    best = sorted(after_one, key=lambda i: (after_one[i], i))[:2]
    assert [pos for pos, _ in out] == best
    for pos, r in out:  # the screen round, then the rest: the same steps as one refinement
        whole = refine("RRRR", joints[pos], target, **kw)
        np.testing.assert_array_equal(r.joints, whole.joints)
        assert (r.dtw, r.rounds, r.evaluations, r.start_dtw) == (whole.dtw, whole.rounds, whole.evaluations,
                                                                  whole.start_dtw)
        _check_reported(r, target, False)
    assert not list(refine_screened(types, joints, target, keep=2, cancelled=lambda: True, **kw))
    assert len(list(refine_screened(types, joints, target, keep=9, **kw))) == 4


def test_refine_rejects_bad_input():
    target = _target()
    with pytest.raises(engine.MechanismError):
        refine("RRRR", CRANK_ROCKER[:4], target, invariant=False)
    with pytest.raises(ValueError):
        refine("RRRR", CRANK_ROCKER, target, invariant=False, dtw_range=(0.0, -1.0))


def test_residual_kernels_sum_to_the_metrics():
    """The kernels' blocks square-sum to the DTW of the path's pairs, CV_s^2 and J_hat^2 as
    engine.dtw_path and engine.smoothness compute them (module doc, step 2); a trial that
    does not move as the state does gets the penalty row."""
    from engine.metrics.dtw_path import dtw_path, normalized_pair
    from engine.synthesis.refine_kernels import trial_paths, trial_residuals

    target = _target()
    b = engine.simulate_batch("RRRR", np.stack([_perturbed(3), _perturbed(4)]), coupler_only=True)
    coupler = b.poses[:, :, 0].copy()
    coupler[1, 7] = np.nan  # the second trial loses a pose
    nv = int(b.n_valid[0])
    paths, speeds, ok = np.empty((2, nv, 2)), np.empty((2, nv - 1)), np.empty(2, dtype=bool)
    trial_paths(coupler, b.n_valid, b.n_backward, b.closed, True, int(b.n_backward[0]), 8, paths, speeds, ok)
    assert ok.tolist() == [True, False]
    traj = paths[0]
    d, path = dtw_path(target, traj)
    tn, _, mean, rms = normalized_pair(target, traj)
    n_res = 2 * len(path) + 3 * nv - 7
    bad = np.full(n_res, 7.0)
    out = np.empty((2, n_res))
    trial_residuals(paths, speeds, speeds.mean(axis=1), ok, np.ascontiguousarray(tn[path[:, 0]]),
                    np.ascontiguousarray(path[:, 1]), mean, rms, 1.0, 1.0, 1.0, bad, out)
    sm = engine.smoothness(traj)
    blocks = np.split(out[0], [2 * len(path), 2 * len(path) + nv - 1])
    assert [float(np.sum(x ** 2)) for x in blocks] == pytest.approx([d ** 2, sm.cv_s ** 2, sm.j_hat ** 2],
                                                                      rel=1e-10)
    np.testing.assert_array_equal(out[1], bad)


def test_a_refused_step_is_tried_again_at_half_length(monkeypatch):
    """A round whose least-squares step overshoots (here made four times as long) is refused;
    with backtrack=2 its quarter, the step least_squares found, is kept."""
    real = refinement._round

    def overshooting(cfg, state, max_nfev, counter):
        return state.joints + 4.0 * (real(cfg, state, max_nfev, counter) - state.joints)

    monkeypatch.setattr(refinement, "_round", overshooting)
    target, start = _target(), _perturbed(0)
    plain = refine("RRRR", start, target, invariant=False, max_rounds=1, backtrack=0)
    halved = refine("RRRR", start, target, invariant=False, max_rounds=1, backtrack=2)
    assert not plain.improved and plain.rounds == 0
    assert halved.improved and halved.rounds == 1 and halved.dtw < 0.5 * halved.start_dtw
    _check_reported(halved, target, False)
