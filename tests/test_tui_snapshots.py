"""SVG snapshots of the TUI (pytest-textual-snapshot's `snap_compare`): the main screen after
the first pool has loaded (100 x 30 and 80 x 24), the details view (enter) and the help view
(?), at a fixed size.

Deterministic by construction, on any machine: the pool comes from `tiny.StandInGenerator`
(stored validation mechanisms, no model numerics that could differ between CPUs), the first
run finishes before the screenshot (`run_before` waits for the worker), and the status line's
run time, the one figure that differs between runs, set to 0 before the
screen is taken. Snapshots change between Textual releases (textual is pinned exactly); after
an intended change of the screens, regenerate them with
`python -m pytest tests/test_tui_snapshots.py --snapshot-update` and review the SVGs
(tests/__snapshots__/test_tui_snapshots/).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch loads

import time
from pathlib import Path

import pytest
from tiny import StandInGenerator

from tui.app import SmoothSynthApp

ROOT = Path(__file__).resolve().parents[1]
CURVE = ROOT / "sample_curves" / "fourbar_crank_rocker.csv"
SIZE = (100, 30)
TIMEOUT = 120.0  # seconds a run may take on a busy machine

pytestmark = pytest.mark.usefixtures("torch_one_thread")


@pytest.fixture
def app(monkeypatch) -> SmoothSynthApp:
    """The app on the sample curve with the model-free stand-in generator, in colour."""
    monkeypatch.delenv("NO_COLOR", raising=False)
    return SmoothSynthApp(CURVE, generator=StandInGenerator(), seed=0, refine=0)


async def loaded(pilot) -> None:
    """Wait for the first pool, show a fixed run time (the only run-to-run difference), and
    wait until the screen is still (the table sizes its columns when it is next idle)."""
    app = pilot.app
    t0 = time.monotonic()
    while app.running or app.pool is None:
        if time.monotonic() - t0 > TIMEOUT:
            raise AssertionError("the engine run did not finish")
        await app.workers.wait_for_complete()
        await pilot.pause(0.05)
    app.timings["last_run"] = 0.0
    app.update_status()
    shot = None
    while shot != (shot := app.export_screenshot()):
        if time.monotonic() - t0 > TIMEOUT:
            raise AssertionError("the screen never settled")
        await pilot.pause(0.05)


def test_main_screen(app, snap_compare):
    assert snap_compare(app, terminal_size=SIZE, run_before=loaded)


def test_main_screen_80x24(app, snap_compare):
    assert snap_compare(app, terminal_size=(80, 24), run_before=loaded)


def test_details_view(app, snap_compare):
    assert snap_compare(app, press=["enter"], terminal_size=SIZE, run_before=loaded)


def test_help_view(app, snap_compare):
    assert snap_compare(app, press=["question_mark"], terminal_size=SIZE, run_before=loaded)


async def mechanism_paused(pilot) -> None:
    """The loaded screen with the mechanism view shown (m), paused (p), then stepped (.) to
    frame 5 (it played a few frames between m and p)."""
    await loaded(pilot)
    await pilot.press("m", "p")
    view = pilot.app.main.mechanism
    await pilot.press(*["full_stop"] * ((5 - view.frame) % view.frame_count))
    await pilot.pause(0.1)
    assert view.frame == 5 and not view.playing


def test_mechanism_view_80x24(app, snap_compare):
    assert snap_compare(app, terminal_size=(80, 24), run_before=mechanism_paused)


def test_mechanism_view_120x40(app, snap_compare):
    assert snap_compare(app, terminal_size=(120, 40), run_before=mechanism_paused)
