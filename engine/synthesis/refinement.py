"""Least-squares refinement of a candidate mechanism on DTW correspondences: `refine`, `refine_screened`.

The variables are all joint coordinates (the type is fixed, every joint free). A round:

1. The warping path between the target and the current coupler path (`engine.dtw_path`; in
   invariant mode on the path reordered by the invariant DTW's shift and direction,
   `engine.metrics.dtw.dtw_align_batch`) fixes which pose k of the mechanism each target point i is matched
   with.
2. Residuals: the path's pairs (target_i - coupler_k) / rms_target, whose squares sum to DTW^2
   for that path; when w_s > 0 also the smoothness residuals (s_t - s_bar) / (s_bar sqrt(T-1))
   (squares sum to CV_s^2) and the jerk components j_t / (s_bar sqrt(T-3)) (squares sum to
   J_hat^2). Each block is weighted by sqrt(w / (2 v span)) (v its value at the round's start,
   w, span its weight and range in the score), so that the gradient of the sum of squares
   equals the gradient of the score there.
3. `scipy.optimize.least_squares` (trust region reflective) minimizes them; its Jacobian is a
   forward difference through the simulator: the 2n perturbed mechanisms are simulated in ONE
   `engine.simulate_batch` call per Jacobian (its base point is least_squares' last
   evaluation, whose residuals are kept), and the residuals of a batch come from the numba
   kernels of `engine.synthesis.refine_kernels`, to the last bit those of the numpy
   expressions of step 2. A trial mechanism whose motion is not of the
   state's kind gets large residuals (PENALTY). A crank that turns fully must keep doing so
   with as many poses. A motion between two locks (`free_ends`, the default) may move its
   locks: the trial is read at the state's crank angles, each clamped into the trial's own
   range, so a lock that moves in shortens or lengthens the path at that end instead of
   walling the step off (with `free_ends=False`, as before, the locks' pose counts are fixed,
   which leaves such a motion a range of a degree or so of lock angle to move in). A
   free-ends round that is not kept is tried again with the locks' pose counts fixed, and
   where the score weighs both (w_c, w_s > 0) a round not kept is tried once more on the
   path's residuals alone (its result judged by the same score and rules, step 4).
4. The round's result is kept only if it lowers the score
   w_c (dtw - dtw_lo) / dtw_span + w_s (l_smooth - loss_lo) / loss_span,
   lowers the true DTW too where the score weighs it (w_c > 0: a balanced refinement never
   buys smoothness with fidelity; the smooth preset, w_c = 0, weighs only L_smooth), and the
   mechanism still turns as before: a full turn stays a full turn with as many poses
   and a motion between locks stays one (with `free_ends=False` also with as many poses on
   each side of the initial pose), and the path stays continuous (the largest step at most
   `max_step_ratio` times the start's: no jump to the other assembly branch). A result that
   fails these is tried again `backtrack` times at half the step before (the start plus
   1/2, 1/4, ... of the way to it: the linear model of fixed correspondences overshoots
   where the true path would pair other points), each judged by the same rules, before the
   retries of step 3; when none is kept, refinement stops. So the result is never worse
   than the start.

`refine_screened` runs several starts a round each and goes on with the best (the start that
refines best is often not the one that scored best before).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import least_squares

from engine.kinematics.mechanism import MechanismError, validate
from engine.kinematics.simulation import simulate_batch
from engine.metrics.dtw import dtw_align_batch, dtw_batch
from engine.metrics.dtw_path import dtw_path, normalized_pair
from engine.metrics.smoothness import smoothness
from engine.options import MIN_POSES
from engine.runtime import one_blas_thread
from engine.synthesis.pool import read_only
from engine.synthesis.refine_kernels import trial_paths, trial_residuals

__all__ = ["Refinement", "refine", "refine_screened"]

MAX_ROUNDS = 24  # path recomputations at most (chosen on the tuning split, engine.evaluation.tune_refine)
MAX_NFEV = 16  # least_squares evaluations per round (each with a Jacobian)
FREE_ENDS = True  # a motion between locks may move them (module doc, step 3)
SCREEN_ROUNDS = 1  # rounds every start of `refine_screened` runs before the best go on
MAX_STEP_RATIO = 3.0
FD_STEP = 1e-6  # forward-difference step, relative to the mechanism's size
BACKTRACK = 1  # halvings of a refused round's step tried before its retries (chosen on the tuning split)
PENALTY = 10.0  # residual factor of a trial mechanism that does not turn as the start does


@dataclass(frozen=True, eq=False)
class Refinement:
    """A refined mechanism and its objectives.

    mech_type: str, one of engine.TYPES (the start's type)
    joints: (n, 2) float64, user units
    trajectory: (T, 2) float64, its coupler path, user units
    closed: bool, the crank turns fully
    dtw: float, DTW to the target in target-RMS units, in the DTW mode asked for
    cv_s: float, dimensionless, coefficient of variation of the speeds
    j_hat: float, dimensionless, normalized RMS jerk
    l_smooth: float, alpha cv_s + (1 - alpha) j_hat
    score: float, the weighted score of the module docstring (with w_s = 0 and the default
        ranges it is the DTW)
    rounds: int, refinement rounds kept
    evaluations: int, mechanisms simulated
    seconds: float, wall time of the refinement, seconds
    improved: bool, score is below the start's
    start_dtw: float, the start's DTW, target-RMS units
    start_score: float, the start's score
    """

    mech_type: str
    joints: np.ndarray = field(repr=False)
    trajectory: np.ndarray = field(repr=False)
    closed: bool
    dtw: float
    cv_s: float
    j_hat: float
    l_smooth: float
    score: float
    rounds: int
    evaluations: int
    seconds: float
    improved: bool
    start_dtw: float
    start_score: float


@dataclass(frozen=True)
class _Settings:
    """What one refinement holds fixed: type, target, DTW mode, steps, score weights, ranges."""

    mech_type: str
    target: np.ndarray
    invariant: bool
    steps: int
    alpha: float
    w_c: float
    w_s: float
    dtw_lo: float
    dtw_span: float
    loss_lo: float
    loss_span: float
    free_ends: bool
    backtrack: int


@dataclass(frozen=True, eq=False)
class _State:
    """One refinement iterate: joints, its simulated path and objectives, its largest path
    step, and the pose order its DTW was found on."""

    joints: np.ndarray
    trajectory: np.ndarray
    closed: bool
    n_backward: int
    dtw: float
    cv_s: float
    j_hat: float
    l_smooth: float
    score: float
    max_step: float
    order: np.ndarray  # (T,) pose order of the DTW's warping path (`_dtw_and_order`)


def _span(rng, name) -> tuple[float, float]:
    lo, span = (float(v) for v in rng)
    if not (np.isfinite(lo) and np.isfinite(span) and span >= 0.0):
        raise ValueError(f"{name} must be (lo, span) with finite lo and span >= 0, got {rng!r}")
    return lo, (span if span > 0.0 else 1.0)


def _evaluate(cfg: _Settings, joints: np.ndarray) -> _State | None:
    """The state of a mechanism, or None when it is invalid or reaches < MIN_POSES poses."""
    try:
        validate(cfg.mech_type, joints)
    except MechanismError:
        return None
    b = simulate_batch(cfg.mech_type, joints[None], cfg.steps, check=False)
    nv = int(b.n_valid[0])
    traj = b.coupler[0, :nv]
    if nv < MIN_POSES or not np.isfinite(traj).all():
        return None
    try:
        sm = smoothness(traj, cfg.alpha)
    except ValueError:
        return None
    d, order = _dtw_and_order(cfg, traj, bool(b.closed[0]))
    score = (cfg.w_c * (d - cfg.dtw_lo) / cfg.dtw_span
             + cfg.w_s * (sm.loss - cfg.loss_lo) / cfg.loss_span)
    step = np.hypot(*np.diff(traj, axis=0).T).max()
    return _State(joints.copy(), traj.copy(), bool(b.closed[0]), int(b.n_backward[0]), d,
                  sm.cv_s, sm.j_hat, sm.loss, float(score), float(step), order)


def _dtw_and_order(cfg: _Settings, traj: np.ndarray, closed: bool) -> tuple[float, np.ndarray]:
    """(DTW of the (T, 2) path in the mode asked for, (T,) pose order its warping path is
    taken on: the invariant DTW's start shift and direction, else the poses' own). The
    batch calls of one candidate give `dtw` / `dtw_align`'s values bit for bit, through the
    kernels a pool's scoring compiled (no other entry point to compile on a first run)."""
    order = np.arange(traj.shape[0])
    if not cfg.invariant:
        return float(dtw_batch(cfg.target, [traj])[0]), order
    d, shifts, revs = dtw_align_batch(cfg.target, [traj], closed=np.array([closed]))
    return float(d[0]), np.roll(order[::-1] if revs[0] else order, -int(shifts[0]))


def _correspondences(cfg: _Settings, state: _State) -> tuple[np.ndarray, np.ndarray]:
    """(target indices (L,), pose indices (L,)) of the current DTW path (module doc, step 1)."""
    _, path = dtw_path(cfg.target, state.trajectory[state.order])
    return path[:, 0], state.order[path[:, 1]]


def _block_weights(cfg: _Settings, state: _State) -> tuple[float, float, float]:
    """sqrt factors of the path, CV_s and J_hat residual blocks (module doc, step 2)."""
    tiny = 1e-12
    f_path = np.sqrt(cfg.w_c / (2.0 * max(state.dtw, tiny) * cfg.dtw_span))
    f_cv = np.sqrt(cfg.w_s * cfg.alpha / (2.0 * max(state.cv_s, tiny) * cfg.loss_span))
    f_jerk = np.sqrt(cfg.w_s * (1.0 - cfg.alpha) / (2.0 * max(state.j_hat, tiny) * cfg.loss_span))
    return float(f_path), float(f_cv), float(f_jerk)


def _residuals(coupler: np.ndarray, n_valid, n_back, closed, state: _State, fixed: bool,
               terms: tuple, bad: np.ndarray) -> np.ndarray:
    """(B, R) residuals (module doc, step 2) of B simulated trials: coupler (B, steps, 2),
    n_valid, n_back, closed (B,) as `BatchMotion`'s, read at `state`'s poses (`fixed`: as
    they are, else at its crank angles clamped into each trial's range); a trial that does
    not move as the state does, or whose residuals are not finite, gets the row `bad` (R,).
    terms: (the path's target points (L, 2), their pose indices (L,), mean (2,), rms,
    (f_path, f_cv, f_jerk)) of `_round`."""
    n, nv = coupler.shape[0], state.trajectory.shape[0]
    smooth = bad.size > 2 * terms[1].size  # the smoothness blocks follow the path's pairs
    paths, ok = np.empty((n, nv, 2)), np.empty(n, dtype=bool)
    speeds = np.empty((n, nv - 1 if smooth else 0))
    trial_paths(coupler, n_valid, n_back, closed, fixed, state.n_backward, MIN_POSES, paths, speeds, ok)
    with np.errstate(all="ignore"):  # rows not ok hold anything; a trial that stands still
        s_bar = speeds.mean(axis=1) if speeds.shape[1] else np.zeros(n)
    out = np.empty((n, bad.size))
    trial_residuals(paths, speeds, s_bar, ok, *terms[:4], *terms[4], bad, out)
    return out


def _round(cfg: _Settings, state: _State, max_nfev: int, counter: list) -> np.ndarray:
    """The joints (n, 2) least_squares reaches from `state` in one round (module doc)."""
    shape = state.joints.shape
    size = float(np.max(np.hypot(*(state.joints - state.joints[0]).T)))
    ti, pk = _correspondences(cfg, state)
    target_n, _, mean, rms = normalized_pair(cfg.target, state.trajectory)
    factors = _block_weights(cfg, state)
    terms = (np.ascontiguousarray(target_n[ti]), np.ascontiguousarray(pk, dtype=np.int64),
             np.asarray(mean, dtype=np.float64), float(rms), factors)
    nv = state.trajectory.shape[0]
    smooth = factors[1] > 0.0 or factors[2] > 0.0
    n_res = 2 * len(pk) + ((nv - 1) + 2 * (nv - 3) if smooth else 0)  # path, CV_s, jerk blocks
    r_start = _residuals(state.trajectory[None], np.array([nv]), np.array([state.n_backward]),
                         np.array([state.closed]), state, True, terms, np.zeros(n_res))[0]
    bad = PENALTY * (np.abs(r_start) + 1.0)
    fixed = state.closed or not cfg.free_ends
    last = [None, None]  # the last `fun` point and its residuals: the Jacobian's base row

    def simulate_rows(x_rows: np.ndarray) -> np.ndarray:
        b = simulate_batch(cfg.mech_type, x_rows.reshape(-1, *shape), cfg.steps, coupler_only=True)
        counter[0] += len(x_rows)
        return _residuals(b.poses[:, :, 0], b.n_valid, b.n_backward, b.closed, state, fixed, terms, bad)

    def fun(x):
        last[0], last[1] = x.copy(), simulate_rows(x[None])[0]
        return last[1]

    def jac(x):  # least_squares asks for it at the point `fun` was last evaluated at
        h = FD_STEP * size
        if last[0] is not None and np.array_equal(last[0], x):
            return ((simulate_rows(x + h * np.eye(x.size)) - last[1]) / h).T
        res = simulate_rows(np.vstack([x, x + h * np.eye(x.size)]))
        return ((res[1:] - res[0]) / h).T

    with one_blas_thread():
        sol = least_squares(fun, state.joints.ravel(), jac=jac, method="trf", x_scale=size,
                            max_nfev=max_nfev)
    return sol.x.reshape(shape)


def _turns_as_before(cfg: _Settings, new: _State, start: _State, max_step_ratio: float) -> bool:
    same_range = cfg.free_ends and not start.closed or (
        new.trajectory.shape[0] == start.trajectory.shape[0] and new.n_backward == start.n_backward)
    return new.closed == start.closed and same_range and new.max_step <= max_step_ratio * start.max_step


@dataclass(frozen=True, eq=False)
class _Run:
    """A refinement under way: its settings, start, current state, rounds kept, whether it
    has stopped (a round that did not pay), mechanisms simulated and seconds spent."""

    cfg: _Settings
    start: _State
    state: _State
    rounds: int = 0
    stopped: bool = False
    evaluations: int = 1
    seconds: float = 0.0


def _begin(mech_type: str, joints, target, *, invariant: bool, steps: int = 360, alpha: float = 0.5,
           w_c: float = 1.0, w_s: float = 0.0, dtw_range=(0.0, 1.0), loss_range=(0.0, 1.0),
           free_ends: bool = FREE_ENDS, backtrack: int = BACKTRACK) -> _Run:
    """The run of `refine` before its first round (its arguments; MechanismError as refine)."""
    t0 = time.perf_counter()
    d_lo, d_span = _span(dtw_range, "dtw_range")
    l_lo, l_span = _span(loss_range, "loss_range")
    cfg = _Settings(mech_type, np.asarray(target, dtype=np.float64), bool(invariant), int(steps),
                    float(alpha), float(w_c), float(w_s), d_lo, d_span, l_lo, l_span, bool(free_ends),
                    int(backtrack))
    j0 = np.array(joints, dtype=np.float64)
    validate(mech_type, j0)
    start = _evaluate(cfg, j0)
    if start is None:
        raise MechanismError(f"{mech_type}: the start mechanism reaches fewer than {MIN_POSES} poses")
    return _Run(cfg, start, start, seconds=time.perf_counter() - t0)


def _advance(run: _Run, rounds: int, max_nfev: int, max_step_ratio: float) -> _Run:
    """The run after at most `rounds` more rounds (module doc, steps 1-4); a stopped run is
    returned as it is."""
    t0 = time.perf_counter()
    cfg, start, state = run.cfg, run.start, run.state
    counter, kept, stopped = [run.evaluations], run.rounds, run.stopped
    def kept_round(round_cfg: _Settings) -> _State | None:
        x = _round(round_cfg, state, int(max_nfev), counter)
        for k in range(cfg.backtrack + 1):  # the step, then halves of it
            new = _evaluate(cfg, x if k == 0 else state.joints + 0.5 ** k * (x - state.joints))
            counter[0] += 1
            if (new is not None and new.score < state.score and (cfg.w_c == 0.0 or new.dtw < state.dtw)
                    and _turns_as_before(cfg, new, start, max_step_ratio)):
                return new
        return None

    for _ in range(0 if stopped else int(rounds)):
        new = kept_round(cfg)
        if new is None and cfg.free_ends and not start.closed:  # the locks where they are
            new = kept_round(replace(cfg, free_ends=False))
        if new is None and cfg.w_c > 0.0 and cfg.w_s > 0.0:  # the path's residuals alone
            new = kept_round(replace(cfg, w_s=0.0))
        if new is None:
            stopped = True
            break
        gain = (state.score - new.score) / max(abs(state.score), 1e-12)
        state, kept = new, kept + 1
        if gain < 1e-4:
            stopped = True
            break
    return _Run(cfg, start, state, kept, stopped, counter[0], run.seconds + time.perf_counter() - t0)


def _finish(run: _Run) -> Refinement:
    s, start = run.state, run.start
    return Refinement(run.cfg.mech_type, read_only(s.joints), read_only(s.trajectory), s.closed,
                      s.dtw, s.cv_s, s.j_hat, s.l_smooth, s.score, run.rounds, run.evaluations,
                      run.seconds, s.score < start.score, start.dtw, start.score)


def refine(mech_type: str, joints, target, *, invariant: bool, steps: int = 360,
           alpha: float = 0.5, w_c: float = 1.0, w_s: float = 0.0,
           dtw_range: tuple[float, float] = (0.0, 1.0), loss_range: tuple[float, float] = (0.0, 1.0),
           max_rounds: int = MAX_ROUNDS, max_nfev: int = MAX_NFEV,
           max_step_ratio: float = MAX_STEP_RATIO, free_ends: bool = FREE_ENDS,
           backtrack: int = BACKTRACK) -> Refinement:
    """Refine one mechanism (joints (n, 2), user units) towards the (n, 2) target (module doc).

    invariant: the pool's DTW mode. steps: poses per crank revolution. alpha, w_c, w_s: the
    score's weights; dtw_range, loss_range: (lo, span) of the pool's min-max normalization
    (a span of 0 counts as 1). max_rounds: path recomputations at most; max_nfev:
    least_squares evaluations per round. free_ends: a motion between locks may move them
    (module doc, step 3). Raises MechanismError when the start mechanism is invalid or
    reaches fewer than 8 poses.
    """
    run = _begin(mech_type, joints, target, invariant=invariant, steps=steps, alpha=alpha, w_c=w_c,
                 w_s=w_s, dtw_range=dtw_range, loss_range=loss_range, free_ends=free_ends,
                 backtrack=backtrack)
    return _finish(_advance(run, max_rounds, max_nfev, max_step_ratio))


def refine_screened(mech_types: Sequence[str], joints: Sequence[np.ndarray], target, *, keep: int,
                    screen_rounds: int = SCREEN_ROUNDS, max_rounds: int = MAX_ROUNDS,
                    max_nfev: int = MAX_NFEV, max_step_ratio: float = MAX_STEP_RATIO,
                    cancelled=None, **settings):
    """Refine the `keep` most promising of several starts: every start runs `screen_rounds`
    rounds, then the `keep` with the lowest score after them (ties: the earlier start) go on
    to `max_rounds` rounds in all. Yields (start position, Refinement) for each of those in
    that order, as each finishes; a start that raises MechanismError is passed over.

    mech_types, joints ((n_i, 2) user units): the starts. settings: `refine`'s invariant,
    steps, alpha, w_c, w_s, dtw_range, loss_range and free_ends, one for all. cancelled() is asked
    before each refinement and ends the work."""
    first = min(int(screen_rounds), int(max_rounds))
    runs = []
    for pos, (t, j) in enumerate(zip(mech_types, joints)):
        if cancelled is not None and cancelled():
            return
        try:
            run = _begin(t, j, target, **settings)
        except MechanismError:
            continue
        runs.append((pos, _advance(run, first, max_nfev, max_step_ratio)))
    runs.sort(key=lambda pr: (pr[1].state.score, pr[0]))
    for pos, run in runs[: int(keep)]:
        if cancelled is not None and cancelled():
            return
        yield pos, _finish(_advance(run, int(max_rounds) - first, max_nfev, max_step_ratio))
