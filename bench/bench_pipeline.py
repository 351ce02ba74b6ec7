"""End-to-end pool timing: generate, simulate, score, align, select (combined, 112 grid points
per generator; dense, 224), and Pool.reweight, after a warm-up call: `engine.synthesize` with
default arguments but the strategy and generator (so the invariant DTW and alignment, no
refinement: the TUI refines after showing the pool), median of repeats, and the median of
each stage's time from `Pool.timings` (decode: the generators' decode and the rows mapped to
user units; simulate; score: DTW, smoothness, extra metrics; align: every candidate fitted
to the target; select: the pool built, normalized and selected).

Peer: none exists for this pipeline; the figure is compared with the issue's 1.0 s budget.
Run: python bench/bench_pipeline.py [GENERATOR ...]   (default: hybrid, the product's, then
model and retrieval)
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

import engine  # noqa: E402

STAGES = ("decode", "simulate", "score", "align", "select")


def _median(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main() -> None:
    print(f"{'curve':28s} {'generator':10s} {'strategy':9s} {'cands':>5s} {'pool s':>7s} "
          + " ".join(f"{name + ' ms':>11s}" for name in STAGES) + f" {'reweight ms':>11s}")
    for name in ("fourbar_crank_rocker.csv", "open_arc_mm.csv"):
        curve = engine.load_curve(ROOT / "sample_curves" / name)
        for gen in sys.argv[1:] or ("hybrid", "model", "retrieval"):
            for strategy in ("combined", "dense"):
                engine.synthesize(curve, strategy=strategy, generator=gen, seed=0)  # warm-up
                pools = []
                total = _median(lambda: pools.append(engine.synthesize(
                    curve, strategy=strategy, generator=gen, seed=1)), 5)
                stages = [np.median([p.timings[k] for p in pools]) * 1e3 for k in STAGES]
                pool = pools[0]
                rw = _median(lambda: pool.reweight(preset="smooth", alpha=0.3), 20)
                print(f"{name:28s} {gen:10s} {strategy:9s} {len(pool.candidates):5d} "
                      f"{total:7.3f} " + " ".join(f"{v:11.2f}" for v in stages)
                      + f" {rw * 1e3:11.2f}")


if __name__ == "__main__":
    main()
