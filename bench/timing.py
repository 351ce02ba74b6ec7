"""Timing rule shared by the bench scripts: each contender is one call as a user makes it,
run once per repeat, contenders interleaved within a repeat (so all see the same load), and
the median over repeats reported."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def median_runs(fns: dict[str, Callable[[], object]], repeat: int,
                keep: Callable[[object], object] = lambda result: result
                ) -> tuple[dict[str, tuple[float, float]], dict[str, object]]:
    """Run every fn() once per repeat, interleaved; the median wall and process CPU seconds.

    Returns ({name: (wall_s, cpu_s)}, {name: keep(first result)}); keep runs outside the
    timed region (use it to copy what is compared later and let the rest be freed).
    """
    wall = {name: [] for name in fns}
    cpu = {name: [] for name in fns}
    first: dict[str, object] = {}
    for _ in range(repeat):
        for name, fn in fns.items():
            c0, t0 = time.process_time(), time.perf_counter()
            result = fn()
            t1, c1 = time.perf_counter(), time.process_time()
            wall[name].append(t1 - t0)
            cpu[name].append(c1 - c0)
            if name not in first:
                first[name] = keep(result)
            del result
    return ({name: (float(np.median(wall[name])), float(np.median(cpu[name]))) for name in fns},
            first)
