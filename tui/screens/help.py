"""The help view: every key, the table's marks and the plots' markers."""

from __future__ import annotations

from typing import ClassVar

from rich.table import Table
from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import VerticalScroll
from textual.screen import ModalScreen
from textual.widgets import Footer, Static

from tui.widgets.mechanism_view import LEGEND as MECHANISM_LEGEND
from tui.widgets.path_view import LEGEND

EXTRA = (
    ("up / down", "move the highlighted row (the cursor)"),
    ("enter", "details of the highlighted candidate"),
    ("c / C", "sort by the next column / reverse the order (or click a header)"),
    ("ctrl+p", "command palette (every action)"),
)
NOTES = (
    "Table: sel * = selected by the weights, sel pick = your pick (space; until the next preset",
    "or weight key); P = on the Pareto front of (DTW, L_smooth); rank = by score.",
    "Pareto plot: o affine, + crank, x dense, line = front, * selected, @ highlighted.",
    "Path view: the target (line) and the highlighted path, points by speed:",
    "  " + LEGEND,
    "Mechanism view (m, in the place of the path view): the highlighted candidate's linkage",
    "animated through its motion (p play/pause, , and . one frame; an open one swings):",
    "  " + MECHANISM_LEGEND,
    "Preset, w_c and alpha re-select from the cached pool at once; strategy, generator and",
    "curve changes run the engine in the background (escape cancels).",
)


def keys_table(bindings) -> Table:
    table = Table(box=None, show_header=False, padding=(0, 2))
    table.add_column(style="bold", no_wrap=True)
    table.add_column()
    for b in bindings:
        key = b.key_display or b.key.split(",")[0]
        table.add_row(key, b.description)
    for key, text in EXTRA:
        table.add_row(key, text)
    return table


class HelpScreen(ModalScreen):
    """Keys and legends; escape or ? closes it."""

    BINDINGS: ClassVar[list[BindingType]] = [Binding("escape,question_mark,q", "dismiss", "close", key_display="esc")]

    def __init__(self, bindings) -> None:
        super().__init__()
        self.bindings = list(bindings)

    def compose(self) -> ComposeResult:
        with VerticalScroll(id="help", classes="dialog"):
            yield Static(keys_table(self.bindings))
            yield Static(Text("\n".join(NOTES)))
        yield Footer(compact=True)

    def on_mount(self) -> None:
        self.query_one("#help").border_title = "smoothsynth keys"
