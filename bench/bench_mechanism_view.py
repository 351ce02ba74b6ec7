"""The mechanism view's animation, headless (`App.run_test`) at 120 x 40 and 80 x 24, on the
model-free stand-in generator's pool (tests/tiny.py), the view shown with `m`.

- frame: one frame as the widget renders it (`MechanismView.frame_strips`: the linkage drawn
  over the kept backdrop, turned into Strips), median of N successive frames of the
  highlighted candidate; "scene" is the first frame of a candidate (simulate, drawing points,
  viewport, backdrop), median over candidates.
- fps: frames shown per second while playing for `--seconds` s (the timer asks for
  mechanism_view.FPS); "key" is the round trip of a key press (down, moving the cursor to the
  next candidate) while it plays and, beside it, while it is paused, median of N.
- peer: the path view (plotext) redrawing the same candidate at the same size (the view it
  replaces on screen), median of N.
Run: python bench/bench_mechanism_view.py [--repeats N] [--seconds S]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from tiny import StandInGenerator  # noqa: E402

from tui.app import SmoothSynthApp  # noqa: E402
from tui.widgets import mechanism_view as mv  # noqa: E402
from tui.widgets.path_view import PathView  # noqa: E402

CURVE = ROOT / "sample_curves" / "fourbar_crank_rocker.csv"


def _ms(xs) -> str:
    return f"{1e3 * statistics.median(xs):6.2f} ms"


async def _measure(size, repeats: int, seconds: float) -> None:
    app = SmoothSynthApp(CURVE, generator=StandInGenerator(), seed=0)
    async with app.run_test(size=size) as pilot:
        while app.running or app.pool is None:
            await app.workers.wait_for_complete()
            await pilot.pause(0.05)
        await pilot.press("m")
        await pilot.pause(0.2)
        view, path = app.screen.query_one(mv.MechanismView), app.screen.query_one(PathView)
        frames = []
        for _ in range(repeats):
            view.frame = (view.frame + 1) % view.frame_count
            t0 = time.perf_counter()
            view.frame_strips()
            frames.append(time.perf_counter() - t0)
        scenes = []
        for cand in app.pool.candidates[:repeats]:
            t0 = time.perf_counter()
            view.show(app.pool.target, cand)
            view.frame_strips()
            scenes.append(time.perf_counter() - t0)
        view.show(app.pool.target, app.pool.selected)
        shown = []
        draw = view.frame_strips

        def counted():
            shown.append(view.frame)
            return draw()

        view.frame_strips = counted
        await pilot.pause(0.2)
        shown.clear()
        t0 = time.perf_counter()
        await pilot.pause(seconds)
        fps = len(shown) / (time.perf_counter() - t0)
        keys = {True: [], False: []}
        for playing in (True, False, True, False):  # alternating: the load drifts
            if view.playing != playing:
                view.toggle_play()
            for _ in range(repeats // 2):
                t0 = time.perf_counter()
                await pilot.press("down")
                keys[playing].append(time.perf_counter() - t0)
        view.frame_strips = draw
        cand = next(c for c in app.pool.candidates if c.id == app.highlighted)
        peer = []
        path.styles.display = "block"  # laid out beside it, the same width
        await pilot.pause(0.1)
        for _ in range(repeats):
            path._drawn = None
            path._lines.clear()
            t0 = time.perf_counter()
            path.show(app.pool.target, cand)
            path.render_lines(path.region.reset_offset)
            peer.append(time.perf_counter() - t0)
            path._key = None
        w, h = view.size
        print(f"{size[0]} x {size[1]} (view {w} x {h}, {view.motion.n_valid} poses):")
        print(f"  frame (frame_strips)       {_ms(frames)}")
        print(f"  scene (first frame)        {_ms(scenes)}")
        print(f"  fps while playing          {fps:6.1f}    (timer {mv.FPS}/s, {seconds:g} s)")
        print(f"  key round trip, playing    {_ms(keys[True])}")
        print(f"  key round trip, paused     {_ms(keys[False])}  (the same key, no animation)")
        print(f"  peer: path view redraw     {_ms(peer)}  (plotext, {path.size.width} x {path.size.height})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=21)
    ap.add_argument("--seconds", type=float, default=3.0)
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f}")
    for size in ((120, 40), (80, 24)):
        asyncio.run(_measure(size, args.repeats, args.seconds))


if __name__ == "__main__":
    main()
