"""Simulator throughput: RRRR and six-bars (Watt1T1A1; Steph2T1A1, solved by Newton) at 360
steps, against pylinkage.

Prints microseconds per mechanism on one core and on two (numba threads), and the ratio
against pylinkage 1.3 simulating the same four-bars on its fastest path: the pure-numba
`pylinkage.solver.simulate` loop, called once per mechanism on `linkage_to_solver_data`
arrays (see bench/peer_pylinkage.py; construction and numba compile excluded, best of
repeats). The coupler paths of both are compared (max |difference|), and pylinkage's other
paths (Ensemble batch, Linkage.step_fast, the Linkage.step object path, with and without
construction) are listed for comparison. Run: python bench/bench_simulate.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numba
import numpy as np

from engine.kinematics.simulation import simulate_batch

if str(Path(__file__).resolve().parent) not in sys.path:  # for bench/peer_pylinkage.py
    sys.path.insert(0, str(Path(__file__).resolve().parent))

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


def _six_bars(n: int, mech_type: str = "Watt1T1A1", seed: int = 1) -> np.ndarray:
    """n random mechanisms of mech_type (crank 0.3, other joints in [-2, 2]^2) that turn fully."""
    from engine.kinematics.topologies import get_topology
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        cand = rng.uniform(-2, 2, (4 * n, get_topology(mech_type).n_joints, 2))
        cand[:, 1] = cand[:, 0] + 0.3 * (cand[:, 1] - cand[:, 0]) / np.linalg.norm(
            cand[:, 1] - cand[:, 0], axis=1, keepdims=True)
        res = simulate_batch(mech_type, cand)
        out.extend(cand[res.closed])
    return np.array(out[:n])


def _ours(mech_type: str, joints: np.ndarray, threads: int, coupler_only: bool = False):
    """Contender for best_chunked: simulate joints[sl] on `threads` numba threads."""
    def run(sl: slice) -> np.ndarray:
        numba.set_num_threads(threads)
        return simulate_batch(mech_type, joints[sl], STEPS, check=False,
                              coupler_only=coupler_only).closed
    return run


def main() -> None:
    from peer_pylinkage import best_chunked, prepare_kernel, pylinkage_report

    four = _four_bars(20000)
    six = _six_bars(5000)
    newton = _six_bars(1000, "Steph2T1A1")
    simulate_batch("RRRR", four[:8])  # compile / warm
    simulate_batch("Watt1T1A1", six[:8])

    # RRRR: ours on 1 and 2 threads and pylinkage's fast path, interleaved per chunk of 500
    py_run = prepare_kernel(four, STEPS)  # construction + warm-up, untimed
    t4, r4 = best_chunked({"ours1": _ours("RRRR", four, 1), "ours2": _ours("RRRR", four, 2),
                           "ours1c": _ours("RRRR", four, 1, True),
                           "pylinkage": py_run}, len(four), 500, repeat=3)
    t6, r6 = best_chunked({"ours1": _ours("Watt1T1A1", six, 1),
                           "ours2": _ours("Watt1T1A1", six, 2)}, len(six), 500, repeat=5)
    tn, rn = best_chunked({"ours1": _ours("Steph2T1A1", newton, 1),
                           "ours2": _ours("Steph2T1A1", newton, 2)}, len(newton), 500, repeat=3)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    for r in (r4, r6, rn):
        assert all(np.concatenate(r[k]).mean() > 0.9 for k in ("ours1", "ours2")), \
            "benchmark mechanisms should turn fully"

    ours = simulate_batch("RRRR", four, STEPS)
    py_paths = np.concatenate(r4["pylinkage"])
    assert ours.closed.all() and np.isfinite(py_paths).all()
    diff = float(np.abs(py_paths - ours.coupler).max())

    us = {("RRRR", k): (w / len(four) * 1e6, c / len(four) * 1e6) for k, (w, c) in t4.items()}
    us.update({("Watt1T1A1", k): (w / len(six) * 1e6, c / len(six) * 1e6)
               for k, (w, c) in t6.items()})
    us.update({("Steph2T1A1", k): (w / len(newton) * 1e6, c / len(newton) * 1e6)
               for k, (w, c) in tn.items()})
    py_w, py_c = us[("RRRR", "pylinkage")]
    print("us/mech at 360 steps: wall = per chunk best of repeats, summed; cpu = process CPU "
          "time (all threads), same rule; x pylinkage = pylinkage us / ours us")
    print(f"{'type':10s} {'threads':>7s} {'wall':>9s} {'cpu':>9s} {'x pyl wall':>11s} "
          f"{'x pyl cpu':>10s}")
    for name in ("RRRR", "Watt1T1A1", "Steph2T1A1"):
        for threads in (1, 2):
            w, c = us[(name, f"ours{threads}")]
            ratio = (f"{py_w / w:11.1f} {py_c / c:10.1f}" if name == "RRRR"
                     else f"{'':>11s} {'':>10s}")
            print(f"{name:10s} {threads:7d} {w:9.2f} {c:9.2f} {ratio}")
    w, c = us[("RRRR", "ours1c")]
    print(f"{'RRRR cplr':10s} {1:7d} {w:9.2f} {c:9.2f} {py_w / w:11.1f} {py_c / c:10.1f}   "
          "(coupler_only=True: only the coupler path is written)")
    print(f"{'pylinkage':10s} {1:7d} {py_w:9.2f} {py_c:9.2f} {1.0:11.1f} {1.0:10.1f}   "
          "(RRRR; pylinkage.solver.simulate per mechanism, numba; construction excluded)")
    print(f"max |coupler(pylinkage) - coupler(ours)|, {len(four)} RRRR x {STEPS} steps: "
          f"{diff:.3e}   (alignment: pylinkage row (k-1) mod {STEPS} == our row k)")

    sub = four[:1000]
    rep = pylinkage_report(sub, STEPS, repeat=3, chunk=100, object_n=100)
    sub_diff = max(float(np.abs(v - ours.coupler[: len(v)]).max())
                   for v in rep["paths_by"].values())
    print()
    print(f"pylinkage 1.3 paths, RRRR, first {len(sub)} (Linkage.* rows: first 100), "
          "us/mech wall, cpu:")
    labels = (("kernel", "solver.simulate per mechanism (fast path)"),
              ("kernel+construct", "  + construction"),
              ("construct", "construction (objects + linkage_to_solver_data)"),
              ("kernel_njit", "solver.simulate from our njit loop (not API; bound)"),
              ("ensemble", "population.Ensemble.simulate (batch API)"),
              ("step_fast", "Linkage.step_fast, compiled linkage"),
              ("step_fast+construct", "Linkage.step_fast, fresh linkage (+ construction)"),
              ("step", "Linkage.step (object path)"))
    for key, label in labels:
        w, c = rep["sec"][key]
        print(f"  {label:52s} {w * 1e6:10.2f} {c * 1e6:10.2f}")
    print(f"  max |coupler difference| to ours over all these paths: {sub_diff:.3e}")
    assert diff < 1e-9 and sub_diff < 1e-9


if __name__ == "__main__":
    main()
