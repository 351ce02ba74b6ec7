"""The open dialog: a curve path with completion (tab or right arrow accepts it)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Vertical
from textual.screen import ModalScreen
from textual.suggester import Suggester
from textual.widgets import Footer, Input, Label, Static

CURVE_EXTS = {".csv", ".tsv", ".txt", ".dat", ".xy", ".json", ".npy", ".svg"}


class PathSuggester(Suggester):
    """Completes the last path component: directories first get a trailing '/', then curve
    files, then anything else; the alphabetically first match wins."""

    def __init__(self) -> None:
        super().__init__(use_cache=False, case_sensitive=True)

    async def get_suggestion(self, value: str) -> str | None:
        return complete_path(value)


def complete_path(value: str) -> str | None:
    """The first completion of `value` (a path being typed), or None."""
    if not value:
        return None
    expanded = os.path.expanduser(value)
    head, prefix = os.path.split(expanded)
    try:
        entries = sorted(os.scandir(head or "."), key=lambda e: e.name)
    except OSError:
        return None
    matches = [e for e in entries if e.name.startswith(prefix) and e.name != prefix
               and not (e.name.startswith(".") and not prefix.startswith("."))]

    def rank(e):
        is_dir = e.is_dir()
        return (not is_dir, Path(e.name).suffix.lower() not in CURVE_EXTS)

    if not matches:
        return None
    best = min(matches, key=rank)
    rest = best.name[len(prefix):] + ("/" if best.is_dir() else "")
    return value + rest


class PathInput(Input):
    BINDINGS: ClassVar[list[BindingType]] = [Binding("tab", "complete", "complete", show=False)]

    def action_complete(self) -> None:
        if self._suggestion and self._suggestion != self.value:
            self.value = self._suggestion
            self.cursor_position = len(self.value)


class PathDialog(ModalScreen[Path | None]):
    """A modal path prompt: a question, a completing path input, a hint and an error line.

    Subclasses set NAME (widget ids `NAME`, `NAME-path`, `NAME-error`), TITLE, PROMPT, HINT and
    `initial()`, and handle `on_input_submitted`; the screen dismisses with a Path or None.
    """

    BINDINGS: ClassVar[list[BindingType]] = [Binding("escape", "dismiss(None)", "cancel", key_display="esc")]
    NAME = TITLE = PROMPT = HINT = ""

    def initial(self) -> str:
        return ""

    def compose(self) -> ComposeResult:
        with Vertical(id=self.NAME, classes="dialog"):
            yield Label(self.PROMPT)
            yield PathInput(value=self.initial(), suggester=PathSuggester(), id=f"{self.NAME}-path")
            yield Label(self.HINT, classes="hint")
            yield Static("", id=f"{self.NAME}-error", classes="error")
        yield Footer(compact=True)

    def on_mount(self) -> None:
        self.query_one(f"#{self.NAME}").border_title = self.TITLE

    def show_error(self, text: str) -> None:
        self.query_one(f"#{self.NAME}-error", Static).update(text)


class OpenScreen(PathDialog):
    """Dismisses with the chosen file, or None (escape)."""

    NAME, TITLE = "open", "open curve"
    PROMPT = "Curve file (CSV, TSV, JSON, NPY or SVG), user units:"
    HINT = "tab / right: complete   enter: open   escape: cancel"

    def __init__(self, current: Path) -> None:
        super().__init__()
        self.current = Path(current)

    def initial(self) -> str:
        return str(self.current.parent) + os.sep if self.current.parent.is_dir() else ""

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        path = Path(os.path.expanduser(event.value.strip()))
        if not path.is_file():
            self.show_error(f"{path}: no such file")
            return
        self.dismiss(path)
