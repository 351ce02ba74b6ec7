"""Simulator throughput: RRRR and six-bars (Watt1T1A1; Steph2T1A1, solved by Newton) at 360
steps, against pylinkage.

The timed call is the public one as a user makes it: `simulate_batch(mech_type, joints)` with
default arguments (validation on, the fused kernel chosen by batch size) over the whole batch,
once per repeat; the median of repeats is reported, with all contenders interleaved within a
repeat. Beside it, labelled, the faster internal path `check=False` (no coincidence check: the
caller guarantees valid joints) and the coupler_only option. Microseconds per mechanism on one
numba thread and on two, and the ratio against pylinkage 1.3 simulating the same four-bars on
its fastest path, timed by the same rule: the pure-numba `pylinkage.solver.simulate` loop,
called once per mechanism on `linkage_to_solver_data` arrays (bench/peer_pylinkage.py;
construction and numba compile excluded). The coupler paths of both are compared (max
|difference|), and pylinkage's other paths (Ensemble batch, Linkage.step_fast, the Linkage.step
object path, with and without construction) are listed for comparison, best of repeats per
chunk. Run: python bench/bench_simulate.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numba
import numpy as np

from engine.kinematics.mechanism import Mechanism
from engine.kinematics.simulation import simulate, simulate_batch

if str(Path(__file__).resolve().parent) not in sys.path:  # for bench/peer_pylinkage.py
    sys.path.insert(0, str(Path(__file__).resolve().parent))

from timing import median_runs  # noqa: E402

STEPS = 360
SIZES = (512, 20000)
SINGLE = 200  # mechanisms simulated one call each
REPEAT = 5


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


def _call(threads: int, fn):
    """fn() on `threads` numba threads (setting the count is outside what fn times itself)."""
    def run():
        numba.set_num_threads(threads)
        return fn()
    return run


def _keep(result):
    """What is compared after timing: coupler paths and closed flags (copies; poses freed)."""
    if isinstance(result, np.ndarray):  # pylinkage's coupler paths
        return result
    return result.coupler.copy(), result.closed.copy()


def _contenders(mech_type: str, joints: np.ndarray, coupler_only: bool = False) -> dict:
    """The public default call and the check=False path, on 1 and 2 numba threads."""
    fns = {}
    for threads in (1, 2):
        fns[f"default {threads}"] = _call(threads, lambda: simulate_batch(mech_type, joints))
        fns[f"check=False {threads}"] = _call(
            threads, lambda: simulate_batch(mech_type, joints, check=False))
    if coupler_only:
        fns["coupler_only 1"] = _call(
            1, lambda: simulate_batch(mech_type, joints, coupler_only=True))
    return fns


ROWS = (("default", "simulate_batch(type, joints): the public call, defaults"),
        ("check=False", "check=False: faster internal path, no coincidence check"),
        ("coupler_only", "coupler_only=True: only the coupler path is written"))


def _print_rows(name: str, n: int, us: dict, py: tuple[float, float] | None) -> None:
    for key, label in ROWS:
        for threads in (1, 2):
            if f"{key} {threads}" not in us:
                continue
            w, c = us[f"{key} {threads}"]
            ratio = (f"{py[0] / w:8.1f} {py[1] / c:8.1f}" if py else f"{'':>8s} {'':>8s}")
            print(f"{name:10s} {n:6d} {threads:3d} {w:8.2f} {c:8.2f} {ratio}   {label}")
    ratio = us["default 1"][0] / us["check=False 1"][0]
    print(f"{'':10s} {'':6s} {'':3s} default / check=False on 1 thread (wall): {ratio:.2f}x")


def main() -> None:
    from peer_pylinkage import prepare_kernel, pylinkage_report

    four = _four_bars(20000)
    six = _six_bars(5000)
    newton = _six_bars(1000, "Steph2T1A1")
    for name, joints in (("RRRR", four), ("Watt1T1A1", six), ("Steph2T1A1", newton)):
        simulate_batch(name, joints[:8])  # compile / load both kernels
        simulate_batch(name, joints[:300])

    print(f"us/mech at {STEPS} steps; wall, cpu = median of {REPEAT} runs of one call over the "
          "whole batch (cpu: process CPU time, all threads); x pyl = pylinkage us / ours us")
    print(f"{'type':10s} {'batch':>6s} {'thr':>3s} {'wall':>8s} {'cpu':>8s} {'x pyl w':>8s} "
          f"{'x pyl c':>8s}   call")
    paths = {}
    for n in SIZES:
        batch = four[:n]
        py_run = prepare_kernel(batch, STEPS)  # construction + warm-up, untimed
        fns = _contenders("RRRR", batch, coupler_only=True)
        fns["pylinkage"] = lambda: py_run(slice(None))
        sec, first = median_runs(fns, REPEAT, keep=_keep)
        us = {k: (w / n * 1e6, c / n * 1e6) for k, (w, c) in sec.items()}
        py = us["pylinkage"]
        _print_rows("RRRR", n, us, py)
        print(f"{'pylinkage':10s} {n:6d} {1:3d} {py[0]:8.2f} {py[1]:8.2f} {1.0:8.1f} {1.0:8.1f}"
              "   solver.simulate per mechanism (fast path, numba; construction excluded)")
        for k in ("default 1", "check=False 2"):
            assert first[k][1].all(), "benchmark four-bars should turn fully"
        paths[n] = (first["pylinkage"], first["default 1"][0])
    singles = four[:SINGLE]
    py_run = prepare_kernel(singles, STEPS)
    sec, _ = median_runs({"simulate": _call(1, lambda: [simulate("RRRR", j) for j in singles]),
                          "pylinkage": lambda: py_run(slice(None))}, REPEAT)
    (w, c), (py_w, py_c) = ((a / SINGLE * 1e6, b / SINGLE * 1e6) for a, b in sec.values())
    print(f"{'RRRR':10s} {1:6d} {1:3d} {w:8.2f} {c:8.2f} {py_w / w:8.1f} {py_c / c:8.1f}"
          f"   simulate(type, joints): one mechanism per call, {SINGLE} calls")
    for name, joints in (("RRRR", singles), ("Watt1T1A1", six[:SINGLE])):
        sec, _ = median_runs({"mech": lambda: [Mechanism(name, j) for j in joints]}, REPEAT)
        w, c = (v / SINGLE * 1e6 for v in sec["mech"])
        print(f"{name:10s} {1:6d} {1:3d} {w:8.2f} {c:8.2f} {'':>8s} {'':>8s}"
              f"   Mechanism(type, joints): one validated mechanism per call, {SINGLE} calls")
    for name, joints in (("Watt1T1A1", six), ("Steph2T1A1", newton)):
        sec, first = median_runs(_contenders(name, joints), REPEAT, keep=_keep)
        assert first["default 1"][1].mean() > 0.9, "benchmark mechanisms should turn fully"
        _print_rows(name, len(joints), {k: (w / len(joints) * 1e6, c / len(joints) * 1e6)
                                        for k, (w, c) in sec.items()}, None)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)

    py_paths, ours = paths[max(SIZES)]
    assert np.isfinite(py_paths).all()
    diff = float(np.abs(py_paths - ours).max())
    print(f"max |coupler(pylinkage) - coupler(ours)|, {len(ours)} RRRR x {STEPS} steps: "
          f"{diff:.3e}   (alignment: pylinkage row (k-1) mod {STEPS} == our row k)")

    sub = four[:1000]
    rep = pylinkage_report(sub, STEPS, repeat=3, chunk=100, object_n=100)
    sub_diff = max(float(np.abs(v - ours[: len(v)]).max())
                   for v in rep["paths_by"].values())
    print()
    print(f"pylinkage 1.3 paths, RRRR, first {len(sub)} (Linkage.* rows: first 100), "
          "us/mech wall, cpu, per chunk best of repeats, summed:")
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
