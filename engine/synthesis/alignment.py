"""Similarity alignment of candidate mechanisms to the target: `align`, `align_batch`.

A mechanism moved, turned and scaled as a whole (x -> s R x + t, s > 0, det R = +1) is a
mechanism of the same type whose crank still turns counter-clockwise, and its coupler path is
the same similarity of the old path, pose for pose. So a candidate's placement, orientation
and size can be fitted to the target without simulating again:

1. Order: plain mode uses the trajectory as it is; invariant mode first takes the start shift
   and direction of the invariant DTW (`engine.metrics.dtw.dtw_align_batch`) and works on the candidate
   reordered that way.
2. Iterate (in the target's normalized frame, as DTW measures): the warping path between
   target and candidate (`engine.dtw_path.path_kernel`), then the closed-form least-squares
   similarity of the path's point pairs (Umeyama with det +1; in the plane the complex
   regression t ~ z c + tau, s = |z|, rotation = arg z), each pair weighted by its
   multiplicity on the path. For a fixed path the fit minimizes the DTW cost of that path,
   and the next path can only be cheaper, so the cost never rises; stop when it falls by less
   than `tol` (relative) or after `max_iter` fits. The iteration runs from the generator's
   placement and once more from a moment-matched one (the candidate's centroid on the
   target's, its RMS radius the target's) turned by the best of `starts` (default 4) evenly
   spaced turns, the one whose first warping path is cheapest on every COARSE-th point of
   both curves; the lower final cost of the two wins. From a placement far from the target
   the first path pairs the wrong parts of the curves and the iteration stays near it (the
   tuning-split comparison is in the README, "Fidelity").
3. Keep the transform only if the DTW (`engine.dtw`, in the pool's mode) of the transformed
   trajectory is below the candidate's own: ``dtw <= dtw_raw`` always.

Mirror (``mirror=True``): the mirror image (x -> -x of every joint) is a valid mechanism of the
same type, but its crank turns counter-clockwise too, so its path is the mirrored path run the
other way at another timing: it is simulated again (`engine.simulate_batch`, one call per type
present), aligned the same way, and kept per candidate when it reaches as many poses as the
original and its aligned DTW is lower still. A mirrored result has its own CV_s and J_hat; a
non-mirrored one keeps the candidate's exactly (both are similarity invariant).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from engine.kinematics.simulation import simulate_batch
from engine.kinematics.topologies import get_topology
from engine.metrics.dtw import dtw_align_batch, dtw_batch
from engine.metrics.dtw_path import band_kernel, normalized_pair, path_kernel
from engine.runtime import run_chunks
from engine.synthesis.pool import read_only

__all__ = ["Alignment", "align", "align_batch", "fit_similarity", "similarity_kernel"]

MAX_ITER = 16
TOL = 1e-3
COARSE = 2  # the second start's turn is chosen on every COARSE-th point (a quarter of the cost)
STARTS = 4  # turns of the moment-matched placement tried (module doc, step 2)
BAND_RADIUS = 16  # columns either side of the last path that later paths are searched in


@dataclass(frozen=True, eq=False)
class Alignment:
    """One candidate after alignment.

    joints: (n, 2) float64, user units: ``s R (M joints) + translation`` with M the mirror
    x -> -x when `mirrored`, else the identity. trajectory: (T, 2) the coupler path of those
    joints (what `engine.simulate_batch` gives for them), pose order as simulated. closed: the
    crank turns fully. dtw: DTW of `trajectory` to the target (the mode asked for); dtw_raw:
    the candidate's own. scale: s > 0; rotation: radians, counter-clockwise; translation (2,)
    user units. iterations: similarity fits accepted (0: the candidate is returned as given).
    """

    joints: np.ndarray = field(repr=False)
    trajectory: np.ndarray = field(repr=False)
    closed: bool
    dtw: float
    dtw_raw: float
    scale: float
    rotation: float
    translation: np.ndarray
    mirrored: bool
    iterations: int


# ---- kernels -------------------------------------------------------------------------------

@njit(cache=True, nogil=True)
def similarity_kernel(tn, cn, path, length, out):
    """Least-squares similarity (det +1) taking candidate points onto target points.

    tn (n, 2), cn (m, 2); path (>= length, 2) int64 pairs (i, j). Minimizes
    sum_k ||tn[i_k] - (z cn[j_k] + tau)||^2 over complex z and tau; out[:] = (Re z, Im z,
    tau_x, tau_y). A degenerate set (all candidate points equal) gives the identity.
    """
    mtx = 0.0
    mty = 0.0
    mcx = 0.0
    mcy = 0.0
    for k in range(length):
        i = path[k, 0]
        j = path[k, 1]
        mtx += tn[i, 0]
        mty += tn[i, 1]
        mcx += cn[j, 0]
        mcy += cn[j, 1]
    mtx /= length
    mty /= length
    mcx /= length
    mcy /= length
    sxx = 0.0
    p = 0.0
    q = 0.0
    for k in range(length):
        i = path[k, 0]
        j = path[k, 1]
        ux = cn[j, 0] - mcx
        uy = cn[j, 1] - mcy
        vx = tn[i, 0] - mtx
        vy = tn[i, 1] - mty
        sxx += ux * ux + uy * uy
        p += ux * vx + uy * vy
        q += ux * vy - uy * vx
    if not sxx > 0.0:
        out[0] = 1.0
        out[1] = 0.0
        out[2] = 0.0
        out[3] = 0.0
        return
    a = p / sxx
    b = q / sxx
    out[0] = a
    out[1] = b
    out[2] = mtx - (a * mcx - b * mcy)
    out[3] = mty - (b * mcx + a * mcy)


@njit(cache=True, nogil=True)
def _apply(z, cn, dest):
    for j in range(cn.shape[0]):
        dest[j, 0] = z[0] * cn[j, 0] - z[1] * cn[j, 1] + z[2]
        dest[j, 1] = z[1] * cn[j, 0] + z[0] * cn[j, 1] + z[3]


@njit(cache=True, nogil=True, inline="always")
def _icp(tn, cn, diag, cost, path, spare, length, best, moved, fit, max_iter, tol, radius, out):
    """The DTW/similarity iteration from (m, 2) `cn` as placed, whose warping path (the first
    `length` rows of `path`) costs `best`: out[:] = (Re z, Im z, tau_x, tau_y, squared cost,
    fits accepted) of the fit of cn; later paths are searched within `radius` columns. diag,
    cost: `path_kernel`'s and `band_kernel`'s scratch."""
    out[0] = 1.0
    out[1] = 0.0
    out[2] = 0.0
    out[3] = 0.0
    accepted = 0
    for it in range(max_iter):
        similarity_kernel(tn, cn, path, length, fit)
        _apply(fit, cn, moved)
        if it < 2:
            sq, size = path_kernel(tn, moved, diag, spare)
        else:
            sq, size = band_kernel(tn, moved, path, length, radius, cost, spare)
        if not sq < best:
            break
        gain = (best - sq) / best
        best = sq
        path, spare, length = spare, path, size
        for q in range(4):  # a loop: an array slice assignment compiles numba's shape-error text
            out[q] = fit[q]
        accepted += 1
        if gain < tol:
            break
    out[4] = best
    out[5] = accepted


@njit(cache=True, nogil=True, inline="always")
def _start(a, r, mx, my, z0):
    """z0[:] = (Re z, Im z, tau): centroid (mx, my) to 0, RMS radius r to 1, turned by a."""
    z0[0] = np.cos(a) / r
    z0[1] = np.sin(a) / r
    z0[2] = -(z0[0] * mx - z0[1] * my)
    z0[3] = -(z0[1] * mx + z0[0] * my)


@njit(cache=True, nogil=True, inline="always")
def _align_one(tn, cn, max_iter, tol, radius, starts, out):
    """`_icp` of one ordered candidate from its own placement and from its turned,
    moment-matched one (module doc, step 2; none when `starts` is 0): out[:] as `_icp`'s for
    the lower, composed with the start's (fits + 1). Inlined into `_align_many`."""
    n = tn.shape[0]
    m = cn.shape[0]
    diag = np.empty((n + m, n + 2))  # engine.metrics.dtw_path.path_scratch
    cost = np.empty((n, m))
    path = np.empty((n + m - 1, 2), dtype=np.int64)
    spare = np.empty((n + m - 1, 2), dtype=np.int64)
    moved = np.empty((m, 2))
    fit = np.empty(4)
    best, length = path_kernel(tn, cn, diag, path)
    _icp(tn, cn, diag, cost, path, spare, length, best, moved, fit, max_iter, tol, radius, out)
    if starts < 1:
        return
    mx, my = cn[:, 0].mean(), cn[:, 1].mean()
    r = np.sqrt(((cn[:, 0] - mx) ** 2 + (cn[:, 1] - my) ** 2).mean())
    if not r > 1e-12:
        return
    placed = np.empty((m, 2))
    z0 = np.empty(4)
    step = COARSE if m >= 8 * COARSE else 1  # the turn chosen on every step-th point of both
    tc = np.ascontiguousarray(tn[::step])
    cc = np.ascontiguousarray(cn[::step])
    pc = np.empty((cc.shape[0], 2))
    coarse_path = np.empty((tc.shape[0] + cc.shape[0] - 1, 2), dtype=np.int64)
    first, turn = np.inf, 0
    for k in range(starts):
        _start(2.0 * np.pi * k / starts, r, mx, my, z0)
        _apply(z0, cc, pc)
        sq, size = path_kernel(tc, pc, diag, coarse_path)
        if sq < first:
            first, turn = sq, k
    _start(2.0 * np.pi * turn / starts, r, mx, my, z0)
    _apply(z0, cn, placed)
    first, first_len = path_kernel(tn, placed, diag, path)
    other = np.empty(6)
    _icp(tn, placed, diag, cost, path, spare, first_len, first, moved, fit, max_iter, tol, radius, other)
    if not other[4] < out[4]:
        return
    # composed: z1 (z0 c + tau0) + tau1
    out[0] = other[0] * z0[0] - other[1] * z0[1]
    out[1] = other[1] * z0[0] + other[0] * z0[1]
    out[2] = other[0] * z0[2] - other[1] * z0[3] + other[2]
    out[3] = other[1] * z0[2] + other[0] * z0[3] + other[3]
    out[4] = other[4]
    out[5] = other[5] + 1


@njit(cache=True, nogil=True)
def _align_many(tn, flat, offsets, max_iter, tol, radius, starts, out):
    """`_align_one` of the flat candidates offsets[c]:offsets[c+1] into out[c] (serial:
    `run_chunks` runs it on row ranges in threads)."""
    for c in range(out.shape[0]):
        _align_one(tn, flat[offsets[c]:offsets[c + 1]], max_iter, tol, radius, starts, out[c])


# ---- public API ----------------------------------------------------------------------------

def fit_similarity(target_points, candidate_points) -> tuple[complex, np.ndarray]:
    """The least-squares similarity with det +1 taking (k, 2) candidate points onto (k, 2)
    target points (row i onto row i): (z, tau) with z = s e^{i theta} complex, tau (2,), so
    that ``target ~ [Re(z c), Im(z c)] + tau``."""
    t = np.ascontiguousarray(target_points, dtype=np.float64)
    c = np.ascontiguousarray(candidate_points, dtype=np.float64)
    if t.shape != c.shape or t.ndim != 2 or t.shape[1] != 2 or t.shape[0] < 1:
        raise ValueError(f"point sets must both be (k, 2), got {t.shape} and {c.shape}")
    pairs = np.repeat(np.arange(t.shape[0], dtype=np.int64)[:, None], 2, axis=1)
    out = np.empty(4)
    similarity_kernel(t, c, pairs, t.shape[0], out)
    return complex(out[0], out[1]), out[2:].copy()


def _raw_and_orders(trajectories, target, invariant: bool, closed, raw=None,
                    given=None) -> tuple[np.ndarray, list[np.ndarray]]:
    """(DTW (R,) of each row as it is, (T,) pose indices of the order its fit works on (module
    doc, step 1)): the invariant DTW's start shift and direction, or the poses' own order;
    one threaded DTW call, none when `raw` (the rows' DTW) is given and, in invariant mode,
    `given` (their (shift, reversed) pairs)."""
    if not invariant:
        raw = dtw_batch(target, list(trajectories)) if raw is None else np.asarray(raw, np.float64)
        return raw, [np.arange(tr.shape[0]) for tr in trajectories]
    if raw is not None and given is not None:
        raw = np.asarray(raw, np.float64)
        shifts, reverse = [g[0] for g in given], [g[1] for g in given]
    else:
        raw, shifts, reverse = dtw_align_batch(target, list(trajectories), closed=np.array(closed))
    out = []
    for tr, shift, rev in zip(trajectories, shifts, reverse):
        idx = np.arange(tr.shape[0])
        out.append(np.roll(idx[::-1] if rev else idx, -int(shift)))
    return raw, out


def _mirrors(mech_types, joints, lengths, steps):
    """{row: (mirrored joints, its trajectory, closed)} for the rows whose mirror image
    reaches as many poses as the original; one simulate_batch call per type."""
    found = {}
    by_type: dict[str, list[int]] = {}
    for r, t in enumerate(mech_types):
        by_type.setdefault(t, []).append(r)
    for t, rows in by_type.items():
        mirrored = np.stack([joints[r] for r in rows]) * np.array([-1.0, 1.0])
        b = simulate_batch(t, mirrored, steps)
        cpl = b.coupler
        for k, r in enumerate(rows):
            nv = int(b.n_valid[k])
            traj = cpl[k, :nv]
            if nv == lengths[r] and np.isfinite(traj).all():
                found[r] = (mirrored[k], traj, bool(b.closed[k]))
    return found


def _check_inputs(mech_types, joints, trajectories, closed):
    n = len(mech_types)
    if not (len(joints) == len(trajectories) == len(closed) == n):
        raise ValueError("mech_types, joints, trajectories and closed must have one entry per candidate")
    js, ts = [], []
    for k in range(n):
        nj = get_topology(mech_types[k]).n_joints
        j = np.asarray(joints[k], dtype=np.float64)
        if j.shape != (nj, 2):
            raise ValueError(f"joints[{k}] must be ({nj}, 2) for {mech_types[k]}, got {j.shape}")
        tr = np.asarray(trajectories[k], dtype=np.float64)
        if tr.ndim != 2 or tr.shape[1] != 2 or tr.shape[0] < 2 or not np.isfinite(tr).all():
            raise ValueError(f"trajectories[{k}] must be a finite (T >= 2, 2) array, got {tr.shape}")
        js.append(j)
        ts.append(tr)
    return js, ts, [bool(c) for c in closed]


def _fit_rows(target, trajs, orders, max_iter, tol, starts):
    """(z (R,) complex, tau (R, 2), fits (R,)) user-unit similarities of candidate rows, each
    fitted on its poses in `orders`."""
    tn, _, mean, rms = normalized_pair(target, trajs[0])
    flat = np.concatenate([tr[o] for tr, o in zip(trajs, orders)])
    offsets = np.zeros(len(trajs) + 1, dtype=np.int64)
    np.cumsum([tr.shape[0] for tr in trajs], out=offsets[1:])
    out = np.empty((len(trajs), 6))
    flat_n = np.ascontiguousarray((flat - mean) / rms)
    run_chunks(lambda lo, hi: _align_many(tn, flat_n, offsets[lo:hi + 1], int(max_iter), float(tol),
                                          BAND_RADIUS, int(starts), out[lo:hi]), len(trajs), min_chunk=2)
    z = out[:, 0] + 1j * out[:, 1]
    mean_c = mean[0] + 1j * mean[1]
    tau_c = mean_c + rms * (out[:, 2] + 1j * out[:, 3]) - z * mean_c  # normalized -> user frame
    return z, np.stack([tau_c.real, tau_c.imag], axis=1), out[:, 5].astype(np.int64)


def _similar(points: np.ndarray, z: complex, tau: np.ndarray) -> np.ndarray:
    w = z * (points[:, 0] + 1j * points[:, 1])
    return np.stack([w.real + tau[0], w.imag + tau[1]], axis=1)


def align_batch(mech_types: Sequence[str], joints: Sequence[np.ndarray],
                trajectories: Sequence[np.ndarray], closed: Sequence[bool], target, *,
                invariant: bool, steps: int = 360, mirror: bool = False,
                max_iter: int = MAX_ITER, tol: float = TOL, starts: int = STARTS, dtw=None,
                orders=None) -> tuple[Alignment, ...]:
    """Align N candidates of a pool to the target (module doc): one Alignment per candidate.

    mech_types: N type names; joints: N (n_k, 2) arrays, user units; trajectories: N (T_k, 2)
    simulated coupler paths of those joints (`steps` poses per revolution); closed: N bools;
    target: (n, 2) user units. invariant: the pool's DTW mode ('invariant' -> True).
    mirror: also try each mirror image. max_iter: similarity fits per candidate at most;
    tol: relative fall of the squared DTW below which the iteration stops. starts: turns of
    the moment-matched placement tried beside the generator's (module doc, step 2; 0: none).
    dtw: N floats, each candidate's DTW to the target in this mode when the caller has it
    (scoring computed it); None computes it. orders: with `dtw` in invariant mode, each
    candidate's (start shift, reversed) of that DTW (`engine.metrics.dtw.dtw_align_batch`'s);
    None computes them.
    """
    types = list(mech_types)
    js, ts, cl = _check_inputs(types, joints, trajectories, closed)
    if not types:
        return ()
    raw, orders = _raw_and_orders(ts, target, invariant, cl, dtw, orders)
    rows = list(range(len(types)))  # candidate index of each fitted row
    fj, ft, fc, flip = list(js), list(ts), list(cl), [False] * len(types)
    if mirror:
        for r, (mj, mt, mc) in _mirrors(types, js, [t.shape[0] for t in ts], steps).items():
            rows.append(r)
            fj.append(mj)
            ft.append(mt)
            fc.append(mc)
            flip.append(True)
    if mirror and len(ft) > len(types):
        orders = orders + _raw_and_orders(ft[len(types):], target, invariant, fc[len(types):])[1]
    z, tau, fits = _fit_rows(target, ft, orders, max_iter, tol, starts)
    moved = [_similar(tr, z[k], tau[k]) for k, tr in enumerate(ft)]
    after = dtw_batch(target, moved, invariant=invariant, closed=np.array(fc))
    best = {}  # candidate -> row whose aligned DTW is lowest and below the candidate's own
    for k, r in enumerate(rows):
        floor = raw[r] if r not in best else after[best[r]]
        if after[k] < floor:
            best[r] = k
    out = []
    for r in range(len(types)):
        k = best.get(r)
        if k is None:
            out.append(Alignment(read_only(js[r]), read_only(ts[r]), cl[r], float(raw[r]), float(raw[r]),
                                 1.0, 0.0, read_only(np.zeros(2)), False, 0))
            continue
        out.append(Alignment(read_only(_similar(fj[k], z[k], tau[k])), read_only(moved[k]), fc[k],
                             float(after[k]), float(raw[r]), float(abs(z[k])),
                             float(np.angle(z[k])), read_only(tau[k]), flip[k], int(fits[k])))
    return tuple(out)


def align(mech_type: str, joints, trajectory, closed: bool, target, *, invariant: bool,
          steps: int = 360, mirror: bool = False, max_iter: int = MAX_ITER,
          tol: float = TOL, starts: int = STARTS) -> Alignment:
    """Align one candidate (joints (n, 2), its trajectory (T, 2), user units) to the (n, 2)
    target: `align_batch` of one."""
    return align_batch([mech_type], [joints], [trajectory], [closed], target, invariant=invariant,
                       steps=steps, mirror=mirror, max_iter=max_iter, tol=tol, starts=starts)[0]
