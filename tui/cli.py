"""The `smoothsynth` console script: its argument parser, the TUI command and the dispatch.

The batch subcommands live in `tui.batch` and `tui.batch_study`, which import no textual, so they
start fast.

Exit codes are part of the interface (`ExitCode`): 0 success, 2 a user mistake (bad file or
option; one line on stderr, no traceback, no output file written).
"""

from __future__ import annotations

import argparse
import sys

from engine.options import DEFAULT_GENERATOR, DTW_MODES, GENERATORS, PRESETS, STRATEGIES
from tui import batch, batch_study
from tui.batch import ExitCode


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
    sel.add_argument("--strategy", choices=STRATEGIES, default="combined",
                     help="sampling grid: affine 56, crank 56, combined 112, dense 224 (default combined)")
    weight = sel.add_mutually_exclusive_group()
    weight.add_argument("--preset", choices=tuple(PRESETS), default=None,
                        help="selection weights: curve w_c=1, balanced 0.5 (default), smooth 0")
    weight.add_argument("--weight", type=float, default=None, metavar="W_C",
                        help="w_c in [0, 1], the weight on DTW (w_s = 1 - w_c)")
    sel.add_argument("--alpha", type=float, default=0.5, help="L_smooth = alpha CV_s + (1 - alpha) J_hat")
    sel.add_argument("--generator", choices=GENERATORS, default=DEFAULT_GENERATOR,
                     help=f"candidate generator (default {DEFAULT_GENERATOR}): the learned model, "
                          "nearest neighbours in a simulated database (built and cached on first "
                          "use), or hybrid: both in one pool")
    sel.add_argument("--type", default=None, help="fix the mechanism type (e.g. RRRR)")
    sel.add_argument("--refine", type=int, default=3, metavar="K",
                     help="refine the K best candidates by least squares; they join the pool "
                          "(default 3; 0: none)")
    sel.add_argument("--no-align", action="store_true",
                     help="keep each candidate where the generator put it (the paper's pipeline)")
    sel.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")
    sel.add_argument("--dtw-mode", choices=DTW_MODES, default=None,
                     help="default: invariant (start and direction of the curve free); plain: as the paper")
    sel.add_argument("--csv", metavar="OUT", help="write the candidates as CSV ('-': standard output)")
    sel.add_argument("--json", metavar="OUT", help="write the pool as JSON ('-': standard output)")
    sel.add_argument("--svg", metavar="OUT", help="draw the selected linkage, its path and the target (SVG)")
    sel.add_argument("--dxf", metavar="OUT", help="the selected linkage and its path as DXF layers (CAD)")
    sel.add_argument("--units", choices=("mm", "cm", "m", "in"), default=None,
                     help="the curve's units, recorded in the DXF and on the SVG's scale bar")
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
    tui.add_argument("--strategy", choices=STRATEGIES, default="combined",
                     help="sampling grid (default combined; `s` cycles it)")
    weight = tui.add_mutually_exclusive_group()
    weight.add_argument("--preset", choices=tuple(PRESETS), default=None,
                        help="selection weights (default balanced; keys 1 2 3)")
    weight.add_argument("--weight", type=float, default=None, metavar="W_C", help="w_c in [0, 1]")
    tui.add_argument("--alpha", type=float, default=0.5, help="L_smooth's CV_s weight in [0, 1]")
    tui.add_argument("--generator", choices=GENERATORS, default=DEFAULT_GENERATOR,
                     help="the generator to start with (`g` cycles them)")
    tui.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")
    tui.add_argument("--model", metavar="PATH", default=None,
                     help="model weights (default engine/data/generator.pt)")
    tui.add_argument("--refine", type=int, default=3, metavar="K",
                     help="candidates refined in the background after each pool (default 3; 0: none)")
    tui.add_argument("--no-mouse", action="store_true", help="do not capture the mouse")


def _tui(args) -> int:
    import math
    import os

    import engine

    for name, value in (("--weight", args.weight), ("--alpha", args.alpha)):
        if value is not None and not (math.isfinite(value) and 0.0 <= value <= 1.0):
            print(f"smoothsynth: {name} must lie in [0, 1], got {value:g}", file=sys.stderr)
            return ExitCode.USAGE
    if args.refine < 0:
        print(f"smoothsynth: --refine must be >= 0, got {args.refine}", file=sys.stderr)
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
                         alpha=args.alpha, generator=args.generator, model=model, seed=args.seed,
                         refine=args.refine)
    app.run(mouse=not args.no_mouse)
    return int(app.return_code or 0)


def _add_evaluate_parser(sub) -> None:
    """`smoothsynth evaluate`: the aggregate study of the paper's Table 1 (engine.evaluation.study)."""
    ev = sub.add_parser("evaluate", help="the aggregate study on the validation set (paper Table 1)")
    ev.add_argument("--samples", type=int, default=500, help="validation samples 0..N-1 (default 500)")
    ev.add_argument("--strategies", default="affine,crank,combined",
                    help="comma-separated, of affine, crank, combined (default all three; one "
                         "combined pool per sample, the others are its subsets)")
    ev.add_argument("--generator", choices=GENERATORS, default=DEFAULT_GENERATOR,
                    help=f"candidate generator (default {DEFAULT_GENERATOR})")
    ev.add_argument("--stages", default="raw,aligned,refined",
                    help="comma-separated, of raw (the paper's pipeline), aligned, refined "
                         "(default all three)")
    ev.add_argument("--model", metavar="PATH", help="model weights (default engine/data/generator.pt)")
    ev.add_argument("--alpha", type=float, default=0.5, help="L_smooth = alpha CV_s + (1 - alpha) J_hat")
    ev.add_argument("--seed", type=int, default=0, help="sample i's pool uses seed + i (default 0)")
    ev.add_argument("--workers", type=int, default=None, help="local worker processes (default: CPUs)")
    ev.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask cluster (pip install 'smoothsynth[dist]')")
    ev.add_argument("--out", metavar="DIR", default="evaluation",
                    help="output folder; a stopped run resumes there (default ./evaluation)")
    ev.add_argument("--dtw", choices=DTW_MODES, default="plain",
                    help="DTW definition (default plain: the paper's)")
    ev.add_argument("--figures", type=int, metavar="SAMPLE_ID",
                    help="only draw the figures of this sample (objective space, speed profiles)")


def main(argv: list[str] | None = None) -> int:
    parser = _build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices
    if not argv or (argv[0] not in commands and argv[0] not in ("-h", "--help")):
        argv = ["tui", *argv]  # `smoothsynth` and `smoothsynth CURVE` open the TUI
    args = parser.parse_args(argv)
    if args.command == "tui":
        return int(_tui(args))
    command = {"simulate": batch.simulate, "select": batch.select, "evaluate": batch_study.evaluate,
               "train": batch_study.train}.get(args.command)
    if command is not None:
        return int(command(args))
    parser.print_help()
    return ExitCode.OK


if __name__ == "__main__":
    raise SystemExit(main())
