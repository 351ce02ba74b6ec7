"""The study's tables and headline comparisons (paper Table 1), and its output files.

`write_report` turns the per-sample records of `engine.evaluation.study.run_study` (sample order) into:

- ``samples.csv``: one row per sample x stage x strategy x condition
  (`engine.evaluation.stages.STAGES`, `engine.evaluation.samples.ROW_CONDITIONS`): sample,
  stage, generator, strategy, condition, dtw, l_smooth, candidates (the strategy's pool size;
  dtw and l_smooth blank where the pool is empty or the sample failed). The refined stage has
  rows for `engine.evaluation.stages.REFINED_STRATEGIES` only.
- ``table.csv`` / ``table.md``: Table 1's layout for each stage: per strategy and condition
  the median DTW with its IQR [q25, q75] and the median L_smooth with its IQR (numpy's linear
  percentiles over the samples that have a value, n of them), the paper's medians beside them;
  the ``random_mean`` row is the expectation of the random draw (each sample's pool mean).
  table.md also gives the floor: the median DTW of each curve's own mechanism.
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
from engine.evaluation.stages import REFINED_STRATEGIES

__all__ = ["PAPER_TABLE1", "SAMPLE_COLUMNS", "TABLE_COLUMNS", "format_headline", "headlines",
           "sample_rows", "table_markdown", "table_rows", "write_report"]

SAMPLE_COLUMNS = ("sample", "stage", "generator", "strategy", "condition", "dtw", "l_smooth",
                  "candidates")
TABLE_COLUMNS = ("stage", "strategy", "condition", "n", "dtw_median", "dtw_q25", "dtw_q75",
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

# the product's quality targets (combined pool): (name, strategy, stage) -> bound; the raw
# stage is held to the paper's figures
TARGETS = {("combined_curve_dtw", "combined", "raw"): 0.96,
           ("smooth_vs_random_l_smooth_reduction", "combined", "raw"): 0.91,
           ("balanced_over_curve_l_smooth", "combined", "raw"): 1 / 3,
           ("balanced_minus_curve_dtw", "combined", "raw"): 0.24,
           ("combined_curve_dtw", "combined", "aligned"): 0.55,
           ("combined_curve_dtw", "combined", "refined"): 0.30,
           ("smooth_vs_random_l_smooth_reduction", "combined", "refined"): 0.91,
           ("balanced_over_curve_l_smooth", "combined", "refined"): 0.5,
           ("balanced_minus_curve_dtw", "combined", "refined"): 0.24}


def stage_strategies(stage: str, strategies) -> list[str]:
    """The strategies a stage has rows for."""
    return [s for s in strategies if stage != "refined" or s in REFINED_STRATEGIES]


def _num(x) -> str:
    return "" if x is None else repr(float(x))


def sample_rows(records: list[dict], strategies, seed: int, stages=("raw",),
                generator: str = "model") -> list[dict]:
    """samples.csv rows (SAMPLE_COLUMNS -> value; None where there is no value)."""
    rows = []
    for rec in records:
        for stage in stages:
            for s in stage_strategies(stage, strategies):
                cond = sample_conditions(rec, s, seed, stage)
                for c in ROW_CONDITIONS:
                    d, l, _ = cond[c]
                    rows.append({"sample": int(rec["sample"]), "stage": stage, "generator": generator,
                                 "strategy": s, "condition": c, "dtw": d, "l_smooth": l,
                                 "candidates": cond["candidates"]})
    return rows


def _stats(values) -> tuple[float | None, float | None, float | None]:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], np.float64)
    if v.size == 0:
        return None, None, None
    q25, med, q75 = np.percentile(v, [25, 50, 75])
    return float(med), float(q25), float(q75)


def table_rows(rows: list[dict], strategies, stages=("raw",)) -> list[dict]:
    """Table 1 rows (TABLE_COLUMNS) from samples.csv rows: per stage and strategy, ROW_CONDITIONS."""
    out = []
    for stage, s, c in ((st, s, c) for st in stages for s in stage_strategies(st, strategies)
                        for c in ROW_CONDITIONS):
        sel = [r for r in rows if r["stage"] == stage and r["strategy"] == s and r["condition"] == c]
        dm, d25, d75 = _stats(r["dtw"] for r in sel)
        lm, l25, l75 = _stats(r["l_smooth"] for r in sel)
        paper = PAPER_TABLE1.get((s, c))
        out.append({"stage": stage, "strategy": s, "condition": c,
                    "n": sum(r["dtw"] is not None for r in sel),
                    "dtw_median": dm, "dtw_q25": d25, "dtw_q75": d75,
                    "l_smooth_median": lm, "l_smooth_q25": l25, "l_smooth_q75": l75,
                    "paper_dtw_median": paper and paper[0],
                    "paper_l_smooth_median": paper and paper[2]})
    return out


def _cell(table, stage, s, c, col):
    for r in table:
        if r["stage"] == stage and r["strategy"] == s and r["condition"] == c:
            return r[col]
    return None


def _paper(s, c, col):
    p = PAPER_TABLE1.get((s, c))
    return None if p is None else p[0 if col == "dtw_median" else 2]


def headlines(table: list[dict]) -> list[dict]:
    """The paper's comparisons (dicts: name, stage, strategy, ours, paper, target, better,
    meets, shortfall, text), for each stage and the strategies the table holds."""
    out = []
    for stage in dict.fromkeys(r["stage"] for r in table):
        out += _stage_headlines([r for r in table if r["stage"] == stage], stage)
    return out


def _stage_headlines(table: list[dict], stage: str) -> list[dict]:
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
        ours = value(fn, lambda s_, c, col: _cell(table, stage, s_, c, col))
        paper = value(fn, _paper)
        target = TARGETS.get((name, s, stage), paper)
        meets = shortfall = None
        if ours is not None and target is not None:
            gap = (ours - target) if better == "lower" else (target - ours)
            meets = gap <= 1e-12
            shortfall = max(gap, 0.0)
        out.append({"name": name, "stage": stage, "strategy": s, "ours": ours, "paper": paper,
                    "target": target, "better": better, "meets": meets, "shortfall": shortfall,
                    "text": f"{stage}, {text}"})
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


def _stage_markdown(table: list[dict]) -> list[str]:
    def f(x, nd):
        return "-" if x is None else f"{x:.{nd}f}"

    lines = ["| Strategy | Condition | Median DTW | IQR | Median L_smooth | IQR | n | Paper DTW | Paper L_smooth |",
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
    return lines


STAGE_TITLES = {"raw": "raw (the paper's pipeline exactly)",
                "aligned": "aligned (every candidate moved, turned and scaled to the target)",
                "refined": "refined (each pick's top 3 refined for its weights, then selected again)"}


def table_markdown(table: list[dict], n_samples: int, dtw_mode: str, floor=None) -> str:
    """table.md's tables, one per stage, and the floor (median, q25, q75 or None)."""
    lines = [(f"Median DTW ({dtw_mode}) and L_smooth with interquartile range, N = {n_samples} "
              "validation samples (paper: Table 1, N = 500).")]
    if floor is not None and floor[0] is not None:
        lines += ["", f"Floor: each validation curve's own mechanism against its target, median DTW "
                      f"{floor[0]:.3f} [{floor[1]:.2f}, {floor[2]:.2f}] (an exact reconstruction's score)."]
    for stage in dict.fromkeys(r["stage"] for r in table):
        lines += ["", f"Stage {STAGE_TITLES.get(stage, stage)}:", ""]
        lines += _stage_markdown([r for r in table if r["stage"] == stage])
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
                 t_start: float, stages=("raw",), generator: str = "model") -> StudyResult:
    """Compute the tables and headlines of `records` and write the study's files into `out`."""
    rows = sample_rows(records, strategies, seed, stages, generator)
    table = table_rows(rows, strategies, stages)
    heads = headlines(table)
    mode = run["settings"]["dtw_mode"]
    floor = _stats(r.get("floor") for r in records)
    md = table_markdown(table, len(records), mode, floor)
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
    run = {**run, "wall_s": time.perf_counter() - t_start, "headlines": heads, "table": table,
           "floor_dtw": {"median": floor[0], "q25": floor[1], "q75": floor[2]}}
    _write(files["run"], json.dumps(run, indent=1, allow_nan=False) + "\n")
    return StudyResult(records=records, table=table, headlines=heads, run=run, files=files)
