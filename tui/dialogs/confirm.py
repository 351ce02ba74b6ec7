"""The app's dialogs (details, help, open, export) and its command palette entries: a mixin
of `SmoothSynthApp` (tui.app), which holds the state they read."""

from __future__ import annotations

from pathlib import Path

from textual.app import SystemCommand


class Dialogs:
    """Actions that push a screen, the CSV export, and `get_system_commands`."""

    def action_details(self) -> None:
        from tui.screens.details import DetailsScreen

        if self.pool is None or not len(self.pool):
            return
        cand = next((c for c in self.pool.candidates if c.id == self.highlighted), self.pool.selected)
        ref = self.refinement if self.refinement and self.refinement["candidate_id"] == cand.id else None
        self.push_screen(DetailsScreen(cand, self.pool, ref))

    def action_help(self) -> None:
        from tui.screens.help import HelpScreen

        self.push_screen(HelpScreen(self.BINDINGS))

    def action_open(self) -> None:
        from tui.dialogs.open import OpenScreen

        def opened(path: Path | None) -> None:
            if path is not None:
                self.start_run(path)

        self.push_screen(OpenScreen(self.curve_path), opened)

    def action_export(self) -> None:
        from tui.dialogs.export import ExportScreen

        if self.pool is None:
            return
        default = Path.cwd() / f"{self.curve_path.stem}_{self.pool.strategy}.csv"

        def chosen(path: Path | None) -> None:
            if path is not None:
                self.export_csv(path)

        self.push_screen(ExportScreen(default), chosen)

    def export_csv(self, path: Path) -> None:
        """Write the shown pool's candidates (CSV_COLUMNS) to `path`, atomically."""
        from engine.atomic import atomic_open

        try:
            with atomic_open(path, newline="") as fh:
                self.pool.write_csv(fh)
        except OSError as exc:
            self.notify(f"{path}: cannot write ({exc.strerror or exc})", severity="error", markup=False)
            return
        self.notify(f"wrote {len(self.pool)} candidates to {path}", title="export", markup=False)

    def get_system_commands(self, screen):
        yield from super().get_system_commands(screen)
        for b in self.BINDINGS:
            if b.action in ("quit", "cancel"):
                continue
            key = b.key_display or b.key.split(",")[0]
            yield SystemCommand(f"smoothsynth: {b.description}", f"key {key}",
                                lambda a=b.action: self.run_action(a))
        yield SystemCommand("smoothsynth: details", "key enter", self.action_details)
        yield SystemCommand("smoothsynth: sort by next column", "key c",
                            lambda: self.main.table.action_sort_next())
        yield SystemCommand("smoothsynth: reverse sort", "key C",
                            lambda: self.main.table.action_sort_reverse())
        yield SystemCommand("smoothsynth: cancel the running job", "key escape", self.action_cancel)

