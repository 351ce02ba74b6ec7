"""The lane state the simulator kernels share: per-op parameters, triangle orientations, the
mechanism's scale, and loading, restarting and finishing a block of lanes (the generic kernel,
`engine.kinematics.kernel`, and the generated fused kernels, `engine.kinematics.generated`).

Positions are float64 in the mechanism's own units. The lock rules' constants live here:
RRRP_MIN .. RRRP_MAX (the RRRP slider's unsigned distance from joint 2, a fraction of
|joint 3 - joint 2|) and RRPR_TRAVEL (the RRPR coupler's travel through its block either way).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from engine.kinematics.topologies import OP_CRANK, OP_DYAD, OP_RIGID, OP_SLIDE, OP_SLOT

# parameter columns per op (float64 rows of 6)
NEWTON_ITERS = 40  # Newton steps of a block solve at most
RRRP_MIN, RRRP_MAX = 0.01, 0.99  # slider's unsigned distance from j2, fraction of |j3 - j2|
RRPR_TRAVEL = 0.48  # coupler travel through the block, fraction of |j3 - j2|
N_PARAMS = (2, 2, 2, 0, 4, 5)  # op_params columns each opcode uses (OP_CRANK .. OP_SLOT)
# a fused kernel's field map starts [n_fields, ALIVE, REACHED, NMAX, G0, BL0, SCALE], then per
# op its first constant's field (`engine.kinematics.codegen.field_map`)
FIELD_HEADER = 7
HEADER_BL0, HEADER_SCALE = 5, 6  # where BL0 and SCALE stand in that header


@njit(cache=True, nogil=True, error_model="numpy")
def op_params(ops, block_pairs, init):
    """Per-op constants from the initial pose `init` (n_internal, 2).

    Returns (params (n_ops, 6), block_len (k,)); lengths in mechanism units.
    """
    n_ops = ops.shape[0]
    p = np.zeros((n_ops, 6))
    for i in range(n_ops):
        op, t, a, b = ops[i, 0], ops[i, 1], ops[i, 2], ops[i, 3]
        if op == OP_CRANK:
            p[i, 0] = init[t, 0] - init[0, 0]
            p[i, 1] = init[t, 1] - init[0, 1]
        elif op == OP_DYAD:
            p[i, 0] = np.hypot(init[t, 0] - init[a, 0], init[t, 1] - init[a, 1])
            p[i, 1] = np.hypot(init[t, 0] - init[b, 0], init[t, 1] - init[b, 1])
        elif op == OP_RIGID:
            ex, ey = init[b, 0] - init[a, 0], init[b, 1] - init[a, 1]
            el = np.hypot(ex, ey)
            ux, uy = ex / el, ey / el
            rx, ry = init[t, 0] - init[a, 0], init[t, 1] - init[a, 1]
            p[i, 0] = rx * ux + ry * uy
            p[i, 1] = ux * ry - uy * rx
        elif op == OP_SLIDE:
            ex, ey = init[b, 0] - init[a, 0], init[b, 1] - init[a, 1]
            el = np.hypot(ex, ey)
            p[i, 0] = np.hypot(init[t, 0] - init[1, 0], init[t, 1] - init[1, 1])
            p[i, 1] = ex / el
            p[i, 2] = ey / el
            p[i, 3] = el
        elif op == OP_SLOT:
            # slot through ground joint a (=2) along u0 = (j3 - j2)/L; coupler carries j1, j4
            ex, ey = init[t, 0] - init[a, 0], init[t, 1] - init[a, 1]
            el = np.hypot(ex, ey)
            ux, uy = ex / el, ey / el
            dx, dy = init[a, 0] - init[1, 0], init[a, 1] - init[1, 1]
            p[i, 0] = ux * dy - uy * dx  # signed offset h of the slot line from joint 1
            p[i, 1] = ux * dx + uy * dy  # initial slide s0 (position of j2 along the slot)
            p[i, 2] = el
            qx, qy = init[b, 0] - init[1, 0], init[b, 1] - init[1, 1]
            p[i, 3] = qx * ux + qy * uy  # joint 4 in the slot frame at joint 1
            p[i, 4] = ux * qy - uy * qx
    k = block_pairs.shape[0]
    blen = np.zeros(k)
    for q in range(k):
        a, b = block_pairs[q, 0], block_pairs[q, 1]
        blen[q] = np.hypot(init[a, 0] - init[b, 0], init[a, 1] - init[b, 1])
    return p, blen


@njit(cache=True, nogil=True, error_model="numpy")
def triangle_signs(triangles, init):
    """(t,) sign of each ternary link's area at the initial pose init (n_internal, 2)."""
    out = np.empty(triangles.shape[0])
    for q in range(triangles.shape[0]):
        i0, i1, i2 = triangles[q, 0], triangles[q, 1], triangles[q, 2]
        out[q] = np.sign((init[i1, 0] - init[i0, 0]) * (init[i2, 1] - init[i0, 1])
                         - (init[i1, 1] - init[i0, 1]) * (init[i2, 0] - init[i0, 0]))
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def mechanism_scale(init):
    """Largest |coordinate difference| of a joint of init (n_internal, 2) from joint 0: the
    length scale of the Newton solve's tolerances."""
    sc = 0.0
    for j in range(init.shape[0]):
        sc = max(sc, abs(init[j, 0] - init[0, 0]), abs(init[j, 1] - init[0, 1]))
    return sc


@njit(cache=True, nogil=True, error_model="numpy")
def load_lanes(st, ops, block_pairs, triangles, inits, ok, start, n_lanes, nmax, fields):
    """Fill a fused kernel's state st (n_fields * L,) with mechanisms start .. start+n_lanes-1
    of inits (N, n_internal, 2) at their initial pose, lane l allowed nmax[l] steps.

    fields: the type's layout (`engine.kinematics.codegen.field_map`). Lanes with not ok[i]
    stay zero and, like lanes with no steps, do not run. Returns the largest step limit of a
    live lane.
    """
    L = st.shape[0] // fields[0]
    n_ops, n_tri = ops.shape[0], triangles.shape[0]
    p0 = FIELD_HEADER  # then per op its first constant's field, per triangle its field, ...
    st[:] = 0.0
    for l in range(n_lanes):
        i = start + l
        if not ok[i]:
            continue
        for j in range(inits.shape[1]):
            st[2 * j * L + l], st[(2 * j + 1) * L + l] = inits[i, j, 0], inits[i, j, 1]
        pr, bl = op_params(ops, block_pairs, inits[i])
        for o in range(n_ops):
            for k in range(N_PARAMS[ops[o, 0]]):
                st[(fields[p0 + o] + k) * L + l] = pr[o, k]
        ts = triangle_signs(triangles, inits[i])
        for q in range(n_tri):
            st[fields[p0 + n_ops + q] * L + l] = ts[q]
        if fields[HEADER_BL0] >= 0:  # a Newton block: its link lengths and the mechanism's size
            for q in range(bl.shape[0]):
                st[(fields[HEADER_BL0] + q) * L + l] = bl[q]
            st[fields[HEADER_SCALE] * L + l] = mechanism_scale(inits[i])
    return restart_lanes(st, inits, ok, start, n_lanes, nmax, fields)


@njit(cache=True, nogil=True, error_model="numpy")
def restart_lanes(st, inits, ok, start, n_lanes, nmax, fields):
    """Put the lanes of a loaded state st back at their initial pose for another run, lane l
    allowed nmax[l] steps (none: it does not run); the constants stay. Returns the largest
    step limit of a live lane."""
    L = st.shape[0] // fields[0]
    top = 0
    for l in range(L):
        for f in range(1, 4):  # ALIVE, REACHED, NMAX
            st[fields[f] * L + l] = 0.0
        i = start + l
        if l >= n_lanes or not ok[i] or nmax[l] <= 0:
            continue
        top = max(top, nmax[l])
        for m in range(fields[4], fields.shape[0], 2):  # the last two poses: the initial one
            t, base = fields[m], fields[m + 1]
            for c in range(2):
                st[(base + c) * L + l] = inits[i, t, c]
                st[(base + 2 + c) * L + l] = inits[i, t, c]
        st[fields[1] * L + l] = 1.0
        st[fields[3] * L + l] = nmax[l]
    return top


@njit(cache=True, nogil=True, error_model="numpy")
def finish_block(poses, inits, ok, out_idx, start, n_lanes, nf, nb, bwd, n_valid, n_back,
                 closed):
    """Assemble the output rows of mechanisms start .. start+n_lanes-1 in crank-angle order.

    On entry poses[i, 1 : nf[l] + 1] (i = start + l) holds lane l's forward run and
    bwd[l, : nb[l]] its backward run (pose 1 first; nb[l] is ignored when nf[l] reached
    the full turn). Writes the initial pose (joints out_idx (k,) of inits[i]), moves the
    forward run up by the backward count, puts the backward run reversed in front and NaN
    after the last pose, NaN throughout for rows with not ok[i]; fills n_valid, n_back and
    closed (N,) at those rows.
    """
    steps, n_out = poses.shape[1], out_idx.shape[0]
    for l in range(n_lanes):
        i = start + l
        if not ok[i]:
            poses[i, :, :, :] = np.nan
            continue
        f = nf[l]
        b = nb[l] if f < steps - 1 else 0
        for j in range(n_out):
            poses[i, 0, j, 0], poses[i, 0, j, 1] = inits[i, out_idx[j], 0], inits[i, out_idx[j], 1]
        if b > 0:
            for r in range(f, -1, -1):  # the initial pose and the forward run move up by b
                for j in range(n_out):
                    poses[i, b + r, j, 0], poses[i, b + r, j, 1] = poses[i, r, j, 0], poses[i, r, j, 1]
            for r in range(b):  # then the backward run, reversed, in front
                for j in range(n_out):
                    poses[i, r, j, 0] = bwd[l, b - 1 - r, j, 0]
                    poses[i, r, j, 1] = bwd[l, b - 1 - r, j, 1]
        n_valid[i], n_back[i], closed[i] = b + 1 + f, b, f == steps - 1
        poses[i, b + 1 + f:, :, :] = np.nan  # the caller need not pre-fill
