"""Choose the product's default mechanism generator on the tuning split.

For each generator ('model', 'retrieval', 'hybrid') and each of the first `n` tuning curves
(`engine.model.make_valset.build("tune")`, never the validation set), the pool the product
makes: `engine.synthesize(curve, strategy='combined', preset='curve', dtw_mode='plain',
seed=i, refine=3)` (every candidate aligned, the top 3 refined); recorded: the curve pick's
DTW. The generator with the lowest median is the product default
(`engine.options.DEFAULT_GENERATOR`, checked by a test against the record). Run
``python -m engine.evaluation.choose_generator [--n 100] [--out FILE]``; the committed record
is `engine/data/generator_choice.json`.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from engine.atomic import atomic_open
from engine.model import make_valset
from engine.options import GENERATORS
from engine.synthesis.pipeline import synthesize

__all__ = ["OUT", "compare", "main"]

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
    out["choice"] = min(out["generators"], key=lambda g: out["generators"][g]["median_curve_dtw"])
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=100)
    p.add_argument("--out", type=Path, default=OUT)
    a = p.parse_args(argv)
    record = compare(a.n)
    with atomic_open(a.out) as fh:
        fh.write(json.dumps(record, indent=1) + "\n")
    print(f"choice: {record['choice']}; wrote {a.out}")


if __name__ == "__main__":
    main()
