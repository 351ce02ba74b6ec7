"""The first pool on a fresh machine: numba compiles every kernel it runs (cache=True).

Each run is a child process with its own NUMBA_CACHE_DIR, doing what `smoothsynth select
CURVE --refine 3` does: import, `engine.warm_up` (its phases), the shipped model loaded,
`engine.synthesize(curve, refine=3)` (its phases). Printed per run: the phase times, the
total wall time and the child's CPU time (user + sys), and the machine's load average.

Runs: cold (a fresh, empty cache dir; warm_up's DTW and alignment kernels compile in its
second process), warm (the same dir again: every kernel loads from the cache), cold with
warm_up(processes=1), and the peer, cold without warm_up (synthesize compiling each kernel on first
use, as before warm_up existed: the same total work, no phase shown to the user).
Run: python bench/bench_cold_start.py [CURVE]
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import engine
from engine.synthesis.pipeline import get_generator
phases = {"import": time.perf_counter() - t0}
if sys.argv[2] != "0":
    t = time.perf_counter()
    phases.update({f"warm_up: {k}": v for k, v in engine.warm_up(processes=int(sys.argv[2])).items()})
    phases["warm_up"] = time.perf_counter() - t
t = time.perf_counter()
gen = get_generator()
phases["load the model"] = time.perf_counter() - t
pool = engine.synthesize(sys.argv[1], generator=gen, refine=3)
phases.update({f"synthesize: {k}": v for k, v in pool.timings.items()})
phases["wall"] = time.perf_counter() - t0
print(json.dumps(phases))
"""


def run(curve: str, cache_dir: str, processes: int) -> dict[str, float]:
    """One child run (processes: warm_up's, 0 for no warm_up): its phases (s), 'wall' and
    'cpu' (user + sys of the child and its helper process, s)."""
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir, "PYTHONPATH": str(ROOT)}
    before = os.times()
    out = subprocess.run([sys.executable, "-c", CHILD, curve, str(processes)], env=env,
                         cwd=ROOT, check=True, capture_output=True, text=True).stdout
    after = os.times()
    phases = json.loads(out.strip().splitlines()[-1])
    phases["cpu"] = (after.children_user - before.children_user) + (after.children_system - before.children_system)
    return phases


def main() -> None:
    curve = sys.argv[1] if len(sys.argv) > 1 else str(ROOT / "sample_curves" / "fourbar_crank_rocker.csv")
    print(f"load average before: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} (cores {os.cpu_count()})")
    with tempfile.TemporaryDirectory() as a, tempfile.TemporaryDirectory() as b, \
            tempfile.TemporaryDirectory() as c:
        t = time.perf_counter()
        runs = {"cold": run(curve, a, 2), "warm": run(curve, a, 2),
                "cold, one process": run(curve, c, 1), "peer: cold, no warm_up": run(curve, b, 0)}
        total = time.perf_counter() - t
    names = list(dict.fromkeys(k for r in runs.values() for k in r))
    print(f"{'phase (s)':40s}" + "".join(f"{k:>24s}" for k in runs))
    for name in names:
        print(f"{name:40s}" + "".join(f"{r[name]:24.2f}" if name in r else f"{'':24s}" for r in runs.values()))
    print(f"load average after: {os.getloadavg()[0]:.2f} ({total:.0f} s for the four runs)")


if __name__ == "__main__":
    main()
