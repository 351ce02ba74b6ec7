"""Sketches: curves an engineer draws, which no mechanism traces exactly.

Six shapes in millimetres, each placed somewhere in the plane (an offset and a turn of its
own) and sampled unevenly, as a digitized sketch is: a figure eight, a kidney, a stadium, a
rounded triangle (closed) and an open S and a straight line (open). They are kept out of
every tuning decision: the tuning split chooses settings, the validation set measures the
model, and these measure what a user gets (`python -m engine.evaluation.sketches`).
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from engine.options import DEFAULT_GENERATOR
from engine.synthesis.fidelity import DEFAULT_REFINE

__all__ = ["SKETCHES", "report", "sketch"]

N_POINTS = 240


def _place(p: np.ndarray, scale_mm: float, angle_deg: float, offset_mm: tuple[float, float]) -> np.ndarray:
    a = math.radians(angle_deg)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    return p @ rot.T * scale_mm + np.asarray(offset_mm)


def _uneven(n: int, closed: bool) -> np.ndarray:
    """n curve parameters in [0, 1) (closed) or [0, 1] (open), spaced unevenly (a hand's pace)."""
    u = np.linspace(0.0, 1.0, n, endpoint=not closed)
    return u + 0.015 * np.sin(2 * math.pi * 3 * u) if closed else u + 0.04 * np.sin(math.pi * u) ** 2 * (0.5 - u)


def _figure_eight(u):
    t = 2 * math.pi * u
    return np.column_stack([np.sin(t), np.sin(t) * np.cos(t)])


def _kidney(u):
    t = 2 * math.pi * u
    r = 1.0 + 0.35 * np.cos(t) - 0.25 * np.cos(2 * t)
    return np.column_stack([r * np.cos(t), 0.8 * r * np.sin(t)])


def _stadium(u):
    straight, radius = 2.0, 1.0  # two straight sides of length 2, two half circles of radius 1
    per = 2 * straight + 2 * math.pi * radius
    s = (u * per) % per
    out = np.empty((len(u), 2))
    for i, d in enumerate(s):
        if d < straight:
            out[i] = (-1.0 + d, -radius)
        elif d < straight + math.pi * radius:
            a = -math.pi / 2 + (d - straight) / radius
            out[i] = (1.0 + radius * math.cos(a), radius * math.sin(a))
        elif d < 2 * straight + math.pi * radius:
            out[i] = (1.0 - (d - straight - math.pi * radius), radius)
        else:
            a = math.pi / 2 + (d - 2 * straight - math.pi * radius) / radius
            out[i] = (-1.0 + radius * math.cos(a), radius * math.sin(a))
    return out


def _rounded_triangle(u):
    t = 2 * math.pi * u
    r = 1.0 / (1.0 + 0.12 * np.cos(3 * t))
    return np.column_stack([r * np.cos(t), r * np.sin(t)])


def _open_s(u):
    t = 2 * math.pi * u  # one period of a sine, drawn upwards: two bows of opposite turn
    return np.column_stack([-0.7 * np.sin(t), 2 * u - 1])


def _line(u):
    return np.column_stack([2 * u - 1, 0.0 * u])


# name -> (shape, closed, scale in mm, turn in degrees, offset in mm)
SKETCHES = {
    "figure_eight": (_figure_eight, True, 60.0, 20.0, (310.0, -45.0)),
    "kidney": (_kidney, True, 35.0, -35.0, (-80.0, 120.0)),
    "stadium": (_stadium, True, 25.0, 10.0, (15.0, 15.0)),
    "rounded_triangle": (_rounded_triangle, True, 40.0, 75.0, (500.0, 260.0)),
    "open_s": (_open_s, False, 30.0, -60.0, (-220.0, -140.0)),
    "straight_line": (_line, False, 50.0, 30.0, (90.0, 400.0)),
}


def sketch(name: str, n: int = N_POINTS) -> np.ndarray:
    """The sketch `name` (a key of SKETCHES): (n, 2) float64 points in millimetres."""
    shape, closed, scale, angle, offset = SKETCHES[name]
    return _place(shape(_uneven(n, closed)), scale, angle, offset)


def report(generator=DEFAULT_GENERATOR, preset: str = "curve", refine: int = DEFAULT_REFINE,
           **synthesize_args) -> list[dict]:
    """Each sketch's pick under `preset` as `smoothsynth select` makes it (`engine.synthesize`,
    aligned, the top `refine` refined): name, closed, type, DTW (in the pool's DTW mode),
    L_smooth, candidates and seconds."""
    from engine.synthesis.pipeline import synthesize

    rows = []
    for name, (_, closed, *_rest) in SKETCHES.items():
        t0 = time.perf_counter()
        pool = synthesize(sketch(name), generator=generator, preset=preset, refine=refine,
                          **synthesize_args)
        c = pool.selected
        rows.append({"sketch": name, "closed": closed, "dtw_mode": pool.dtw_mode,
                     "type": None if c is None else c.mech_type,
                     "dtw": None if c is None else c.dtw,
                     "l_smooth": None if c is None else c.l_smooth, "candidates": len(pool),
                     "seconds": time.perf_counter() - t0})
    return rows


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description="The curve pick on each sketch (module doc).")
    p.add_argument("--generator", default=DEFAULT_GENERATOR)
    p.add_argument("--preset", default="curve")
    p.add_argument("--refine", type=int, default=DEFAULT_REFINE)
    p.add_argument("--no-align", action="store_true")
    p.add_argument("--json", action="store_true", help="print the rows as JSON")
    a = p.parse_args(argv)
    rows = report(a.generator, a.preset, a.refine, align=not a.no_align)
    if a.json:
        print(json.dumps(rows, indent=1))
        return
    for r in rows:
        dtw = "-" if r["dtw"] is None else f"{r['dtw']:.3f}"
        print(f"{r['sketch']:18s} {'closed' if r['closed'] else 'open':6s} {r['dtw_mode']:9s} "
              f"{r['type'] or '-':11s} DTW {dtw:>7s}  ({r['candidates']} candidates, {r['seconds']:.1f} s)")
    worst = max((r["dtw"] for r in rows if r["dtw"] is not None), default=float("nan"))
    print(f"worst DTW {worst:.3f}")


if __name__ == "__main__":
    main()
