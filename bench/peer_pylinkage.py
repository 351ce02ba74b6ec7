"""Peer measurement: the same RRRR four-bars simulated by pylinkage 1.3.0.

Each four-bar, joints (5, 2) in our convention (0 crank ground pivot, 1 crank pin, 2 follower
ground pivot, 3 coupler-follower pin, 4 coupler point rigid on link 1-3), becomes the pylinkage
linkage

    O1 = Ground(joint 0)                    O2 = Ground(joint 2)
    crank = Crank(O1, |1-0|, angular_velocity=2 pi / steps, initial_angle=angle(1-0))
    pin = RRRDyad(crank.output, O2, |3-1|, |3-2|, x, y = joint 3)   # branch hint: the given pose
    cp = FixedDyad(crank.output, pin, |4-1|, angle(4-1) - angle(3-1))  # rigid on link 1-3
    Linkage([O1, crank, O2, pin, cp])       # component i == our joint i

(`FixedDyad` is pylinkage's polar "fixed joint": distance and angle from anchor1, the angle
measured from the anchor1->anchor2 line, so the point is rigidly attached to link 1-3;
`PointTracker` is the same kernel, JOINT_FIXED, under a "sensor" name.)

pylinkage paths timed by `pylinkage_report` (the first three are the same kernel, within noise):

* ``kernel``: `pylinkage.solver.simulate` (public, in `solver.__all__`), the pure-numba loop
  over `step_single`, called from Python once per mechanism on arrays prebuilt by
  `pylinkage.solver.linkage_to_solver_data`. This is pylinkage's fastest public path: one
  compiled call per mechanism; pylinkage has no multi-mechanism compiled loop.
* ``ensemble``: `pylinkage.population.Ensemble(...).simulate` - the batch API; a Python loop
  over the same `simulate`, plus per-member copies.
* ``step_fast``: `Linkage.step_fast` (compiles the linkage to SolverData on first call).
* ``step``: `Linkage.step`, the object path (Python loop over components' `reload`).
* ``kernel_njit``: NOT a pylinkage API - our own njit loop calling pylinkage's `simulate`
  per mechanism, i.e. the kernel with zero Python dispatch: a lower bound for pylinkage.

Alignment: pylinkage's `simulate` turns the crank *before* recording, so its trajectory row k
is at crank angle (k + 1) * 2 pi / steps and row steps-1 is the full turn (the initial pose).
Our engine's row k is at k * 2 pi / steps (row 0 = the given pose), so
ours[:, k] == pylinkage[:, (k - 1) mod steps]: `np.roll(traj, 1, axis=1)`. The paths returned
here are already rolled into our convention.
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np
import pylinkage as pl
from pylinkage.population import Ensemble
from pylinkage.simulation import Linkage
from pylinkage.solver import linkage_to_solver_data, simulate

COUPLER = 4


def _dist(a: np.ndarray, b: np.ndarray) -> float:
    return float(math.hypot(a[0] - b[0], a[1] - b[1]))


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    """Direction of a -> b."""
    return math.atan2(b[1] - a[1], b[0] - a[0])


def build_linkage(j: np.ndarray, steps: int = 360) -> Linkage:
    """One RRRR four-bar (joints (5, 2)) as a pylinkage 1.3 Linkage; component i == joint i."""
    j = np.asarray(j, dtype=np.float64)
    o1 = pl.Ground(float(j[0, 0]), float(j[0, 1]), name="O1")
    o2 = pl.Ground(float(j[2, 0]), float(j[2, 1]), name="O2")
    crank = pl.Crank(o1, _dist(j[0], j[1]), angular_velocity=2 * math.pi / steps,
                     initial_angle=_angle(j[0], j[1]), name="crank")
    pin = pl.RRRDyad(crank.output, o2, _dist(j[1], j[3]), _dist(j[2], j[3]),
                     x=float(j[3, 0]), y=float(j[3, 1]), name="pin")
    cp = pl.FixedDyad(crank.output, pin, _dist(j[1], j[4]),
                      _angle(j[1], j[4]) - _angle(j[1], j[3]), name="coupler")
    return Linkage([o1, crank, o2, pin, cp], name="RRRR")


def _construct(joints: np.ndarray, steps: int):
    """Linkages, and the per-mechanism solver arrays stacked (structure shared by all)."""
    links = [build_linkage(j, steps) for j in joints]
    datas = [linkage_to_solver_data(lk) for lk in links]
    t = datas[0]
    pos = np.stack([d.positions for d in datas])
    cons = np.stack([d.constraints for d in datas])
    return links, t, pos, cons


def _sim_kernel(t, pos, cons, steps):
    """pylinkage.solver.simulate once per mechanism (pos is mutated: pass a copy)."""
    out = np.empty((pos.shape[0], steps, pos.shape[1], 2))
    jt, par, off, order = t.joint_types, t.parent_indices, t.constraint_offsets, t.solve_order
    for i in range(pos.shape[0]):
        out[i] = simulate(pos[i], cons[i], jt, par, off, order, steps, 1.0)
    return out


@numba.njit(cache=False)
def _njit_driver(pos, cons, jt, par, off, order, steps, out):
    for i in range(pos.shape[0]):
        out[i] = simulate(pos[i], cons[i], jt, par, off, order, steps, 1.0)


def _sim_kernel_njit(t, pos, cons, steps):
    out = np.empty((pos.shape[0], steps, pos.shape[1], 2))
    _njit_driver(pos, cons, t.joint_types, t.parent_indices, t.constraint_offsets,
                 t.solve_order, steps, out)
    return out


def _align(traj: np.ndarray) -> np.ndarray:
    """pylinkage rows (crank angle (k+1) dtheta) -> our rows (k dtheta)."""
    return np.roll(traj, 1, axis=1)


def best_chunked(fns: dict, n: int, chunk: int, repeat: int) -> tuple[dict, dict]:
    """Time several contenders fn(slice) over the same chunks of n mechanisms, interleaved.

    For every repeat and every chunk, each contender runs back to back (so all see the same
    load), and per chunk and contender the best wall time and the best process CPU time
    (`time.process_time`, all threads) are kept; they are summed over chunks. On shared, loaded
    cores this is far steadier than the minimum of whole multi-second passes.
    Returns ({name: (wall_s, cpu_s)}, {name: [first-pass result per chunk]}).
    """
    chunks = [slice(a, min(a + chunk, n)) for a in range(0, n, chunk)]
    wall = {k: np.full(len(chunks), np.inf) for k in fns}
    cpu = {k: np.full(len(chunks), np.inf) for k in fns}
    results = {k: [None] * len(chunks) for k in fns}
    for _ in range(repeat):
        for c, sl in enumerate(chunks):
            for k, fn in fns.items():
                c0, t0 = time.process_time(), time.perf_counter()
                r = fn(sl)
                t1, c1 = time.perf_counter(), time.process_time()
                wall[k][c] = min(wall[k][c], t1 - t0)
                cpu[k][c] = min(cpu[k][c], c1 - c0)
                if results[k][c] is None:
                    results[k][c] = r
    return {k: (float(wall[k].sum()), float(cpu[k].sum())) for k in fns}, results


def prepare_kernel(joints: np.ndarray, steps: int = 360):
    """Build the pylinkage linkages and their solver arrays (untimed) and warm the kernel up.

    Returns run(sl) -> (n, steps, 2) coupler paths of joints[sl] from `pylinkage.solver.simulate`
    (one call per mechanism), rolled into our alignment. Only the simulation and a copy of the
    start positions (simulate mutates them; ~0.1 us of ~100s) are inside run.
    """
    joints = np.ascontiguousarray(joints, dtype=np.float64)
    _, t, pos, cons = _construct(joints[:2], steps)
    _sim_kernel(t, pos.copy(), cons, steps)  # compile, or load numba's on-disk cache
    _, t, pos, cons = _construct(joints, steps)

    def run(sl: slice) -> np.ndarray:
        return _align(_sim_kernel(t, pos[sl].copy(), cons[sl], steps)[:, :, COUPLER])
    return run


def pylinkage_paths(joints: np.ndarray, steps: int = 360, repeat: int = 5, chunk: int = 250
                    ) -> tuple[np.ndarray, float]:
    """Coupler paths (N, steps, 2) from pylinkage's fastest public path, and its wall seconds
    per mechanism (simulation only: construction and numba compile excluded; per chunk of
    mechanisms the best of repeat, summed).

    The path is `pylinkage.solver.simulate` per mechanism on `linkage_to_solver_data` arrays;
    row k is at crank angle k * 2 pi / steps counter-clockwise from the given pose (row 0 is
    the given pose: pylinkage's trajectory rolled by one, see the module docstring).
    """
    run = prepare_kernel(joints, steps)
    n = len(joints)
    times, res = best_chunked({"kernel": run}, n, chunk, repeat)
    return np.concatenate(res["kernel"]), times["kernel"][0] / n


def pylinkage_report(joints: np.ndarray, steps: int = 360, repeat: int = 5, chunk: int = 100,
                     object_n: int = 200) -> dict:
    """Time every pylinkage path on joints (N, 5, 2) with `best_chunked` (interleaved).

    Returns {"sec": {path: (wall, cpu) s/mech}, "paths_by": {path: (n, steps, 2) coupler
    paths in our alignment}}. `Linkage.step_fast` and the object path `Linkage.step`
    (~ms per mechanism) run on the first object_n mechanisms only.
    """
    joints = np.ascontiguousarray(joints, dtype=np.float64)
    n = joints.shape[0]
    m = min(n, object_n)
    by = {}

    # warm-up: numba compile of pylinkage's kernels (cache=True, may load from disk) and ours
    lk, t, pos, cons = _construct(joints[:2], steps)
    _sim_kernel(t, pos.copy(), cons, steps)
    _sim_kernel_njit(t, pos.copy(), cons, steps)
    lk[0].step_fast(iterations=steps)
    for _ in lk[1].step(iterations=3):
        pass
    Ensemble(lk[0], np.array([lk[0].get_constraints()]), pos[:1].copy()).simulate(steps)

    links, t, pos, cons = _construct(joints, steps)
    # Ensemble: the template linkage plus user constraint vectors (crank radius, RRR d1 d2,
    # fixed distance angle) = the solver constraints without the crank's angle rate.
    dims = np.delete(cons, 1, axis=1)
    assert np.allclose(dims[0], links[0].get_constraints())
    ens = {a: Ensemble(links[0], dims[a:a + chunk], pos[a:a + chunk].copy())
           for a in range(0, n, chunk)}
    fast = {
        "construct": lambda sl: _construct(joints[sl], steps) and None,
        "kernel": lambda sl: _sim_kernel(t, pos[sl].copy(), cons[sl], steps)[:, :, COUPLER],
        "kernel_njit": lambda sl: _sim_kernel_njit(t, pos[sl].copy(), cons[sl],
                                                   steps)[:, :, COUPLER],
        "ensemble": lambda sl: ens[sl.start].simulate(steps, store=False)[:, :, COUPLER],
    }
    sec, res = best_chunked(fast, n, chunk, repeat)
    for k in ("kernel", "kernel_njit", "ensemble"):
        by[k] = _align(np.concatenate(res[k]))
    sec["kernel+construct"] = tuple(a + b for a, b in zip(sec["kernel"], sec["construct"]))

    # Linkage.step_fast on compiled linkages, and Linkage.step (the object path) on others. Both
    # sync the final positions back, and a full turn returns them to the given pose up to
    # ~1e-14, so repeats restart from it.
    comp = links[:m]
    for lk in comp:
        lk.compile()
    obj = [build_linkage(j, steps) for j in joints[:m]]

    def _object(sl):
        out = np.empty((sl.stop - sl.start, steps, 2))
        for i, lk in enumerate(obj[sl]):
            for k, p in enumerate(lk.step(iterations=steps)):
                out[i, k] = p[COUPLER]
        return out
    slow = {
        "step_fast": lambda sl: np.stack([lk.step_fast(iterations=steps)[:, COUPLER]
                                          for lk in comp[sl]]),
        "step_fast+construct": lambda sl: np.stack(
            [build_linkage(j, steps).step_fast(iterations=steps)[:, COUPLER]
             for j in joints[sl]]),
        "step": _object,
    }
    sec2, res = best_chunked(slow, m, max(1, chunk // 10), max(1, repeat // 2 + 1))
    sec.update(sec2)
    for k in slow:
        by[k] = _align(np.concatenate(res[k]))
    return {"sec": {k: (v[0] / (m if k in slow else n), v[1] / (m if k in slow else n))
                    for k, v in sec.items()}, "paths_by": by}
