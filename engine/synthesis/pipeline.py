"""The candidate-pool pipeline (paper Algorithms 1 and 2): a target curve in, a scored pool out.

`synthesize(curve, ...)`:
1. Target: the curve's DTW target (`engine.curves.geometry.target_points`, 200 points, user units) and
   the model input (`engine.model.generator.prepare_curve`: canonical frame, 64 control points).
2. Generation: every grid point of the strategy (`engine.synthesis.sampling`) is decoded in ONE batched
   `Generator.decode` call: an affine point decodes the transformed control points
   ``affine.apply(ctrl)`` (one row), a crank point the original control points with its crank
   prefix (`crank_bins`), a dense point both; `mech_type` fixes the type prefix of every row.
   Sampling: the generator's default setting unless temperature / top_k are given (the
   model's is tuned on the tuning split: `engine.model.generator.SAMPLING`), seeded by `seed`
   (a private torch generator: a seeded run is reproducible bit for bit).
3. Every row is mapped back to user units (`to_user`; the affine inverse first for affine
   rows). Rows with invalid joints are dropped ('invalid joints').
4. The valid ones are simulated, grouped by type (`engine.simulate_batch`, `steps` poses per
   crank revolution); dropped: 'does not move' (fewer than 4 poses, or a coupler that stays
   put), 'too few poses' (fewer than 8).
5. Scoring: DTW against the target (`engine.dtw_batch`; dtw_mode 'plain', or 'invariant': the
   minimum over start shifts of a closed path and both directions; default: invariant when
   the target is closed, plain otherwise), CV_s / J_hat (`engine.smoothness_batch`), the
   extra metrics, then `engine.synthesis.selection` (min-max scores, argmin, Pareto front).
6. Optional refinement (`refine=True`): bounded Nelder-Mead on the selected candidate's joints
   (module `_refine`), reported in `pool.refinement`.

Generators: "model" (the shipped weights, `engine/data/generator.pt`, loaded once per process
and path by `get_generator`), "retrieval" (nearest neighbours in a simulated database,
`engine.synthesis.retrieval.get_retrieval`: built and cached on first use), or any object with
`Generator.decode`'s contract (a `Generator`, an `engine.synthesis.retrieval.RetrievalGenerator`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import time
from functools import lru_cache
from pathlib import Path
from types import MappingProxyType

import numpy as np

from engine.curves.geometry import as_points, is_closed, load_curve, target_points
from engine.kinematics.mechanism import Mechanism, MechanismError, validate
from engine.kinematics.simulation import simulate_batch
from engine.kinematics.topologies import TYPES, get_topology
from engine.metrics.dtw import dtw, dtw_batch
from engine.metrics.smoothness import (
    smoothness,
    smoothness_batch,
    sparc,
    speed_metric,
    speed_profile,
    transmission_angle,
)
from engine.model import tokens
from engine.model.generator import (
    DEFAULT_PATH,
    Generator,
    crank_bins,
    load_generator,
    prepare_curve,
    to_user,
)
from engine.options import DTW_MODES, GENERATORS, MIN_POSES, check_alpha, check_steps
from engine.synthesis.pool import Pool, read_only, resolve_weights
from engine.synthesis.sampling import grid as sampling_grid
from engine.synthesis.selection import Weights

__all__ = ["DROP_REASONS", "check_mech_type", "get_generator", "resolve_generator_spec", "synthesize"]

DROP_REASONS = ("invalid joints", "does not move", "too few poses", "non-finite score")
MIN_MOVING = 4  # poses a mechanism must reach to count as moving (Motion.moves)
REFINE_BOUND = 0.2  # refinement moves each joint coordinate within +-20% of the mechanism size
REFINE_EVALS = 200  # refinement's budget of objective evaluations
REFINE_PENALTY = 1e6  # objective of a refinement step that does not simulate


@lru_cache(maxsize=1)
def _blas_controller():
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # optional: without it the fits run with BLAS's own thread count
        return None
    return ThreadpoolController()


def _one_blas_thread():
    """A context in which BLAS runs on one thread (threadpoolctl, when installed).

    The curve fits are 640 x 64 least-squares problems: on a busy 2-core machine OpenBLAS's
    threads wait for each other far longer than such a small problem takes on one thread.
    """
    ctl = _blas_controller()
    return contextlib.nullcontext() if ctl is None else ctl.limit(limits=1, user_api="blas")


@lru_cache(maxsize=4)
def _load_cached(path: str) -> Generator:
    return load_generator(path)


def get_generator(path: str | os.PathLike | None = None) -> Generator:
    """The generator at `path` (default: the shipped engine/data/generator.pt), loaded once per
    process and path (a read-only cache). FileNotFoundError when the file does not exist."""
    p = Path(path) if path is not None else DEFAULT_PATH
    p = p.expanduser().resolve()
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no trained generator (train one with `smoothsynth train`)")
    return _load_cached(str(p))


def check_mech_type(mech_type: str | None) -> str | None:
    """The canonical type name (None passes); ValueError naming the known types otherwise."""
    if mech_type is None:
        return None
    try:
        return TYPES[tokens.type_index(mech_type)]
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"unknown mechanism type {mech_type!r}; choose one of: {', '.join(TYPES)}") from None


def resolve_generator_spec(generator) -> Generator:
    """The generator object of a `synthesize(generator=...)` argument (module doc)."""
    if isinstance(generator, Generator):
        return generator
    if generator == "model":
        return get_generator()
    if generator == "retrieval":
        from engine.synthesis.retrieval import get_retrieval

        return get_retrieval()
    if isinstance(generator, str):
        raise ValueError(f"unknown generator {generator!r}; choose one of: {', '.join(GENERATORS)}"
                         " (or pass a Generator)")
    if hasattr(generator, "decode"):  # duck-typed generator
        return generator
    raise TypeError(f"generator must be 'model' or a Generator, got {type(generator).__name__}")


def grid_batch(inp, grid):
    """The decoder batch of a grid for one prepared curve (`prepare_curve`): (ctrl (C, 64, 2),
    closed (C,), counts (C,), crank (R, 2) bins or None), R = len(grid) rows in grid order;
    consecutive points with the same affine share one encoder input."""
    ctrls, counts, last = [], [], object()
    for gp in grid:
        if counts and gp.affine == last:
            counts[-1] += 1
        else:
            ctrls.append(inp.ctrl if gp.affine is None else gp.affine.apply(inp.ctrl))
            counts.append(1)
            last = gp.affine
    crank = np.full((len(grid), 2), -1, np.int64)
    for i, gp in enumerate(grid):
        if gp.crank is not None:
            crank[i] = crank_bins(*gp.crank)
    return (np.stack(ctrls), np.full(len(ctrls), inp.closed), np.array(counts),
            crank if (crank >= 0).any() else None)


def _decode_grid(gen, inp, grid, type_prefix, temperature, top_k, seed):
    """One batched decode of every grid point: (tokens, type_idx, joints canonical) per row."""
    ctrl, closed, counts, crank = grid_batch(inp, grid)
    tp = None if type_prefix is None else np.full(len(grid), type_prefix, np.int64)
    return gen.decode(ctrl, closed, counts, temperature=temperature, top_k=top_k, type_prefix=tp,
                      crank_prefix=crank, seed=seed)


def _extra_metrics(traj, poses, mech_type, steps):
    """(speed_metric, sparc, transmission angle) of a scored candidate; None where undefined."""
    try:
        sm = speed_metric(traj)
    except ValueError:
        sm = None
    try:
        sp = sparc(speed_profile(traj), fs=float(steps))[0]
    except (ValueError, IndexError):
        sp = None
    ta = None
    if mech_type == "RRRR":
        try:
            ta = transmission_angle(poses)
        except ValueError:
            ta = None
    return sm, sp, ta


def synthesize(curve, *, strategy: str = "combined", generator="model", preset: str | None = "balanced",
               weights: float | Weights | None = None, alpha: float = 0.5, mech_type: str | None = None,
               refine: bool = False, seed: int | None = 0, dtw_mode: str | None = None,
               temperature: float | None = None, top_k: int | None = None, steps: int = 360) -> Pool:
    """A scored, selected candidate pool for `curve` (module doc).

    curve: (m, 2) points in user units, or a curve file path (`engine.load_curve`).
    strategy: 'affine' (56), 'crank' (56), 'combined' (112) or 'dense' (224), `engine.synthesis.sampling`.
    generator: 'model', 'retrieval' or an object with `Generator.decode` (module doc).
    preset / weights: `engine.synthesis.selection.weights_for`
    (weights = w_c, or a Weights, overrides the preset). alpha: L_smooth's CV_s weight.
    mech_type: fix every candidate's type. refine: refine the selected candidate. seed: the
    sampling seed (None: torch's global RNG, not reproducible). dtw_mode: 'plain',
    'invariant' or None (invariant for a closed target). temperature, top_k: sampling (None:
    the generator's default; top_k 0: no top-k cut).
    steps: poses per crank revolution of the simulation.
    Raises ValueError (CurveError for a bad curve file) on bad arguments before generating, and
    FileNotFoundError when generator='model' and no weights file exists.
    """
    t_start = time.perf_counter()
    grid = sampling_grid(strategy)
    w = resolve_weights(preset, weights)
    a = check_alpha(alpha)
    mech_type = check_mech_type(mech_type)
    if dtw_mode not in (None, *DTW_MODES):
        raise ValueError(f"unknown dtw_mode {dtw_mode!r}; choose one of: {', '.join(DTW_MODES)}")
    steps = check_steps(steps)
    if isinstance(curve, (str, os.PathLike)):
        curve = load_curve(curve)
    points = as_points(curve, "curve")
    gen = resolve_generator_spec(generator)
    timings = {}
    dropped = dict.fromkeys(DROP_REASONS, 0)

    t0 = time.perf_counter()
    closed = is_closed(points)
    mode = dtw_mode or ("invariant" if closed else "plain")
    with _one_blas_thread():
        target = read_only(target_points(points, 200, closed))
        inp = prepare_curve(points, closed)
    timings["prepare"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    type_prefix = None if mech_type is None else tokens.type_index(mech_type)
    seq, type_idx, joints = _decode_grid(gen, inp, grid, type_prefix, temperature, top_k, seed)
    timings["decode"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    by_type = _map_rows(inp, grid, seq, type_idx, joints, dropped)
    timings["map"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    kept = _simulate_rows(by_type, steps, dropped)
    timings["simulate"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    parts = _score_rows(kept, grid, target, mode == "invariant", a, steps, dropped)
    timings["score"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    pool = Pool.build(parts, w, a, target=target, dtw_mode=mode, dropped=dropped, timings={},
                      strategy=strategy, grid_size=len(grid), seed=seed, steps=steps,
                      target_closed=closed)
    timings["select"] = time.perf_counter() - t0

    refinement = None
    if refine and pool.selected is not None:
        t0 = time.perf_counter()
        refinement = _refine(pool)
        timings["refine"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_start
    return dataclasses.replace(pool, timings=timings, refinement=refinement)


def _map_rows(inp, grid, seq, type_idx, joints, dropped) -> dict[str, list[tuple[int, np.ndarray]]]:
    """Decoded rows in user units, grouped by type: type -> [(grid index, joints (n, 2))];
    rows with invalid joints are counted in dropped['invalid joints']."""
    by_type: dict[str, list[tuple[int, np.ndarray]]] = {}
    for i, gp in enumerate(grid):
        g = to_user(inp, seq[i], int(type_idx[i]), joints[i], gp.affine)
        if g.error is not None:
            dropped["invalid joints"] += 1
        else:
            by_type.setdefault(g.mech_type, []).append((i, g.joints))
    return by_type


def _simulate_rows(by_type, steps: int, dropped) -> dict[int, tuple]:
    """grid index -> (type, joints, trajectory (T, 2), poses (T, n, 2), closed) of the rows
    that move through at least MIN_POSES poses (one batched simulation per type)."""
    kept: dict[int, tuple] = {}
    for t, rows in by_type.items():
        b = simulate_batch(t, np.stack([j for _, j in rows]), steps, check=False)
        cpl = get_topology(t).coupler
        for k, (i, j) in enumerate(rows):
            nv = int(b.n_valid[k])
            if nv < MIN_MOVING:
                dropped["does not move"] += 1
                continue
            if nv < MIN_POSES:
                dropped["too few poses"] += 1
                continue
            poses = b.poses[k, :nv]
            traj = poses[:, cpl]
            step = np.hypot(*np.diff(traj, axis=0).T)
            if not (np.isfinite(traj).all() and step.mean() > 0.0):
                dropped["does not move"] += 1
                continue
            kept[i] = (t, j, traj, poses, bool(b.closed[k]))
    return kept


def _score_rows(kept, grid, target, invariant: bool, alpha: float, steps: int, dropped) -> list[dict]:
    """The scored candidates' fields (`Pool.build`'s parts), in grid order."""
    order = sorted(kept)
    trajs = [kept[i][2] for i in order]
    if order:
        d = dtw_batch(target, trajs, invariant=invariant, closed=np.array([kept[i][4] for i in order]))
        sm = smoothness_batch(trajs, alpha)
        cv, jh = sm.cv_s, sm.j_hat
    else:
        d = cv = jh = np.zeros(0)
    parts = []
    for n, i in enumerate(order):
        if not (math.isfinite(d[n]) and math.isfinite(cv[n]) and math.isfinite(jh[n])):
            dropped["non-finite score"] += 1
            continue
        t, j, traj, poses, cl = kept[i]
        sm_, sp_, ta_ = _extra_metrics(traj, poses, t, steps)
        gp = grid[i]
        parts.append({"id": i, "strategy": gp.strategy, "params": gp.params,
                      "mechanism": Mechanism(t, j), "trajectory": read_only(traj), "closed": cl,
                      "dtw": float(d[n]), "cv_s": float(cv[n]), "j_hat": float(jh[n]),
                      "speed_metric": sm_, "sparc": sp_, "transmission_angle": ta_})
    return parts


# ---- refinement ----------------------------------------------------------------------------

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


def _refine(pool: Pool, bound: float = REFINE_BOUND, max_evals: int = REFINE_EVALS) -> MappingProxyType:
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
