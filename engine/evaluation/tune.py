"""Tune the generator's sampling settings (temperature, top-k) on the tuning split.

The validation set is never used to choose settings: this module scores sampling
settings on the tuning split (`engine.model.make_valset.build("tune")`, drawn like the
validation set from its own seed space) and writes what it measured. For each setting and
each of the first `n` tuning curves it records, DTW plain as in the paper's study:

- `best56`: the best DTW of 56 plain samples (no affine transform, no prefix), the model-quality figure;
- `curve`: the DTW of the curve preset's pick from the combined pool (112 candidates,
  `engine.synthesize`), the study's headline figure;
- `balanced_dtw`, `balanced_l`, `curve_l`: the balanced and curve picks' DTW / L_smooth.

Medians over curves are reported per setting; the setting with the lowest median `curve`
figure is `best`. Run ``python -m engine.evaluation.tune [--n 100] [--out FILE]``; the committed
record is `engine/data/sampling_tuning.json`, and `engine.model.generator.SAMPLING` holds its
choice.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

# (temperature, top_k); top_k 0: no top-k cut
SETTINGS = ((1.0, 0), (0.6, 0), (0.6, 16), (0.5, 8), (0.4, 8), (0.3, 8), (0.5, 4), (0.4, 4),
            (0.3, 4), (0.2, 8), (0.2, 16))
OUT = Path(__file__).resolve().parents[1] / "data" / "sampling_tuning.json"


def score_setting(gen, split: dict, n: int, temperature: float, top_k: int,
                  seed: int = 0) -> dict:
    """Per-curve figures (module doc) of one sampling setting (top_k 0: no cut) on the first
    n split curves."""
    from engine.curves.geometry import target_points
    from engine.evaluation.quality import candidate_scores
    from engine.synthesis.pipeline import synthesize

    rows = {k: [] for k in ("best56", "curve", "curve_l", "balanced_dtw", "balanced_l")}
    for i in range(n):
        nv = int(split["n_valid"][i])
        curve = split["curve"][i, :nv].astype(np.float64)
        closed = bool(split["closed"][i])
        target = target_points(curve, 200, closed)
        _, ti, jo = gen.decode(split["ctrl"][i][None].astype(np.float32), [closed], 56,
                               temperature=temperature, top_k=top_k, seed=seed + i)
        rows["best56"].append(float(candidate_scores(target, ti, jo, False)[0].min()))
        pool = synthesize(curve, strategy="combined", generator=gen, preset="curve",
                          seed=seed + i, dtw_mode="plain", temperature=temperature, top_k=top_k)
        if not pool.candidates:
            for k in ("curve", "curve_l", "balanced_dtw", "balanced_l"):
                rows[k].append(float("inf"))
            continue
        cur, bal = pool.selected, pool.reweight(preset="balanced").selected
        rows["curve"].append(cur.dtw)
        rows["curve_l"].append(cur.l_smooth)
        rows["balanced_dtw"].append(bal.dtw)
        rows["balanced_l"].append(bal.l_smooth)
    return rows


def tune(gen, n: int = 100, settings=SETTINGS, seed: int = 0, progress=None) -> dict:
    """Score every (temperature, top_k) of `settings` on n tuning curves; the record to write."""
    from engine.model import make_valset

    split = make_valset.build("tune", n)
    results = []
    for t, k in settings:
        t0 = time.perf_counter()
        rows = score_setting(gen, split, n, t, k, seed)
        med = {key: float(np.median(v)) for key, v in rows.items()}
        results.append({"temperature": t, "top_k": k, "median": med,
                        "seconds": time.perf_counter() - t0})
        if progress is not None:
            progress(results[-1])
    best = min(results, key=lambda r: r["median"]["curve"])
    return {"split": "tune", "n_curves": n, "seed": seed, "dtw_mode": "plain",
            "criterion": "lowest median DTW of the combined pool's curve-preset pick",
            "results": results,
            "best": {"temperature": best["temperature"], "top_k": best["top_k"] or None}}


def _settings(text: str) -> tuple[tuple[float, int], ...]:
    """--settings "T:K,T:K,..." -> ((T, K), ...); argparse reports a malformed one in a line."""
    try:
        out = tuple((float(t), int(k)) for t, k in (item.split(":") for item in text.split(",")))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected T:K,T:K,... such as 0.3:8,0.2:16") from None
    if any(t < 0 or k < 0 for t, k in out):
        raise argparse.ArgumentTypeError(f"{text!r}: temperatures and top-k must be >= 0")
    return out


def main(argv: list[str] | None = None) -> None:
    from engine.atomic import atomic_open
    from engine.model.generator import load_generator

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=100, help="tuning curves (default 100)")
    p.add_argument("--model", default=None, help="weights (default: the shipped generator)")
    p.add_argument("--out", type=Path, default=OUT, help=f"record (default {OUT})")
    p.add_argument("--settings", type=_settings, default=SETTINGS,
                   help="T:K,T:K,... instead of the default grid (K 0: no top-k cut)")
    a = p.parse_args(argv)
    gen = load_generator(a.model)

    def show(r):
        m = r["median"]
        print(f"T {r['temperature']:.2f} top_k {r['top_k']}: best56 {m['best56']:.3f} "
              f"curve {m['curve']:.3f} balanced {m['balanced_dtw']:.3f} / L {m['balanced_l']:.3f} "
              f"(curve L {m['curve_l']:.3f}) {r['seconds']:.0f} s", flush=True)

    rec = tune(gen, a.n, a.settings, progress=show)
    rec["model_step"] = gen.record.get("step")
    with atomic_open(a.out, "w") as f:
        json.dump(rec, f, indent=1)
    print(f"best: T {rec['best']['temperature']} top_k {rec['best']['top_k']} -> {a.out}")


if __name__ == "__main__":
    main()
