"""Random candidate mechanisms of one type, screened, simulated and post-processed into
canonical training samples: the sampler and the rejection rules of `engine.model.dataset`
(whose docstring states the distribution and the rules in words).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from functools import cache

import numpy as np
from numba import njit, prange

from engine.curves.geometry import K_CTRL
from engine.kinematics.simulation import simulate_batch
from engine.kinematics.topologies import TYPES, get_topology
from engine.model.frame import FIT_M, fit_into, fit_operators, resample_into
from engine.model.tokens import MAX_JOINTS

__all__ = ["COARSE_STEPS", "LIMIT", "MIN_VALID", "SAMPLER", "STEPS", "TypeInfo", "sample_joints",
           "screen", "simulate_candidates", "type_info"]

STEPS = 360
COARSE_STEPS = 36
MIN_VALID = 60  # poses
MIN_COARSE_VALID = 6  # poses at 10 degrees: 50 degrees of motion
MIN_RMS = 0.02  # curve rms radius / size
MIN_COARSE_RMS = 0.015
MIN_SEP = 1e-3  # joint separation / size
MAX_LINK_RATIO = 25.0
LIMIT = 3.9  # canonical coordinate bound (tokens cover [-4, 4])
COARSE_LIMIT = (3.95, 4.2)  # the pre-screen's bound for a (closed, open) coarse motion
# codes of the post-simulation kernel
_OK, _MOTION, _NONFINITE, _SMALL, _RANGE, _AMBIGUOUS = range(6)
_KERNEL_REASONS = (None, "motion", "nonfinite", "small", "range", "ambiguous")
_COARSE_REASONS = (None, "coarse_motion", "coarse_motion", "coarse_motion", "coarse_range", None)

# Per type: crank radius range (lo, hi) and the half-width of the box of a tracer coupler
# point (a coupler joint on one link only); every other joint is uniform in [-1, 1]^2. Each
# entry is the point of a grid (crank ranges (0.1, 0.3) ... (0.3, 0.8), boxes 1, 1.5, 2) with
# the lowest sampling cost per kept sample for its type.
SAMPLER: dict[str, tuple[float, float, float]] = {
    "RRRR": (0.15, 0.45, 2.0),
    "RRPR": (0.2, 0.5, 1.5),
    "RRRP": (0.1, 0.3, 1.0),
    "Steph1T1": (0.1, 0.3, 1.5),
    "Steph1T2": (0.2, 0.5, 1.5),
    "Steph1T3": (0.2, 0.5, 1.5),
    "Steph2T1A1": (0.3, 0.8, 1.0),
    "Steph2T1A2": (0.1, 0.3, 2.0),
    "Steph2T2A1": (0.25, 0.6, 1.0),
    "Steph2T2A2": (0.15, 0.45, 1.0),
    "Steph3T1A1": (0.1, 0.3, 1.0),
    "Steph3T1A2": (0.15, 0.45, 1.0),
    "Steph3T2A1": (0.15, 0.45, 1.5),
    "Steph3T2A2": (0.15, 0.45, 2.0),
    "Watt1T1A1": (0.15, 0.45, 1.5),
    "Watt1T1A2": (0.1, 0.3, 2.0),
    "Watt1T2A1": (0.15, 0.45, 2.0),
    "Watt1T2A2": (0.1, 0.3, 1.5),
    "Watt1T3A1": (0.2, 0.5, 1.0),
    "Watt1T3A2": (0.1, 0.3, 1.0),
    "Watt2T1A1": (0.15, 0.45, 1.5),
    "Watt2T1A2": (0.2, 0.5, 1.5),
    "Watt2T2A1": (0.15, 0.45, 2.0),
    "Watt2T2A2": (0.1, 0.3, 1.5),
}


# --- per-type constants -------------------------------------------------------------------

@dataclass(frozen=True)
class TypeInfo:
    """A type's joint layout as the sampler and the screen need it.

    n: int, number of joints
    coupler: int, index of the coupler (tracer) joint
    crank_joints: (c,) int64, joints turning with the crank, joint 0 excluded
    other_joints: (n - 1 - c,) int64, the remaining joints other than joint 0
    tracer: bool, the coupler joint is on one link only (its placement moves no link)
    link_pairs: (k, 2) int64, joint pairs on one link (ground included)
    all_pairs: (n (n - 1) / 2, 2) int64, every joint pair
    """

    n: int
    coupler: int
    crank_joints: np.ndarray
    other_joints: np.ndarray
    tracer: bool
    link_pairs: np.ndarray
    all_pairs: np.ndarray


@cache
def type_info(t: int) -> TypeInfo:
    topo = get_topology(TYPES[t])
    n = topo.n_joints
    crank = next(link for link in topo.links if 0 in link and 1 in link)
    crank_joints = np.array([j for j in crank if 0 < j < n], np.int64)
    other = np.array([j for j in range(1, n) if j not in crank_joints], np.int64)
    pairs = set()
    for link in (*topo.links, topo.ground):
        given = sorted(j for j in link if j < n)
        pairs |= set(itertools.combinations(given, 2))
    tracer = sum(topo.coupler in link for link in topo.links) == 1
    return TypeInfo(n, topo.coupler, crank_joints, other, tracer, np.array(sorted(pairs), np.int64),
                     np.array(list(itertools.combinations(range(n), 2)), np.int64))


def sample_joints(rng: np.random.Generator, t: int, m: int, params=None) -> np.ndarray:
    """m candidate mechanisms of type index t: (m, n, 2) float64 (module docstring); params
    (crank lo, crank hi, tracer box) default to SAMPLER's."""
    info = type_info(t)
    lo, hi, box = SAMPLER[TYPES[t]] if params is None else params
    joints = np.zeros((m, info.n, 2))
    joints[:, info.other_joints] = rng.uniform(-1.0, 1.0, (m, len(info.other_joints), 2))
    if info.tracer and box != 1.0:
        joints[:, info.coupler] *= box
    k = len(info.crank_joints)
    radius = rng.uniform(lo, hi, (m, k))
    angle = rng.uniform(0.0, 2.0 * np.pi, (m, k))
    joints[:, info.crank_joints, 0] = radius * np.cos(angle)
    joints[:, info.crank_joints, 1] = radius * np.sin(angle)
    return joints


def screen(t: int, joints: np.ndarray) -> np.ndarray:
    """(m,) int codes before simulating: 0 ok, 1 coincident joints, 2 extreme link ratio."""
    info = type_info(t)
    size = np.max(np.hypot(*(joints - joints[:, :1]).transpose(2, 0, 1)), axis=1)
    a, b = info.all_pairs.T
    sep = np.hypot(*(joints[:, a] - joints[:, b]).transpose(2, 0, 1))  # (m, pairs)
    ia = np.searchsorted(  # link pairs' columns in all_pairs
        a * info.n + b, info.link_pairs[:, 0] * info.n + info.link_pairs[:, 1])
    links = sep[:, ia]
    code = np.zeros(len(joints), np.int64)
    code[links.max(axis=1) > MAX_LINK_RATIO * links.min(axis=1)] = 2
    code[sep.min(axis=1) < MIN_SEP * size] = 1
    return code


# --- the post-simulation kernel -----------------------------------------------------------

@njit(cache=True, nogil=True)
def _is_closed(c, nv):
    """`engine.curves.geometry.is_closed` of c[:nv] (finite, nv >= 2); the median segment is only
    computed when the first and last segments do not decide."""
    seg = np.empty(nv - 1)
    length = 0.0
    first = -1.0
    last = -1.0
    n_moving = 0
    for i in range(nv - 1):
        dx, dy = c[i + 1, 0] - c[i, 0], c[i + 1, 1] - c[i, 1]
        seg[i] = math.sqrt(dx * dx + dy * dy)
        length += seg[i]
        if seg[i] > 0:
            n_moving += 1
            last = seg[i]
            if first < 0:
                first = seg[i]
    if not length > 0:
        return False
    dx, dy = c[nv - 1, 0] - c[0, 0], c[nv - 1, 1] - c[0, 1]
    gap = math.sqrt(dx * dx + dy * dy)
    if gap > 0.25 * length:
        return False
    if gap <= 0.02 * length or gap <= 2.0 * max(first, last):
        return True
    moving = np.empty(n_moving)
    k = 0
    for i in range(nv - 1):
        if seg[i] > 0:
            moving[k] = seg[i]
            k += 1
    return gap <= 2.0 * np.median(moving)


@njit(cache=True, nogil=True, parallel=True)
def _postprocess(poses, n_valid, closed, joints, coupler, min_valid, min_rms, limit_closed,
                 limit_open, final, ops_closed, ops_open, reason, out_joints, out_curve, out_ctrl):
    """Rejection rules and canonicalization of m simulated mechanisms.

    poses (m, T, k, 2) with the coupler path in column `coupler`, n_valid (m,), closed (m,),
    joints (m, n, 2). Writes reason (m,) codes
    (_OK ...), and for final runs that pass: out_joints (m, 8, 2) canonical joints, out_curve
    (m, T, 2) canonical curve, out_ctrl (m, 64, 2) its B-spline control points (ops_closed,
    ops_open: `fit_operators`).
    """
    m, n = joints.shape[0], joints.shape[1]
    for i in prange(m):
        nv = n_valid[i]
        if nv < min_valid:
            reason[i] = _MOTION
            continue
        fin = True
        for k in range(nv):
            x, y = poses[i, k, coupler, 0], poses[i, k, coupler, 1]
            fin = fin and np.isfinite(x) and np.isfinite(y)
        if not fin:
            reason[i] = _NONFINITE
            continue
        # the canonical frame is that of the curve resampled evenly by arc length, so that it
        # does not depend on how the curve was sampled (a user's curve is sampled arbitrarily)
        even = np.empty((FIT_M, 2))
        resample_into(poses[i, :, coupler], nv, closed[i], even)
        mx, my = even[:, 0].mean(), even[:, 1].mean()
        vv = 0.0
        for k in range(FIT_M):
            dx, dy = even[k, 0] - mx, even[k, 1] - my
            vv += dx * dx + dy * dy
        rms = math.sqrt(vv / FIT_M)
        size = 0.0
        for j in range(n):
            size = max(size, math.hypot(joints[i, j, 0] - joints[i, 0, 0],
                                        joints[i, j, 1] - joints[i, 0, 1]))
        if not rms >= min_rms * size:
            reason[i] = _SMALL
            continue
        big = 0.0
        for j in range(n):
            x, y = (joints[i, j, 0] - mx) / rms, (joints[i, j, 1] - my) / rms
            big = max(big, abs(x), abs(y))
            if final:
                out_joints[i, j, 0], out_joints[i, j, 1] = x, y
        big = max(big, abs(joints[i, 1, 0] - joints[i, 0, 0]) / rms,
                  abs(joints[i, 1, 1] - joints[i, 0, 1]) / rms)
        if not big <= (limit_closed if closed[i] else limit_open):
            reason[i] = _RANGE
            continue
        if not final:
            reason[i] = _OK
            continue
        for k in range(nv):
            out_curve[i, k, 0] = (poses[i, k, coupler, 0] - mx) / rms
            out_curve[i, k, 1] = (poses[i, k, coupler, 1] - my) / rms
        if _is_closed(out_curve[i], nv) != closed[i]:
            reason[i] = _AMBIGUOUS
            continue
        if closed[i]:
            fit_into(out_curve[i], nv, True, ops_closed, out_ctrl[i])
        else:
            fit_into(out_curve[i], nv, False, ops_open, out_ctrl[i])
        reason[i] = _OK


def simulate_candidates(rng, t: int, m: int, rejected: dict, want_curve: bool, params=None, *,
                        fused: bool = True):
    """Sample, screen, simulate and post-process m candidates of type t.

    Returns dict of arrays for the valid ones: joints (v, 8, 2), ctrl (v, 64, 2), curve
    (v, 360, 2) when asked for (all float64, canonical), closed, n_valid, start. fused: the
    type's fused kernel (True) or the generic one (False): the same results bit for bit."""
    name = TYPES[t]
    joints = sample_joints(rng, t, m, params)
    code = screen(t, joints)
    rejected["coincident"] += int(np.sum(code == 1))
    rejected["link_ratio"] += int(np.sum(code == 2))
    joints = joints[code == 0]
    mm = len(joints)
    dummy = np.zeros((1, 1, 2))
    ops_c, ops_o = fit_operators(True), fit_operators(False)
    if mm:  # coarse pre-screen
        coarse = simulate_batch(name, joints, COARSE_STEPS, check=False, coupler_only=True,
                                fused=fused)
        reason = np.empty(mm, np.int64)
        _postprocess(coarse.poses, coarse.n_valid, coarse.closed, joints, 0,
                     MIN_COARSE_VALID, MIN_COARSE_RMS, *COARSE_LIMIT, False, ops_c, ops_o,
                     reason, dummy, dummy, dummy)
        for c in (_MOTION, _NONFINITE, _SMALL, _RANGE):
            rejected[_COARSE_REASONS[c]] += int(np.sum(reason == c))
        keep = reason == _OK
        fwd = coarse.n_valid - 1 - coarse.n_backward
        key = np.where(coarse.closed, -1, fwd * (COARSE_STEPS + 1) + coarse.n_backward)
        order = np.flatnonzero(keep)[np.argsort(key[keep], kind="stable")]
        joints = joints[order]
        mm = len(joints)
    out = {"joints": np.zeros((0, MAX_JOINTS, 2)), "ctrl": np.zeros((0, K_CTRL, 2)),
           "closed": np.zeros(0, bool), "n_valid": np.zeros(0, np.int64),
           "start": np.zeros(0, np.int64)}
    if want_curve:
        out["curve"] = np.zeros((0, STEPS, 2))
    if not mm:
        return out
    sim = simulate_batch(name, joints, STEPS, check=False, coupler_only=True,
                         fused=fused)  # pose column 0
    reason = np.empty(mm, np.int64)
    cj = np.full((mm, MAX_JOINTS, 2), np.nan)
    curve = np.full((mm, STEPS, 2), np.nan)
    ctrl = np.empty((mm, K_CTRL, 2))
    _postprocess(sim.poses, sim.n_valid, sim.closed, joints, 0, MIN_VALID, MIN_RMS,
                 LIMIT, LIMIT, True, ops_c, ops_o, reason, cj, curve, ctrl)
    for c in range(1, 6):
        rejected[_KERNEL_REASONS[c]] += int(np.sum(reason == c))
    ok = np.flatnonzero(reason == _OK)
    out.update(joints=cj[ok], ctrl=ctrl[ok], closed=sim.closed[ok].copy(),
               n_valid=sim.n_valid[ok].copy(), start=sim.n_backward[ok].copy())
    if want_curve:
        out["curve"] = curve[ok]
    return out
