"""The peer of the least-squares refinement in bench/bench_fidelity.py: the bounded
Nelder-Mead refinement of the selected candidate that the pipeline shipped before
(scipy.optimize.minimize, the composite score as objective, 200 evaluations). Kept here, out
of the engine, only to be measured against."""

from __future__ import annotations

import math
import time
from types import MappingProxyType

import numpy as np

from engine.kinematics.mechanism import Mechanism, MechanismError, validate
from engine.kinematics.simulation import simulate_batch
from engine.metrics.dtw import dtw
from engine.metrics.smoothness import smoothness
from engine.options import MIN_POSES
from engine.synthesis.pool import Pool, read_only

REFINE_BOUND = 0.2  # each joint coordinate moves within +-20% of the mechanism size
REFINE_EVALS = 200  # the budget of objective evaluations
REFINE_PENALTY = 1e6  # objective of a step that does not simulate


def _evaluate(pool: Pool, mech_type: str, joints: np.ndarray):
    """(dtw, cv_s, j_hat, trajectory, closed) of a mechanism against the pool's target, or
    None when it is invalid or reaches fewer than MIN_POSES poses."""
    try:
        validate(mech_type, joints)
    except MechanismError:
        return None
    b = simulate_batch(mech_type, joints[None], pool.steps, check=False)
    nv = int(b.n_valid[0])
    if nv < MIN_POSES:
        return None
    traj = b.coupler[0, :nv]
    try:
        sm = smoothness(traj, pool.alpha)
        d = dtw(pool.target, traj, invariant=pool.dtw_mode == "invariant",
                    closed=bool(b.closed[0]))
    except ValueError:
        return None
    if not math.isfinite(d):
        return None
    return d, sm.cv_s, sm.j_hat, traj, bool(b.closed[0])


def nelder_mead_refine(pool: Pool, bound: float = REFINE_BOUND, max_evals: int = REFINE_EVALS) -> MappingProxyType:
    """Bounded local optimization of the selected candidate (type fixed).

    Variables: the joint coordinates, each within +-bound x the mechanism's size
    (`Mechanism.size`) of its start. Objective: the candidate's composite score with the pool's
    own min-max ranges (w_c (d - d_min) / (d_max - d_min) + w_s (l - l_min) / (l_max - l_min);
    a constant objective's range counts as 1), i.e. the DTW term, plus the smoothness term when
    w_s > 0; REFINE_PENALTY where the mechanism does not simulate. Nelder-Mead (adaptive, with
    bounds), an initial simplex of 5% of the size per coordinate, at most max_evals
    evaluations; deterministic. The best point is never worse than the start.
    """
    from scipy.optimize import minimize

    c = pool.selected
    w_c, w_s = pool.weights.w_c, pool.weights.w_s
    loss = np.asarray([x.l_smooth for x in pool.candidates])
    d_lo, d_span = float(pool.dtw.min()), float(np.ptp(pool.dtw)) or 1.0
    l_lo, l_span = float(loss.min()), float(np.ptp(loss)) or 1.0
    a = pool.alpha
    t = c.mech_type
    shape = c.joints.shape
    x0 = c.joints.reshape(-1).copy()
    size = c.mechanism.size()
    lo, hi = x0 - bound * size, x0 + bound * size

    def score_of(d, cv, jh):
        return w_c * (d - d_lo) / d_span + w_s * (a * cv + (1 - a) * jh - l_lo) / l_span

    n_evals = 0

    def objective(x):
        nonlocal n_evals
        n_evals += 1
        r = _evaluate(pool, t, np.clip(x, lo, hi).reshape(shape))
        return REFINE_PENALTY if r is None else score_of(*r[:3])

    t0 = time.perf_counter()
    r0 = _evaluate(pool, t, c.joints.copy())  # the start (a pool candidate: it simulates)
    n_evals = 1
    f0 = REFINE_PENALTY if r0 is None else score_of(*r0[:3])
    simplex = np.vstack([x0, x0 + np.eye(x0.size) * (0.05 * size)])
    res = minimize(objective, x0, method="Nelder-Mead", bounds=list(zip(lo, hi)),
                   options={"maxfev": max_evals - 1, "initial_simplex": simplex, "adaptive": True,
                            "xatol": 1e-6 * size, "fatol": 1e-9})
    x_best = np.clip(res.x, lo, hi)
    f_best = float(res.fun)
    improved = f_best < f0
    if not improved:
        x_best, f_best = x0, f0
    j_best = x_best.reshape(shape)
    r = _evaluate(pool, t, j_best) if improved else r0
    mech = Mechanism(t, j_best)

    def summary(mechanism, res_, score_):
        d, cv, jh, traj, closed = res_
        return MappingProxyType({
            "mechanism": mechanism, "dtw": float(d), "cv_s": float(cv), "j_hat": float(jh),
            "l_smooth": float(a * cv + (1 - a) * jh), "score": float(score_),
            "closed": closed, "trajectory": read_only(traj)})

    before = summary(c.mechanism, r0, f0)
    return MappingProxyType({
        "candidate_id": c.id, "candidate_index": pool.selected_index, "method": "Nelder-Mead",
        "bound": bound, "max_evals": max_evals, "n_evals": n_evals,
        "seconds": time.perf_counter() - t0, "weights": pool.weights, "alpha": a,
        "improved": bool(improved), "before": before, "after": summary(mech, r, f_best),
    })
