"""refine / refine_top: never worse than the start, checked by simulating the result again."""

from __future__ import annotations

import numpy as np
import pytest

import engine
import engine.synthesis.refinement as refinement
from engine.synthesis.refinement import refine, refine_top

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


def test_one_simulate_batch_call_per_jacobian(monkeypatch):
    calls = []
    real = refinement.simulate_batch

    def counting(mech_type, joints, steps=360, **kw):
        calls.append(len(joints))
        return real(mech_type, joints, steps, **kw)

    monkeypatch.setattr(refinement, "simulate_batch", counting)
    refine("RRRR", _perturbed(0), _target(), invariant=False, max_rounds=1)
    n_vars = CRANK_ROCKER.size
    assert n_vars + 1 in calls  # a Jacobian: the point and its n_vars perturbations at once
    assert set(calls) <= {1, n_vars + 1}


def test_refine_top_takes_distinct_candidates_by_score():
    target = _target()
    joints = [_perturbed(0), _perturbed(0), _perturbed(1), _perturbed(2, 0.1)]
    dtw = [engine.dtw(target, engine.simulate("RRRR", j).coupler) for j in joints]
    loss = [engine.smoothness(engine.simulate("RRRR", j).coupler).loss for j in joints]
    out = refine_top(["RRRR"] * 4, joints, dtw, loss, target, invariant=False, k=3, max_rounds=1)
    assert len(out) == 3
    starts = sorted(r.start_dtw for r in out)
    assert starts == pytest.approx(sorted(np.unique(dtw))[:3])
    assert all(r.score <= r.start_score for r in out)


def test_refine_rejects_bad_input():
    target = _target()
    with pytest.raises(engine.MechanismError):
        refine("RRRR", CRANK_ROCKER[:4], target, invariant=False)
    with pytest.raises(ValueError):
        refine("RRRR", CRANK_ROCKER, target, invariant=False, dtw_range=(0.0, -1.0))
    with pytest.raises(ValueError):
        refine_top(["RRRR"], [CRANK_ROCKER], [1.0, 2.0], [1.0], target, invariant=False)
