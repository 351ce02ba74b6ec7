"""The export dialog: a CSV path; an existing file is only replaced after a confirmation."""

from __future__ import annotations

import os
from pathlib import Path
from typing import ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Vertical
from textual.screen import ModalScreen
from textual.widgets import Footer, Input, Label

from tui.dialogs.open import PathDialog


class ConfirmScreen(ModalScreen[bool]):
    """y: True, n / escape: False."""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("y", "dismiss(True)", "overwrite"),
        Binding("n,escape", "dismiss(False)", "cancel", key_display="n"),
    ]

    def __init__(self, question: str) -> None:
        super().__init__()
        self.question = question

    def compose(self) -> ComposeResult:
        with Vertical(id="confirm", classes="dialog"):
            yield Label(self.question)
            yield Label("y: overwrite   n / escape: cancel", classes="hint")
        yield Footer(compact=True)


class ExportScreen(PathDialog):
    """Dismisses with the path to write (confirmed if it exists), or None."""

    NAME, TITLE = "export", "export CSV"
    PROMPT = "Export every candidate (the README's CSV columns) to:"
    HINT = "enter: write   escape: cancel"

    def __init__(self, default: Path) -> None:
        super().__init__()
        self.default = Path(default)

    def initial(self) -> str:
        return str(self.default)

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        text = event.value.strip()
        if not text:
            self.show_error("enter a file name")
            return
        path = Path(os.path.expanduser(text))
        if path.is_dir():
            self.show_error(f"{path}: is a folder")
            return
        if not path.resolve().parent.is_dir():
            self.show_error(f"{path.parent}: no such folder")
            return
        if path.exists():
            def confirmed(yes: bool | None) -> None:
                if yes:
                    self.dismiss(path)
                else:
                    self.show_error(f"{path} exists: not overwritten")

            self.app.push_screen(ConfirmScreen(f"{path} exists. Overwrite it?"), confirmed)
            return
        self.dismiss(path)
