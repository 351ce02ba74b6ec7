"""The Textual app, driven by Pilot (`App.run_test`): start-up, the re-selection keys and the
worker (strategy, generator, cancel, errors as notifications). Dialogs, screens and terminal
sizes are in tests/test_tui_dialogs.py; the harness is tests/tui_driver.py.

All on tiny randomly initialised models. No pytest-asyncio: each test runs its coroutine with
`asyncio.run`.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch loads

import asyncio
import time

import pytest
from tui_driver import GEN, GEN_B, BrokenGen, HeldGen, SlowGen, drive, expected_pool, settle

import engine
from tui.app import STRATEGIES, SmoothSynthApp, with_pick
from tui.messages import PoolReady
from tui.widgets.candidate_table import CandidateTable
from tui.widgets.speed_profiles import SpeedProfiles

pytestmark = pytest.mark.usefixtures("torch_one_thread")

# --- start-up ---------------------------------------------------------------------------------

def test_first_run_fills_every_view():
    async def scenario(app, pilot, notes):
        table = app.screen.query_one(CandidateTable)
        status = str(app.screen.query_one("#status").render())
        return table.row_count, table.highlighted_id, status, app.screen.query_one(SpeedProfiles)

    app, (rows, hid, status, _) = drive(scenario)
    ref = expected_pool()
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
    assert app.pool.selected.id == expected_pool().selected.id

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
        assert sel == expected_pool(preset=name).selected.id == hid  # the cursor follows the selection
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
    assert expected_pool(alpha=0.0).selected.id is not None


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
    ref = expected_pool()
    assert hid != ref.selected.id
    assert picked[:4] == (hid, hid, "pick", 1) and f"pick #{hid}" in picked[4]
    assert after_alpha == (hid, hid)
    assert after_preset == (None, ref.selected.id)


def test_with_pick_marks_exactly_one():
    pool = expected_pool()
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
        for _ in range(100):  # the key's action has run (press only waits for idle; a busy machine is slower)
            await pilot.pause(0.02)
            if app.running:
                break
        await pilot.pause()  # and its watchers (the busy line); the slow generator takes >= 1 s
        busy = (app.running, app.screen.query_one("#busy").display)
        await settle(app, pilot)
        dense = (app.strategy, app.pool.strategy, len(app.pool) + sum(app.pool.dropped.values()))
        await pilot.press("s", "s", "s")  # affine, crank, combined: the earlier runs go stale
        await settle(app, pilot)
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
        await settle(app, pilot)
        return first, [c.mechanism for c in app.pool.candidates]

    app, (first, second) = drive(scenario, generator={"tiny-a": GEN, "tiny-b": GEN_B})
    assert app.generator_name == app.settings.generator == "tiny-b"
    assert first != second
    assert [c.mechanism for c in app.pool.candidates] == [c.mechanism for c in expected_pool(gen=GEN_B).candidates]

    async def single(app, pilot, notes):
        await pilot.press("g")
        return list(notes)

    _, notes = drive(single)
    assert any(sev == "warning" and "only one generator" in text for sev, text in notes)


def test_escape_cancels_a_running_worker():
    gen = HeldGen(GEN)

    async def scenario(app, pilot, notes):
        pool = app.pool
        gen.hold()  # the next run waits in its generator until released
        await pilot.press("s")
        running = app.running
        await pilot.press("escape")
        state = (app.running, app.strategy, app.pool is pool)
        gen.release()  # the cancelled run goes on in its thread: what it posts is dropped
        await app.workers.wait_for_complete()
        await pilot.pause()
        return running, state, app.pool is pool, list(notes)

    _, (running, state, kept, notes) = drive(scenario, generator=gen)
    assert running
    assert state == (False, "combined", True)
    assert kept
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
