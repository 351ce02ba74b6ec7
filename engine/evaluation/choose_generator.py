"""Choose the product's default mechanism generator on the tuning split.

For each generator ('model', 'retrieval', 'hybrid') and each of the first `n` tuning curves
(`engine.model.make_valset.build("tune")`, never the validation set), the pool the product
makes: `engine.synthesize(curve, strategy='combined', preset='curve', dtw_mode='plain',
seed=i, refine=3)` (every candidate aligned, the top 3 refined); recorded: the curve pick's
DTW. The generator with the lowest median is the product default
(`engine.options.DEFAULT_GENERATOR`, checked by a test against the record). Run
``python -m engine.evaluation.choose_generator [--n 100] [--generators G,H] [--out FILE]``; the
committed record is `engine/data/generator_choice.json`, what ``--n 100`` writes (it was made as
two processes side by side, ``--generators hybrid --out a.json`` and ``--generators
model,retrieval --out b.json``, joined by ``--merge a.json b.json``; one process gives the same
DTW figures).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from engine.atomic import atomic_open
from engine.evaluation.records import same_run
from engine.model import make_valset
from engine.options import GENERATORS, check_choice
from engine.synthesis.pipeline import synthesize

__all__ = ["OUT", "compare", "main", "merge"]

OUT = Path(__file__).resolve().parents[1] / "data" / "generator_choice.json"


def compare(n: int = 100, generators=GENERATORS, refine: int = 3, progress=print) -> dict:
    """The comparison record (module doc): per generator the curve pick's DTW on each of the
    first n tuning curves, its median, and the choice."""
    split = make_valset.build("tune", n)
    out = {"split": "tune", "n": n, "refine": refine, "strategy": "combined", "dtw_mode": "plain",
           "generators": {}}
    for gen in generators:
        t0, values = time.perf_counter(), []
        for i in range(n):
            curve = split["curve"][i, : int(split["n_valid"][i])].astype(np.float64)
            pool = synthesize(curve, strategy="combined", generator=gen, preset="curve",
                              dtw_mode="plain", seed=i, refine=refine)
            values.append(float(pool.selected.dtw) if pool.selected is not None else float("inf"))
        out["generators"][gen] = {"median_curve_dtw": float(np.median(values)),
                                  "curve_dtw": values, "seconds": time.perf_counter() - t0}
        progress(f"{gen}: median curve-pick DTW {np.median(values):.4f} ({time.perf_counter() - t0:.0f} s)")
    return _chosen(out)


def _chosen(record: dict) -> dict:
    record["choice"] = min(record["generators"], key=lambda g: record["generators"][g]["median_curve_dtw"])
    return record


def merge(records: list[dict]) -> dict:
    """One record from runs on the same curves with different generators: their generators
    joined (in GENERATORS order), the choice made again over all of them."""
    keys = ("split", "n", "refine", "strategy", "dtw_mode")
    first = same_run(records, keys)
    runs = {g: v for r in records for g, v in r["generators"].items()}
    out = {key: first[key] for key in keys}
    out["generators"] = {g: runs[g] for g in GENERATORS if g in runs}
    return _chosen(out)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=100)
    p.add_argument("--out", type=Path, default=OUT)
    p.add_argument("--generators", default=",".join(GENERATORS),
                   help="generators to compare, comma-separated (default: all)")
    p.add_argument("--merge", type=Path, nargs="+", default=None, metavar="RECORD",
                   help="join these records (runs on the same curves) into --out instead of running")
    a = p.parse_args(argv)
    if a.merge:
        record = merge([json.loads(f.read_text()) for f in a.merge])
    else:
        try:
            gens = tuple(check_choice("generator", g, GENERATORS) for g in a.generators.split(","))
        except ValueError as e:
            p.error(str(e))
        record = compare(a.n, gens)
    with atomic_open(a.out) as fh:
        fh.write(json.dumps(record, indent=1) + "\n")
    print(f"choice: {record['choice']}; wrote {a.out}")


if __name__ == "__main__":
    main()
