"""The generator's quality on the fixed validation set, DTW as the engine
defines it.

Figures, over the first `n_curves` validation curves:
- `valid_rate`: fraction of decoded candidates (all sampling modes) that simulate (valid
  joints, and the mechanism moves through at least 4 crank steps).
- `greedy_median_dtw`: median over curves of the greedy candidate's DTW (inf when it fails).
- `best56_median_dtw`: median over curves of the best of 56 samples (the generator's default
  sampling setting, tuned on the tuning split; no affine transform).
- `crank_hit_rate`: with crank prefixes (the paper's 7 radii x 8 angles), the fraction of
  valid mechanisms whose decoded crank vector lies within one bin of the requested one.
DTW is plain (`invariant=False`) by default, as in the paper; both are reported by `evaluate`.
"""

from __future__ import annotations

import time

import numpy as np

from engine.curves.geometry import target_points
from engine.kinematics.simulation import simulate_batch
from engine.kinematics.topologies import TYPES
from engine.metrics.dtw import dtw_batch
from engine.model import tokens
from engine.model.generator import crank_bins
from engine.synthesis.sampling import CRANK_GRID


def candidate_scores(target: np.ndarray, type_idx: np.ndarray, joints: np.ndarray, invariant: bool):
    """DTW of each decoded row (canonical joints (R, 8, 2)) to target (200, 2); inf if invalid.

    Returns (dtw (R,), valid (R,) bool, crank (R, 2) decoded crank vectors).
    """
    R = len(type_idx)
    out = np.full(R, np.inf)
    valid = np.zeros(R, bool)
    for t in np.unique(type_idx):
        rows = np.flatnonzero(type_idx == t)
        n = int(tokens.N_JOINTS[t])
        res = simulate_batch(TYPES[t], joints[rows, :n].astype(np.float64), coupler_only=True)
        moves = res.n_valid >= 4
        valid[rows] = moves
        if moves.any():
            cands = [res.coupler[k, : res.n_valid[k]] for k in np.flatnonzero(moves)]
            out[rows[moves]] = dtw_batch(target, cands, invariant=invariant,
                                         closed=res.closed[moves])
    crank = joints[:, 1] - joints[:, 0]
    return out, valid, crank


def evaluate(generator, valset: dict, n_curves: int = 100, *, seed: int = 0,
             samples: int = 56, invariant: bool = False) -> dict:
    """Quality figures of `generator` on the first n_curves validation curves (module doc)."""
    t0 = time.perf_counter()
    greedy, best, valid_all, crank_hits, crank_valid = [], [], [], 0, 0
    grid_bins = np.array([crank_bins(*gp.crank) for gp in CRANK_GRID])  # the paper's 7 x 8
    for i in range(n_curves):
        nv = int(valset["n_valid"][i])
        curve = valset["curve"][i, :nv].astype(np.float64)
        closed = bool(valset["closed"][i])
        target = target_points(curve, 200, closed)
        ctrl = valset["ctrl"][i][None].astype(np.float32)
        _, ti, jo = generator.decode(ctrl, [closed], 1, temperature=0.0)
        d, v, _ = candidate_scores(target, ti, jo, invariant)
        greedy.append(d[0])
        valid_all.append(v)
        _, ti, jo = generator.decode(ctrl, [closed], samples, seed=seed + i)
        d, v, _ = candidate_scores(target, ti, jo, invariant)
        best.append(d.min())
        valid_all.append(v)
        _, ti, jo = generator.decode(ctrl, [closed], len(grid_bins),
                                     crank_prefix=grid_bins, seed=seed + 10_000 + i)
        d, v, crank = candidate_scores(target, ti, jo, invariant)
        valid_all.append(v)
        got = tokens.to_bin(crank)
        hit = np.all(np.abs(got - grid_bins) <= 1, axis=1)
        crank_hits += int((hit & v).sum())
        crank_valid += int(v.sum())
    valid = np.concatenate(valid_all)
    return {
        "n_curves": n_curves, "dtw_mode": "invariant" if invariant else "plain",
        "sampling": getattr(generator, "sampling", None),
        "valid_rate": float(valid.mean()),
        "greedy_median_dtw": float(np.median(greedy)),
        "best56_median_dtw": float(np.median(best)),
        "crank_hit_rate": crank_hits / max(crank_valid, 1),
        "seconds": time.perf_counter() - t0,
    }
