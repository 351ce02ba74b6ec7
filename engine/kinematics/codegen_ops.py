"""Straight-line code for the fused kernels (`engine.kinematics.codegen`): one op of a solve
plan for one lane, and one Newton step of a plan's block, with the generic kernel's arithmetic
in the same order (`engine.kinematics.kernel`)."""

from __future__ import annotations

import itertools

from engine.kinematics.topologies import OP_BLOCK, OP_CRANK, OP_DYAD, OP_RIGID, OP_SLIDE, OP_SLOT

__all__ = ["block_index", "guessed_joints", "newton_lines", "op_lines"]


def op_lines(i: int, op: list[int]) -> list[str]:
    """Scalar code for op i of a plan: the generic kernel's arithmetic for one lane."""
    kind, t, a, b = op
    p = [f"p{i}_{k}" for k in range(6)]
    if kind == OP_CRANK:
        return [f"x{t} = x0 + c * {p[0]} - s * {p[1]}",
                f"y{t} = y0 + s * {p[0]} + c * {p[1]}"]
    if kind == OP_RIGID:
        return [f"ex, ey = x{b} - x{a}, y{b} - y{a}",
                "inv = 1.0 / np.sqrt(ex * ex + ey * ey)",
                "ux, uy = ex * inv, ey * inv",
                f"x{t} = x{a} + {p[0]} * ux - {p[1]} * uy",
                f"y{t} = y{a} + {p[0]} * uy + {p[1]} * ux"]
    guess = [f"gx = qx{t} + g * (qx{t} - rx{t})", f"gy = qy{t} + g * (qy{t} - ry{t})"]
    pick = ["first = (ax - gx) ** 2 + (ay - gy) ** 2 <= (bx - gx) ** 2 + (by - gy) ** 2",
            f"x{t} = ax if first else bx",
            f"y{t} = ay if first else by"]
    if kind == OP_DYAD:
        return [f"dx, dy = x{b} - x{a}, y{b} - y{a}",
                "d2 = dx * dx + dy * dy",
                "d = np.sqrt(d2)",
                f"along = ({p[0]} * {p[0]} - {p[1]} * {p[1]} + d2) / (2.0 * d)",
                f"h2 = {p[0]} * {p[0]} - along * along",
                "h = np.sqrt(h2 if h2 > 0.0 else 0.0)",
                "ux, uy = dx / d, dy / d",
                f"mx, my = x{a} + along * ux, y{a} + along * uy",
                "ax, ay = mx - h * uy, my + h * ux",
                "bx, by = mx + h * uy, my - h * ux",
                *guess, *pick,
                f"q = {p[0]} * {p[0]} - {p[1]} * {p[1]} + d2",
                f"ok = ok & (4.0 * d2 * {p[0]} * {p[0]} >= q * q) & (d2 > 0.0)"]
    if kind == OP_SLIDE:
        return [f"wx, wy = x1 - x{a}, y1 - y{a}",
                f"proj = wx * {p[1]} + wy * {p[2]}",
                f"perp = {p[1]} * wy - {p[2]} * wx",
                f"h2 = {p[0]} * {p[0]} - perp * perp",
                "h = np.sqrt(h2 if h2 > 0.0 else 0.0)",
                *guess,
                "f1, f2 = proj - h, proj + h",
                f"ax, ay = x{a} + f1 * {p[1]}, y{a} + f1 * {p[2]}",
                f"bx, by = x{a} + f2 * {p[1]}, y{a} + f2 * {p[2]}",
                *pick,
                f"along = (x{t} - x{a}) * {p[1]} + (y{t} - y{a}) * {p[2]}",
                f"dist = abs(along) / {p[3]}",
                f"ok = ok & ({p[0]} * {p[0]} >= perp * perp) & (dist >= RRRP_MIN) "
                "& (dist <= RRRP_MAX)"]
    if kind == OP_SLOT:
        return [f"dx, dy = x{a} - x1, y{a} - y1",
                "d = np.sqrt(dx * dx + dy * dy)",
                f"sb = {p[0]} / d",
                "cb = np.sqrt(1.0 - sb * sb if sb * sb < 1.0 else 0.0)",
                "ex, ey = dx / d, dy / d",
                *guess,
                "u1x, u1y = ex * cb + ey * sb, ey * cb - ex * sb",
                "u2x, u2y = -ex * cb + ey * sb, -ey * cb - ex * sb",
                f"e1 = (x{a} + {p[2]} * u1x - gx) ** 2 + (y{a} + {p[2]} * u1y - gy) ** 2",
                f"e2 = (x{a} + {p[2]} * u2x - gx) ** 2 + (y{a} + {p[2]} * u2y - gy) ** 2",
                "ux = u1x if e1 <= e2 else u2x",
                "uy = u1y if e1 <= e2 else u2y",
                f"x{t}, y{t} = x{a} + {p[2]} * ux, y{a} + {p[2]} * uy",
                f"x{b} = x1 + {p[3]} * ux - {p[4]} * uy",
                f"y{b} = y1 + {p[3]} * uy + {p[4]} * ux",
                f"ux, uy = (x{t} - x{a}) / {p[2]}, (y{t} - y{a}) / {p[2]}",
                "slide = dx * ux + dy * uy",
                "d2 = dx * dx + dy * dy",
                f"ok = ok & (d2 > 0.0) & ({p[0]} * {p[0]} <= d2) "
                f"& (abs(slide - {p[1]}) <= RRPR_TRAVEL * {p[2]})"]
    raise ValueError(f"op {kind} has no fused form")


def block_index(plan) -> int:
    """Index of the plan's Newton block op, or -1."""
    kinds = plan.ops[:, 0].tolist()
    return kinds.index(OP_BLOCK) if OP_BLOCK in kinds else -1


def guessed_joints(plan) -> list[int]:
    """Joints placed from the extrapolation of their last two poses: branch choices, and
    the Newton block's start."""
    out = {op[1] for op in plan.ops.tolist() if op[0] in (OP_DYAD, OP_SLIDE, OP_SLOT)}
    if block_index(plan) >= 0:
        out |= set(plan.block_joints.tolist())
    return sorted(out)


def newton_lines(plan, at) -> list[str]:
    """One Newton step of the block for one lane, as straight-line code (`engine.kinematics.kernel`
    `_solve_block`'s arithmetic, unrolled: the residuals, the convergence test, the Jacobian,
    Gaussian elimination with partial pivoting, whose row swaps are selects on the pivot row,
    back substitution and the update). A lane that has converged or failed (not act) keeps
    its values, so every lane gets exactly the values of a solve on its own."""
    bj = plan.block_joints.tolist()
    pairs = plan.block_pairs.tolist()
    nv = 2 * len(bj)
    slot = {j: i for i, j in enumerate(bj)}
    names = itertools.count()

    def fresh() -> str:
        return f"v{next(names)}"

    lines = [f"{v}{j} = {at(f'{v}{j}')}" for j in sorted({j for pq in pairs for j in pq})
             for v in "xy"]
    lines += [f"act = {at('ACT')} > 0.0", f"good = {at('GOOD')} > 0.0", f"sc = {at('SCALE')}",
              "w = 0.0"]
    M = [["0.0"] * nv for _ in range(nv)]  # the Jacobian's entries, as expressions
    for q, (a, b) in enumerate(pairs):
        lines += [f"dx{q}, dy{q} = x{a} - x{b}, y{a} - y{b}",
                  f"bl = {at(f'bl{q}')}",
                  f"r{q} = -0.5 * (dx{q} * dx{q} + dy{q} * dy{q} - bl * bl)",
                  f"w = _sel(abs(r{q}) > w, abs(r{q}), w)"]
        for j, sign in ((a, ""), (b, "-")):
            if j in slot:
                if sign:
                    lines.append(f"nx{q}, ny{q} = -dx{q}, -dy{q}")
                M[q][2 * slot[j]] = f"nx{q}" if sign else f"dx{q}"
                M[q][2 * slot[j] + 1] = f"ny{q}" if sign else f"dy{q}"
    lines += ["tol = 1e-13 * sc * sc",
              "good = good | (act & (w <= tol))",
              "act = act & (not (w <= tol))"]
    R = [f"r{q}" for q in range(nv)]
    for c in range(nv):
        lines += [f"piv = {c}", f"best = abs({M[c][c]})"]
        for rr in range(c + 1, nv):
            lines += [f"v = abs({M[rr][c]})", f"piv = {rr} if v > best else piv",
                      "best = _sel(v > best, v, best)"]
        lines.append("act = act & (not (best < 1e-14 * sc))")
        for rr in range(c + 1, nv):
            lines.append(f"sw = piv == {rr}")
            top, low = M[c], M[rr]
            for cc in range(c, nv):
                if top[cc] == low[cc] == "0.0":
                    continue
                a_, b_ = fresh(), fresh()
                lines += [f"{a_} = _sel(sw, {low[cc]}, {top[cc]})",
                          f"{b_} = _sel(sw, {top[cc]}, {low[cc]})"]
                top[cc], low[cc] = a_, b_
            a_, b_ = fresh(), fresh()
            lines += [f"{a_} = _sel(sw, {R[rr]}, {R[c]})", f"{b_} = _sel(sw, {R[c]}, {R[rr]})"]
            R[c], R[rr] = a_, b_
        for rr in range(c + 1, nv):
            lines.append(f"f = {M[rr][c]} / {M[c][c]}")
            for cc in range(c + 1, nv):
                v = fresh()
                lines.append(f"{v} = {M[rr][cc]} - f * {M[c][cc]}")
                M[rr][cc] = v
            v = fresh()
            lines.append(f"{v} = {R[rr]} - f * {R[c]}")
            R[rr] = v
    S = [""] * nv
    for c in range(nv - 1, -1, -1):
        acc = R[c]
        for cc in range(c + 1, nv):
            v = fresh()
            lines.append(f"{v} = {acc} - {M[c][cc]} * {S[cc]}")
            acc = v
        S[c] = fresh()
        lines.append(f"{S[c]} = {acc} / {M[c][c]}")
    for i, j in enumerate(bj):
        lines += [f"{at(f'x{j}')} = x{j} + {S[2 * i]} if act else x{j}",
                  f"{at(f'y{j}')} = y{j} + {S[2 * i + 1]} if act else y{j}"]
    lines += [f"{at('ACT')} = 1.0 if act else 0.0", f"{at('GOOD')} = 1.0 if good else 0.0"]
    return lines
