"""Tune the refinement's settings (screening, rounds, evaluations) on the tuning split.

Like `engine.evaluation.tune`, this never looks at the validation set or the sketches. For
each of the first `n` tuning curves it builds the product's pool once (`engine.synthesize`,
combined strategy, the product's default generator, aligned, not refined; plain DTW as in
the paper's study) and then, for each setting, refines it as the product does
(`engine.synthesis.fidelity.refine_pool`, k = 3) for the curve and the balanced preset and
records the picks:

- `curve`, `curve_l`: the curve preset's pick's DTW (the study's headline figure) and L_smooth;
- `balanced`, `balanced_l`: the balanced preset's pick's;
- `seconds`: the wall time of the two refinements.

Medians over curves are reported per setting, with the study's two balanced figures from
them (`balanced_gap` = median balanced DTW - median curve DTW, `balanced_l_ratio` = median
balanced L_smooth / median curve L_smooth); the setting with the lowest sum of the median
`curve` and `balanced` figures (the study's headline pick and the product's default preset's)
whose median `seconds` is within the cost budget (`BUDGET_S`) is `best`.
Run ``python -m engine.evaluation.tune_refine [--n 48] [--only I,J] [--out FILE]``; the
committed record is `engine/data/refine_tuning.json`, what ``--n 144 --only
8,10,13,15,17,16,19,18,20,21`` writes (it was made as processes two at a time side by side,
``--only 17,16`` beside ``--only 19,18``, then ``--only 8,10`` beside ``--only 13,15``, each
with its own ``--out``, joined by ``--merge`` in the order 8,10 / 13,15 / 17,16 / 19,18; then
``--only 20`` beside ``--only 21``, joined with that record by ``--merge``; one process gives
the same DTW figures, and seconds that vary from run to run and from machine to machine), and
`engine.synthesis.fidelity.SCREEN` and `engine.synthesis.refinement.MAX_ROUNDS` / `MAX_NFEV` /
`FREE_ENDS` / `BACKTRACK` hold its choice.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from engine.evaluation.records import same_run

# (screen, max_rounds, max_nfev, free_ends, backtrack); (1, 8, 12, False, 0) is the refinement
# before screening and free ends
_EARLIER = ((1, 8, 12, False), (2, 8, 12, False), (4, 8, 12, False), (6, 8, 12, False),
            (4, 12, 12, False), (1, 8, 12, True), (2, 8, 12, True), (4, 8, 12, True),
            (6, 8, 12, True), (4, 12, 12, True), (6, 16, 12, True), (6, 24, 12, True),
            (6, 32, 12, True), (8, 24, 12, True), (10, 24, 12, True), (12, 24, 12, True),
            (8, 24, 16, True), (6, 24, 16, True), (8, 24, 24, True), (12, 24, 16, True))
SETTINGS = tuple(s + (0,) for s in _EARLIER) + ((6, 24, 16, True, 1), (6, 24, 16, True, 2))
KEYS = ("screen", "max_rounds", "max_nfev", "free_ends", "backtrack")
DEFAULTS = {"backtrack": 0}  # what a record made before a key existed ran with
OUT = Path(__file__).resolve().parents[1] / "data" / "refine_tuning.json"
# The budget is the tighter of the two costs, converted to these runs (both presets,
# two processes side by side) on the record's machine with setting (6, 24, 16), which took
# 1.55 s in them:
# - refinement, 1 s per preset for one process alone on one core (what
#   bench/bench_fidelity.py times, curve preset): that setting took 0.60 s alone, so 1 s alone
#   is about 1.55 / 0.60 = 2.58 s here;
# - the study, 15 minutes on 2 cores (`smoothsynth evaluate`, nearly all of it refinement):
#   802 s with that setting, so 900 s is about 1.55 * 900 / 802 = 1.74 s here.
# (The same code has refined in 0.22 s alone on another day's machine: seconds are the
# machine's, the DTWs are not.)
BUDGET_S = 1.74
K = 3


def score_curve(pool, settings=SETTINGS) -> list[dict]:
    """Per-setting figures (module doc) of one aligned, unrefined pool (curve preset)."""
    from engine.synthesis.fidelity import refine_pool

    out = []
    for setting in settings:
        t0 = time.perf_counter()
        kw = dict(zip(KEYS, setting))
        cur = refine_pool(pool, K, **kw).selected
        bal = refine_pool(pool.reweight(preset="balanced"), K, **kw).selected
        out.append({"curve": cur.dtw, "curve_l": cur.l_smooth, "balanced": bal.dtw,
                    "balanced_l": bal.l_smooth, "seconds": time.perf_counter() - t0})
    return out


def tune(n: int = 48, settings=SETTINGS, generator=None, progress=None) -> dict:
    """Score every setting on n tuning curves; the record to write."""
    from engine.evaluation.samples import target_of
    from engine.model import make_valset
    from engine.options import DEFAULT_GENERATOR
    from engine.synthesis.pipeline import synthesize

    generator = DEFAULT_GENERATOR if generator is None else generator
    split = make_valset.build("tune", n)
    rows = [[] for _ in settings]
    t0 = time.perf_counter()
    for i in range(n):
        pool = synthesize(target_of(split, i), strategy="combined", generator=generator, preset="curve",
                          dtw_mode="plain", seed=i)
        if not pool.candidates:
            continue
        for r, figures in zip(rows, score_curve(pool, settings)):
            r.append(figures)
        if progress is not None:
            progress(i + 1, n, time.perf_counter() - t0, _medians(settings, rows))
    return _record(n, str(generator), _medians(settings, rows))


def _record(n: int, generator: str, results: list[dict]) -> dict:
    results = [{**DEFAULTS, **r} for r in results]  # rows made before a key existed
    ok = [r for r in results if r["median"]["seconds"] <= BUDGET_S] or results
    best = min(ok, key=lambda r: r["median"]["curve"] + r["median"]["balanced"])
    return {"split": "tune", "n_curves": n, "dtw_mode": "plain", "generator": generator,
            "k": K,
            "criterion": f"lowest median curve-pick + median balanced-pick DTW with median seconds <= {BUDGET_S}",
            "results": results,
            "best": {key: best[key] for key in KEYS}}


def merge(records: list[dict]) -> dict:
    """One record from several runs on the same curves (e.g. processes side by side, each
    with its own --only): their results joined, `best` chosen again over all of them."""
    first = same_run(records, ("split", "n_curves", "dtw_mode", "generator", "k"))
    return _record(first["n_curves"], first["generator"], [x for r in records for x in r["results"]])


def _medians(settings, rows) -> list[dict]:
    out = []
    for setting, got in zip(settings, rows):
        med = {key: float(np.median([x[key] for x in got])) if got else float("nan")
               for key in ("curve", "curve_l", "balanced", "balanced_l", "seconds")}
        med["balanced_gap"] = med["balanced"] - med["curve"]
        med["balanced_l_ratio"] = med["balanced_l"] / med["curve_l"]
        out.append({**dict(zip(KEYS, setting)), "median": med})
    return out


def main(argv: list[str] | None = None) -> None:
    from engine.atomic import atomic_open

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=48, help="tuning curves (default 48)")
    p.add_argument("--out", type=Path, default=OUT, help=f"record (default {OUT})")
    p.add_argument("--only", type=str, default=None,
                   help="indices into SETTINGS to run, comma-separated (default: all)")
    p.add_argument("--merge", type=Path, nargs="+", default=None, metavar="RECORD",
                   help="join these records (runs on the same curves) into --out instead of running")
    a = p.parse_args(argv)
    settings = SETTINGS if a.only is None else tuple(SETTINGS[int(i)] for i in a.only.split(","))

    def show(done, n, seconds, results):
        print(f"{done}/{n} curves, {seconds:.0f} s", flush=True)
        for r in results:
            m = r["median"]
            print(f"  screen {r['screen']} rounds {r['max_rounds']} nfev {r['max_nfev']} "
                  f"backtrack {r['backtrack']} free ends {r['free_ends']}: curve {m['curve']:.3f} "
                  f"balanced gap {m['balanced_gap']:+.3f} L ratio {m['balanced_l_ratio']:.3f} "
                  f"{m['seconds']:.2f} s", flush=True)

    if a.merge:
        rec = merge([json.loads(f.read_text()) for f in a.merge])
    else:
        rec = tune(a.n, settings, progress=show)
    with atomic_open(a.out, "w") as f:
        json.dump(rec, f, indent=1)
    print(f"best: {rec['best']} -> {a.out}")


if __name__ == "__main__":
    main()
