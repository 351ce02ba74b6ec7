"""The Textual app, driven by Pilot: the open, export, details and help dialogs, refinement
rows, sorting, the command palette and the 80 x 24 layout (harness: tests/tui_driver.py).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch loads

import csv
import io

import numpy as np
import pytest
from textual.geometry import Region
from textual.widgets import Footer, Input
from tui_driver import CURVE, GEN, OPEN_CURVE, csv_rows, drive, expected_pool, settle

import engine
from tui.app import SmoothSynthApp
from tui.dialogs.confirm import ConfirmScreen
from tui.dialogs.export import ExportScreen
from tui.dialogs.open import OpenScreen, complete_path
from tui.screens.details import DetailsScreen
from tui.screens.help import HelpScreen
from tui.screens.main import MainScreen
from tui.widgets.candidate_table import CandidateTable
from tui.widgets.pareto_plot import ParetoPlot
from tui.widgets.path_view import PathView
from tui.widgets.speed_profiles import SpeedProfiles

pytestmark = pytest.mark.usefixtures("torch_one_thread")

# --- dialogs: open, export, details, help -----------------------------------------------------

async def _open(app, pilot, path) -> None:
    await pilot.press("o")
    await pilot.pause()
    assert isinstance(app.screen, OpenScreen)
    app.screen.query_one(Input).value = str(path)
    await pilot.press("enter")
    await settle(app, pilot)


def test_open_key_loads_another_curve_and_a_bad_file_is_a_notification(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y\n1,2\nnot,numbers\n")

    async def scenario(app, pilot, notes):
        await _open(app, pilot, OPEN_CURVE)
        opened = (app.curve_path, len(app.pool), str(app.screen.query_one("#status").render()))
        pool = app.pool
        await _open(app, pilot, bad)
        return opened, app.curve_path, app.pool is pool, list(notes)

    _, (opened, after, kept, notes) = drive(scenario)
    assert opened[0] == OPEN_CURVE and opened[1] == len(expected_pool(curve=OPEN_CURVE))
    assert "open_arc_mm.csv" in opened[2]
    assert after == OPEN_CURVE and kept  # the bad file changed nothing ...
    assert any(sev == "error" and "bad.csv" in text for sev, text in notes)  # ... but said why


def test_path_completion(tmp_path):
    (tmp_path / "curves").mkdir()
    (tmp_path / "curves" / "arc.csv").write_text("x,y\n")
    (tmp_path / "curl.txt").write_text("")
    assert complete_path(str(tmp_path / "cur")) == str(tmp_path / "curves") + "/"
    assert complete_path(str(tmp_path / "curves" / "a")) == str(tmp_path / "curves" / "arc.csv")
    assert complete_path(str(tmp_path / "nothing")) is None


def test_export_writes_the_engines_rows_and_never_overwrites_silently(tmp_path):
    out = tmp_path / "pool.csv"

    async def export(app, pilot, answer=None):
        await pilot.press("e")
        await pilot.pause()
        assert isinstance(app.screen, ExportScreen)
        app.screen.query_one(Input).value = str(out)
        await pilot.press("enter")
        await pilot.pause()
        if answer is not None:
            assert isinstance(app.screen, ConfirmScreen)
            await pilot.press(answer)
            await pilot.pause()
            if answer == "n":
                await pilot.press("escape")
                await pilot.pause()
        assert isinstance(app.screen, MainScreen)

    async def scenario(app, pilot, notes):
        await pilot.press("3")
        await export(app, pilot)
        first = out.read_text()
        await pilot.press("1")
        await export(app, pilot, "n")  # exists: asked, declined, unchanged
        declined = out.read_text()
        await export(app, pilot, "y")  # confirmed: replaced
        return first, declined, out.read_text()

    _, (first, declined, confirmed) = drive(scenario)
    assert list(csv.DictReader(io.StringIO(first))) == csv_rows(expected_pool(preset="smooth").csv_rows())
    assert declined == first
    assert list(csv.DictReader(io.StringIO(confirmed))) == csv_rows(expected_pool(preset="curve").csv_rows())
    assert [p.name for p in tmp_path.iterdir()] == ["pool.csv"]  # no temporary file left


def test_enter_shows_details_and_question_mark_help():
    async def scenario(app, pilot, notes):
        await pilot.press("enter")
        await pilot.pause()
        details = app.screen
        await pilot.press("escape")
        await pilot.press("question_mark")
        await pilot.pause()
        help_screen = app.screen
        await pilot.press("escape")
        await pilot.pause()
        return details, help_screen, app.screen

    app, (details, help_screen, back) = drive(scenario)
    sel = app.pool.selected
    assert isinstance(details, DetailsScreen) and details.cand.id == sel.id
    assert isinstance(help_screen, HelpScreen) and isinstance(back, MainScreen)


def test_details_lists_every_metric():
    from rich.console import Console

    from tui.screens.details import describe

    pool = expected_pool()
    c = pool.selected
    console = Console(width=200, record=True, file=io.StringIO())
    console.print(describe(c, pool))
    text = console.export_text()
    for needle in (c.mech_type, c.dsl[:40], "DTW", "CV_s", "J_hat", "SPARC", "transmission angle",
                   "link lengths", f"{c.dtw:.6g}"):
        assert needle in text


def test_refine_key_adds_a_refined_row_and_picks_it_when_better():
    async def scenario(app, pilot, notes):
        table = app.screen.query_one(CandidateTable)
        start = app.highlighted
        before = {c.id: c.score for c in app.pool.candidates}
        await pilot.press("r")
        await settle(app, pilot)
        return start, before, table.row_count, list(notes)

    app, (start, before, rows, notes) = drive(scenario)
    refined = [c for c in app.pool.candidates if c.strategy == "refined"]
    if not refined:  # refinement found nothing better: said so, nothing added
        assert any("no better mechanism" in text for _, text in notes)
        return
    (new,) = refined
    assert new.parent == start and rows == len(app.pool) == len(before) + 1
    assert any(f"#{start} -> #{new.id}" in text for _, text in notes)
    parent = next(c for c in app.pool.candidates if c.id == start)
    assert (app.user_pick == new.id) == (new.score < parent.score)
    again = engine.simulate(new.mechanism)  # the row's mechanism traces the row's path
    np.testing.assert_allclose(again.coupler, new.trajectory, atol=1e-9)


def test_background_refinement_rows_appear_with_progress():
    statuses = []

    async def scenario(app, pilot, notes):
        statuses.append(app.refining)
        await settle(app, pilot)
        statuses.append(str(app.screen.query_one("#status").render()))
        return len([c for c in app.pool.candidates if c.strategy == "refined"])

    app, n_refined = drive(scenario, refine=3)
    base = expected_pool()
    assert len(app.pool) == len(base) + n_refined and n_refined <= 3
    parents = [c.parent for c in app.pool.candidates if c.strategy == "refined"]
    assert len(set(parents)) == len(parents)
    assert app.refining == "" and "refining" not in statuses[-1]


def test_align_key_shows_the_raw_pool():
    async def scenario(app, pilot, notes):
        aligned = app.pool
        await pilot.press("a")
        raw = app.pool
        await pilot.press("a")
        return aligned, raw, app.pool

    app, (aligned, raw, back) = drive(scenario)
    ref_raw = engine.synthesize(CURVE, generator=GEN, seed=0, align=False)
    assert aligned.aligned and not raw.aligned and back.aligned
    assert list(raw.dtw) == list(ref_raw.dtw) and list(aligned.dtw) == list(expected_pool().dtw)
    assert all(c.dtw <= c.dtw_raw for c in aligned.candidates)


def test_sorting_by_key_and_header_keeps_the_selection_under_the_cursor():
    async def scenario(app, pilot, notes):
        table = app.screen.query_one(CandidateTable)
        await pilot.press("c")  # rank -> id
        by_id = (table.sort_state.column, table.row_ids(), table.highlighted_id)
        await pilot.press("C")
        rev = (table.sort_state.reverse, table.row_ids())
        x = 1 + sum(table.columns[k].get_render_width(table) for k in ("sel", "rank", "id"))
        await pilot.click(CandidateTable, offset=(x + 2, 0))  # the DTW header
        await pilot.pause()
        dtw = (table.sort_state.column, table.row_ids(), table.highlighted_id)
        return by_id, rev, dtw

    app, (by_id, rev, dtw) = drive(scenario)
    ids = sorted(c.id for c in app.pool.candidates)
    sel = app.pool.selected.id
    assert by_id == ("id", ids, sel)
    assert rev == (True, ids[::-1])
    by_dtw = [c.id for c in sorted(app.pool.candidates, key=lambda c: c.dtw)]
    assert dtw[0] == "dtw" and dtw[1] == by_dtw and dtw[2] == sel


def test_a_table_drawn_before_it_sized_its_columns_is_redrawn_at_full_width():
    async def scenario(app, pilot, notes):
        table = app.screen.query_one(CandidateTable)
        for column in table.columns.values():
            column.content_width = 0  # as before the first pool
        table.show(app.pool, new=True)  # the columns are sized when the table is next idle
        table.render_lines(Region(0, 0, *table.size))  # drawn before that (a busy machine)
        await pilot.pause()
        await pilot.pause()
        return table.render_line(1).text  # the first row: the selection (rank 1)

    app, row = drive(scenario)
    sel = app.pool.selected
    assert f"{sel.dtw:.4g}" in row and f"{sel.score:.4f}" in row and sel.mech_type in row


def test_every_binding_is_in_the_palette_and_q_quits():
    async def scenario(app, pilot, notes):
        titles = [c.title for c in app.get_system_commands(app.screen)]
        await pilot.press("ctrl+p")
        await pilot.pause()
        await pilot.press(*"preset smooth")
        await pilot.pause(0.5)
        await pilot.press("enter")
        await pilot.pause()
        via_palette = (app.preset, app.pool.weights.w_c)
        await pilot.press("q")
        await pilot.pause()
        return titles, via_palette

    app, (titles, via_palette) = drive(scenario)
    for b in SmoothSynthApp.BINDINGS:
        if b.action not in ("quit", "cancel"):
            assert f"smoothsynth: {b.description}" in titles
    assert "smoothsynth: details" in titles
    assert via_palette == ("smooth", 0.0)
    assert app.return_code == 0 and not app.is_running


# --- terminals --------------------------------------------------------------------------------

def test_80x24_layout_shows_every_part(monkeypatch):
    monkeypatch.setenv("NO_COLOR", "1")

    async def scenario(app, pilot, notes):
        screen = app.screen
        parts = {}
        for q in (CandidateTable, ParetoPlot, PathView, SpeedProfiles, Footer, "#status"):
            w = screen.query_one(q)
            parts[str(q)] = (w.region, w.size)
        table = screen.query_one(CandidateTable)
        visible = table.size.height - 1  # less the header
        return parts, visible, app.no_color, screen.region

    _, (parts, visible, no_color, region) = drive(scenario, size=(80, 24))
    assert no_color
    for name, (reg, size) in parts.items():
        assert size.width > 0 and size.height > 0, name
        assert region.contains_region(reg), name
    assert visible >= 8  # rows of candidates at 80 x 24
    assert parts[str(ParetoPlot)][1].width >= 28 and parts[str(PathView)][1].height >= 6
