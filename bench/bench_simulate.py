"""Simulator throughput: RRRR and a six-bar (Watt1T1A1) at 360 steps, against pylinkage.

Prints mechanisms per second on one core and on two (numba threads), and the ratio against
pylinkage simulating the same four-bars (its fastest path: `Linkage.step` with numba-free
pure Python, the only one it has). Run: python bench/bench_simulate.py
"""

from __future__ import annotations

import time

import numba
import numpy as np

from engine.simulation import simulate_batch

STEPS = 360


def _four_bars(n: int, seed: int = 0) -> np.ndarray:
    """Grashof crank-rockers (full turns): ground (0,0),(1,0), crank 0.3, coupler 1, rocker 0.9."""
    rng = np.random.default_rng(seed)
    j = np.zeros((n, 5, 2))
    j[:, 2] = (1.0, 0.0)
    crank = 0.25 + 0.1 * rng.random(n)
    j[:, 1, 0] = crank
    # joint 3 at distance ~1 from joint 1 and ~0.9 from joint 2
    ang = 1.2 + 0.1 * rng.random(n)
    j[:, 3] = j[:, 2] + 0.9 * np.stack([np.cos(ang), np.sin(ang)], 1)
    j[:, 4] = 0.5 * (j[:, 1] + j[:, 3]) + (0.0, 0.4)
    return j


def _six_bars(n: int, seed: int = 1) -> np.ndarray:
    from engine.topologies import get_topology
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        cand = rng.uniform(-2, 2, (4 * n, get_topology("Watt1T1A1").n_joints, 2))
        cand[:, 1] = cand[:, 0] + 0.3 * (cand[:, 1] - cand[:, 0]) / np.linalg.norm(
            cand[:, 1] - cand[:, 0], axis=1, keepdims=True)
        res = simulate_batch("Watt1T1A1", cand)
        out.extend(cand[res.closed])
    return np.array(out[:n])


def _rate(mech_type: str, joints: np.ndarray, threads: int, repeat: int = 5) -> float:
    numba.set_num_threads(threads)
    simulate_batch(mech_type, joints[:8])  # compile / warm
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = simulate_batch(mech_type, joints, check=False)
        best = min(best, time.perf_counter() - t0)
    assert res.closed.mean() > 0.9, "benchmark mechanisms should turn fully"
    return joints.shape[0] / best


def _pylinkage_rate(joints: np.ndarray) -> float:
    import pylinkage as pl
    best = np.inf
    for k in range(min(len(joints), 20)):
        j = joints[k]
        crank = pl.Crank(j[1, 0], j[1, 1], joint0=tuple(j[0]), angle=2 * np.pi / STEPS,
                         distance=float(np.hypot(*(j[1] - j[0]))))
        pin = pl.Revolute(j[3, 0], j[3, 1], joint0=crank, joint1=tuple(j[2]),
                          distance0=float(np.hypot(*(j[3] - j[1]))),
                          distance1=float(np.hypot(*(j[3] - j[2]))))
        linkage = pl.Linkage(joints=(crank, pin), order=(crank, pin))
        t0 = time.perf_counter()
        for _ in linkage.step(iterations=STEPS, dt=1):
            pass
        best = min(best, time.perf_counter() - t0)
    return 1.0 / best


def main() -> None:
    four = _four_bars(20000)
    six = _six_bars(5000)
    py = _pylinkage_rate(four)
    rows = []
    for name, mech_type, joints in (("RRRR", "RRRR", four), ("Watt1T1A1", "Watt1T1A1", six)):
        for threads in (1, 2):
            r = _rate(mech_type, joints, threads)
            rows.append((name, threads, r))
    print(f"{'type':10s} {'threads':>7s} {'mech/s':>12s} {'us/mech':>9s} {'x pylinkage':>12s}")
    for name, threads, r in rows:
        print(f"{name:10s} {threads:7d} {r:12,.0f} {1e6 / r:9.2f} {r / py:12.1f}")
    print(f"{'pylinkage':10s} {1:7d} {py:12,.0f} {1e6 / py:9.2f} {1.0:12.1f}   (RRRR, Linkage.step)")


if __name__ == "__main__":
    main()
