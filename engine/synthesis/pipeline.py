"""The candidate-pool pipeline (paper Algorithms 1 and 2): a target curve in, a scored pool out.

`synthesize(curve, ...)`:
1. Target: the curve's DTW target (`engine.curves.geometry.target_points`, 200 points, user
   units) and the model input (`engine.model.generator.prepare_curve`: canonical frame, 64
   control points).
2. Generation: every grid point of the strategy (`engine.synthesis.sampling`) is decoded in
   ONE batched `decode` call per generator (`engine.synthesis.generators`; 'hybrid' decodes
   the grid by the model and by the retrieval database into one pool): an affine point
   decodes the transformed control points ``affine.apply(ctrl)`` (one row), a crank point the
   original control points with its crank prefix (`crank_bins`), a dense point both;
   `mech_type` fixes the type prefix of every row. Sampling: the generator's default setting
   unless temperature / top_k are given (the model's is tuned on the tuning split:
   `engine.model.generator.SAMPLING`), seeded by `seed` (a private torch generator: a seeded
   run is reproducible bit for bit).
3. Every row is mapped back to user units (`to_user`; the affine inverse first for affine
   rows). Rows with invalid joints are dropped ('invalid joints').
4. The valid ones are simulated, grouped by type (`engine.simulate_batch`, `steps` poses per
   crank revolution); dropped: 'does not move' (fewer than 4 poses, or a coupler that stays
   put), 'too few poses' (fewer than 8).
5. Scoring: DTW against the target (`engine.dtw_batch`; dtw_mode 'plain', or 'invariant': the
   minimum over start shifts of a closed path and both directions, by
   `engine.metrics.dtw.dtw_align_batch`, the same values with the shift and direction that
   give them; default: invariant, open targets too: a motor turns either way and a rocking
   linkage runs its path both ways, so neither the start nor the direction of the curve as
   drawn is a property of the mechanism wanted), CV_s / J_hat (`engine.smoothness_batch`), the
   extra metrics. In invariant mode the retrieval also matches an open curve run backwards,
   and the crank grid's query at every start point of a closed one (`_decode_grid`).
6. Alignment (`align=True`, the default): each candidate's mechanism moved, turned and scaled
   as a whole to fit the target (`engine.synthesis.fidelity.align_parts`, starting from the
   scoring's shifts and directions); its DTW never rises and its smoothness does not change.
   `align=False` is the paper's pipeline exactly.
7. Selection (`engine.synthesis.selection`: min-max scores, argmin, Pareto front), then
   refinement of the top `refine` candidates for the pool's weights, which join the pool as
   'refined' candidates, and the selection again (`engine.synthesis.fidelity.refine_pool`).
"""

from __future__ import annotations

import dataclasses
import math
import os
import time

import numpy as np

from engine.curves.geometry import as_points, is_closed, load_curve, target_points
from engine.kinematics.mechanism import Mechanism
from engine.kinematics.simulation import simulate_batch
from engine.kinematics.topologies import TYPES, get_topology
from engine.metrics.dtw import dtw_align_batch, dtw_batch
from engine.metrics.smoothness import extra_metrics, smoothness_batch
from engine.model import tokens
from engine.model.generator import crank_bins, prepare_curve, to_user
from engine.options import DTW_MODES, MIN_POSES, check_alpha, check_steps
from engine.runtime import one_blas_thread
from engine.synthesis.fidelity import align_parts, refine_pool
from engine.synthesis.generators import generator_members, get_generator, resolve_generator_spec
from engine.synthesis.pool import Pool, read_only, resolve_weights
from engine.synthesis.sampling import grid as sampling_grid
from engine.synthesis.selection import Weights

__all__ = ["DROP_REASONS", "check_mech_type", "get_generator", "grid_batch", "resolve_generator_spec",
           "synthesize"]

DROP_REASONS = ("invalid joints", "does not move", "too few poses", "non-finite score")
MIN_MOVING = 4  # poses a mechanism must reach to count as moving (Motion.moves)


def check_mech_type(mech_type: str | None) -> str | None:
    """The canonical type name (None passes); ValueError naming the known types otherwise."""
    if mech_type is None:
        return None
    try:
        return TYPES[tokens.type_index(mech_type)]
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"unknown mechanism type {mech_type!r}; choose one of: {', '.join(TYPES)}") from None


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


START_SHIFTS = 64
"""Start points the retrieval compares the crank grid's query at, in invariant mode."""


def _decode_grid(gen, inp, grid, type_prefix, temperature, top_k, seed, invariant):
    """One batched decode of every grid point: (tokens, type_idx, joints canonical) per row.
    invariant: the DTW does not count the curve's start or direction, so a generator that
    can (MATCHES_INVARIANT: the retrieval) also matches an open curve run backwards, and the
    crank grid's query (the unmoved input, one for all its rows) at START_SHIFTS start points
    of a closed curve: about the cost of the affine grid's 56 queries, and its rows match the
    shape wherever the curve starts (measured: README)."""
    ctrl, closed, counts, crank = grid_batch(inp, grid)
    tp = None if type_prefix is None else np.full(len(grid), type_prefix, np.int64)
    extra = {}
    if invariant and getattr(gen, "MATCHES_INVARIANT", False):
        first = np.concatenate([[0], np.cumsum(counts)[:-1]])
        unmoved = np.array([grid[int(r)].affine is None for r in first])
        extra = {"either_direction": True, "start_shifts": np.where(unmoved, START_SHIFTS, 1)}
    return gen.decode(ctrl, closed, counts, temperature=temperature, top_k=top_k, type_prefix=tp,
                      crank_prefix=crank, seed=seed, **extra)


def synthesize(curve, *, strategy: str = "combined", generator="model", preset: str | None = "balanced",
               weights: float | Weights | None = None, alpha: float = 0.5, mech_type: str | None = None,
               align: bool = True, refine: int = 0, seed: int | None = 0, dtw_mode: str | None = None,
               temperature: float | None = None, top_k: int | None = None, steps: int = 360,
               model_path=None, progress=None) -> Pool:
    """A scored, selected candidate pool for `curve` (module doc).

    curve: (m, 2) points in user units, or a curve file path (`engine.load_curve`).
    strategy: 'affine' (56), 'crank' (56), 'combined' (112) or 'dense' (224), `engine.synthesis.sampling`.
    generator: 'model', 'retrieval', 'hybrid' (both), an object with `Generator.decode`, or a
    list of them (`engine.synthesis.generators.generator_members`); model_path: the weights
    'model' and 'hybrid' load (default the shipped ones).
    preset / weights: `engine.synthesis.selection.weights_for` (weights = w_c, or a Weights,
    overrides the preset). alpha: L_smooth's CV_s weight.
    mech_type: fix every candidate's type.
    align: align every candidate to the target (False: the paper's pipeline exactly).
    refine: refine this many of the best candidates (0: none).
    seed: the sampling seed (None: torch's global RNG, not reproducible).
    dtw_mode: 'plain', 'invariant' or None (invariant; 'plain' as the paper's study).
    temperature, top_k: sampling (None: the generator's default; top_k 0: no top-k cut).
    steps: poses per crank revolution of the simulation.
    progress: called as progress(phase name) as each phase starts.
    Raises ValueError (CurveError for a bad curve file) on bad arguments before generating, and
    FileNotFoundError when a model is asked for and no weights file exists.
    """
    t_start = time.perf_counter()
    grid = sampling_grid(strategy)
    w = resolve_weights(preset, weights)
    a = check_alpha(alpha)
    mech_type = check_mech_type(mech_type)
    steps = _check_rest(dtw_mode, steps, refine)
    points = as_points(load_curve(curve) if isinstance(curve, (str, os.PathLike)) else curve, "curve")
    say = progress or (lambda phase: None)
    say("loading the generator")
    members = generator_members(generator, model_path)
    timings, dropped = {}, dict.fromkeys(DROP_REASONS, 0)

    t0 = time.perf_counter()
    closed, target, inp = _target_and_input(points)
    mode = dtw_mode or "invariant"
    timings["prepare"] = time.perf_counter() - t0

    say("generating")
    t0 = time.perf_counter()
    type_prefix = None if mech_type is None else tokens.type_index(mech_type)
    by_type: dict[str, list[tuple[int, np.ndarray]]] = {}
    for m, (_, gen) in enumerate(members):
        seq, type_idx, joints = _decode_grid(gen, inp, grid, type_prefix, temperature, top_k, seed,
                                             mode == "invariant")
        _map_rows(inp, grid, seq, type_idx, joints, dropped, by_type, m * len(grid))
    timings["decode"] = time.perf_counter() - t0

    say("simulating")
    t0 = time.perf_counter()
    kept = _simulate_rows(by_type, steps, dropped)
    timings["simulate"] = time.perf_counter() - t0

    say("scoring")
    t0 = time.perf_counter()
    labels = [label for label, _ in members]
    parts, orders = _score_rows(kept, grid, labels, target, mode == "invariant", a, steps, dropped)
    timings["score"] = time.perf_counter() - t0
    if align:
        say("aligning")
        t0 = time.perf_counter()
        parts = align_parts(parts, target, invariant=mode == "invariant", steps=steps, orders=orders)
        timings["align"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    pool = Pool.build(parts, w, a, target=target, dtw_mode=mode, dropped=dropped, timings={},
                      strategy=strategy, grid_size=len(grid) * len(members), seed=seed, steps=steps,
                      target_closed=closed, generators=tuple(labels), aligned=bool(align))
    timings["select"] = time.perf_counter() - t0
    if refine:
        say("refining")
        t0 = time.perf_counter()
        pool = refine_pool(pool, int(refine))
        timings["refine"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_start
    return dataclasses.replace(pool, timings=timings)


def _target_and_input(points: np.ndarray) -> tuple[bool, np.ndarray, np.ndarray]:
    """(closed, the (200, 2) DTW target, the generator's input curve) of (m, 2) points."""
    closed = is_closed(points)
    with one_blas_thread():
        return closed, read_only(target_points(points, 200, closed)), prepare_curve(points, closed)


def _check_rest(dtw_mode, steps, refine) -> int:
    """Check synthesize's dtw_mode and refine; the steps as an int (ValueError otherwise)."""
    if dtw_mode not in (None, *DTW_MODES):
        raise ValueError(f"unknown dtw_mode {dtw_mode!r}; choose one of: {', '.join(DTW_MODES)}")
    if isinstance(refine, bool) or int(refine) != refine or refine < 0:
        raise ValueError(f"refine must be an integer >= 0, got {refine!r}")
    return check_steps(steps)


def _map_rows(inp, grid, seq, type_idx, joints, dropped, by_type, offset: int) -> None:
    """Decoded rows in user units, added to by_type: type -> [(row id, joints (n, 2))], row
    id = offset + grid index; rows with invalid joints are counted in dropped['invalid joints']."""
    for i, gp in enumerate(grid):
        g = to_user(inp, seq[i], int(type_idx[i]), joints[i], gp.affine)
        if g.error is not None:
            dropped["invalid joints"] += 1
        else:
            by_type.setdefault(g.mech_type, []).append((offset + i, g.joints))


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


def _score_rows(kept, grid, labels, target, invariant: bool, alpha: float, steps: int,
                dropped) -> tuple[list[dict], list | None]:
    """(The scored candidates' fields (`Pool.build`'s parts), in row-id order (labels: the
    generators' names, member m owning row ids m * len(grid) ...); in invariant mode each
    part's (start shift, reversed) of its DTW (`dtw_align_batch`, the same values as
    `dtw_batch`'s), which the alignment starts from, else None)."""
    order = sorted(kept)
    trajs = [kept[i][2] for i in order]
    shift = rev = None
    if order:
        closed = np.array([kept[i][4] for i in order])
        if invariant:
            d, shift, rev = dtw_align_batch(target, trajs, closed=closed)
        else:
            d = dtw_batch(target, trajs, closed=closed)
        sm = smoothness_batch(trajs, alpha)
        cv, jh = sm.cv_s, sm.j_hat
    else:
        d = cv = jh = np.zeros(0)
    parts, orders = [], []
    for n, i in enumerate(order):
        if not (math.isfinite(d[n]) and math.isfinite(cv[n]) and math.isfinite(jh[n])):
            dropped["non-finite score"] += 1
            continue
        t, j, traj, poses, cl = kept[i]
        sm_, sp_, ta_ = extra_metrics(traj, poses, t, steps)
        gp = grid[i % len(grid)]
        parts.append({"id": i, "strategy": gp.strategy, "params": gp.params,
                      "mechanism": Mechanism(t, j), "trajectory": read_only(traj), "closed": cl,
                      "dtw": float(d[n]), "cv_s": float(cv[n]), "j_hat": float(jh[n]),
                      "speed_metric": sm_, "sparc": sp_, "transmission_angle": ta_,
                      "generator": labels[i // len(grid)], "dtw_raw": float(d[n])})
        orders.append(None if shift is None else (int(shift[n]), bool(rev[n])))
    return parts, (orders if invariant else None)
