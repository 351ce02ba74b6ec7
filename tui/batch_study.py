"""The study and training commands of the console script: `evaluate` and `train`.

Like `tui.batch` they import no textual (an import contract in pyproject.toml checks it); a
user mistake prints one line on stderr and returns ExitCode.USAGE.
"""

from __future__ import annotations

import math
import sys

from tui.batch import ExitCode, fail, retrieval_generator

__all__ = ["evaluate", "print_study", "train"]


def evaluate(args) -> int:
    """`smoothsynth evaluate`: the study (or one sample's figures) with a progress bar."""
    if not (math.isfinite(args.alpha) and 0.0 <= args.alpha <= 1.0):
        return fail(f"--alpha must lie in [0, 1], got {args.alpha:g}")
    strategies = [s.strip() for s in args.strategies.split(",") if s.strip()]
    stages = [s.strip() for s in args.stages.split(",") if s.strip()]
    settings = {"strategies": strategies, "generator": args.generator, "model": args.model,
                "alpha": args.alpha, "seed": args.seed, "dtw_mode": args.dtw}
    try:
        from engine.model.checkpoint import ModelFileError
        from engine.synthesis.pipeline import get_generator

        if args.generator in ("model", "hybrid"):
            get_generator(args.model)  # a missing or broken file: one line, before any work
    except (FileNotFoundError, ModelFileError) as exc:
        return fail(exc)
    if args.generator in ("retrieval", "hybrid"):
        retrieval_generator()  # built (first use) or loaded with a progress bar, then cached
    from rich.console import Console

    console = Console()
    if not console.is_terminal:  # a log or a pipe: room for the table
        console.width = max(console.width, 120)
    if args.figures is not None:
        from engine.evaluation.figures import make_figures

        try:
            fig = make_figures(args.out, args.figures, **settings)
        except ValueError as exc:
            return fail(exc)
        print(fig["text"])
        if fig["png"]:
            console.print(f"PNG figures skipped: {fig['png']}", markup=False, soft_wrap=True)
        console.print("wrote " + ", ".join(str(p) for p in fig["files"]), markup=False, soft_wrap=True)
        return ExitCode.OK

    from rich.progress import BarColumn, Progress, TextColumn

    from engine.evaluation.study import run_study

    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                  TextColumn("{task.fields[info]}"), console=console) as bar:
        task = bar.add_task("evaluate", total=args.samples, info="starting")

        def show(done, total, rate, eta) -> None:
            left = "" if eta is None else f", {int(eta) // 60}:{int(eta) % 60:02d} left"
            bar.update(task, completed=done, total=total, info=f"{rate:.0f} candidates/s{left}")

        try:
            res = run_study(args.out, samples=args.samples, workers=args.workers,
                            scheduler=args.scheduler, progress=show, stages=stages, **settings)
        except (ValueError, ImportError) as exc:
            bar.stop()
            return fail(exc)
        except OSError as exc:  # e.g. a scheduler that does not answer, an unwritable folder
            bar.stop()
            return fail(f"{args.scheduler or args.out}: {exc}")
        except KeyboardInterrupt:
            bar.stop()
            print(f"smoothsynth: interrupted; finished samples are in {args.out}/results.jsonl, "
                  "run the same command again to resume", file=sys.stderr)
            return ExitCode.FAILURE
    print_study(console, res)
    return ExitCode.OK


def print_study(console, res) -> None:
    from rich import box
    from rich.table import Table

    from engine.evaluation.report import CONDITION_LABELS, format_headline

    def f(x, nd):
        return "-" if x is None else f"{x:.{nd}f}"

    run = res.run
    table = Table(title=f"Median DTW ({run['settings']['dtw_mode']}) and L_smooth [IQR], "
                        f"N = {len(res.records)} (paper Table 1: N = 500)", box=box.SIMPLE_HEAD,
                  pad_edge=False)
    for col in ("stage", "strategy", "condition", "DTW [IQR]", "L_smooth [IQR]", "paper", "paper"):
        table.add_column(col, justify="left" if col in ("stage", "strategy", "condition") else "right",
                         no_wrap=True)
    labels = {**CONDITION_LABELS, "random_mean": "E(random)"}
    last = last_stage = None
    for r in res.table:
        if r["stage"] != last_stage:
            last = None
        table.add_row(r["stage"] if r["stage"] != last_stage else "",
                      r["strategy"] if r["strategy"] != last else "", labels[r["condition"]],
                      f"{f(r['dtw_median'], 3)} [{f(r['dtw_q25'], 2)}, {f(r['dtw_q75'], 2)}]",
                      f"{f(r['l_smooth_median'], 3)} [{f(r['l_smooth_q25'], 3)}, {f(r['l_smooth_q75'], 3)}]",
                      f(r["paper_dtw_median"], 3), f(r["paper_l_smooth_median"], 3))
        last, last_stage = r["strategy"], r["stage"]
    console.print(table)
    floor = run.get("floor_dtw", {}).get("median")
    if floor is not None:
        console.print(f"floor (each curve's own mechanism): median DTW {floor:.3f}", soft_wrap=True)
    for h in res.headlines:
        style = "green" if h["meets"] else "red" if h["meets"] is False else None
        console.print(format_headline(h), style=style, markup=False, highlight=False, soft_wrap=True)
    rate = run["candidates_per_s"]
    console.print(f"{run['samples_computed']} samples computed, {run['samples_resumed']} resumed; "
                  f"{run['candidates_evaluated']} candidates evaluated"
                  + (f", {rate:.0f} candidates/s" if rate else "")
                  + f"; {run['wall_s']:.1f} s ({run['settings']['backend']})",
                  soft_wrap=True)
    if run["errors"]:
        console.print(f"{len(run['errors'])} samples failed: see {res.files['run']}", style="yellow")
    console.print("wrote " + ", ".join(str(res.files[k]) for k in ("table_md", "table_csv", "samples", "run")),
                  markup=False, soft_wrap=True)


def train(args) -> int:
    """`smoothsynth train`: train or resume with a progress bar."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from engine.model.train import train as train_model

    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                  TimeRemainingColumn(), TextColumn("{task.fields[info]}")) as bar:
        task = bar.add_task("training", total=args.steps, info="")

        def show(info: dict) -> None:
            text = f"loss {info['loss']:.3f} {info['samples_per_s']:.0f}/s" if "loss" in info else ""
            if "val" in info:
                text += " | val " + " ".join(f"{k} {v:.3f}" for k, v in info["val"].items())
                bar.console.print(f"step {info['step']}: {text}")
            bar.update(task, completed=info["step"], info=text)

        rec = train_model(args.out_dir, steps=args.steps, batch_size=args.batch_size, lr=args.lr,
                    seed=args.seed, resume=not args.no_resume, val_every=args.val_every,
                    ckpt_every=args.ckpt_every, progress=show)
    print(f"done: {rec.get('step')} steps; weights in {args.out_dir}/model.pt")
    return ExitCode.OK
