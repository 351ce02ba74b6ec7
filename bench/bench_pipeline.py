"""End-to-end pool timing: generate, simulate, score, select (combined, 112 candidates), and
Pool.reweight, with the shipped model and the retrieval generator, after a warm-up call.

Peer: none exists for this pipeline; the figure is compared with the issue's 1.0 s budget.
Run: python bench/bench_pipeline.py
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


def _best(fn, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    print(f"{'curve':28s} {'generator':10s} {'strategy':9s} {'cands':>5s} {'pool s':>7s} "
          f"{'reweight ms':>11s}")
    for name in ("fourbar_crank_rocker.csv", "open_arc_mm.csv"):
        curve = engine.load_curve(ROOT / "sample_curves" / name)
        for gen in ("model", "retrieval"):
            for strategy in ("combined", "dense"):
                engine.synthesize(curve, strategy=strategy, generator=gen, seed=0)  # warm-up
                pool = engine.synthesize(curve, strategy=strategy, generator=gen, seed=1)
                t = _best(lambda curve=curve, strategy=strategy, gen=gen:
                          engine.synthesize(curve, strategy=strategy, generator=gen,
                                                    seed=1), 3)
                rw = _best(lambda pool=pool: pool.reweight(preset="smooth", alpha=0.3), 20)
                print(f"{name:28s} {gen:10s} {strategy:9s} {len(pool.candidates):5d} "
                      f"{t:7.3f} {rw * 1e3:11.2f}")


if __name__ == "__main__":
    main()
