"""The Textual app, driven by Pilot (`App.run_test`): every binding and the state it changes,
the export against `engine.synthesize`, worker errors and bad files as notifications, the
80 x 24 layout.

All on tiny randomly initialised models (their mechanisms are random, which is all the app's
bookkeeping needs). No pytest-asyncio: each test runs its coroutine with `asyncio.run`.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch loads

import asyncio
import csv
import io
import time
from pathlib import Path

import numpy as np
import pytest
from textual.geometry import Region
from textual.widgets import Footer, Input
from tiny import tiny_model

import engine
from engine.model.generator import Generator
from engine.synthesis.pool import CSV_COLUMNS
from tui.app import STRATEGIES, SmoothSynthApp, with_pick
from tui.dialogs.confirm import ConfirmScreen
from tui.dialogs.export import ExportScreen
from tui.dialogs.open import OpenScreen, complete_path
from tui.messages import PoolReady
from tui.screens.details import DetailsScreen
from tui.screens.help import HelpScreen
from tui.screens.main import MainScreen
from tui.widgets.candidate_table import CandidateTable
from tui.widgets.pareto_plot import ParetoPlot
from tui.widgets.path_view import PathView
from tui.widgets.speed_profiles import SpeedProfiles

ROOT = Path(__file__).resolve().parents[1]
CURVE = ROOT / "sample_curves" / "fourbar_crank_rocker.csv"
OPEN_CURVE = ROOT / "sample_curves" / "open_arc_mm.csv"
TIMEOUT = 120.0  # seconds a run may take on a busy machine

pytestmark = pytest.mark.usefixtures("torch_one_thread")


def _tiny(seed: int) -> Generator:
    return Generator(tiny_model(seed))


GEN = _tiny(0)
GEN_B = _tiny(1)


class SlowGen:
    """A generator that takes `delay` seconds longer (to cancel a run while it runs)."""

    def __init__(self, gen, delay: float) -> None:
        self.gen, self.delay = gen, delay

    def decode(self, *args, **kw):
        time.sleep(self.delay)
        return self.gen.decode(*args, **kw)


class BrokenGen:
    def decode(self, *args, **kw):
        raise RuntimeError("the generator broke")


async def _settle(app, pilot, timeout: float = TIMEOUT) -> None:
    """Wait until no run is in flight and the screen is idle."""
    t0 = time.monotonic()
    await pilot.pause()
    while app.running or app.refining:
        if time.monotonic() - t0 > timeout:
            raise AssertionError("the engine run did not finish")
        await pilot.pause(0.05)
    await pilot.pause()


def _notes(app) -> list[tuple[str, str]]:
    """Record the app's notifications as (severity, message)."""
    notes = []
    orig = app.notify

    def notify(message, *, title="", severity="information", timeout=None, markup=True):
        notes.append((severity, f"{title}: {message}" if title else str(message)))
        return orig(message, title=title, severity=severity, timeout=timeout, markup=markup)

    app.notify = notify
    return notes


def drive(scenario, *, size=(120, 40), curve=CURVE, generator=GEN, hook=None, **kw):
    """Run `scenario(app, pilot, notes)` on a fresh app whose first run has finished."""

    kw.setdefault("refine", 0)  # the pool as synthesize makes it; refinement has its own tests

    async def main():
        app = SmoothSynthApp(curve, generator=generator, **kw)
        notes = _notes(app)
        async with app.run_test(size=size, message_hook=hook) as pilot:
            await _settle(app, pilot)
            result = await scenario(app, pilot, notes)
        return app, result

    return asyncio.run(main())


def _expected(preset="balanced", alpha=0.5, strategy="combined", curve=CURVE, gen=GEN):
    return engine.synthesize(curve, strategy=strategy, generator=gen, preset=preset, alpha=alpha, seed=0)


def _csv(rows) -> list[dict]:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return list(csv.DictReader(io.StringIO(buf.getvalue())))


# --- start-up ---------------------------------------------------------------------------------

def test_first_run_fills_every_view():
    async def scenario(app, pilot, notes):
        table = app.screen.query_one(CandidateTable)
        status = str(app.screen.query_one("#status").render())
        return table.row_count, table.highlighted_id, status, app.screen.query_one(SpeedProfiles)

    app, (rows, hid, status, _) = drive(scenario)
    ref = _expected()
    assert rows == len(app.pool) == len(ref)
    assert app.pool.selected.id == ref.selected.id == hid == app.highlighted
    for text in ("fourbar_crank_rocker.csv", "combined", "custom", "balanced w_c 0.5", "alpha 0.5",
                 f"{len(ref)} cand", "dropped", "run "):
        assert text in status
    assert app.timings["first_screen"] > 0 and app.timings["last_run"] > 0



def test_a_cold_first_run_shows_the_raw_pool_while_the_alignment_compiles(monkeypatch):
    """On a fresh numba cache (WarmUp.cold) the raw pool goes on screen first (mode raw, the
    status line naming the alignment's compilation), then the aligned pool replaces it."""
    from engine.synthesis.warmup import WarmUp

    class ColdWarmUp(WarmUp):
        def __init__(self, progress=None):
            super().__init__(progress, processes=1)
            self.cold = True

    monkeypatch.setattr(engine, "WarmUp", ColdWarmUp)
    seen = []
    orig = SmoothSynthApp.on_pool_ready

    def on_pool_ready(self, message):
        orig(self, message)
        seen.append((message.partial, sorted(message.pools), self.mode,
                     str(self.screen.query_one("#status").render()), "first_screen" in self.timings))

    monkeypatch.setattr(SmoothSynthApp, "on_pool_ready", on_pool_ready)

    async def scenario(app, pilot, notes):
        return app.mode, sorted(app.base_pools)

    app, (mode, pools) = drive(scenario)
    assert [s[:3] for s in seen] == [("aligning (first run: compiling the alignment)", ["raw"], "raw"),
                                     ("", ["aligned", "raw"], "aligned")]
    assert " raw · " in seen[0][3] and "aligning (first run" in seen[0][3]
    assert (mode, pools) == ("aligned", ["aligned", "raw"]) and app.kernels_ready
    assert app.pool.selected.id == _expected().selected.id

# --- re-selection keys ------------------------------------------------------------------------

def test_preset_keys_reselect_from_the_cached_pool():
    async def scenario(app, pilot, notes):
        base = app.base_pools["aligned"]
        seen = []
        for key, name in (("3", "smooth"), ("1", "curve"), ("2", "balanced")):
            t0, c0 = time.perf_counter(), time.thread_time()
            await pilot.press(key)
            await pilot.pause()
            seen.append((name, app.preset, app.w_c, app.pool.weights.w_c, app.pool.selected.id,
                         app.screen.query_one(CandidateTable).highlighted_id,
                         time.perf_counter() - t0, time.thread_time() - c0, app.timings["reselect"]))
        return base, seen

    app, (base, seen) = drive(scenario)
    assert app.base_pools["aligned"] is base  # no new run
    for name, preset, w_c, pool_wc, sel, hid, wall, cpu, resel in seen:
        assert preset == name and w_c == pool_wc == engine.PRESETS[name]
        assert sel == _expected(preset=name).selected.id == hid  # the cursor follows the selection
        print(f"preset {name}: key to redraw {wall * 1e3:.0f} ms wall, {cpu * 1e3:.0f} ms CPU "
              f"(re-selection {resel * 1e3:.1f} ms)")
        assert resel < 1.0


def test_weight_keys_move_w_c_and_clamp():
    async def scenario(app, pilot, notes):
        out = []
        await pilot.press("left_square_bracket")
        out.append((app.preset, app.w_c, app.pool.weights.w_c))
        await pilot.press("right_square_bracket", "right_square_bracket")
        out.append((app.preset, app.w_c, app.pool.weights.w_c))
        await pilot.press(*["right_square_bracket"] * 6)
        out.append((app.preset, app.w_c, app.pool.weights.w_c))
        await pilot.press("1", *["left_square_bracket"] * 12)
        out.append((app.preset, app.w_c, app.pool.weights.w_c))
        return out

    _, out = drive(scenario)
    assert out == [(None, 0.4, 0.4), (None, 0.6, 0.6), (None, 1.0, 1.0), (None, 0.0, 0.0)]


def test_alpha_keys_move_alpha_and_clamp():
    async def scenario(app, pilot, notes):
        out = []
        for keys in (["minus"], ["plus", "equals_sign"], ["plus"] * 8, ["minus"] * 12):
            await pilot.press(*keys)
            await pilot.pause()
            c = app.pool.selected
            out.append((app.alpha, app.pool.alpha, c.l_smooth, app.alpha * c.cv_s + (1 - app.alpha) * c.j_hat))
        return out

    _, out = drive(scenario)
    assert [o[0] for o in out] == [0.4, 0.6, 1.0, 0.0]
    for alpha, pool_alpha, loss, recomputed in out:
        assert pool_alpha == alpha and loss == pytest.approx(recomputed)
    assert _expected(alpha=0.0).selected.id is not None


def test_space_picks_the_highlighted_until_a_preset_or_weight_key():
    async def scenario(app, pilot, notes):
        table = app.screen.query_one(CandidateTable)
        await pilot.press("down", "down")
        hid = table.highlighted_id
        await pilot.press("space")
        await pilot.pause()
        picked = (app.user_pick, app.pool.selected.id, str(table.get_cell(str(hid), "sel")),
                  sum(c.selected for c in app.pool.candidates), str(app.screen.query_one("#status").render()))
        await pilot.press("minus")  # alpha keeps the pick
        after_alpha = (app.user_pick, app.pool.selected.id)
        await pilot.press("2")  # a preset key ends it
        after_preset = (app.user_pick, app.pool.selected.id)
        return hid, picked, after_alpha, after_preset

    _, (hid, picked, after_alpha, after_preset) = drive(scenario)
    ref = _expected()
    assert hid != ref.selected.id
    assert picked[:4] == (hid, hid, "pick", 1) and f"pick #{hid}" in picked[4]
    assert after_alpha == (hid, hid)
    assert after_preset == (None, ref.selected.id)


def test_with_pick_marks_exactly_one():
    pool = _expected()
    other = next(c.id for c in pool.candidates if not c.selected)
    p = with_pick(pool, other)
    assert p.selected.id == other and [c.id for c in p.candidates if c.selected] == [other]


# --- the worker: strategy, generator, cancel, errors ------------------------------------------

def test_strategy_key_cycles_and_runs_the_worker():
    ready = []

    def hook(message):
        if isinstance(message, PoolReady):
            ready.append(message.run_id)

    async def scenario(app, pilot, notes):
        await pilot.press("s")
        busy = (app.running, app.screen.query_one("#busy").display)
        await _settle(app, pilot)
        dense = (app.strategy, app.pool.strategy, len(app.pool) + sum(app.pool.dropped.values()))
        await pilot.press("s", "s", "s")  # affine, crank, combined: the earlier runs go stale
        await _settle(app, pilot)
        await pilot.pause(0.5)
        return busy, dense, app.strategy, app.pool.strategy, app.run_id, app.timings["last_run"]

    app, (busy, dense, strategy, pool_strategy, run_id, last) = drive(scenario, hook=hook,
                                                                      generator=SlowGen(GEN, 1.0))
    assert busy == (True, True)
    assert dense == ("dense", "dense", 224)
    assert strategy == pool_strategy == "combined" == STRATEGIES[2]
    assert app.settings.strategy == "combined" and run_id == 5
    assert last > 1.0
    assert ready[-1] == run_id and len(ready) < run_id  # stale runs' pools were dropped or never came


def test_generator_key_cycles_the_generators():
    async def scenario(app, pilot, notes):
        first = [c.mechanism for c in app.pool.candidates]
        await pilot.press("g")
        await _settle(app, pilot)
        return first, [c.mechanism for c in app.pool.candidates]

    app, (first, second) = drive(scenario, generator={"tiny-a": GEN, "tiny-b": GEN_B})
    assert app.generator_name == app.settings.generator == "tiny-b"
    assert first != second
    assert [c.mechanism for c in app.pool.candidates] == [c.mechanism for c in _expected(gen=GEN_B).candidates]

    async def single(app, pilot, notes):
        await pilot.press("g")
        return list(notes)

    _, notes = drive(single)
    assert any(sev == "warning" and "only one generator" in text for sev, text in notes)


def test_escape_cancels_a_running_worker():
    async def scenario(app, pilot, notes):
        pool = app.pool
        await pilot.press("s")
        running = app.running
        await pilot.press("escape")
        state = (app.running, app.strategy, app.pool is pool)
        await pilot.pause(2.5)  # the cancelled run finishes in its thread: its result is dropped
        return running, state, app.pool is pool, list(notes)

    _, (running, state, kept, notes) = drive(scenario, generator=SlowGen(GEN, 1.0))
    assert running and state == (False, "combined", True) and kept
    assert any("cancelled" in text for _, text in notes)


def test_worker_error_is_a_notification():
    async def scenario(app, pilot, notes):
        return list(notes), app.check_action("export", ()), app.check_action("refine", ())

    app, (notes, export, refine) = drive(scenario, generator=BrokenGen())
    assert app.pool is None and not app.running
    assert any(sev == "error" and "the generator broke" in text for sev, text in notes)
    assert export is None and refine is None  # greyed out without a pool


def test_missing_model_file_is_a_notification(tmp_path):
    app, notes = drive(lambda app, pilot, notes: asyncio.sleep(0, list(notes)), generator="model",
                       model=tmp_path / "missing.pt")
    assert app.pool is None
    assert any(sev == "error" and "no trained generator" in text for sev, text in notes)


# --- dialogs: open, export, details, help -----------------------------------------------------

async def _open(app, pilot, path) -> None:
    await pilot.press("o")
    await pilot.pause()
    assert isinstance(app.screen, OpenScreen)
    app.screen.query_one(Input).value = str(path)
    await pilot.press("enter")
    await _settle(app, pilot)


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
    assert opened[0] == OPEN_CURVE and opened[1] == len(_expected(curve=OPEN_CURVE))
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
    assert list(csv.DictReader(io.StringIO(first))) == _csv(_expected(preset="smooth").csv_rows())
    assert declined == first
    assert list(csv.DictReader(io.StringIO(confirmed))) == _csv(_expected(preset="curve").csv_rows())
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

    pool = _expected()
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
        await _settle(app, pilot)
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
        await _settle(app, pilot)
        statuses.append(str(app.screen.query_one("#status").render()))
        return len([c for c in app.pool.candidates if c.strategy == "refined"])

    app, n_refined = drive(scenario, refine=3)
    base = _expected()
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
    assert list(raw.dtw) == list(ref_raw.dtw) and list(aligned.dtw) == list(_expected().dtw)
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
