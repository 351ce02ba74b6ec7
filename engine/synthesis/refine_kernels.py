"""Numba kernels of a refinement round's residuals (`engine.synthesis.refinement`, step 2).

One least-squares evaluation simulates a batch of trial mechanisms and turns each coupler path
into residuals for fixed correspondences. These kernels do that second part in two passes over
the batch, with the arithmetic of the numpy expressions they replace in the same order (so
the residuals are the same to the last bit):

- `trial_paths`: each trial's path read at the state's poses (the first nv, or the state's
  crank angles clamped into the trial's range), whether it moves as the state does, and its
  speeds;
- `trial_residuals`: the path block f_path (target_n[ti] - (path[pk] - mean) / rms), then,
  when the score weighs smoothness, the CV_s block f_cv (s_t - s_bar) / (s_bar sqrt(T-1))
  and the jerk block f_jerk j_t / (s_bar sqrt(T-3)); a trial that does not move as the state
  does, or whose residuals are not finite, gets the penalty row.

s_bar, each trial's mean speed, is numpy's `mean` of `trial_paths`' speeds between the two
(numpy's pairwise summation, which the residuals' last bits depend on).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def trial_paths(coupler, n_valid, n_back, closed, fixed, state_back, min_poses, paths, speeds, ok):
    """Fill paths (B, nv, 2), speeds (B, nv - 1) (when speeds has columns) and ok (B,) bool.

    coupler: (B, steps, 2) the trials' coupler paths, NaN past n_valid; n_valid, n_back
    (B,) int64, closed (B,) bool: their simulation. fixed: the state turns fully or keeps
    its locks, so a trial must reach the state's poses as they are (n_valid == nv and
    n_back == state_back); otherwise a trial must move between locks with >= min_poses
    poses, and it is read at the state's crank angles clamped into its range.
    """
    n_rows, nv = paths.shape[0], paths.shape[1]
    with_speed = speeds.shape[1] > 0
    for b in range(n_rows):
        if fixed:
            good = n_valid[b] == nv and n_back[b] == state_back
        else:
            good = not closed[b] and n_valid[b] >= min_poses
        hi = max(n_valid[b], 1) - 1
        for k in range(nv):
            g = k
            if not fixed:
                g = min(max(k - state_back + n_back[b], 0), hi)
            x, y = coupler[b, g, 0], coupler[b, g, 1]
            paths[b, k, 0] = x
            paths[b, k, 1] = y
            if not (np.isfinite(x) and np.isfinite(y)):
                good = False
        ok[b] = good
        if with_speed and good:
            for k in range(nv - 1):
                speeds[b, k] = np.hypot(paths[b, k + 1, 0] - paths[b, k, 0],
                                        paths[b, k + 1, 1] - paths[b, k, 1])


@njit(cache=True, error_model="numpy")
def trial_residuals(paths, speeds, s_bar, ok, target_pairs, pose_ids, mean, rms, f_path, f_cv,
                    f_jerk, bad, out):
    """Fill out (B, R) with each trial's residuals (module doc); ok (B,) is cleared where
    they are not finite.

    paths (B, nv, 2), speeds (B, nv - 1) (no columns: no smoothness blocks), s_bar (B,):
    from `trial_paths`. target_pairs: (L, 2) the normalized target points of the path's
    pairs; pose_ids: (L,) int64 their poses; mean (2,), rms: the normalization; bad (R,):
    the penalty row.
    """
    n_rows, nv = paths.shape[0], paths.shape[1]
    n_pairs = pose_ids.shape[0]
    smooth = speeds.shape[1] > 0
    t_1 = nv - 1
    root_cv, root_jerk = math.sqrt(t_1), math.sqrt(t_1 - 2)
    for b in range(n_rows):
        good = ok[b]
        if good:
            for i in range(n_pairs):
                k = pose_ids[i]
                out[b, 2 * i] = f_path * (target_pairs[i, 0] - (paths[b, k, 0] - mean[0]) / rms)
                out[b, 2 * i + 1] = f_path * (target_pairs[i, 1] - (paths[b, k, 1] - mean[1]) / rms)
            if smooth:
                sb = s_bar[b]
                off = 2 * n_pairs
                for t in range(t_1):
                    out[b, off + t] = f_cv * (speeds[b, t] - sb) / (sb * root_cv)
                off += t_1
                for t in range(nv - 3):
                    for c in range(2):
                        d0 = paths[b, t + 1, c] - paths[b, t, c]
                        d1 = paths[b, t + 2, c] - paths[b, t + 1, c]
                        d2 = paths[b, t + 3, c] - paths[b, t + 2, c]
                        jerk = (d2 - d1) - (d1 - d0)
                        out[b, off + 2 * t + c] = f_jerk * jerk / (sb * root_jerk)
            for r in range(out.shape[1]):
                if not np.isfinite(out[b, r]):
                    good = False
                    break
        ok[b] = good
        if not good:
            out[b, :] = bad
