"""The `smoothsynth` console script. Batch subcommands import no textual, so they start fast.

Exit codes are part of the interface (`ExitCode`): 0 success, 2 a user mistake (bad file or
option; one line on stderr, no traceback, no output file written).
"""

from __future__ import annotations

import argparse
import csv
import sys
from enum import IntEnum


class ExitCode(IntEnum):
    OK = 0
    FAILURE = 1
    USAGE = 2


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, status 2
        print(f"smoothsynth: {message}", file=sys.stderr)
        raise SystemExit(ExitCode.USAGE)


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="smoothsynth", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)
    sim = sub.add_parser("simulate", help="simulate mechanisms from a CSV or JSON file")
    sim.add_argument("mechs", help="JSON list of {type, joints} or DSL strings, or CSV")
    sim.add_argument("--steps", type=int, default=360, help="poses per crank turn (default 360)")
    sim.add_argument("--out", help="write coupler paths to this CSV (default: standard output)")
    sel = sub.add_parser("select", help="synthesize a candidate pool for a curve and select one")
    sel.add_argument("curve", help="target curve file (CSV/TSV/JSON/NPY/SVG, user units)")
    sel.add_argument("--strategy", choices=("affine", "crank", "combined", "dense"), default="combined",
                     help="sampling grid: affine 56, crank 56, combined 112, dense 224 (default combined)")
    weight = sel.add_mutually_exclusive_group()
    weight.add_argument("--preset", choices=("curve", "balanced", "smooth"), default=None,
                        help="selection weights: curve w_c=1, balanced 0.5 (default), smooth 0")
    weight.add_argument("--weight", type=float, default=None, metavar="W_C",
                        help="w_c in [0, 1], the weight on DTW (w_s = 1 - w_c)")
    sel.add_argument("--alpha", type=float, default=0.5, help="L_smooth = alpha CV_s + (1 - alpha) J_hat")
    sel.add_argument("--generator", choices=("model", "retrieval"), default="model",
                     help="candidate generator: the learned model (default) or nearest neighbours "
                          "in a simulated database (built and cached on first use)")
    sel.add_argument("--type", default=None, help="fix the mechanism type (e.g. RRRR)")
    sel.add_argument("--refine", action="store_true", help="locally refine the selected candidate")
    sel.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")
    sel.add_argument("--dtw-mode", choices=("plain", "invariant"), default=None,
                     help="default: invariant for a closed target, plain for an open one")
    sel.add_argument("--csv", metavar="OUT", help="write the candidates as CSV ('-': standard output)")
    sel.add_argument("--json", metavar="OUT", help="write the pool as JSON ('-': standard output)")
    sel.add_argument("--selected-only", action="store_true", help="CSV/JSON hold only the selection")
    sel.add_argument("--model", metavar="PATH", help="model weights (default engine/data/generator.pt)")
    tr = sub.add_parser("train", help="train (or resume training) the generative model")
    tr.add_argument("out_dir", help="folder for ckpt.pt (resumable) and model.pt (shippable)")
    tr.add_argument("--steps", type=int, default=14000, help="optimizer steps (schedule length)")
    tr.add_argument("--batch-size", type=int, default=256)
    tr.add_argument("--lr", type=float, default=1e-3)
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--val-every", type=int, default=1000)
    tr.add_argument("--ckpt-every", type=int, default=250)
    tr.add_argument("--no-resume", action="store_true", help="start over even if ckpt.pt exists")
    _add_tui_parser(sub)
    _add_evaluate_parser(sub)
    return parser


def _add_tui_parser(sub) -> None:
    """`smoothsynth tui [CURVE]` (also `smoothsynth [CURVE]`): the Textual app."""
    tui = sub.add_parser("tui", help="explore a curve's candidates in the terminal (the default)")
    tui.add_argument("curve", nargs="?", default=None,
                     help="target curve file (default: sample_curves/fourbar_crank_rocker.csv)")
    tui.add_argument("--strategy", choices=("affine", "crank", "combined", "dense"), default="combined",
                     help="sampling grid (default combined; `s` cycles it)")
    weight = tui.add_mutually_exclusive_group()
    weight.add_argument("--preset", choices=("curve", "balanced", "smooth"), default=None,
                        help="selection weights (default balanced; keys 1 2 3)")
    weight.add_argument("--weight", type=float, default=None, metavar="W_C", help="w_c in [0, 1]")
    tui.add_argument("--alpha", type=float, default=0.5, help="L_smooth's CV_s weight in [0, 1]")
    tui.add_argument("--generator", choices=("model", "retrieval"), default="model",
                     help="the generator to start with (`g` cycles them)")
    tui.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")
    tui.add_argument("--model", metavar="PATH", default=None,
                     help="model weights (default engine/data/generator.pt)")
    tui.add_argument("--no-mouse", action="store_true", help="do not capture the mouse")


def _tui(args) -> int:
    import math
    import os

    import engine

    for name, value in (("--weight", args.weight), ("--alpha", args.alpha)):
        if value is not None and not (math.isfinite(value) and 0.0 <= value <= 1.0):
            print(f"smoothsynth: {name} must lie in [0, 1], got {value:g}", file=sys.stderr)
            return ExitCode.USAGE
    from tui.app import SAMPLE_CURVE, SmoothSynthApp

    curve = args.curve or SAMPLE_CURVE
    try:
        engine.load_curve(curve)
    except engine.CurveError as exc:
        print(f"smoothsynth: {exc}", file=sys.stderr)
        return ExitCode.USAGE
    model = args.model or os.environ.get("SMOOTHSYNTH_MODEL")  # the env var: for tests
    app = SmoothSynthApp(curve, strategy=args.strategy, preset=args.preset, weight=args.weight,
                         alpha=args.alpha, generator=args.generator, model=model, seed=args.seed)
    app.run(mouse=not args.no_mouse)
    return int(app.return_code or 0)


def _add_evaluate_parser(sub) -> None:
    """`smoothsynth evaluate`: the aggregate study of the paper's Table 1 (engine.study)."""
    ev = sub.add_parser("evaluate", help="the aggregate study on the validation set (paper Table 1)")
    ev.add_argument("--samples", type=int, default=500, help="validation samples 0..N-1 (default 500)")
    ev.add_argument("--strategies", default="affine,crank,combined",
                    help="comma-separated, of affine, crank, combined (default all three; one "
                         "combined pool per sample, the others are its subsets)")
    ev.add_argument("--generator", choices=("model", "retrieval"), default="model", help="candidate generator")
    ev.add_argument("--model", metavar="PATH", help="model weights (default engine/data/generator.pt)")
    ev.add_argument("--alpha", type=float, default=0.5, help="L_smooth = alpha CV_s + (1 - alpha) J_hat")
    ev.add_argument("--seed", type=int, default=0, help="sample i's pool uses seed + i (default 0)")
    ev.add_argument("--workers", type=int, default=None, help="local worker processes (default: CPUs)")
    ev.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask cluster (pip install 'smoothsynth[dist]')")
    ev.add_argument("--out", metavar="DIR", default="evaluation",
                    help="output folder; a stopped run resumes there (default ./evaluation)")
    ev.add_argument("--dtw", choices=("plain", "invariant"), default="plain",
                    help="DTW definition (default plain: the paper's)")
    ev.add_argument("--figures", type=int, metavar="SAMPLE_ID",
                    help="only draw the figures of this sample (objective space, speed profiles)")


def _evaluate(args) -> int:
    import math

    def fail(message) -> int:
        print(f"smoothsynth: {' '.join(str(message).split())}", file=sys.stderr)
        return ExitCode.USAGE

    if not (math.isfinite(args.alpha) and 0.0 <= args.alpha <= 1.0):
        return fail(f"--alpha must lie in [0, 1], got {args.alpha:g}")
    strategies = [s.strip() for s in args.strategies.split(",") if s.strip()]
    settings = {"strategies": strategies, "generator": args.generator, "model": args.model,
                "alpha": args.alpha, "seed": args.seed, "dtw_mode": args.dtw}
    try:
        from engine.model.generator import ModelFileError
        from engine.pipeline import get_generator

        if args.generator == "model":
            get_generator(args.model)  # a missing or broken file: one line, before any work
    except (FileNotFoundError, ModelFileError) as exc:
        return fail(exc)
    from rich.console import Console

    console = Console()
    if not console.is_terminal:  # a log or a pipe: room for the table
        console.width = max(console.width, 120)
    if args.figures is not None:
        from engine.study_figures import make_figures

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

    from engine.study import run_study

    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                  TextColumn("{task.fields[info]}"), console=console) as bar:
        task = bar.add_task("evaluate", total=args.samples, info="starting")

        def show(done, total, rate, eta) -> None:
            left = "" if eta is None else f", {int(eta) // 60}:{int(eta) % 60:02d} left"
            bar.update(task, completed=done, total=total, info=f"{rate:.0f} candidates/s{left}")

        try:
            res = run_study(args.out, samples=args.samples, workers=args.workers,
                            scheduler=args.scheduler, progress=show, **settings)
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
    _print_study(console, res)
    return ExitCode.OK


def _print_study(console, res) -> None:
    from rich import box
    from rich.table import Table

    from engine.study_report import CONDITION_LABELS, format_headline

    def f(x, nd):
        return "-" if x is None else f"{x:.{nd}f}"

    run = res.run
    table = Table(title=f"Median DTW ({run['settings']['dtw_mode']}) and L_smooth [IQR], "
                        f"N = {len(res.records)} (paper Table 1: N = 500)", box=box.SIMPLE_HEAD,
                  pad_edge=False)
    for col in ("strategy", "condition", "DTW [IQR]", "L_smooth [IQR]", "paper", "paper"):
        table.add_column(col, justify="left" if col in ("strategy", "condition") else "right", no_wrap=True)
    labels = {**CONDITION_LABELS, "random_mean": "E(random)"}
    last = None
    for r in res.table:
        table.add_row(r["strategy"] if r["strategy"] != last else "", labels[r["condition"]],
                      f"{f(r['dtw_median'], 3)} [{f(r['dtw_q25'], 2)}, {f(r['dtw_q75'], 2)}]",
                      f"{f(r['l_smooth_median'], 3)} [{f(r['l_smooth_q25'], 3)}, {f(r['l_smooth_q75'], 3)}]",
                      f(r["paper_dtw_median"], 3), f(r["paper_l_smooth_median"], 3))
        last = r["strategy"]
    console.print(table)
    for h in res.headlines:
        style = "green" if h["meets"] else "red" if h["meets"] is False else None
        console.print(format_headline(h), style=style, markup=False, highlight=False, soft_wrap=True)
    rate = run["candidates_per_s"]
    console.print(f"{run['samples_computed']} samples computed, {run['samples_resumed']} resumed; "
                  f"{run['candidates_evaluated']} candidates evaluated"
                  + (f", {rate:.0f} candidates/s" if rate else "") + f"; {run['wall_s']:.1f} s ({run['settings']['backend']})",
                  soft_wrap=True)
    if run["errors"]:
        console.print(f"{len(run['errors'])} samples failed: see {res.files['run']}", style="yellow")
    console.print("wrote " + ", ".join(str(res.files[k]) for k in ("table_md", "table_csv", "samples", "run")),
                  markup=False, soft_wrap=True)


def _train(args) -> int:
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from engine.model.train import train

    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                  TimeRemainingColumn(), TextColumn("{task.fields[info]}")) as bar:
        task = bar.add_task("training", total=args.steps, info="")

        def show(info: dict) -> None:
            text = f"loss {info['loss']:.3f} {info['samples_per_s']:.0f}/s" if "loss" in info else ""
            if "val" in info:
                text += " | val " + " ".join(f"{k} {v:.3f}" for k, v in info["val"].items())
                bar.console.print(f"step {info['step']}: {text}")
            bar.update(task, completed=info["step"], info=text)

        rec = train(args.out_dir, steps=args.steps, batch_size=args.batch_size, lr=args.lr,
                    seed=args.seed, resume=not args.no_resume, val_every=args.val_every,
                    ckpt_every=args.ckpt_every, progress=show)
    print(f"done: {rec.get('step')} steps; weights in {args.out_dir}/model.pt")
    return ExitCode.OK


def _simulate(args) -> int:
    import numpy as np

    import engine
    from engine.atomic import atomic_open
    from engine.mech_io import MechFileError, load_mechanisms

    if args.steps < 4:
        print(f"smoothsynth: --steps must be >= 4, got {args.steps}", file=sys.stderr)
        return ExitCode.USAGE
    try:
        mechs = load_mechanisms(args.mechs)
    except MechFileError as exc:
        print(f"smoothsynth: {exc}", file=sys.stderr)
        return ExitCode.USAGE
    motions = [engine.simulate(m, steps=args.steps) for m in mechs]

    def write(fh) -> None:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["id", "type", "closed", "step", "crank_deg", "x", "y"])
        for i, (m, mo) in enumerate(zip(mechs, motions)):
            for k, (angle, (x, y)) in enumerate(zip(np.degrees(mo.crank_angles), mo.coupler)):
                w.writerow([i, m.mech_type, int(mo.closed), k, f"{angle:.6g}", repr(float(x)), repr(float(y))])

    if args.out:
        try:
            with atomic_open(args.out, newline="") as fh:
                write(fh)
        except OSError as exc:
            print(f"smoothsynth: {args.out}: cannot write ({exc.strerror or exc})", file=sys.stderr)
            return ExitCode.USAGE
    else:
        write(sys.stdout)
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"{len(mechs)} mechanisms, {args.steps} steps per crank turn")
    for col in ("id", "type", "closed", "poses", "crank range (deg)", "L_smooth"):
        table.add_column(col, justify="right" if col not in ("type",) else "left")
    for i, (m, mo) in enumerate(zip(mechs, motions)):
        deg = np.degrees(mo.crank_angles)
        loss = f"{engine.smoothness(mo.coupler).loss:.4f}" if mo.moves else "-"
        table.add_row(str(i), m.mech_type, "yes" if mo.closed else "no", str(mo.n_valid),
                      f"{deg[0]:.0f} .. {deg[-1]:.0f}", loss)
    Console(stderr=not args.out).print(table)
    return ExitCode.OK


def _retrieval_generator():
    """`engine.retrieval.get_retrieval`, with a rich progress bar on stderr while its database
    is built (first use only; a cached database loads silently)."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    from engine.retrieval import get_retrieval

    state = {}

    def show(done: int, total: int) -> None:
        if "bar" not in state:
            state["bar"] = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                                    TimeRemainingColumn(), console=Console(stderr=True))
            state["bar"].start()
            state["task"] = state["bar"].add_task("building the retrieval database (once)", total=total)
        state["bar"].update(state["task"], completed=done)

    try:
        return get_retrieval(progress=show)
    finally:
        if "bar" in state:
            state["bar"].stop()


def _select(args) -> int:
    import json
    import math
    from pathlib import Path

    import engine
    from engine.atomic import atomic_open
    from engine.pipeline import check_mech_type, get_generator, synthesize
    from engine.sampling import describe

    def fail(message) -> int:
        text = " ".join(str(message).split())
        print(f"smoothsynth: {text}", file=sys.stderr)
        return ExitCode.USAGE

    for name, value in (("--weight", args.weight), ("--alpha", args.alpha)):
        if value is not None and not (math.isfinite(value) and 0.0 <= value <= 1.0):
            return fail(f"{name} must lie in [0, 1], got {value:g}")
    try:
        mech_type = check_mech_type(args.type)
    except ValueError as exc:
        return fail(exc)
    if args.csv == "-" and args.json == "-":
        return fail("only one of --csv and --json can write to standard output")
    for opt, out in (("--csv", args.csv), ("--json", args.json)):
        if out and out != "-" and not Path(out).resolve().parent.is_dir():
            return fail(f"{opt} {out}: no such directory")
    try:
        curve = engine.load_curve(args.curve)
    except engine.CurveError as exc:
        return fail(exc)
    if args.generator == "retrieval":
        if args.model:
            return fail("--model applies to --generator model only")
        gen = _retrieval_generator()
    else:
        from engine.model.generator import ModelFileError

        try:
            gen = get_generator(args.model)
        except (FileNotFoundError, ModelFileError) as exc:
            return fail(exc)
    try:
        pool = synthesize(curve, strategy=args.strategy, generator=gen, preset=args.preset,
                          weights=args.weight, alpha=args.alpha, mech_type=mech_type,
                          refine=args.refine, seed=args.seed, dtw_mode=args.dtw_mode)
    except ValueError as exc:  # e.g. a curve the fit cannot use
        return fail(exc)
    if pool.selected is None:
        lost = ", ".join(f"{k} {v}" for k, v in pool.dropped.items() if v)
        print(f"smoothsynth: no candidate survived ({lost}); nothing written", file=sys.stderr)
        return ExitCode.FAILURE

    def write_csv(fh) -> None:
        pool.write_csv(fh, args.selected_only)

    text = json.dumps(pool.to_dict(args.selected_only), allow_nan=False) + "\n" if args.json else None
    for out, write in ((args.csv, write_csv), (args.json, lambda fh: fh.write(text))):
        if not out:
            continue
        if out == "-":
            write(sys.stdout)
            sys.stdout.flush()
            continue
        try:
            with atomic_open(out, newline="") as fh:
                write(fh)
        except OSError as exc:
            return fail(f"{out}: cannot write ({exc.strerror or exc})")

    from rich.console import Console
    from rich.table import Table

    w = pool.weights
    dropped = sum(pool.dropped.values())
    from rich import box

    table = Table(title=f"Pareto set: {len(pool.pareto_indices)} of {len(pool)} candidates "
                        f"({pool.strategy}: {pool.grid_size} sampled, {dropped} dropped)",
                  caption=f"DTW {pool.dtw_mode}; w_c {w.w_c:g}, w_s {w.w_s:g}, alpha {pool.alpha:g}; "
                          f"* selected; {pool.timings['total']:.2f} s", box=box.SIMPLE_HEAD,
                  pad_edge=False)
    mixed = pool.strategy == "combined"  # else the title names every candidate's strategy
    for col in ("", "id", *(("strategy",) if mixed else ()), "grid point", "type", "DTW",
                "L_smooth", "score"):
        table.add_column(col, justify="left" if col in ("strategy", "grid point", "type") else "right",
                         no_wrap=True)
    for i in pool.pareto_indices:
        c = pool.candidates[i]
        table.add_row("*" if c.selected else "", str(c.id), *((c.strategy,) if mixed else ()),
                      describe(c.params), c.mech_type, f"{c.dtw:.3f}", f"{c.l_smooth:.4f}",
                      f"{c.score:.4f}", style="bold" if c.selected else None)
    console = Console(stderr="-" in (args.csv, args.json))
    console.print(table)
    c = pool.selected
    console.print(f"selected: id {c.id} ({c.strategy} {describe(c.params)}) {engine.format_dsl(c.mechanism)}")
    if pool.refinement is not None:
        r = pool.refinement
        b, a = r["before"], r["after"]
        console.print(f"refined ({r['n_evals']} evaluations, {r['seconds']:.2f} s): score {b['score']:.4f} -> "
                      f"{a['score']:.4f}, DTW {b['dtw']:.4f} -> {a['dtw']:.4f}, L_smooth "
                      f"{b['l_smooth']:.4f} -> {a['l_smooth']:.4f}")
    return ExitCode.OK


def main(argv: list[str] | None = None) -> int:
    parser = _build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices
    if not argv or (argv[0] not in commands and argv[0] not in ("-h", "--help")):
        argv = ["tui", *argv]  # `smoothsynth` and `smoothsynth CURVE` open the TUI
    args = parser.parse_args(argv)
    if args.command == "tui":
        return int(_tui(args))
    if args.command == "simulate":
        return int(_simulate(args))
    if args.command == "select":
        return int(_select(args))
    if args.command == "evaluate":
        return int(_evaluate(args))
    if args.command == "train":
        return int(_train(args))
    parser.print_help()
    return ExitCode.OK


if __name__ == "__main__":
    raise SystemExit(main())
