"""Numba kernels that move a mechanism through its input motion.

One generic kernel runs every type from its compiled plan (`engine.kinematics.topologies.Plan`). All
positions are float64 in the mechanism's own units; angles in radians. The conventions are
those of `shared/reference/README.md`:

- the crank (joint 1, and any joint on the crank link) turns about joint 0 by 2 pi / steps
  counter-clockwise per step; step 0 is the initial pose;
- a dyad joint is the circle-circle intersection nearest the linear extrapolation of its last
  two positions (the last position alone at the first step of a run);
- a joint on a link with two joints already known is placed rigidly (never mirrored);
- a block of joints with no dyad order is solved by Newton's method on its link lengths,
  started from the extrapolated positions;
- the RRRP slider pin is the point of its line, at its distance from joint 1, nearest the
  extrapolation; it locks when its unsigned distance from joint 2 leaves RRRP_MIN .. RRRP_MAX
  times |joint 3 - joint 2| (it may pass joint 2 and go on along the line); the RRPR coupler
  locks when it has slid more than RRPR_TRAVEL |joint 3 - joint 2| through its block either way;
- when the crank cannot turn further, the run stops; the crank then runs the other way from
  the initial pose until it locks again (at most `steps` poses in all), and the poses are
  ordered by crank angle.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from engine.kinematics.lanes import (
    NEWTON_ITERS,
    RRPR_TRAVEL,
    RRRP_MAX,
    RRRP_MIN,
    finish_block,
    mechanism_scale,
    op_params,
    triangle_signs,
)
from engine.kinematics.topologies import OP_BLOCK, OP_CRANK, OP_DYAD, OP_RIGID, OP_SLIDE, OP_SLOT


@njit(cache=True, nogil=True, error_model="numpy")
def _solve_block(pos, guess, block_joints, block_pairs, blen, scale, slot, J, r):
    """Newton on the block's link lengths from `guess`; writes `pos`. Returns success.

    slot (n_internal,) int64, J (2m, 2m), r (2m,): work arrays, overwritten.
    """
    m = block_joints.shape[0]
    nv = 2 * m
    slot[:] = -1
    for i in range(m):
        slot[block_joints[i]] = i
        pos[block_joints[i], 0] = guess[block_joints[i], 0]
        pos[block_joints[i], 1] = guess[block_joints[i], 1]
    tol = 1e-13 * scale * scale
    for _ in range(NEWTON_ITERS):
        worst = 0.0
        for q in range(nv):
            a, b = block_pairs[q, 0], block_pairs[q, 1]
            dx, dy = pos[a, 0] - pos[b, 0], pos[a, 1] - pos[b, 1]
            r[q] = -0.5 * (dx * dx + dy * dy - blen[q] * blen[q])
            if abs(r[q]) > worst:
                worst = abs(r[q])
        if worst <= tol:
            return True
        J[:, :] = 0.0  # the Jacobian only when another step is needed
        size = 0.0  # sum of |coordinate differences| (NaN stays NaN): the skips need finite values
        for q in range(nv):
            a, b = block_pairs[q, 0], block_pairs[q, 1]
            dx, dy = pos[a, 0] - pos[b, 0], pos[a, 1] - pos[b, 1]
            size += abs(dx) + abs(dy)
            if slot[a] >= 0:
                J[q, 2 * slot[a]] = dx
                J[q, 2 * slot[a] + 1] = dy
            if slot[b] >= 0:
                J[q, 2 * slot[b]] = -dx
                J[q, 2 * slot[b] + 1] = -dy
        finite = size < 1e100
        # Gaussian elimination with partial pivoting (tiny system). Entries below the
        # diagonal are never read once their column is done, so neither the row swaps nor the
        # row updates touch them; a row whose entry in column c is already zero is left alone
        # (the update would subtract zeros). Both keep every value the full elimination gives.
        for c in range(nv):
            piv = c
            for rr in range(c + 1, nv):
                if abs(J[rr, c]) > abs(J[piv, c]):
                    piv = rr
            if abs(J[piv, c]) < 1e-14 * scale:
                return False
            if piv != c:
                for cc in range(c, nv):
                    J[c, cc], J[piv, cc] = J[piv, cc], J[c, cc]
                r[c], r[piv] = r[piv], r[c]
            for rr in range(c + 1, nv):
                if J[rr, c] == 0.0 and finite:
                    continue
                f = J[rr, c] / J[c, c]
                for cc in range(c + 1, nv):
                    J[rr, cc] -= f * J[c, cc]
                r[rr] -= f * r[c]
        for c in range(nv - 1, -1, -1):
            acc = r[c]
            for cc in range(c + 1, nv):
                acc -= J[c, cc] * r[cc]
            r[c] = acc / J[c, c]
        for i in range(m):
            j = block_joints[i]
            pos[j, 0] += r[2 * i]
            pos[j, 1] += r[2 * i + 1]
    return False


@njit(cache=True, nogil=True, error_model="numpy")
def _guess(p1, p2, g, j, k, lane):
    """Linear extrapolation of joint j's coordinate k from the last two poses (g = 1.0), or
    the last pose alone (g = 0.0)."""
    return p1[j, k, lane] + g * (p1[j, k, lane] - p2[j, k, lane])


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _slide(params, i, t, a, pos, p1, p2, g, ok):
    """OP_SLIDE of `_lane_step`: the RRRP slider pin t on the line through joint a, every lane."""
    L = ok.shape[0]
    for l in range(L):
        # slider pin: on the line through joint a along u, at distance r from joint 1
        rad, ux, uy = params[i, 0, l], params[i, 1, l], params[i, 2, l]
        wx, wy = pos[1, 0, l] - pos[a, 0, l], pos[1, 1, l] - pos[a, 1, l]
        proj = wx * ux + wy * uy
        perp = ux * wy - uy * wx
        h2 = rad * rad - perp * perp
        h = np.sqrt(h2 if h2 > 0.0 else 0.0)
        gx, gy = _guess(p1, p2, g, t, 0, l), _guess(p1, p2, g, t, 1, l)
        f1, f2 = proj - h, proj + h
        x1, y1 = pos[a, 0, l] + f1 * ux, pos[a, 1, l] + f1 * uy
        x2, y2 = pos[a, 0, l] + f2 * ux, pos[a, 1, l] + f2 * uy
        first = (x1 - gx) ** 2 + (y1 - gy) ** 2 <= (x2 - gx) ** 2 + (y2 - gy) ** 2
        pos[t, 0, l] = x1 if first else x2
        pos[t, 1, l] = y1 if first else y2
    for l in range(L):  # the circle meets the line, and the slider stays in its slot:
        # its distance from joint a is unsigned (it may pass joint a and go on)
        rad, ux, uy, el = params[i, 0, l], params[i, 1, l], params[i, 2, l], params[i, 3, l]
        wx, wy = pos[1, 0, l] - pos[a, 0, l], pos[1, 1, l] - pos[a, 1, l]
        perp = ux * wy - uy * wx
        along = (pos[t, 0, l] - pos[a, 0, l]) * ux + (pos[t, 1, l] - pos[a, 1, l]) * uy
        dist = abs(along) / el
        ok[l] = ok[l] & (rad * rad >= perp * perp) & (dist >= RRRP_MIN) & (dist <= RRRP_MAX)


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _slot(params, i, t, a, b, pos, p1, p2, g, ok):
    """OP_SLOT of `_lane_step`: the RRPR slot through ground joint a and its block, every lane."""
    L = ok.shape[0]
    for l in range(L):
        h, el = params[i, 0, l], params[i, 2, l]
        qx, qy = params[i, 3, l], params[i, 4, l]
        dx, dy = pos[a, 0, l] - pos[1, 0, l], pos[a, 1, l] - pos[1, 1, l]
        d = np.sqrt(dx * dx + dy * dy)
        # slot direction u with cross(u, d) = h: d/|d| turned by -beta, sin(beta) = h/d
        sb = h / d
        cb = np.sqrt(1.0 - sb * sb if sb * sb < 1.0 else 0.0)
        ex, ey = dx / d, dy / d
        gx, gy = _guess(p1, p2, g, t, 0, l), _guess(p1, p2, g, t, 1, l)
        u1x, u1y = ex * cb + ey * sb, ey * cb - ex * sb
        u2x, u2y = -ex * cb + ey * sb, -ey * cb - ex * sb
        e1 = (pos[a, 0, l] + el * u1x - gx) ** 2 + (pos[a, 1, l] + el * u1y - gy) ** 2
        e2 = (pos[a, 0, l] + el * u2x - gx) ** 2 + (pos[a, 1, l] + el * u2y - gy) ** 2
        ux = u1x if e1 <= e2 else u2x
        uy = u1y if e1 <= e2 else u2y
        pos[t, 0, l], pos[t, 1, l] = pos[a, 0, l] + el * ux, pos[a, 1, l] + el * uy
        pos[b, 0, l] = pos[1, 0, l] + qx * ux - qy * uy
        pos[b, 1, l] = pos[1, 1, l] + qx * uy + qy * ux
    for l in range(L):  # the slot reaches ground joint a, within the block's travel
        h, s0, el = params[i, 0, l], params[i, 1, l], params[i, 2, l]
        dx, dy = pos[a, 0, l] - pos[1, 0, l], pos[a, 1, l] - pos[1, 1, l]
        ux, uy = (pos[t, 0, l] - pos[a, 0, l]) / el, (pos[t, 1, l] - pos[a, 1, l]) / el
        slide = dx * ux + dy * uy
        d2 = dx * dx + dy * dy
        ok[l] = ok[l] & (d2 > 0.0) & (h * h <= d2) & (abs(slide - s0) <= RRPR_TRAVEL * el)


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _block(block_joints, block_pairs, blen, scale, pos, p1, p2, g, ok):
    """OP_BLOCK of `_lane_step`: the joints of a rigid loop solved together (`_solve_block`),
    lane by lane."""
    L = ok.shape[0]
    n_int = pos.shape[0]
    lp = np.empty((n_int, 2))
    lg = np.empty((n_int, 2))
    nv = 2 * block_joints.shape[0]
    slot = np.empty(n_int, np.int64)
    J = np.empty((nv, nv))
    r = np.empty(nv)
    for l in range(L):
        if not ok[l]:
            continue
        for j in range(n_int):
            for k in range(2):
                lp[j, k] = pos[j, k, l]
                lg[j, k] = _guess(p1, p2, g, j, k, l)
        ok[l] = _solve_block(lp, lg, block_joints, block_pairs, blen[:, l], scale[l],
                             slot, J, r)
        for j in range(block_joints.shape[0]):
            jj = block_joints[j]
            pos[jj, 0, l], pos[jj, 1, l] = lp[jj, 0], lp[jj, 1]


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _lane_step(ops, params, block_joints, block_pairs, blen, triangles, tri_sign, scale,
               pos, p1, p2, have2, c, s, ok):
    """Place every joint of L mechanisms (lanes) at crank rotation (c, s) = (cos, sin).

    pos, p1, p2: (n_internal, 2, L) this pose (ground joints already set) and the last two.
    params: (n_ops, 6, L); blen: (k, L); tri_sign: (t, L); scale: (L,).
    ok: (L,) bool, cleared for every lane that cannot reach this crank angle (it locks).
    """
    L = ok.shape[0]
    g = 1.0 if have2 else 0.0
    for i in range(ops.shape[0]):
        op, t, a, b = ops[i, 0], ops[i, 1], ops[i, 2], ops[i, 3]
        if op == OP_CRANK:
            for l in range(L):
                rx, ry = params[i, 0, l], params[i, 1, l]
                pos[t, 0, l] = pos[0, 0, l] + c * rx - s * ry
                pos[t, 1, l] = pos[0, 1, l] + s * rx + c * ry
        elif op == OP_RIGID:
            for l in range(L):
                ex, ey = pos[b, 0, l] - pos[a, 0, l], pos[b, 1, l] - pos[a, 1, l]
                inv = 1.0 / np.sqrt(ex * ex + ey * ey)
                ux, uy = ex * inv, ey * inv
                lx, ly = params[i, 0, l], params[i, 1, l]
                pos[t, 0, l] = pos[a, 0, l] + lx * ux - ly * uy
                pos[t, 1, l] = pos[a, 1, l] + lx * uy + ly * ux
        elif op == OP_DYAD:
            for l in range(L):  # positions (kept free of the lock test so it vectorizes)
                ra, rb = params[i, 0, l], params[i, 1, l]
                dx, dy = pos[b, 0, l] - pos[a, 0, l], pos[b, 1, l] - pos[a, 1, l]
                d2 = dx * dx + dy * dy
                d = np.sqrt(d2)
                along = (ra * ra - rb * rb + d2) / (2.0 * d)
                h2 = ra * ra - along * along
                h = np.sqrt(h2 if h2 > 0.0 else 0.0)
                ux, uy = dx / d, dy / d
                mx, my = pos[a, 0, l] + along * ux, pos[a, 1, l] + along * uy
                x1, y1 = mx - h * uy, my + h * ux
                x2, y2 = mx + h * uy, my - h * ux
                gx, gy = _guess(p1, p2, g, t, 0, l), _guess(p1, p2, g, t, 1, l)
                first = (x1 - gx) ** 2 + (y1 - gy) ** 2 <= (x2 - gx) ** 2 + (y2 - gy) ** 2
                pos[t, 0, l] = x1 if first else x2
                pos[t, 1, l] = y1 if first else y2
            for l in range(L):  # the circles meet: 4 d^2 ra^2 >= (ra^2 - rb^2 + d^2)^2
                ra, rb = params[i, 0, l], params[i, 1, l]
                dx, dy = pos[b, 0, l] - pos[a, 0, l], pos[b, 1, l] - pos[a, 1, l]
                d2 = dx * dx + dy * dy
                q = ra * ra - rb * rb + d2
                ok[l] = ok[l] & (4.0 * d2 * ra * ra >= q * q) & (d2 > 0.0)
        elif op == OP_SLIDE:
            _slide(params, i, t, a, pos, p1, p2, g, ok)
        elif op == OP_SLOT:
            _slot(params, i, t, a, b, pos, p1, p2, g, ok)
        elif op == OP_BLOCK:
            _block(block_joints, block_pairs, blen, scale, pos, p1, p2, g, ok)
    for q in range(triangles.shape[0]):
        i0, i1, i2 = triangles[q, 0], triangles[q, 1], triangles[q, 2]
        for l in range(L):
            area = ((pos[i1, 0, l] - pos[i0, 0, l]) * (pos[i2, 1, l] - pos[i0, 1, l])
                    - (pos[i1, 1, l] - pos[i0, 1, l]) * (pos[i2, 0, l] - pos[i0, 0, l]))
            ok[l] = ok[l] & (area * tri_sign[q, l] > 0.0)


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _lane_run(ops, params, block_joints, block_pairs, blen, triangles, tri_sign, scale, init,
              cos_t, sin_t, direction, n_max, alive, out, row0, col0, out_idx):
    """One run of L lanes from the initial pose init (n_internal, 2, L) in `direction`.

    n_max: (L,) most poses past the initial one each lane may take; alive: (L,) lanes that
    run. Pose k (k >= 1) of lane l goes to out[row0 + l, col0 + k - 1]. Returns (L,) poses
    reached.
    """
    L = alive.shape[0]
    pos = init.copy()
    p1 = init.copy()
    p2 = init.copy()
    reached = np.zeros(L, np.int64)
    run = alive.copy()
    ok = np.empty(L, np.bool_)
    top = 0
    for l in range(L):
        if run[l]:
            top = max(top, n_max[l])
    for k in range(1, top + 1):
        any_alive = False
        for l in range(L):
            run[l] = run[l] and k <= n_max[l]
            ok[l] = run[l]
            any_alive = any_alive or run[l]
        if not any_alive:
            break
        _lane_step(ops, params, block_joints, block_pairs, blen, triangles, tri_sign, scale,
                   pos, p1, p2, k > 1, cos_t[k], direction * sin_t[k], ok)
        for l in range(L):
            if run[l]:
                if ok[l]:
                    reached[l] = k
                    for j in range(out_idx.shape[0]):
                        out[row0 + l, col0 + k - 1, j, 0] = pos[out_idx[j], 0, l]
                        out[row0 + l, col0 + k - 1, j, 1] = pos[out_idx[j], 1, l]
                else:
                    run[l] = False
        p2, p1, pos = p1, pos, p2  # rotate the buffers (ground joints are the same in all)
    return reached


@njit(cache=True, nogil=True, error_model="numpy")
def simulate_block(ops, block_joints, block_pairs, triangles, inits, ok, start, L,
                    cos_t, sin_t, out_idx, poses, n_valid, n_back, closed):
    """Simulate mechanisms start .. start+L-1 of inits (N, n_internal, 2) into poses."""
    N, n_int = inits.shape[0], inits.shape[1]
    steps = cos_t.shape[0]
    n_ops, k_pairs, n_tri = ops.shape[0], block_pairs.shape[0], triangles.shape[0]
    init = np.zeros((n_int, 2, L))
    params = np.zeros((n_ops, 6, L))
    blen = np.zeros((k_pairs, L))
    tri_sign = np.zeros((n_tri, L))
    scale = np.ones(L)
    alive = np.zeros(L, np.bool_)
    for l in range(L):
        i = start + l
        if i >= N or not ok[i]:
            continue
        alive[l] = True
        p, bl = op_params(ops, block_pairs, inits[i])
        # element loops, not slice assignments: an array assigned to a slice compiles numba's
        # shape-mismatch message (string formatting), seconds of first-run compilation
        for q in range(n_ops):
            for c in range(6):
                params[q, c, l] = p[q, c]
        for q in range(k_pairs):
            blen[q, l] = bl[q]
        for j in range(n_int):
            init[j, 0, l], init[j, 1, l] = inits[i, j, 0], inits[i, j, 1]
        scale[l] = mechanism_scale(inits[i])
        signs = triangle_signs(triangles, inits[i])
        for q in range(n_tri):
            tri_sign[q, l] = signs[q]
    n_max = np.full(L, steps - 1, np.int64)
    bwd = np.empty((L, steps - 1, out_idx.shape[0], 2))
    nf = np.zeros(L, np.int64)
    run = alive.copy()
    for d in range(2):  # forward, then back from the initial pose: one call site (one copy)
        dest = poses if d == 0 else bwd
        reached = _lane_run(ops, params, block_joints, block_pairs, blen, triangles, tri_sign,
                            scale, init, cos_t, sin_t, 1.0 - 2.0 * d, n_max, run, dest,
                            start if d == 0 else 0, 1 - d, out_idx)
        if d == 0:
            nf = reached
            for l in range(L):
                run[l] = alive[l] and nf[l] < steps - 1
                n_max[l] = steps - 1 - nf[l]
    nb = reached
    finish_block(poses, inits, ok, out_idx, start, min(L, N - start), nf, nb, bwd, n_valid,
                 n_back, closed)


LANES = 32


@njit(cache=True, nogil=True, parallel=True, error_model="numpy")
def simulate_many(ops, block_joints, block_pairs, triangles, inits, ok, cos_t, sin_t, out_idx, poses):
    """Simulate inits (N, n_internal, 2) in parallel blocks of LANES; rows with not ok[i] skip.

    cos_t, sin_t: (steps,) cos/sin of k * 2 pi / steps. out_idx: (k,) the joints to output.
    poses: (N, steps, k, 2) output (need not be initialised: every element is written, NaN
    past n_valid[i] and for skipped rows), ordered by crank angle. Returns (n_valid, n_backward, closed)
    (N,) arrays: pose k of mechanism i has crank angle (k - n_backward[i]) * 2 pi / steps.
    """
    n = inits.shape[0]
    n_valid = np.zeros(n, np.int64)
    n_back = np.zeros(n, np.int64)
    closed = np.zeros(n, np.bool_)
    n_blocks = (n + LANES - 1) // LANES
    for blk in prange(n_blocks):
        simulate_block(ops, block_joints, block_pairs, triangles, inits, ok, blk * LANES, LANES,
                        cos_t, sin_t, out_idx, poses, n_valid, n_back, closed)
    return n_valid, n_back, closed


def simulate_serial(ops, block_joints, block_pairs, triangles, inits, ok, cos_t, sin_t, out_idx,
                    poses):
    """`simulate_many` on the calling thread: the same arguments and results bit for bit (each
    block of LANES is independent). A Python loop over the compiled `simulate_block`: nothing
    more to compile than the block kernel (each numba level above it would compile the whole
    kernel again), which is what a small batch (a candidate pool's dozens per type) wants on a
    first run; one call per LANES mechanisms costs microseconds against their milliseconds."""
    n = inits.shape[0]
    n_valid = np.zeros(n, np.int64)
    n_back = np.zeros(n, np.int64)
    closed = np.zeros(n, np.bool_)
    for blk in range((n + LANES - 1) // LANES):
        simulate_block(ops, block_joints, block_pairs, triangles, inits, ok, np.int64(blk * LANES),
                       np.int64(LANES), cos_t, sin_t, out_idx, poses, n_valid, n_back, closed)
    return n_valid, n_back, closed
