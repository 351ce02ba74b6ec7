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


def main(argv: list[str] | None = None) -> int:
    parser = _build_parser()
    args = parser.parse_args(argv)
    if args.command == "simulate":
        return int(_simulate(args))
    if args.command == "train":
        return int(_train(args))
    parser.print_help()
    return ExitCode.OK


if __name__ == "__main__":
    raise SystemExit(main())
