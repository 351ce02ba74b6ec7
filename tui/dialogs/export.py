"""The export dialog: a path whose extension says what is written (.csv, .json, .svg, .dxf); an
existing file is only replaced after a confirmation."""

from __future__ import annotations

import os
from pathlib import Path

from textual.widgets import Input

from tui.dialogs.confirm import ConfirmScreen
from tui.dialogs.open import PathDialog

EXTENSIONS = (".csv", ".json", ".svg", ".dxf")


class ExportScreen(PathDialog):
    """Dismisses with the path to write (confirmed if it exists), or None."""

    NAME, TITLE = "export", "export"
    PROMPT = ".csv / .json: every candidate; .svg / .dxf: a drawing of the selected linkage. Write to:"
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
        if path.suffix.lower() not in EXTENSIONS:
            self.show_error(f"{path.name}: end it with {', '.join(EXTENSIONS)}")
            return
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
