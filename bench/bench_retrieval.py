"""Retrieval decode latency: one `RetrievalGenerator.decode` of the combined grid (57 queries,
112 rows) as the pipeline makes it, and the start-point search against comparing every form.

The public call: the pool's decode of the combined grid of a closed and an open sample
curve, in plain mode (no keywords) and in invariant mode (the pipeline's keywords: either
direction, and the crank grid's query at `pipeline.START_SHIFTS` start points). Peers, each
of which must return the same entries: for the row search (`engine.synthesis.nearest.
nearest_turned`, pruned by its DCT-coefficient bound) the exhaustive float32 pass over every
entry (`nearest_turned_exhaustive`), on the open curve's 57 queries; for the start-point
search (`nearest_any_start`, pruned by its DFT-magnitude bound) every entry compared with
each of the 64 rolled queries (`nearest_turned_exhaustive` per form, merged by `nearer`), on
the crank query of the closed curve. Median of repeats, interleaved (`bench/timing.py`), one BLAS thread. The first run
builds the 200,000-entry database (about two minutes, once per machine).

Run: python bench/bench_retrieval.py [--repeats 7]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one BLAS thread: the per-core figure
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from timing import median_runs  # noqa: E402

from engine.curves.io import load_curve  # noqa: E402
from engine.model.generator import prepare_curve  # noqa: E402
from engine.synthesis import nearest, pipeline, turning  # noqa: E402
from engine.synthesis.retrieval import CRANK_POOL, DEFAULT_TOP_K, get_retrieval  # noqa: E402
from engine.synthesis.sampling import grid  # noqa: E402

CURVES = {"closed": "fourbar_crank_rocker.csv", "open": "open_arc_mm.csv"}


def decode_calls(gen, name: str) -> dict:
    """{label: decode call}: the combined grid of a sample curve, plain and invariant."""
    inp = prepare_curve(load_curve(ROOT / "sample_curves" / CURVES[name]), None)
    g = grid("combined")
    ctrl, closed, counts, crank = pipeline.grid_batch(inp, g)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    unmoved = np.array([g[int(r)].affine is None for r in first])  # as pipeline._decode_grid
    inv = {"either_direction": True, "start_shifts": np.where(unmoved, pipeline.START_SHIFTS, 1)}
    base = dict(crank_prefix=crank, seed=0)
    return {f"{name}, plain": lambda: gen.decode(ctrl, closed, counts, **base),
            f"{name}, invariant": lambda: gen.decode(ctrl, closed, counts, **base, **inv)}


def row_search(gen, repeats: int) -> None:
    """nearest_turned (the coefficient bound) against the exhaustive pass, on the open curve's
    57 queries (the grid's shortlist sizes) over the open entries."""
    inp = prepare_curve(load_curve(ROOT / "sample_curves" / CURVES["open"]), None)
    ctrl, _, counts, _ = pipeline.grid_batch(inp, grid("combined"))
    q = ctrl.reshape(len(ctrl), -1)
    rows = np.flatnonzero(~gen.closed)
    lo, hi = rows[0], rows[-1] + 1  # the open entries come last
    x, sq, coef = gen.ctrl[lo:hi], gen.sqnorm[lo:hi], gen.coef[lo:hi]
    sizes = [int(c) + (CRANK_POOL if c > 1 else DEFAULT_TOP_K) for c in counts]  # as the retrieval's
    fns = {"nearest_turned (default)": lambda: nearest.nearest_turned(x, sq, coef, q, sizes),
           "peer: exhaustive pass": lambda: nearest.nearest_turned_exhaustive(x, sq, q, sizes)}
    times, first = median_runs(fns, repeats)
    same = all(np.array_equal(a[0], b[0]) for a, b in zip(*first.values()))
    print(f"row search, {len(q)} queries, {hi - lo} open entries:")
    for label, (wall, _) in times.items():
        print(f"  {label:32s} {wall * 1e3:8.1f} ms")
    print(f"  same entries: {same}")


def start_point_search(gen, repeats: int) -> None:
    """nearest_any_start against every form compared, on the closed curve's crank query."""
    inp = prepare_curve(load_curve(ROOT / "sample_curves" / CURVES["closed"]), None)
    q = np.asarray(inp.ctrl, np.float64).reshape(1, -1)
    lo, hi = np.flatnonzero(gen.closed)[[0, -1]] + [0, 1]  # the closed entries come first
    x, sq, mag = gen.ctrl[lo:hi], gen.sqnorm[lo:hi], gen.mags[lo:hi]
    size = 56 + CRANK_POOL  # the crank query's shortlist: its 56 rows and the window
    forms = np.concatenate([q, turning.query_forms(q[0], True, False, 64)])
    fns = {"nearest_any_start (default)": lambda: nearest.nearest_any_start(x, sq, mag, q, [size], [64])[0],
           "peer: every form compared": lambda: turning.nearer(
               nearest.nearest_turned_exhaustive(x, sq, forms, [size] * 64), size)}
    times, first = median_runs(fns, repeats)
    same = np.array_equal(first["nearest_any_start (default)"][0], first["peer: every form compared"][0])
    print(f"start-point search, 64 start points, {hi - lo} closed entries, shortlist {size}:")
    for label, (wall, _) in times.items():
        print(f"  {label:32s} {wall * 1e3:8.1f} ms")
    print(f"  same entries: {same}")


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=7)
    args = p.parse_args(argv)
    gen = get_retrieval()
    calls = {k: v for name in CURVES for k, v in decode_calls(gen, name).items()}
    for fn in calls.values():
        fn()  # warm-up (numba, BLAS)
    times, _ = median_runs(calls, args.repeats)
    print(f"RetrievalGenerator.decode, combined grid (112 rows), median of {args.repeats}:")
    for label, (wall, _) in times.items():
        print(f"  {label:20s} {wall * 1e3:8.1f} ms")
    row_search(gen, args.repeats)
    start_point_search(gen, args.repeats)


if __name__ == "__main__":
    main()
