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
    return parser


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


def _fmt_params(params) -> str:
    """A grid point in a few characters: R<rotation deg> (tx,ty) for affine, r<radius>@<deg>
    for a crank prefix."""
    parts = []
    if "rotation_deg" in params:
        parts.append(f"R{params['rotation_deg']:g} ({params['tx']:g},{params['ty']:g})")
    if "crank_r" in params:
        parts.append(f"r{params['crank_r']:g}@{params['crank_theta_deg']:g}")
    return " ".join(parts)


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
    from engine.pool import CSV_COLUMNS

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
        try:
            gen = get_generator(args.model)
        except FileNotFoundError as exc:
            return fail(exc)
        except Exception as exc:  # a file that is not a model: torch/pickle errors of any kind
            first = str(exc).split(". ")[0][:120]
            return fail(f"{args.model or 'engine/data/generator.pt'}: not a smoothsynth model file "
                        f"({type(exc).__name__}: {first})")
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
        w = csv.DictWriter(fh, fieldnames=CSV_COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(pool.csv_rows(args.selected_only))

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
                      _fmt_params(c.params), c.mech_type, f"{c.dtw:.3f}", f"{c.l_smooth:.4f}",
                      f"{c.score:.4f}", style="bold" if c.selected else None)
    console = Console(stderr="-" in (args.csv, args.json))
    console.print(table)
    c = pool.selected
    console.print(f"selected: id {c.id} ({c.strategy} {_fmt_params(c.params)}) {engine.format_dsl(c.mechanism)}")
    if pool.refinement is not None:
        r = pool.refinement
        b, a = r["before"], r["after"]
        console.print(f"refined ({r['n_evals']} evaluations, {r['seconds']:.2f} s): score {b['score']:.4f} -> "
                      f"{a['score']:.4f}, DTW {b['dtw']:.4f} -> {a['dtw']:.4f}, L_smooth "
                      f"{b['l_smooth']:.4f} -> {a['l_smooth']:.4f}")
    return ExitCode.OK


def main(argv: list[str] | None = None) -> int:
    parser = _build_parser()
    args = parser.parse_args(argv)
    if args.command == "simulate":
        return int(_simulate(args))
    if args.command == "select":
        return int(_select(args))
    if args.command == "train":
        return int(_train(args))
    parser.print_help()
    return ExitCode.OK


if __name__ == "__main__":
    raise SystemExit(main())
