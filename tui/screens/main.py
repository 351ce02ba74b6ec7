"""The main screen: status line, candidate table, Pareto plot, path view, speed profiles.

Attributes down: the app calls `show_pool`, `show_highlight`, `show_status`, `set_busy`.
Messages up: the table posts `CandidateTable.Highlighted`, handled by the app.
"""

from __future__ import annotations

from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.message import Message
from textual.screen import Screen
from textual.widgets import Footer, Label, LoadingIndicator, Static

from tui.widgets.candidate_table import CandidateTable
from tui.widgets.mechanism_view import LEGEND as MECHANISM_LEGEND
from tui.widgets.mechanism_view import MechanismView
from tui.widgets.pareto_plot import ParetoPlot
from tui.widgets.path_view import LEGEND, PathView
from tui.widgets.speed_profiles import SpeedProfiles


class MainScreen(Screen):
    """The one working screen (the app's default screen)."""

    class Ready(Message):
        """The screen is composed and mounted: the app may show things and start a run."""

    def compose(self) -> ComposeResult:
        with Horizontal(id="status-bar"):
            yield Static("starting", id="status")
            yield LoadingIndicator(id="busy")
            yield Label("", id="progress")
        with Horizontal(id="body"):
            with Vertical(id="left"):
                yield CandidateTable(id="table")
                yield SpeedProfiles(id="speeds")
            with Vertical(id="right"):
                yield ParetoPlot(id="pareto")
                yield PathView(id="path")
                yield MechanismView(id="mechanism")
                yield Label(LEGEND, id="legend")
        yield Footer(compact=True)

    def on_mount(self) -> None:
        self.set_busy(False)
        self.query_one(CandidateTable).focus()
        self.post_message(self.Ready())

    @property
    def table(self) -> CandidateTable:
        return self.query_one(CandidateTable)

    def show_pool(self, pool, pick: int | None, *, new: bool) -> None:
        """A new pool (new=True) or a re-selection of the shown one."""
        self.table.show(pool, pick, new=new)

    def show_highlight(self, pool, target, highlighted, picks: dict) -> None:
        """Plots and sparklines for the pool's selection and the highlighted candidate."""
        self.query_one(ParetoPlot).show(pool, None if highlighted is None else highlighted.id)
        self.query_one(PathView).show(target, highlighted)
        self.mechanism.show(target, highlighted)
        self.query_one(SpeedProfiles).show(None if pool is None else pool.selected, highlighted, picks)

    @property
    def mechanism(self) -> MechanismView:
        return self.query_one(MechanismView)

    def toggle_mechanism(self) -> None:
        """Show the mechanism view in the place of the path view, or the path view again."""
        shown = not self.mechanism.display
        self.mechanism.set_shown(shown)
        self.query_one(PathView).display = not shown
        self.query_one("#legend", Label).update(MECHANISM_LEGEND if shown else LEGEND)

    def show_status(self, text: str) -> None:
        self.query_one("#status", Static).update(text)

    def set_busy(self, busy: bool, text: str = "") -> None:
        self.query_one("#busy").display = busy
        progress = self.query_one("#progress", Label)
        progress.display = busy
        progress.update(text)
