"""DTW throughput: engine.metrics.dtw against tslearn and dtaidistance, and invariant vs brute force.

Run: .venv/bin/python bench/bench_dtw.py   (about 20-40 s; JIT warm-up excluded from timings)

Pairs are random smooth closed curves (a few Fourier harmonics plus 1% noise). Peers get the
already normalized curves, so every column times the same DP on the same numbers; "dtw()" is
our public call including validation and normalization, "kernel" the numba DP alone.
Timings are the median of several repeats of a loop (time.perf_counter); the invariant rows
time the public call ``dtw_batch(target, cands, invariant=True)`` with default arguments on
one thread, per pair, on random pairs and on a pool of simulated four-bar coupler curves.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import importlib

D = importlib.import_module("engine.metrics.dtw")  # the module (engine.metrics.dtw is also the function)

N_PTS = 200
N_PAIRS = 64
N_BATCH = 512
INV_N, INV_M = 200, 360


def smooth_curve(rng: np.random.Generator, m: int, noise: float = 0.01) -> np.ndarray:
    """(m, 2) closed curve without a repeated end point."""
    th = np.linspace(0.0, 2.0 * np.pi, m, endpoint=False)
    c = np.zeros((m, 2))
    for h in range(1, 5):
        a = rng.normal(size=4) / h**1.5
        c[:, 0] += a[0] * np.cos(h * th) + a[1] * np.sin(h * th)
        c[:, 1] += a[2] * np.cos(h * th) + a[3] * np.sin(h * th)
    return c + noise * rng.normal(size=c.shape)


def per_call(fn, args_list, repeats: int = 5, min_time: float = 0.2) -> float:
    """Median-of-`repeats` seconds per call of fn(*args) over args_list (looped to min_time)."""
    loops = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(loops):
            for args in args_list:
                fn(*args)
        if time.perf_counter() - t0 >= min_time / repeats or loops >= 1 << 12:
            break
        loops *= 2
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(loops):
            for args in args_list:
                fn(*args)
        times.append((time.perf_counter() - t0) / (loops * len(args_list)))
    return float(np.median(times))


def coupler_pool(seed: int, count: int) -> np.ndarray:
    """(k, 360, 2) closed coupler curves of perturbed crank-rocker four-bars: a pool."""
    from engine import simulate_batch

    rng = np.random.default_rng(seed)
    base = np.array([[0, 0], [0.3, 0], [1, 0], [0.8, 0.9], [0.5, 1.2]], float)
    res = simulate_batch("RRRR", base + 0.08 * rng.normal(size=(count, 5, 2)))
    return res.coupler[res.closed & (res.n_valid == 360)]


def invariant_batch_rows(target, cands, label):
    """Per-pair seconds of the public invariant and plain batch calls, 1 thread, + peer."""
    from dtaidistance import dtw_ndim

    D.dtw_batch(target, cands[:2], invariant=True)
    t_inv = per_call(lambda: D.dtw_batch(target, cands, invariant=True), [()], 7) / len(cands)
    t_plain = per_call(lambda: D.dtw_batch(target, cands), [()], 7) / len(cands)
    t_one = per_call(lambda t, c: D.dtw(t, c, invariant=True), [(target, c) for c in cands], 7)
    peer = [D.prepare(target, c)[1:] for c in cands[:8]]
    args = [(np.c_[tx, ty], np.c_[cx, cy]) for tx, ty, cx, cy in peer]
    t_dd = per_call(dtw_ndim.distance_fast, args, repeats=3)
    print(f"  {label}: {len(cands)} pairs {INV_N} x {INV_M}, 1 thread, us/pair")
    print(f"    dtw_batch(target, cands, invariant=True) {t_inv * 1e6:9.1f}"
          f"  ({t_inv / t_plain:.1f}x plain)")
    print(f"    dtw(target, cand, invariant=True) calls  {t_one * 1e6:9.1f}")
    print(f"    dtw_batch(target, cands) (plain)         {t_plain * 1e6:9.1f}")
    print(f"    peer: dtaidistance distance_fast (plain) {t_dd * 1e6:9.1f}")


def engine_target(curve: np.ndarray) -> np.ndarray:
    """The DTW target of a curve as the pipeline builds it (B-spline, 200 points)."""
    import engine

    return engine.target_points(curve, n=INV_N)


def bruteforce_rows(rng, threads: int) -> None:
    """The invariant DTW against brute force (every shift and direction), 200 x 360 pairs."""
    numba.set_num_threads(1)
    inv_pairs = [(smooth_curve(rng, INV_N), smooth_curve(rng, INV_M)) for _ in range(4)]
    base = smooth_curve(np.random.default_rng(1), INV_M)
    inv_pairs.append((base[::2][:INV_N], 1.05 * np.roll(base, 77, axis=0)[::-1]))  # near copy
    D.dtw(*inv_pairs[0], invariant=True)
    D.dtw_invariant_bruteforce(*inv_pairs[0])
    inv_fast = [D.dtw(t, c, invariant=True) for t, c in inv_pairs]
    inv_slow = [D.dtw_invariant_bruteforce(t, c) for t, c in inv_pairs]
    diff_inv = float(np.max(np.abs(np.subtract(inv_fast, inv_slow))))
    t_inv = per_call(lambda t, c: D.dtw(t, c, invariant=True), inv_pairs, repeats=3)
    t_bf = per_call(D.dtw_invariant_bruteforce, inv_pairs, repeats=2, min_time=0.5)
    numba.set_num_threads(threads)
    inv_batch = [c for _, c in inv_pairs] * 4
    t_inv_b = per_call(
        lambda t, cs: D.dtw_batch(t, cs, invariant=True), [(inv_pairs[0][0], inv_batch)], repeats=2
    ) / len(inv_batch)

    print(f"invariant closed DTW, {INV_N} x {INV_M} (all {INV_M} shifts x 2 directions), "
          f"{len(inv_pairs)} pairs")
    print(f"  {'implementation':<36}{'ms/pair':>10}{'speedup':>12}")
    print(f"  {'ours (Maes + pruning), 1 thread':<36}{t_inv * 1e3:>10.3f}{t_bf / t_inv:>11.1f}x")
    print(f"  {f'ours dtw_batch, {threads} threads':<36}{t_inv_b * 1e3:>10.3f}"
          f"{t_bf / t_inv_b:>11.1f}x")
    print(f"  {'brute force (720 plain DPs)':<36}{t_bf * 1e3:>10.3f}{1.0:>11.1f}x")
    print(f"  max |fast - brute force| = {diff_inv:.2e}")


def main() -> None:
    t_start = time.perf_counter()
    rng = np.random.default_rng(0)
    target = smooth_curve(rng, N_PTS)
    cands = [smooth_curve(rng, N_PTS) for _ in range(N_PAIRS)]
    prepared = [D.prepare(target, c)[1:] for c in cands]  # normalized by the target
    tx, ty = prepared[0][:2]
    cxy = [p[2:] for p in prepared]
    tn = np.c_[tx, ty]
    cn = [np.c_[cx, cy] for cx, cy in cxy]
    batch = np.stack([smooth_curve(rng, N_PTS) for _ in range(N_BATCH)])

    # ---- warm-up (JIT compile or load from cache), and peers
    import tslearn.metrics as tsm
    from dtaidistance import dtw_ndim

    D.dtw(target, cands[0])
    D.dtw_batch(target, batch[:4])
    tsm.dtw(tn, cn[0])
    dtw_ndim.distance_fast(tn, cn[0])

    # ---- agreement
    ours = np.array([D.dtw(target, c) for c in cands])
    ts_vals = np.array([tsm.dtw(tn, c) for c in cn])
    dd_vals = np.array([dtw_ndim.distance_fast(tn, c) for c in cn])
    diff_ts = float(np.abs(ours - ts_vals).max())
    diff_dd = float(np.abs(ours - dd_vals).max())

    # ---- single pair, one core
    numba.set_num_threads(1)
    t_call = per_call(D.dtw, [(target, c) for c in cands])
    t_kernel = per_call(D.dtw_sq, [(tx, ty, cx, cy) for cx, cy in cxy])
    t_b1 = per_call(D.dtw_batch, [(target, batch)], repeats=3) / N_BATCH
    threads = min(2, numba.config.NUMBA_NUM_THREADS)
    numba.set_num_threads(threads)
    t_b2 = per_call(D.dtw_batch, [(target, batch)], repeats=3) / N_BATCH
    numba.set_num_threads(1)
    t_ts = per_call(tsm.dtw, [(tn, c) for c in cn[:16]], repeats=3)
    t_dd = per_call(dtw_ndim.distance_fast, [(tn, c) for c in cn], repeats=3)

    us = 1e6
    print(f"DTW benchmark  ({os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}, "
          f"numba {numba.__version__})")
    print(f"plain DTW, {N_PTS} x {N_PTS} smooth curves, {N_PAIRS} pairs")
    print(f"  {'implementation':<36}{'us/pair':>10}{'pairs/s':>12}{'vs ours':>10}")
    rows = [
        ("ours dtw() call, 1 thread", t_call),
        ("ours kernel only, 1 thread", t_kernel),
        (f"ours dtw_batch (N={N_BATCH}), 1 thread", t_b1),
        (f"ours dtw_batch (N={N_BATCH}), {threads} threads", t_b2),
        ("tslearn.metrics.dtw", t_ts),
        ("dtaidistance dtw_ndim.distance_fast", t_dd),
    ]
    for name, t in rows:
        print(f"  {name:<36}{t * us:>10.1f}{1.0 / t:>12.0f}{t / t_call:>9.2f}x")
    print(f"  max |ours - tslearn|      = {diff_ts:.2e}")
    print(f"  max |ours - dtaidistance| = {diff_dd:.2e}  (dtaidistance ndim: sqrt of summed"
          " squared distances, same definition)")
    bruteforce_rows(rng, threads)
    numba.set_num_threads(1)
    inv_target = smooth_curve(np.random.default_rng(2), INV_N)
    random_cands = np.stack([smooth_curve(rng, INV_M) for _ in range(16)])
    pool = coupler_pool(3, 40)
    pool_target = engine_target(pool[0])
    print("public invariant call (exact: every shift, both directions)")
    invariant_batch_rows(inv_target, random_cands, "random smooth pairs")
    invariant_batch_rows(pool_target, pool[1:33], "four-bar coupler pool")
    print(f"total bench time {time.perf_counter() - t_start:.1f} s")


if __name__ == "__main__":
    main()
