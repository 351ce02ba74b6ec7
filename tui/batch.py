"""The batch commands of the console script: `select` and `simulate` (`evaluate` and `train` are
in `tui.batch_study`), and what they share: exit codes, one-line errors, the retrieval database.

They import no textual (an import contract in pyproject.toml checks it), so they start fast
and run on machines without a terminal. A user mistake prints one line on stderr and returns
ExitCode.USAGE; nothing is written then (outputs go through a temporary file and a rename).
"""

from __future__ import annotations

import csv
import math
import sys
from enum import IntEnum

__all__ = ["ExitCode", "fail", "print_pool", "retrieval_generator", "select", "simulate"]


class ExitCode(IntEnum):
    """The console script's exit codes (part of its interface)."""

    OK = 0
    FAILURE = 1
    USAGE = 2


def fail(message) -> int:
    """Print `message` as one line on stderr; ExitCode.USAGE."""
    print(f"smoothsynth: {' '.join(str(message).split())}", file=sys.stderr)
    return ExitCode.USAGE


def simulate(args) -> int:
    """`smoothsynth simulate`: coupler paths of mechanisms from a file."""
    import numpy as np

    import engine
    from engine.atomic import atomic_open
    from engine.kinematics.mechanism_io import MechFileError, load_mechanisms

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


def retrieval_generator():
    """`engine.synthesis.retrieval.get_retrieval`, with a rich progress bar on stderr while its database
    is built (first use only; a cached database loads silently)."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    from engine.synthesis.retrieval import get_retrieval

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


def _check_select(args):
    """(mech_type, curve, generator) of `smoothsynth select`'s arguments; a str (the message)
    for a user mistake."""
    from pathlib import Path

    import engine
    from engine.model.checkpoint import ModelFileError
    from engine.synthesis.pipeline import check_mech_type, get_generator

    for name, value in (("--weight", args.weight), ("--alpha", args.alpha)):
        if value is not None and not (math.isfinite(value) and 0.0 <= value <= 1.0):
            return f"{name} must lie in [0, 1], got {value:g}"
    try:
        mech_type = check_mech_type(args.type)
    except ValueError as exc:
        return str(exc)
    if args.csv == "-" and args.json == "-":
        return "only one of --csv and --json can write to standard output"
    if "-" in (args.svg, args.dxf):
        return "--svg and --dxf write files, not standard output"
    for opt, out in (("--csv", args.csv), ("--json", args.json), ("--svg", args.svg), ("--dxf", args.dxf)):
        if out and out != "-" and not Path(out).resolve().parent.is_dir():
            return f"{opt} {out}: no such directory"
    try:
        curve = engine.load_curve(args.curve)
    except engine.CurveError as exc:
        return str(exc)
    if args.generator == "retrieval":
        if args.model:
            return "--model applies to --generator model or hybrid only"
        return mech_type, curve, retrieval_generator()
    try:
        model = get_generator(args.model)
    except (FileNotFoundError, ModelFileError) as exc:
        return str(exc)
    return mech_type, curve, ([model, retrieval_generator()] if args.generator == "hybrid" else model)


def _write_outputs(args, pool) -> str | None:
    """Write the CSV / JSON outputs asked for (atomically); the message of a failure."""
    import json

    from engine.atomic import atomic_open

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
            return f"{out}: cannot write ({exc.strerror or exc})"
    return _write_drawings(args, pool)


def _write_drawings(args, pool) -> str | None:
    """The selected mechanism as SVG / DXF (atomically); the message of a failure."""
    from engine.kinematics.drawing import write_dxf, write_svg

    c = pool.selected
    for out, write in ((args.svg, write_svg), (args.dxf, write_dxf)):
        if not out:
            continue
        try:
            write(out, c.mechanism, c.trajectory, pool.target, units=args.units, closed=c.closed)
        except OSError as exc:
            return f"{out}: cannot write ({exc.strerror or exc})"
    return None


def select(args) -> int:
    """`smoothsynth select`: synthesize, score and select; print the Pareto set, write outputs."""
    from rich.console import Console

    from engine.synthesis.pipeline import synthesize

    checked = _checked_and_warm(args)
    if isinstance(checked, str):
        return fail(checked)
    mech_type, curve, gen = checked
    try:
        with Console(stderr=True).status("generating") as status:  # the phase, on stderr
            pool = synthesize(curve, strategy=args.strategy, generator=gen, preset=args.preset,
                              weights=args.weight, alpha=args.alpha, mech_type=mech_type,
                              align=not args.no_align, refine=args.refine, seed=args.seed,
                              dtw_mode=args.dtw_mode, model_path=args.model, progress=status.update)
    except ValueError as exc:  # e.g. a curve the fit cannot use
        return fail(exc)
    if pool.selected is None:
        lost = ", ".join(f"{k} {v}" for k, v in pool.dropped.items() if v)
        print(f"smoothsynth: no candidate survived ({lost}); nothing written", file=sys.stderr)
        return ExitCode.FAILURE
    problem = _write_outputs(args, pool)
    if problem is not None:
        return fail(problem)
    print_pool(pool, stderr="-" in (args.csv, args.json))
    return ExitCode.OK


def _checked_and_warm(args):
    """`_check_select(args)` (which loads the model), then `engine.WarmUp`'s two stages, with a
    transient status line on stderr naming each ("compiling the simulator (first run only)");
    on a cold cache the second process compiles DTW while the model loads. Milliseconds when
    numba's cache is warm."""
    from rich.console import Console

    from engine.synthesis.warmup import WarmUp

    with Console(stderr=True).status("loading the model") as status, \
            WarmUp(lambda phase: status.update(f"{phase} (first run only)")) as warm:
        checked = _check_select(args)
        if not isinstance(checked, str):
            status.update("loading the compiled kernels")
            warm.pool()
            warm.fidelity()
    return checked


def print_pool(pool, stderr: bool) -> None:
    """The pool's Pareto set, its selection and refinement as a table (stderr or stdout)."""
    from rich import box
    from rich.console import Console
    from rich.table import Table

    import engine
    from engine.synthesis.sampling import describe

    w = pool.weights
    dropped = sum(pool.dropped.values())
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
    console = Console(stderr=stderr)
    console.print(table)
    c = pool.selected
    console.print(f"selected: id {c.id} ({c.strategy} {describe(c.params)}) {engine.format_dsl(c.mechanism)}")
    by_id = {x.id: x for x in pool.candidates}
    for r in (x for x in pool.candidates if x.strategy == "refined"):
        p = by_id[r.parent]
        console.print(f"refined #{p.id} -> #{r.id}: DTW {p.dtw:.4f} -> {r.dtw:.4f}, L_smooth "
                      f"{p.l_smooth:.4f} -> {r.l_smooth:.4f}, score {p.score:.4f} -> {r.score:.4f}")
    if "refine" in pool.timings:
        console.print(f"refinement {pool.timings['refine']:.2f} s; alignment "
                      f"{pool.timings.get('align', 0.0):.2f} s")
