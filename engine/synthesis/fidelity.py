"""Fidelity moves on a pool: every candidate aligned to the target, the best ones refined.

Neither changes what the selection framework is: both produce better mechanisms of the same
types, and the pool is then scored, normalized and selected exactly as before (the paper's
Algorithm 1, `engine.synthesis.selection`).

- `align_parts`: the similarity transform (scale, rotation, translation) of each candidate's
  whole mechanism that best fits its coupler path to the target (`engine.synthesis.alignment`);
  a candidate keeps its generator's placement when no transform lowers its DTW. CV_s, J_hat,
  L_smooth and the transmission angle are invariant under it: only DTW changes. `dtw_raw`
  records the DTW before.
- `refine_pool`: least-squares refinement (`engine.synthesis.refinement`) of k candidates for
  the pool's own weights. The candidates are taken by the pool's current score (distinct
  mechanisms whose refinement the pool does not hold yet, `refine_order`), SCREEN = 6 per
  refined one; each of those runs one round, and the k whose score is lowest after it go on
  (`refine_top`): which start refines best is not the one that scores best before. Each
  result becomes a candidate (strategy 'refined', `parent` the id it started from) and the
  pool is selected again over all.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from engine.kinematics.mechanism import Mechanism, MechanismError
from engine.kinematics.simulation import simulate, simulate_batch
from engine.metrics.dtw import dtw_batch
from engine.metrics.smoothness import extra_metrics
from engine.synthesis.alignment import align_batch
from engine.synthesis.pool import Candidate, Pool, read_only
from engine.synthesis.refinement import Refinement, refine, refine_screened

__all__ = ["DEFAULT_REFINE", "RefinedMechanism", "add_refined", "align_parts", "refine_one",
           "refine_order", "refine_pool", "refine_top"]

DEFAULT_REFINE = 3
"""Candidates the product refines after each pool (`smoothsynth select`, the TUI)."""

SCREEN = 6
"""Candidates screened (one refinement round each) per refined one (`refine_top`); chosen on
the tuning split (`python -m engine.evaluation.tune_refine`)."""


def align_parts(parts: list[dict], target: np.ndarray, *, invariant: bool, steps: int,
                mirror: bool = False, orders: list | None = None) -> list[dict]:
    """The candidates' fields (`Pool.build`'s parts) with each mechanism aligned to the
    (n, 2) target: new mechanism, trajectory, closed and dtw; dtw_raw the DTW before.

    The aligned mechanisms are simulated again (one batch per type) and their trajectories
    and DTWs are those of the new simulation; a candidate whose new motion reaches another
    number of poses, or whose DTW would not fall, keeps its generator's placement. orders:
    each part's (start shift, reversed) of its invariant DTW when scoring found them
    (`align_batch`'s), else None."""
    if not parts:
        return []
    aligned = align_batch([p["mechanism"].mech_type for p in parts],
                          [p["mechanism"].joints for p in parts],
                          [p["trajectory"] for p in parts], [p["closed"] for p in parts], target,
                          invariant=invariant, steps=steps, mirror=mirror,
                          dtw=[p["dtw"] for p in parts], orders=orders)
    moved = [k for k, a in enumerate(aligned) if a.iterations > 0 or a.mirrored]
    motions = _simulate_moved(parts, aligned, moved, steps)
    ok = [k for k in moved if motions[k][0].shape[0] == parts[k]["trajectory"].shape[0]]
    new_dtw = dtw_batch(target, [motions[k][0] for k in ok], invariant=invariant,
                        closed=np.array([motions[k][1] for k in ok], dtype=bool)) if ok else []
    out = [{**p, "dtw_raw": float(p["dtw"])} for p in parts]
    for k, d in zip(ok, new_dtw):
        if d < parts[k]["dtw"]:
            traj, closed = motions[k]
            out[k].update(mechanism=Mechanism(parts[k]["mechanism"].mech_type, np.array(aligned[k].joints)),
                          trajectory=read_only(traj), closed=closed, dtw=float(d))
    return out


def _simulate_moved(parts, aligned, moved, steps) -> dict[int, tuple[np.ndarray, bool]]:
    """{part index: (coupler path (T, 2), closed)} of the moved mechanisms, simulated again."""
    by_type: dict[str, list[int]] = {}
    for k in moved:
        by_type.setdefault(parts[k]["mechanism"].mech_type, []).append(k)
    out = {}
    for t, rows in by_type.items():
        b = simulate_batch(t, np.stack([aligned[k].joints for k in rows]), steps, check=False)
        for n, k in enumerate(rows):
            nv = int(b.n_valid[n])
            out[k] = (b.coupler[n, :nv].copy(), bool(b.closed[n]))
    return out


def refine_order(pool: Pool) -> list[int]:
    """Indices of the pool's candidates in the order `refine_pool` takes them: by score
    (then DTW), skipping refined ones, those already refined, and repeated mechanisms."""
    refined = {c.parent for c in pool.candidates if c.parent is not None}
    seen, order = set(), []
    score = np.array([c.score for c in pool.candidates])
    for i in np.lexsort((pool.dtw, score)):
        c = pool.candidates[int(i)]
        key = (c.mech_type, np.round(c.joints, 9).tobytes())
        if c.strategy == "refined" or c.id in refined or key in seen:
            continue
        seen.add(key)
        order.append(int(i))
    return order


def _ranges(pool: Pool) -> tuple[tuple[float, float], tuple[float, float]]:
    loss = np.array([c.l_smooth for c in pool.candidates])
    return ((float(pool.dtw.min()), float(np.ptp(pool.dtw))), (float(loss.min()), float(np.ptp(loss))))


@dataclass(frozen=True, eq=False)
class RefinedMechanism:
    """A refinement of one candidate of a pool, ready to join it (`add_refined`).

    parent: the id of the candidate it started from.
    refinement: the least-squares result (joints, trajectory, closed, dtw, cv_s, j_hat, ...).
    speed_metric: mean / peak speed of its coupler path (None where undefined).
    sparc: SPARC of its speed profile (None where undefined).
    transmission_angle: minimum transmission angle in degrees (RRRR only, else None).
    """

    parent: int
    refinement: Refinement
    speed_metric: float | None
    sparc: float | None
    transmission_angle: float | None


def _settings(pool: Pool) -> dict:
    """`refine`'s settings for the pool's DTW mode, steps, weights and min-max ranges."""
    dtw_range, loss_range = _ranges(pool)
    return dict(invariant=pool.dtw_mode == "invariant", steps=pool.steps, alpha=pool.alpha,
                w_c=pool.weights.w_c, w_s=pool.weights.w_s, dtw_range=dtw_range, loss_range=loss_range)


def _joined(pool: Pool, parent: Candidate, r: Refinement) -> RefinedMechanism | None:
    """The refinement r of parent, ready to join the pool; None when it does not lower the score."""
    if not (r.improved and math.isfinite(r.dtw) and math.isfinite(r.l_smooth)):
        return None
    poses = simulate(r.mech_type, r.joints, steps=pool.steps).poses
    sm, sp, ta = extra_metrics(r.trajectory, poses, r.mech_type, pool.steps)
    return RefinedMechanism(parent.id, r, sm, sp, ta)


def refine_one(pool: Pool, index: int) -> RefinedMechanism | None:
    """Refine pool.candidates[index] for the pool's weights and ranges; None when refinement
    does not lower its score or the mechanism cannot be refined. The pool is not changed."""
    parent = pool.candidates[index]
    try:
        r = refine(parent.mech_type, parent.joints, pool.target, **_settings(pool))
    except MechanismError:
        return None
    return _joined(pool, parent, r)


def refine_top(pool: Pool, k: int = DEFAULT_REFINE, screen: int = SCREEN,
               cancelled: Callable[[], bool] | None = None,
               **options) -> Iterator[tuple[int, RefinedMechanism | None]]:
    """The refinements of the pool's k most promising candidates (module doc), for the pool's
    weights and ranges: yields (candidate index, RefinedMechanism or None) as each finishes.
    The first `screen` k candidates of `refine_order` each run one round; the k lowest
    scores after it go on (`engine.synthesis.refinement.refine_screened`). The pool is not
    changed; cancelled() is asked before each refinement and ends the work. options:
    `refine_screened`'s max_rounds, max_nfev, max_step_ratio and free_ends."""
    if isinstance(k, bool) or int(k) != k or k < 0:
        raise ValueError(f"refine must be an integer >= 0, got {k!r}")
    if isinstance(screen, bool) or int(screen) != screen or screen < 1:
        raise ValueError(f"screen must be an integer >= 1, got {screen!r}")
    if not len(pool) or not k:
        return
    order = refine_order(pool)[: int(screen) * int(k)]
    starts = [pool.candidates[i] for i in order]
    for pos, r in refine_screened([c.mech_type for c in starts], [c.joints for c in starts], pool.target,
                                  keep=int(k), cancelled=cancelled, **options, **_settings(pool)):
        yield order[pos], _joined(pool, starts[pos], r)


def add_refined(pool: Pool, refined: RefinedMechanism) -> tuple[Pool, Candidate]:
    """(the pool with the refined mechanism as a candidate, id `pool.next_id()`, of strategy
    'refined' with its parent's grid point and generator, selected again; the new candidate).
    ValueError when the pool holds no candidate with the refinement's parent id."""
    parent = next((c for c in pool.candidates if c.id == refined.parent), None)
    if parent is None:
        raise ValueError(f"the pool holds no candidate #{refined.parent}")
    r, cid = refined.refinement, pool.next_id()
    new = pool.extended([{
        "id": cid, "strategy": "refined", "params": parent.params,
        "mechanism": Mechanism(r.mech_type, np.array(r.joints)), "trajectory": r.trajectory,
        "closed": r.closed, "dtw": r.dtw, "cv_s": r.cv_s, "j_hat": r.j_hat,
        "speed_metric": refined.speed_metric, "sparc": refined.sparc,
        "transmission_angle": refined.transmission_angle, "generator": parent.generator,
        "dtw_raw": parent.dtw_raw, "parent": parent.id}])
    return new, next(c for c in new.candidates if c.id == cid)


def refine_pool(pool: Pool, k: int = DEFAULT_REFINE,
                on_candidate: Callable[[Pool, Candidate | None, int], object] | None = None,
                cancelled: Callable[[], bool] | None = None, screen: int = SCREEN, **options) -> Pool:
    """The pool with its k most promising candidates refined (`refine_top`), each joining it
    and the pool selected again. on_candidate(pool, new candidate or None, done) is called
    after each refinement (for progress); cancelled() is asked before each and stops the
    work (the pool so far is returned). options: `refine_top`'s."""
    for done, (_, refined) in enumerate(refine_top(pool, k, screen, cancelled, **options), 1):
        new = None
        if refined is not None:
            pool, new = add_refined(pool, refined)
        if on_candidate is not None:
            on_candidate(pool, new, done)
    return pool
