"""The details view of one candidate: type, joints, link lengths, DSL, every metric, the
transmission angle, its generator, its placement before alignment, and for a refined
candidate the one it started from."""

from __future__ import annotations

from typing import ClassVar

from rich.console import Group
from rich.table import Table
from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import VerticalScroll
from textual.screen import ModalScreen
from textual.widgets import Footer, Static

from tui.widgets.candidate_table import fmt_params

METRICS = (
    ("dtw", "DTW to the target"), ("l_smooth", "L_smooth = a CV_s + (1-a) J_hat"),
    ("cv_s", "CV_s (speed variation)"), ("j_hat", "J_hat (normalized jerk)"),
    ("score", "score S"), ("speed_metric", "mean / peak speed"), ("sparc", "SPARC"),
    ("transmission_angle", "min transmission angle (deg)"),
)


def _num(v) -> str:
    return "-" if v is None else f"{v:.6g}"


def describe(cand, pool) -> Group:
    """A rich renderable with everything about `cand` (a Candidate of `pool`)."""
    topo = cand.mechanism.topology
    head = Table.grid(padding=(0, 2))
    head.add_column(style="bold")
    head.add_column()
    mark = "selected" if cand.selected else ("Pareto-optimal" if cand.pareto else "")
    head.add_row("candidate", f"#{cand.id} {mark}")
    head.add_row("strategy", f"{cand.strategy} {fmt_params(cand.params)}")
    head.add_row("generator", cand.generator)
    if pool.aligned and cand.dtw_raw is not None:
        head.add_row("aligned", f"DTW {cand.dtw_raw:.6g} where the generator put it, {cand.dtw:.6g} here")
    head.add_row("type", f"{cand.mech_type} ({topo.n_joints} joints)")
    head.add_row("closed path", "yes (full crank turn)" if cand.closed else "no (the crank rocks)")
    head.add_row("weights", f"w_c {pool.weights.w_c:g}, w_s {pool.weights.w_s:g}, alpha {pool.alpha:g}")
    head.add_row("DSL", Text(cand.dsl, overflow="fold"))

    metrics = Table(title="metrics", title_justify="left", show_header=False, box=None)
    metrics.add_column(style="bold")
    metrics.add_column(justify="right")
    for key, label in METRICS:
        metrics.add_row(label, _num(getattr(cand, key)))
    metrics.add_row("Pareto-optimal", "yes" if cand.pareto else "no")

    joints = Table(title="joints", title_justify="left", box=None)
    for col in ("joint", "x", "y"):
        joints.add_column(col, justify="right")
    for k, (x, y) in enumerate(cand.joints):
        joints.add_row(str(k), f"{x:.6g}", f"{y:.6g}")

    links = Table(title="link lengths", title_justify="left", box=None)
    links.add_column("joints", justify="right")
    links.add_column("length", justify="right")
    for (a, b), length in cand.mechanism.link_lengths().items():
        links.add_row(f"{a}-{b}", f"{length:.6g}")

    parts = [head, Text(""), metrics, Text(""), joints, Text(""), links]
    parent = next((c for c in pool.candidates if c.id == cand.parent), None)
    if parent is not None:
        ref = Table(title=f"refined from #{parent.id} (least squares)", title_justify="left", box=None)
        for col in ("", f"#{parent.id}", f"#{cand.id}"):
            ref.add_column(col, justify="right")
        for key in ("score", "dtw", "l_smooth", "cv_s", "j_hat"):
            ref.add_row(key, _num(getattr(parent, key)), _num(getattr(cand, key)))
        parts += [Text(""), ref]
    return Group(*parts)


class DetailsScreen(ModalScreen):
    """Everything about one candidate; escape or enter closes it."""

    BINDINGS: ClassVar[list[BindingType]] = [Binding("escape,enter", "dismiss", "close", key_display="esc")]

    def __init__(self, cand, pool) -> None:
        super().__init__()
        self.cand, self.pool = cand, pool

    def compose(self) -> ComposeResult:
        with VerticalScroll(id="details", classes="dialog"):
            yield Static(describe(self.cand, self.pool), id="details-body")
        yield Footer(compact=True)

    def on_mount(self) -> None:
        self.query_one("#details").border_title = f"candidate #{self.cand.id}"
