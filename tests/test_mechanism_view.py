"""The mechanism view (tui/widgets/mechanism_view.py): the drawing's pieces against brute-force
references (braille bits dot by dot, the viewport's scale from first principles, the frame
order round a cycle and there and back), and the widget in the app through Pilot: m shows and
hides it, p plays and pauses the timer, , and . step the frame, it follows the cursor.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch loads

import asyncio
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tiny import StandInGenerator

import engine
from tui.app import SmoothSynthApp
from tui.widgets import mechanism_view as mv
from tui.widgets.candidate_table import CandidateTable
from tui.widgets.mechanism_view import MechanismView
from tui.widgets.path_view import PathView

ROOT = Path(__file__).resolve().parents[1]
CURVE = ROOT / "sample_curves" / "fourbar_crank_rocker.csv"
TIMEOUT = 120.0

pytestmark = pytest.mark.usefixtures("torch_one_thread")


@dataclass(frozen=True)
class Geometry:
    """engine.kinematics.linkage.LinkageGeometry's fields, for drawing tests that name their own links
    (independent of the type table)."""

    ground: tuple[int, ...]
    links: tuple[tuple[int, ...], ...]
    coupler: int
    sliders: tuple[tuple[int, int, int], ...] = ()


FOURBAR = Geometry(ground=(0, 2), links=((0, 1), (2, 3), (1, 3, 4)), coupler=4)
FOURBAR_JOINTS = np.array([[0.0, 0.0], [0.3, 0.4], [1.5, 0.0], [1.2, 1.1], [0.6, 1.5]])


# --- pure pieces ------------------------------------------------------------------------------

@settings(max_examples=60, deadline=None)
@given(st.integers(1, 200), st.booleans(), st.integers(-1000, 1000))
def test_frame_pose_runs_round_a_cycle_or_there_and_back(n, closed, frame):
    period = mv.frame_count(n, closed)
    poses = [mv.frame_pose(f, n, closed) for f in range(period)]
    assert mv.frame_pose(frame, n, closed) == poses[frame % period]
    if closed or n <= 2:
        assert poses == list(range(n))
    else:  # there and back: every pose, each limit once, neighbours one apart
        assert poses == list(range(n)) + list(range(n - 2, 0, -1))
        assert all(abs(a - b) == 1 for a, b in zip(poses, poses[1:] + poses[:1]))


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-5, 5), st.floats(-5, 5)), min_size=1, max_size=30),
       st.integers(4, 120), st.integers(2, 40))
def test_viewport_is_equal_scale_and_shows_every_point_inside_the_margin(points, cols, rows):
    pts = np.array(points)
    view = mv.fit_viewport(pts, cols, rows, margin=0.1)
    dots = view.to_dots(pts)
    assert (dots[:, 0] >= 0).all() and (dots[:, 0] <= 2 * cols).all()
    assert (dots[:, 1] >= 0).all() and (dots[:, 1] <= 4 * rows).all()
    # one user unit is the same number of dots across and down (a dot is square)
    unit = view.to_dots(np.array([[1.0, 1.0]])) - view.to_dots(np.array([[0.0, 0.0]]))
    assert unit[0, 0] == pytest.approx(-unit[0, 1])
    span = np.ptp(pts, axis=0) * view.scale
    assert (span <= np.array([2 * cols, 4 * rows]) / 1.2 + 1e-6).all()  # the margin is kept


def test_braille_bits_match_a_dot_by_dot_reference():
    rng = np.random.default_rng(3)
    dots = rng.uniform(-3, 43, size=(300, 2))
    bits = mv.braille_bits(dots, 20, 10)
    ref = np.zeros((10, 20), np.uint8)
    layout = {(0, 0): 1, (1, 0): 2, (2, 0): 4, (0, 1): 8, (1, 1): 16, (2, 1): 32, (3, 0): 64, (3, 1): 128}
    for x, y in dots:
        xi, yi = int(np.floor(x)), int(np.floor(y))
        if 0 <= xi < 40 and 0 <= yi < 40:
            ref[yi // 4, xi // 2] |= layout[(yi % 4, xi % 2)]
    assert (bits == ref).all()
    assert chr(0x2800 + int(mv.braille_bits(np.array([[0.5, 0.5], [1.5, 3.5]]), 1, 1)[0, 0])) == "⢁"


def test_segment_samples_cover_each_segment_at_the_spacing():
    a, b = np.array([[0.0, 0.0], [5.0, 5.0]]), np.array([[3.0, 4.0], [5.0, 5.0]])
    pts, seg = mv.segment_samples(a, b, 0.5)
    first = pts[seg == 0]
    assert first[0].tolist() == [0.0, 0.0] and first[-1].tolist() == [3.0, 4.0]
    assert np.abs(np.diff(first, axis=0)).max() <= 0.5 + 1e-12
    assert pts[seg == 1].tolist() == [[5.0, 5.0]]  # a point segment is one point


def test_link_pairs_draw_a_ternary_link_as_its_three_sides():
    pairs = {tuple(sorted(p)) for p in mv.link_pairs(FOURBAR).tolist()}
    assert pairs == {(0, 1), (2, 3), (1, 3), (3, 4), (1, 4)}
    slider = Geometry(ground=(0, 2), links=((0, 1), (1, 4)), coupler=4, sliders=((3, 2, 4),))
    assert mv.link_pairs(slider).tolist() == [[0, 1], [1, 4], [2, 4]]


def _cell(view, point) -> tuple[int, int]:
    col, row = np.floor(view.to_dots(np.asarray(point, float)) / (2, 4)).astype(int)
    return int(row), int(col)


def test_a_frame_marks_ground_joints_coupler_and_draws_every_link():
    motion = engine.simulate("RRRR", FOURBAR_JOINTS, 120)
    view = mv.fit_viewport(motion.poses.reshape(-1, 2), 60, 24)
    target = motion.coupler + 0.05
    base = mv.backdrop(view, target, motion.coupler, motion.closed)
    pose = motion.poses[17]
    codes, layers = mv.draw_frame(base, view, pose, FOURBAR)
    text = np.vectorize(chr)(codes)
    assert text[_cell(view, pose[0])] == mv.GROUND and text[_cell(view, pose[2])] == mv.GROUND
    assert text[_cell(view, pose[1])] == mv.JOINT and text[_cell(view, pose[3])] == mv.JOINT
    assert text[_cell(view, pose[4])] == mv.COUPLER
    for a, b in mv.link_pairs(FOURBAR):  # the middle of every side is a line character
        assert text[_cell(view, 0.5 * (pose[a] + pose[b]))] in "─│╱╲", (a, b)
    braille = (codes >= 0x2800) & (codes < 0x2900)
    assert braille.sum() > 20 and (layers[braille] == mv.PATH).all()  # the coupler path
    assert (text == mv.TARGET_DOT).any()  # the target shows where nothing covers it
    assert (codes != base[0]).any() and (base[0] == mv.backdrop(view, target, motion.coupler, True)[0]).all()


def test_a_slider_type_draws_its_slot_and_slot_point_on_every_frame():
    from engine.kinematics.linkage import linkage_geometry

    joints = np.array([[2.703, -0.547], [2.344, 0.094], [1.766, -2.828], [1.172, 0.328], [-0.453, 0.422]])
    motion, points = mv.simulate_points("RRPR", joints)
    geometry = linkage_geometry("RRPR")
    assert motion.closed and points.shape == (motion.n_valid, geometry.n_points, 2)
    view = mv.fit_viewport(points.reshape(-1, 2), 60, 24)
    base = mv.backdrop(view, None, motion.coupler, True)
    for pose in points[::17]:
        text = np.vectorize(chr)(mv.draw_frame(base, view, pose, geometry)[0])
        slider, a, b = geometry.sliders[0]
        assert text[_cell(view, pose[slider])] == mv.SLIDER
        assert text[_cell(view, pose[geometry.coupler])] == mv.COUPLER
        assert text[_cell(view, 0.5 * (pose[a] + pose[b]))] in "─│╱╲" + mv.JOINT + mv.SLIDER


def test_strips_hold_the_frames_characters_row_by_row():
    codes = np.array([[ord("a"), ord("b"), ord("▲")], [ord(" "), ord("─"), ord("─")]], np.int32)
    layers = np.array([[1, 1, 5], [0, 3, 3]], np.int8)
    strips = mv.to_strips(codes, layers, {}, mv.Style())
    assert [s.text for s in strips] == ["ab▲", " ──"]
    assert [len(list(s)) for s in strips] == [2, 2]  # one segment per run of a layer


# --- the widget in the app --------------------------------------------------------------------

async def _loaded(app, pilot) -> None:
    t0 = time.monotonic()
    while app.running or app.pool is None:
        assert time.monotonic() - t0 < TIMEOUT, "the engine run did not finish"
        await app.workers.wait_for_complete()
        await pilot.pause(0.05)
    await pilot.pause()


def drive(scenario, size=(120, 40)):
    async def main():
        app = SmoothSynthApp(CURVE, generator=StandInGenerator(), seed=0, refine=0)
        async with app.run_test(size=size) as pilot:
            await _loaded(app, pilot)
            return app, await scenario(app, pilot)

    return asyncio.run(main())


def test_m_shows_the_view_in_the_place_of_the_path_view_and_hides_it():
    async def scenario(app, pilot):
        view, path = app.screen.query_one(MechanismView), app.screen.query_one(PathView)
        await pilot.press("p", "full_stop")  # no effect while the view is hidden
        states = [(view.display, path.display, view.motion is None, view.playing, view.frame)]
        await pilot.press("m")
        await pilot.pause()
        states.append((view.display, path.display, view.motion is None, view.playing))
        size, text = view.size, [s.text for s in view.frame_strips()]
        caption = view._caption()
        await pilot.press("m")
        await pilot.pause()
        states.append((view.display, path.display, view.animating))
        return states, size, text, caption, app.highlighted, view.motion

    _, (states, size, text, caption, hid, motion) = drive(scenario, size=(80, 24))
    assert states == [(False, True, True, True, 0), (True, False, False, True), (False, True, False)]
    assert size.width >= 28 and size.height >= 6  # usable at 80 x 24
    assert text[0] == caption[: size.width].ljust(size.width)
    assert caption.startswith(f" playing #{hid} ") and f"/{motion.n_valid} " in caption
    drawing = "".join(text[1:])
    assert mv.GROUND in drawing and mv.COUPLER in drawing


def test_p_plays_and_pauses_the_timer_and_playing_moves_the_frame():
    async def scenario(app, pilot):
        view = app.screen.query_one(MechanismView)
        await pilot.press("m")
        await pilot.pause(0.5)
        moved = view.frame
        await pilot.press("p")
        await pilot.pause()
        paused = (view.playing, view.animating, view.frame)
        await pilot.pause(0.3)
        still = view.frame
        await pilot.press("p")
        await pilot.pause(0.3)
        return moved, paused, still, (view.playing, view.animating)

    _, (moved, paused, still, playing) = drive(scenario)
    assert moved > 0  # it plays when shown
    assert paused[:2] == (False, False) and still == paused[2]
    assert playing == (True, True)


def test_comma_and_full_stop_step_round_the_cycle_after_pausing():
    async def scenario(app, pilot):
        view = app.screen.query_one(MechanismView)
        await pilot.press("m")
        await pilot.pause()
        view.toggle_play()
        view.frame = 0
        await pilot.press("comma")
        back = (view.playing, view.frame, view.pose_index)
        await pilot.press("full_stop", "full_stop")
        on = (view.frame, view.pose_index)
        view.toggle_play()
        await pilot.press("full_stop")
        return back, on, view.playing, view.frame_count, view.motion

    _, (back, on, playing, count, motion) = drive(scenario)
    assert count == mv.frame_count(motion.n_valid, motion.closed)
    assert back == (False, count - 1, mv.frame_pose(count - 1, motion.n_valid, motion.closed))
    assert on == (1, 1) and playing is False  # stepping pauses first


def test_an_open_mechanism_swings_back_at_its_limit():
    async def scenario(app, pilot):
        view = app.screen.query_one(MechanismView)
        await pilot.press("m")
        await pilot.pause()
        cand = next(c for c in app.pool.candidates if not c.closed)
        view.show(app.pool.target, cand)
        n = view.motion.n_valid
        view.step(n - 1 - view.frame)  # to the last pose
        seen = [view.pose_index]
        for _ in range(3):
            await pilot.press("full_stop")
            seen.append(view.pose_index)
        return n, seen, view.frame_count, view.motion.closed

    _, (n, seen, count, closed) = drive(scenario)
    assert not closed and count == 2 * n - 2
    assert seen == [n - 1, n - 2, n - 3, n - 4]


def test_the_view_follows_the_cursor_and_simulates_each_candidate_once(monkeypatch):
    calls = []
    simulate = engine.simulate

    def counting(mech_type, joints, steps=360):
        calls.append(mech_type)
        return simulate(mech_type, joints, steps)

    monkeypatch.setattr(engine, "simulate", counting)

    async def scenario(app, pilot):
        view = app.screen.query_one(MechanismView)
        table = app.screen.query_one(CandidateTable)
        await pilot.press("m")
        await pilot.pause()
        first = (view.candidate.id, app.highlighted)
        await pilot.press("down")
        await pilot.pause()
        second = (view.candidate.id, app.highlighted, table.highlighted_id)
        await pilot.press("up")
        await pilot.pause(0.3)  # frames played meanwhile: no simulate for a frame
        return first, second, view.candidate.id

    _, (first, second, back) = drive(scenario)
    assert first[0] == first[1] and second[0] == second[1] == second[2] != first[0]
    assert back == first[0]
    assert len(calls) == 2  # one per candidate shown, none for frames or coming back
