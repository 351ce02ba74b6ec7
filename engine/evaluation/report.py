"""The study's tables and headline comparisons (paper Table 1), and its output files.

`write_report` turns the per-sample records of `engine.evaluation.study.run_study` (sample order) into:

- ``samples.csv``: one row per sample x strategy x condition (`engine.evaluation.study.ROW_CONDITIONS`):
  sample, strategy, condition, dtw, l_smooth, candidates (the strategy's pool size; dtw and
  l_smooth blank where the pool is empty or the sample failed).
- ``table.csv`` / ``table.md``: Table 1's layout: per strategy and condition the median DTW
  with its IQR [q25, q75] and the median L_smooth with its IQR (numpy's linear percentiles
  over the samples that have a value, n of them), the paper's medians beside them; the
  ``random_mean`` row is the expectation of the random draw (each sample's pool mean).
- ``run.json``: the run's settings, versions, timings, candidate counts, headlines, table.

Headlines (`headlines`): the paper's comparisons, ours beside the paper's figure and the
target (`TARGETS` where it states one, else the paper's), with the shortfall where
ours falls short. All files are written atomically (`engine.atomic`).
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
from pathlib import Path

import numpy as np

from engine.atomic import atomic_open
from engine.evaluation.samples import RESULTS, ROW_CONDITIONS, StudyResult, sample_conditions

__all__ = ["PAPER_TABLE1", "SAMPLE_COLUMNS", "TABLE_COLUMNS", "format_headline", "headlines",
           "sample_rows", "table_markdown", "table_rows", "write_report"]

SAMPLE_COLUMNS = ("sample", "strategy", "condition", "dtw", "l_smooth", "candidates")
TABLE_COLUMNS = ("strategy", "condition", "n", "dtw_median", "dtw_q25", "dtw_q75",
                 "l_smooth_median", "l_smooth_q25", "l_smooth_q75", "paper_dtw_median",
                 "paper_l_smooth_median")

PAPER_TABLE1 = {  # (strategy, condition): (median DTW, IQR, median L_smooth, IQR), N = 500
    ("affine", "random"): (5.562, (3.25, 10.37), 0.311, (0.212, 0.551)),
    ("affine", "curve"): (1.016, (0.52, 1.92), 0.290, (0.168, 0.469)),
    ("affine", "balanced"): (1.576, (0.85, 2.93), 0.089, (0.045, 0.156)),
    ("affine", "smooth"): (4.864, (2.65, 9.02), 0.030, (0.013, 0.066)),
    ("crank", "random"): (10.009, (5.86, 18.66), 0.249, (0.170, 0.442)),
    ("crank", "curve"): (1.415, (0.73, 2.68), 0.248, (0.143, 0.401)),
    ("crank", "balanced"): (2.076, (1.12, 3.85), 0.104, (0.052, 0.182)),
    ("crank", "smooth"): (7.577, (4.12, 14.06), 0.042, (0.019, 0.092)),
    ("combined", "random"): (7.642, (4.47, 14.25), 0.294, (0.200, 0.521)),
    ("combined", "curve"): (0.961, (0.49, 1.82), 0.283, (0.164, 0.458)),
    ("combined", "balanced"): (1.199, (0.65, 2.23), 0.088, (0.044, 0.154)),
    ("combined", "smooth"): (6.188, (3.37, 11.48), 0.026, (0.012, 0.057)),
}
"""The paper's Table 1."""

CONDITION_LABELS = {"random": "Random", "random_mean": "Random (expected)", "curve": "Curve",
                    "balanced": "Balanced", "smooth": "Smooth"}

# the product's quality targets (combined pool): name -> bound
TARGETS = {("combined_curve_dtw", "combined"): 0.96,
           ("smooth_vs_random_l_smooth_reduction", "combined"): 0.91,
           ("balanced_over_curve_l_smooth", "combined"): 1 / 3,
           ("balanced_minus_curve_dtw", "combined"): 0.24}


def _num(x) -> str:
    return "" if x is None else repr(float(x))


def sample_rows(records: list[dict], strategies, seed: int) -> list[dict]:
    """samples.csv rows (SAMPLE_COLUMNS -> value; None where there is no value)."""
    rows = []
    for rec in records:
        for s in strategies:
            cond = sample_conditions(rec, s, seed)
            for c in ROW_CONDITIONS:
                d, l, _ = cond[c]
                rows.append({"sample": int(rec["sample"]), "strategy": s, "condition": c,
                             "dtw": d, "l_smooth": l, "candidates": cond["candidates"]})
    return rows


def _stats(values) -> tuple[float | None, float | None, float | None]:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], np.float64)
    if v.size == 0:
        return None, None, None
    q25, med, q75 = np.percentile(v, [25, 50, 75])
    return float(med), float(q25), float(q75)


def table_rows(rows: list[dict], strategies) -> list[dict]:
    """Table 1 rows (TABLE_COLUMNS) from samples.csv rows: per strategy, ROW_CONDITIONS."""
    out = []
    for s in strategies:
        for c in ROW_CONDITIONS:
            sel = [r for r in rows if r["strategy"] == s and r["condition"] == c]
            dm, d25, d75 = _stats(r["dtw"] for r in sel)
            lm, l25, l75 = _stats(r["l_smooth"] for r in sel)
            paper = PAPER_TABLE1.get((s, c))
            out.append({"strategy": s, "condition": c,
                        "n": sum(r["dtw"] is not None for r in sel),
                        "dtw_median": dm, "dtw_q25": d25, "dtw_q75": d75,
                        "l_smooth_median": lm, "l_smooth_q25": l25, "l_smooth_q75": l75,
                        "paper_dtw_median": paper and paper[0],
                        "paper_l_smooth_median": paper and paper[2]})
    return out


def _cell(table, s, c, col):
    for r in table:
        if r["strategy"] == s and r["condition"] == c:
            return r[col]
    return None


def _paper(s, c, col):
    p = PAPER_TABLE1.get((s, c))
    return None if p is None else p[0 if col == "dtw_median" else 2]


def headlines(table: list[dict]) -> list[dict]:
    """The paper's comparisons (dicts: name, strategy, ours, paper, target, better, meets,
    shortfall, text), for the strategies the table holds."""
    strategies = list(dict.fromkeys(r["strategy"] for r in table))
    D, L = "dtw_median", "l_smooth_median"
    defs = []  # (name, strategy, better, fn(get) -> value, text)
    for s in strategies:
        defs += [
            ("smooth_vs_random_l_smooth_reduction", s, "higher",
             lambda g, s=s: 1 - g(s, "smooth", L) / g(s, "random", L),
             f"{s}: smooth vs random, reduction of median L_smooth"),
            ("smooth_vs_random_mean_l_smooth_reduction", s, "higher",
             lambda g, s=s: 1 - g(s, "smooth", L) / g(s, "random_mean", L),
             f"{s}: smooth vs random expectation, reduction of median L_smooth"),
            ("curve_vs_random_dtw_reduction", s, "higher",
             lambda g, s=s: 1 - g(s, "curve", D) / g(s, "random", D),
             f"{s}: curve vs random, reduction of median DTW"),
            ("balanced_over_curve_l_smooth", s, "lower",
             lambda g, s=s: g(s, "balanced", L) / g(s, "curve", L),
             f"{s}: balanced / curve, median L_smooth"),
            ("balanced_minus_curve_dtw", s, "lower",
             lambda g, s=s: g(s, "balanced", D) - g(s, "curve", D),
             f"{s}: balanced - curve, median DTW"),
        ]
    if "combined" in strategies:
        defs.append(("combined_curve_dtw", "combined", "lower",
                     lambda g: g("combined", "curve", D), "combined: curve, median DTW"))
    if {"combined", "affine"} <= set(strategies):
        defs.append(("combined_minus_affine_curve_dtw", "combined", "lower",
                     lambda g: g("combined", "curve", D) - g("affine", "curve", D),
                     "combined - affine: curve, median DTW"))

    def value(fn, get):
        try:
            v = fn(get)
        except (TypeError, ZeroDivisionError):  # a missing cell (None) or a zero median
            return None
        return float(v) if math.isfinite(v) else None

    out = []
    for name, s, better, fn, text in defs:
        ours = value(fn, lambda s_, c, col: _cell(table, s_, c, col))
        paper = value(fn, _paper)
        target = TARGETS.get((name, s), paper)
        meets = shortfall = None
        if ours is not None and target is not None:
            gap = (ours - target) if better == "lower" else (target - ours)
            meets = gap <= 1e-12
            shortfall = max(gap, 0.0)
        out.append({"name": name, "strategy": s, "ours": ours, "paper": paper, "target": target,
                    "better": better, "meets": meets, "shortfall": shortfall, "text": text})
    return out


def _pct(name) -> bool:
    return name.endswith("reduction")


def format_headline(h: dict) -> str:
    """One line: text, ours, the paper's figure, the target and the shortfall."""
    def f(x):
        if x is None:
            return "n/a"
        return f"{100 * x:.1f}%" if _pct(h["name"]) else f"{x:+.3f}" if "minus" in h["name"] else f"{x:.3f}"

    line = f"{h['text']}: {f(h['ours'])} (paper {f(h['paper'])}"
    if h["target"] is not None and h["target"] != h["paper"]:
        line += f", target {'<=' if h['better'] == 'lower' else '>='} {f(h['target'])}"
    line += ")"
    if h["meets"] is True:
        line += ": meets"
    elif h["meets"] is False:
        gap = f"{100 * h['shortfall']:.1f} points" if _pct(h["name"]) else f"{h['shortfall']:.3f}"
        line += f": short by {gap}"
    return line


def table_markdown(table: list[dict], n_samples: int, dtw_mode: str) -> str:
    def f(x, nd):
        return "-" if x is None else f"{x:.{nd}f}"

    lines = [(f"Median DTW ({dtw_mode}) and L_smooth with interquartile range, N = {n_samples} "
              "validation samples (paper: Table 1, N = 500)."), "",
             "| Strategy | Condition | Median DTW | IQR | Median L_smooth | IQR | n | Paper DTW | Paper L_smooth |",
             "|---|---|---:|---|---:|---|---:|---:|---:|"]
    last = None
    for r in table:
        s = r["strategy"].capitalize() if r["strategy"] != last else ""
        last = r["strategy"]
        lines.append(
            f"| {s} | {CONDITION_LABELS[r['condition']]} | {f(r['dtw_median'], 3)} | "
            f"[{f(r['dtw_q25'], 2)}, {f(r['dtw_q75'], 2)}] | {f(r['l_smooth_median'], 3)} | "
            f"[{f(r['l_smooth_q25'], 3)}, {f(r['l_smooth_q75'], 3)}] | {r['n']} | "
            f"{f(r['paper_dtw_median'], 3)} | {f(r['paper_l_smooth_median'], 3)} |")
    return "\n".join(lines) + "\n"


def _csv_text(columns, rows) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (_num(v) if isinstance(v, float) or (v is None) else v) for k, v in r.items()})
    return buf.getvalue()


def _write(path: Path, text: str) -> None:
    with atomic_open(path, newline="") as fh:
        fh.write(text)


def write_report(out: Path, records: list[dict], strategies, seed: int, run: dict,
                 t_start: float) -> StudyResult:
    """Compute the tables and headlines of `records` and write the study's files into `out`."""
    rows = sample_rows(records, strategies, seed)
    table = table_rows(rows, strategies)
    heads = headlines(table)
    mode = run["settings"]["dtw_mode"]
    md = table_markdown(table, len(records), mode)
    md += "\nHeadline comparisons (ours vs the paper):\n\n" + "".join(
        f"- {format_headline(h)}\n" for h in heads)
    if run["errors"]:
        md += f"\n{len(run['errors'])} samples failed (no candidates): see run.json.\n"
    files = {"samples": out / "samples.csv", "table_csv": out / "table.csv",
             "table_md": out / "table.md", "run": out / "run.json",
             "results": out / RESULTS}
    _write(files["samples"], _csv_text(SAMPLE_COLUMNS, rows))
    _write(files["table_csv"], _csv_text(TABLE_COLUMNS, table))
    _write(files["table_md"], md)
    run = {**run, "wall_s": time.perf_counter() - t_start, "headlines": heads, "table": table}
    _write(files["run"], json.dumps(run, indent=1, allow_nan=False) + "\n")
    return StudyResult(records=records, table=table, headlines=heads, run=run, files=files)
