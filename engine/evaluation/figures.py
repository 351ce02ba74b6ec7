"""Figures of one validation sample of the study (the paper's Figs. 3-5): `make_figures`.

The sample's combined pool is synthesized again exactly as `engine.evaluation.study.run_study` does
(seed + sample, one torch thread), so the figures show the study's own candidates. Per
strategy (its subset of the combined pool):

- objective space: every candidate (DTW, L_smooth), the Pareto front of the strategy's
  candidates (dashed in the PNG) and the picks of the presets curve (C), balanced (B) and
  smooth (S), selected within the strategy's candidates (Figs. 3 and 4);
- the speed profiles s_t / s_bar (`engine.metrics.smoothness.speed_profile`) of the three picks against
  the fraction of the simulated arc (Fig. 5, bottom row).

As text (plotext, no colour codes) in ``DIR/figure_<id>.txt``, and as PNG
(``figure_<id>_objective.png``, ``figure_<id>_speed.png``) when matplotlib is importable (the
optional extra ``plots``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from engine.atomic import atomic_open
from engine.evaluation.samples import (
    STUDY_STRATEGIES,
    check_strategies,
    load_valset,
    one_torch_thread,
    resolve_generator,
    sample_pool,
    target_of,
)
from engine.metrics.smoothness import speed_profile
from engine.options import DEFAULT_GENERATOR
from engine.synthesis.sampling import describe
from engine.synthesis.selection import PRESETS, pareto_front, select, weights_for

__all__ = ["make_figures", "strategy_view"]

MARKS = {"curve": "C", "balanced": "B", "smooth": "S"}


def strategy_view(pool, strategy: str) -> dict:
    """A strategy's subset of a combined pool: candidates, dtw, l_smooth, the Pareto front
    (indices into the subset, by DTW), preset -> pick index (within the subset) and preset ->
    the pick's speed profile s_t / s_bar."""
    cands = [c for c in pool.candidates if strategy == "combined" or c.strategy == strategy]
    d = np.asarray([c.dtw for c in cands], np.float64)
    l = np.asarray([c.l_smooth for c in cands], np.float64)
    picks = {p: int(select(d, l, weights_for(p))) for p in PRESETS} if cands else {}
    speeds = {p: speed_profile(cands[j].trajectory) for p, j in picks.items()}
    return {"strategy": strategy, "candidates": cands, "dtw": d, "l_smooth": l,
            "front": pareto_front(d, l), "picks": picks, "speeds": speeds}


def _text_figures(sample: int, views: list[dict], width: int, height: int) -> str:
    import plotext as plt

    parts = []
    for v in views:
        s, d, l = v["strategy"], v["dtw"], v["l_smooth"]
        head = f"sample {sample}, {s}: {len(d)} candidates, {len(v['front'])} on the Pareto front"
        if not len(d):
            parts.append(head + "\n")
            continue
        plt.clear_figure()
        plt.plot_size(width, height)
        plt.theme("clear")
        plt.scatter(d.tolist(), l.tolist(), marker="dot", label="candidates")
        f = v["front"]
        plt.plot(d[f].tolist(), l[f].tolist(), label="Pareto front")
        for p, j in v["picks"].items():
            plt.scatter([float(d[j])], [float(l[j])], marker=MARKS[p], label=p)
        plt.title(f"Objective space: sample {sample}, {s} pool")
        plt.xlabel("DTW")
        plt.ylabel("L_smooth")
        obj = plt.uncolorize(plt.build())
        plt.clear_figure()
        plt.plot_size(width, height)
        plt.theme("clear")
        for p, sp in v["speeds"].items():
            plt.plot(np.linspace(0, 1, len(sp)).tolist(), sp.tolist(), label=p, marker=MARKS[p])
        plt.title(f"Speed profiles of the picks: sample {sample}, {s} pool")
        plt.xlabel("fraction of simulated arc")
        plt.ylabel("s_t / s_bar")
        spd = plt.uncolorize(plt.build())
        plt.clear_figure()
        lines = [head]
        for p, j in v["picks"].items():
            c, sp = v["candidates"][j], v["speeds"][p]
            lines.append(f"  {MARKS[p]} {p:8s} id {c.id:3d} {c.strategy:6s} {describe(c.params):18s} {c.mech_type:7s}"
                         f" DTW {c.dtw:.3f}  L_smooth {c.l_smooth:.4f}  peak speed {sp.max():.2f} x mean")
        parts.append("\n".join(lines) + "\n\n" + obj.rstrip() + "\n\n" + spd.rstrip() + "\n")
    return "\n".join(parts)


def _png_figures(out: Path, sample: int, views: list[dict]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as mpl

    files = []
    n = len(views)
    for kind in ("objective", "speed"):
        fig, axes = mpl.subplots(1, n, figsize=(5 * n, 4), squeeze=False)
        for ax, v in zip(axes[0], views):
            d, l = v["dtw"], v["l_smooth"]
            if kind == "objective":
                ax.scatter(d, l, s=12, alpha=0.6, label="candidates")
                f = v["front"]
                ax.plot(d[f], l[f], "k--", lw=1, label="Pareto front")
                for p, j in v["picks"].items():
                    ax.scatter([d[j]], [l[j]], marker="*", s=150, zorder=3, label=f"{p} ({MARKS[p]})")
                    ax.annotate(MARKS[p], (d[j], l[j]), textcoords="offset points", xytext=(6, 6))
                ax.set_xlabel("DTW")
                ax.set_ylabel("L_smooth")
            else:
                for p, sp in v["speeds"].items():
                    ax.plot(np.linspace(0, 1, len(sp)), sp, label=p)
                ax.set_xlabel("fraction of simulated arc")
                ax.set_ylabel("s_t / s_bar")
            ax.set_title(f"sample {sample}, {v['strategy']}")
            ax.legend(fontsize=8)
        fig.tight_layout()
        path = out / f"figure_{sample}_{kind}.png"
        try:
            with atomic_open(path, "wb") as fh:
                fig.savefig(fh, format="png", dpi=120)
        finally:
            mpl.close(fig)
        files.append(path)
    return files


def make_figures(out_dir, sample: int, *, strategies=STUDY_STRATEGIES, generator=DEFAULT_GENERATOR, model=None,
                 alpha: float = 0.5, seed: int = 0, dtw_mode: str = "plain", steps: int = 360,
                 valset=None, width: int = 100, height: int = 28) -> dict:
    """The figures of validation sample `sample` (module doc), written into `out_dir`.

    Returns {"text": the text figures, "files": paths written, "png": None when PNGs were
    written, else why they were skipped}. ValueError for a bad sample or setting.
    """
    strategies = check_strategies(strategies)
    vs = load_valset(valset)
    n = len(vs["curve"])
    if isinstance(sample, bool) or int(sample) != sample or not 0 <= sample < n:
        raise ValueError(f"sample must be an integer in [0, {n - 1}], got {sample!r}")
    sample = int(sample)
    gen, _ = resolve_generator(generator, model)
    params = {"seed": int(seed), "alpha": float(alpha), "dtw_mode": dtw_mode, "steps": int(steps)}
    with one_torch_thread():  # as in the study's workers: the same pool
        pool = sample_pool(sample, target_of(vs, sample), params, gen)
    views = [strategy_view(pool, s) for s in strategies]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    text = _text_figures(sample, views, width, height)
    files = [out / f"figure_{sample}.txt"]
    with atomic_open(files[0]) as fh:
        fh.write(text)
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return {"text": text, "files": files,
                "png": "matplotlib is not installed (pip install 'smoothsynth[plots]')"}
    files += _png_figures(out, sample, views)
    return {"text": text, "files": files, "png": None}
