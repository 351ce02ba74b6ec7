"""The TUI in a real terminal (tmux): start `smoothsynth CURVE` with a tiny model, wait for the
table, press 3, export to a file through the dialog, quit; the file holds the engine's rows
and the process exits 0.

Skipped where tmux is not installed (`.ci/run` installs it). The model comes from the
SMOOTHSYNTH_MODEL environment variable (read by `smoothsynth tui` when --model is not given).
The tmux server is a private one (`tmux -L <name>`), killed at the end.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import csv
import io
import shutil
import subprocess
import sys
import time
import uuid
from pathlib import Path

import ezdxf
import numpy as np
import pytest
import torch

import engine
from engine.model.network import MechTransformer, ModelConfig
from engine.synthesis.pipeline import get_generator
from engine.synthesis.pool import CSV_COLUMNS

ROOT = Path(__file__).resolve().parents[1]
CURVE = ROOT / "sample_curves" / "fourbar_crank_rocker.csv"
TINY = ModelConfig(d_model=32, n_heads=2, n_enc=1, n_dec=2, d_ff=64)
TIMEOUT = 180.0

pytestmark = [
    pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed (apt-get install tmux)"),
    pytest.mark.usefixtures("torch_one_thread"),
]


class Tmux:
    def __init__(self, width: int = 80, height: int = 24) -> None:
        self.socket = f"smoothsynth-test-{uuid.uuid4().hex[:8]}"
        self.width, self.height = width, height

    def run(self, *args: str) -> str:
        return subprocess.run(["tmux", "-L", self.socket, *args], check=True, capture_output=True,
                              text=True).stdout

    def start(self, command: str, cwd: Path) -> None:
        self.run("new-session", "-d", "-s", "t", "-x", str(self.width), "-y", str(self.height),
                 "-c", str(cwd), command)

    def keys(self, *keys: str, literal: bool = False) -> None:
        self.run("send-keys", "-t", "t", *(["-l"] if literal else []), *keys)

    def screen(self) -> str:
        return self.run("capture-pane", "-t", "t", "-p")

    def wait_for(self, text: str, timeout: float = TIMEOUT) -> float:
        t0 = time.monotonic()
        while text not in self.screen():
            if time.monotonic() - t0 > timeout:
                raise AssertionError(f"{text!r} never appeared; the screen:\n{self.screen()}")
            time.sleep(0.1)
        return time.monotonic() - t0

    def wait_gone(self, text: str, timeout: float = 30.0) -> None:
        t0 = time.monotonic()
        while text in self.screen():
            if time.monotonic() - t0 > timeout:
                raise AssertionError(f"{text!r} stayed; the screen:\n{self.screen()}")
            time.sleep(0.1)

    def kill(self) -> None:
        subprocess.run(["tmux", "-L", self.socket, "kill-server"], capture_output=True, check=False)


def _quit(tm: Tmux, rc: Path) -> None:
    """q, then wait until the app has exited and written its status to rc."""
    tm.keys("q")
    t1 = time.monotonic()
    while not rc.exists() or not rc.read_text().strip():
        assert time.monotonic() - t1 < 30, f"smoothsynth did not exit; the screen:\n{tm.screen()}"
        time.sleep(0.1)


def _command(model: Path, rc: Path) -> str:
    script = Path(sys.executable).with_name("smoothsynth")
    exe = str(script) if script.exists() else f"{sys.executable} -m tui.cli"
    env = (f"SMOOTHSYNTH_MODEL={model} OMP_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE TERM=xterm-256color "
           "TEXTUAL_COLOR_SYSTEM=256 "
           f"PYTHONPATH={ROOT}")
    return f"env {env} {exe} {CURVE} --generator model --refine 0; echo $? > {rc}"


def test_smoothsynth_in_tmux_at_80x24(tmp_path):
    model = tmp_path / "tiny.pt"
    torch.manual_seed(0)
    torch.save({"config": TINY.to_dict(), "state_dict": MechTransformer(TINY).eval().state_dict()}, model)
    out, drawing, rc = tmp_path / "smooth.csv", tmp_path / "pick.dxf", tmp_path / "rc"
    tm = Tmux()
    try:
        t0 = time.monotonic()
        tm.start(_command(model, rc), tmp_path)
        tm.wait_for(" run ")  # the status line's run time: the first pool is on screen
        startup = time.monotonic() - t0
        screen = tm.screen()
        assert "fourbar_crank_rocker.csv" in screen and "DTW" in screen and "L_smooth" in screen
        tm.keys("3")
        tm.wait_for("smooth w_c 0")
        for path in (out, drawing):
            for attempt in range(3):  # a key pressed as a toast closes can be lost: press again
                tm.keys("e")
                try:
                    tm.wait_for(".svg / .dxf", timeout=10)
                    break
                except AssertionError:
                    if attempt == 2:
                        raise
            tm.keys("C-u")  # clear the default path, then type ours
            tm.wait_gone("_combined.csv")
            tm.keys(str(path), literal=True)
            tm.wait_for(path.name)
            tm.keys("Enter")
            tm.wait_for("wrote")
            tm.wait_gone("wrote", timeout=15)  # the notification times out
        _quit(tm, rc)
    finally:
        tm.kill()
    print(f"tmux: start-up to a full screen {startup:.1f} s")
    assert rc.read_text().strip() == "0"
    rows = list(csv.DictReader(io.StringIO(out.read_text())))
    ref = engine.synthesize(CURVE, strategy="combined", generator=get_generator(model), preset="smooth",
                            alpha=0.5, seed=0)
    assert list(rows[0]) == list(CSV_COLUMNS)
    assert len(rows) == len(ref)
    assert [r["selected"] for r in rows].count("1") == 1
    assert next(r["id"] for r in rows if r["selected"] == "1") == str(ref.selected.id)
    assert [r["dsl"] for r in rows] == [c.dsl for c in ref.candidates]
    # the DXF of the selection: its links on LINKS, its coupler path as one polyline
    doc = ezdxf.readfile(drawing)
    links = doc.modelspace().query('*[layer=="LINKS"]')
    (path,) = doc.modelspace().query('LWPOLYLINE[layer=="COUPLER_PATH"]')
    assert len(links) >= 3
    np.testing.assert_allclose(np.array([p[:2] for p in path.get_points()]), ref.selected.trajectory, atol=1e-9)


def test_mechanism_view_animates_in_tmux(tmp_path):
    """m shows the mechanism view; it plays: captures 0.3 s apart differ (or, where the swing
    of an open motion came back to the same pose, 0.15 s later); p pauses it."""
    model = tmp_path / "tiny.pt"
    torch.manual_seed(0)
    torch.save({"config": TINY.to_dict(), "state_dict": MechTransformer(TINY).eval().state_dict()}, model)
    rc = tmp_path / "rc"
    tm = Tmux()
    try:
        tm.start(_command(model, rc), tmp_path)
        tm.wait_for(" run ")
        tm.keys("m")
        tm.wait_for(" pose ", timeout=20)
        tm.wait_for(" playing #", timeout=5)
        first = tm.screen()
        time.sleep(0.3)
        second = tm.screen()
        time.sleep(0.15)  # an open motion's swing can bring a pose back after 0.3 s
        third = tm.screen()
        tm.keys("p")
        tm.wait_for(" paused #", timeout=5)
        paused = tm.screen()
        time.sleep(0.3)
        still = tm.screen()
        _quit(tm, rc)
    finally:
        tm.kill()
    assert first != second or second != third, first
    assert "▲" in first and "*" in first  # ground pivots, the coupler joint
    assert paused == still
    assert rc.read_text().strip() == "0"
