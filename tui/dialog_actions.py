"""The app's dialogs (details, help, open, export) and its command palette entries: a mixin
of `SmoothSynthApp` (tui.app), which holds the state they read."""

from __future__ import annotations

from pathlib import Path

from textual.app import SystemCommand


class Dialogs:
    """Actions that push a screen, the export, and `get_system_commands`."""

    def action_details(self) -> None:
        from tui.screens.details import DetailsScreen

        if self.pool is None or not len(self.pool):
            return
        cand = next((c for c in self.pool.candidates if c.id == self.highlighted), self.pool.selected)
        self.push_screen(DetailsScreen(cand, self.pool))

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
                self.export_file(path)

        self.push_screen(ExportScreen(default), chosen)

    def export_file(self, path: Path) -> None:
        """Write the shown pool by the file's extension, atomically: .csv every candidate (the
        README's columns), .json the pool (a mechanism file `smoothsynth simulate` reads back),
        .svg / .dxf a drawing of the selected linkage, its coupler path and the target."""
        import json

        from engine.atomic import atomic_open
        from engine.kinematics.drawing import write_dxf, write_svg

        pool, kind = self.pool, path.suffix.lower()
        try:
            if kind in (".svg", ".dxf"):
                c = pool.selected
                (write_svg if kind == ".svg" else write_dxf)(path, c.mechanism, c.trajectory, pool.target,
                                                             closed=c.closed)
                what = f"candidate #{c.id} ({c.mech_type})"
            else:
                with atomic_open(path, newline="") as fh:
                    if kind == ".json":
                        fh.write(json.dumps(pool.to_dict(), allow_nan=False) + "\n")
                    else:
                        pool.write_csv(fh)
                what = f"{len(pool)} candidates"
        except (OSError, ValueError) as exc:
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
            self.notify(f"{path}: cannot write ({reason})", severity="error", markup=False)
            return
        self.notify(f"wrote {what} to {path}", title="export", markup=False)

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

