"""TUI timings, headless (`App.run_test`), at 120 x 40 and 80 x 24: start-up to a full screen,
the redraw after a preset key (median of N presses), after an alpha key, and the run time of
a strategy change.

"redraw" is the app's own figure (`app.timings["redraw"]`): from the re-selection's start to
the end of the screen refresh that shows it (wall clock; the issue's budget is 100 ms). "CPU"
is the UI thread's CPU time over the same interval, steadier on a busy machine. "preset" keys
cycle 1 2 3 after each was pressed once (the plots have drawn each pick before); "first" is
the first press of 3 and of 1 (nothing drawn before); "alpha" steps alpha down 0.5 -> 0.0 (a
new Pareto plot every step). Peer: none (the figures are compared with the budget); the
machine's load average is printed beside them.
Run: python bench/bench_tui.py [--presses N] [--generator model|retrieval|hybrid] [--profile];
with a fresh NUMBA_CACHE_DIR, "start-up" is the first screen on a fresh numba cache (the first
size only: the second finds the kernels compiled). "start-up" is the app's own timer (from its
construction); the line below the first size gives the same moment since the process started.
"""

from __future__ import annotations

import argparse
import asyncio
import cProfile
import os
import pstats
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tui.app import SmoothSynthApp  # noqa: E402

KEYS = ("1", "2", "3")


async def _idle(app, pilot, timeout: float = 300.0) -> None:
    t0 = time.monotonic()
    await pilot.pause()
    while app.running or app.refining:  # a first run aligns (and a hybrid one adds) in the background
        if time.monotonic() - t0 > timeout:
            raise RuntimeError("the engine run did not finish")
        await pilot.pause(0.02)
    await pilot.pause()


def _cpu_clock(app, out: list) -> None:
    """Append the UI thread's CPU time over each "redraw" interval (re-selection to refresh)."""
    reselect, record = app.reselect, app._record
    start = [0.0]

    def timed_reselect(*args, **kw):
        start[0] = time.thread_time()
        return reselect(*args, **kw)

    def timed_record(name, t0):
        if name == "redraw":
            out.append(time.thread_time() - start[0])
        return record(name, t0)

    app.reselect, app._record = timed_reselect, timed_record


async def _redraws(app, pilot, keys) -> tuple[list[float], list[float]]:
    """Press each key; (wall, CPU) seconds of each redraw."""
    wall, cpu = [], []
    _cpu_clock(app, cpu)
    for key in keys:
        app.timings.pop("redraw", None)
        await pilot.press(key)
        while "redraw" not in app.timings:
            await pilot.pause(0.001)
        wall.append(app.timings["redraw"])
        await pilot.pause(0.05)  # let the screen settle between presses
    del app.reselect, app._record
    return wall, cpu


async def _measure(size, presses: int, generator: str, profile: cProfile.Profile | None) -> dict:
    app = SmoothSynthApp(generator=generator, seed=0, refine=0)
    async with app.run_test(size=size) as pilot:
        await _idle(app, pilot)
        while "first_screen" not in app.timings:
            await pilot.pause(0.01)
        shown = app._t_created + app.timings["first_screen"]  # perf_counter time of the first screen
        out = {"first_screen": app.timings["first_screen"], "n": len(app.pool),
               "age": _process_age() - (time.perf_counter() - shown)}
        out["first"], _ = await _redraws(app, pilot, ("3", "1"))
        await pilot.press("2")
        await pilot.pause()
        if profile is not None:
            profile.enable()
        out["preset"], out["cpu"] = await _redraws(app, pilot, [KEYS[i % 3] for i in range(presses)])
        if profile is not None:
            profile.disable()
        out["alpha"], _ = await _redraws(app, pilot, ["minus"] * 5)
        t0 = time.perf_counter()
        await pilot.press("s")
        await _idle(app, pilot)
        out["strategy"] = time.perf_counter() - t0
        out["strategy_run"] = app.timings["last_run"]
    return out


def _process_age() -> float:
    """Seconds since this process started (Linux /proc; imports included), or NaN elsewhere."""
    try:
        with open("/proc/self/stat") as fh:
            ticks = int(fh.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/stat") as fh:
            boot = float(next(line.split()[1] for line in fh if line.startswith("btime")))
        return time.time() - (boot + ticks / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError, StopIteration):
        return float("nan")


def _ms(xs) -> float:
    return statistics.median(xs) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presses", type=int, default=9, help="preset presses (median)")
    ap.add_argument("--generator", default="model", choices=("model", "retrieval", "hybrid"))
    ap.add_argument("--profile", action="store_true", help="cProfile the preset presses")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} CPUs")
    print("redraw ms: median (min-max); start-up and strategy in s")
    print(f"{'size':>7s} {'cands':>5s} {'start-up':>8s} {'preset':>15s} {'CPU':>5s} {'first':>6s} "
          f"{'alpha':>6s} {'strategy':>8s} {'(run)':>5s}")
    for size in ((120, 40), (80, 24)):
        prof = cProfile.Profile() if args.profile else None
        r = asyncio.run(_measure(size, args.presses, args.generator, prof))
        p = r["preset"]
        print(f"{size[0]:>3d}x{size[1]:<3d} {r['n']:5d} {r['first_screen']:8.2f} "
              f"{_ms(p):5.1f} ({min(p) * 1e3:3.0f}-{max(p) * 1e3:3.0f}) {_ms(r['cpu']):5.1f} "
              f"{_ms(r['first']):6.1f} {_ms(r['alpha']):6.1f} {r['strategy']:8.2f} "
              f"{r['strategy_run']:5.2f}")
        if size == (120, 40):
            print(f"        first screen {r['age']:.2f} s after this process started (imports included)")
        if prof is not None:
            pstats.Stats(prof).sort_stats("cumulative").print_stats(40)
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} (budget: redraw <= 100 ms)")


if __name__ == "__main__":
    main()
