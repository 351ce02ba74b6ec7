"""What the retrieval tests share: the size of their database and a numerical brute force of
its nearest entries up to a turn."""

from __future__ import annotations

import math

import numpy as np

from engine.synthesis.turning import SECTOR_DEG

N = 2000  # entries of the tests' database (conftest's retrieval_gen)


def brute(g, q, closed, t=-1, keep=80):
    """Entries with that closed flag (and type) sorted by distance after their best turn within
    +-SECTOR_DEG, found numerically: every entry on a grid of 721 angles, then scipy's bounded
    scalar minimizer on the `keep` best (and both ends of the sector), the distance from the explicitly turned points.
    Returns (indices, distances, turns) of those, sorted."""
    from scipy.optimize import minimize_scalar

    q = np.asarray(q, np.float64).reshape(64, 2)
    ok = (g.closed == closed) & ((g.type_idx == t) if t >= 0 else True)
    idx = np.flatnonzero(ok)
    x = g.ctrl[idx].astype(np.float64).reshape(-1, 64, 2)
    phi = math.radians(SECTOR_DEG)
    grid = np.linspace(-phi, phi, 721)
    a = np.einsum("kpd,pd->k", x, q)
    b = np.einsum("kp,p->k", x[..., 0], q[:, 1]) - np.einsum("kp,p->k", x[..., 1], q[:, 0])
    f = -(a[:, None] * np.cos(grid) + b[:, None] * np.sin(grid))  # |R x - q|^2 less constants
    near = np.argsort(f.min(1), kind="stable")[:keep]

    def dist(p, ang):
        c, s_ = math.cos(ang), math.sin(ang)
        return float(np.sqrt(((p @ np.array([[c, s_], [-s_, c]]) - q) ** 2).sum()))

    res = [minimize_scalar(lambda ang, p=x[k]: dist(p, ang), bounds=(-phi, phi), method="bounded",
                           options={"xatol": 1e-12}) for k in near]
    ends = [min((dist(x[k], e), e) for e in (-phi, phi)) for k in near]  # a clamped optimum
    d = np.array([min(r.fun, e[0]) for r, e in zip(res, ends)])
    ang = np.array([r.x if r.fun <= e[0] else e[1] for r, e in zip(res, ends)])
    order = np.lexsort((idx[near], d))
    return idx[near][order], d[order], ang[order]


def query(g, i):
    return g.ctrl[i].reshape(1, 64, 2)
