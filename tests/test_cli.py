"""The console script's batch paths, and import hygiene of the engine."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

import engine
from engine.kinematics.mechanism_io import MechFileError, load_mechanisms
from tui.cli import main


def test_engine_imports_no_ui_and_no_torch():
    code = ("import sys, engine; bad = [m for m in ('textual', 'rich', 'torch') if m in sys.modules];"
            "print(','.join(bad))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def _mechs_file(tmp_path):
    p = tmp_path / "m.json"
    p.write_text(json.dumps([
        {"type": "RRRR", "joints": [[0, 0], [0.3, 0], [1, 0], [0.8, 0.9], [0.5, 1.2]]},
        "<SOS> MECH_TYPE: RRRR POINTS: P0 X: BIN_103 Y: BIN_100 P1 X: BIN_108 Y: BIN_109 "
        "P2 X: BIN_105 Y: BIN_112 <EOS>",
    ]))
    return p


def test_simulate_writes_coupler_paths(tmp_path, capsys):
    out = tmp_path / "paths.csv"
    assert main(["simulate", str(_mechs_file(tmp_path)), "--out", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 720 and rows[0]["type"] == "RRRR" and rows[0]["closed"] == "1"
    expected = engine.simulate("RRRR", [[0, 0], [0.3, 0], [1, 0], [0.8, 0.9], [0.5, 1.2]]).coupler
    got = np.array([[float(r["x"]), float(r["y"])] for r in rows if r["id"] == "0"])
    np.testing.assert_array_equal(got, expected)


def test_simulate_csv_input(tmp_path):
    p = tmp_path / "m.csv"
    p.write_text("type,x0,y0,x1,y1,x2,y2,x3,y3,x4,y4\nRRRR,0,0,0.3,0,1,0,0.8,0.9,0.5,1.2\n")
    (m,) = load_mechanisms(p)
    assert m.mech_type == "RRRR" and m.joints[3, 1] == 0.9


@pytest.mark.parametrize("content, needle", [
    ("", "empty file"),
    ("[1, 2]", "item 0"),
    ('[{"type": "RRRR", "joints": [[0, 0]]}]', "5 joints"),
    ("type,x0\nFOO,1\n", "m.csv:2: unknown mechanism type"),
    ("type,x0,y0,x1,y1,x2,y2,x3,y3,x4,y4\nRRRR,0,0,a,0,1,0,0.8,0.9,0.5,1.2\n", "m.csv:2: non-numeric"),
    ("[{", "malformed JSON"),
])
def test_bad_mechanism_files(tmp_path, content, needle):
    p = tmp_path / ("m.json" if content.startswith("[") else "m.csv")
    p.write_text(content)
    with pytest.raises(MechFileError, match=needle.replace("m.csv", ".*m.csv")):
        load_mechanisms(p)


def test_cli_bad_input_exits_2_one_line_no_output(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("[1]")
    out = tmp_path / "out.csv"
    proc = subprocess.run([sys.executable, "-m", "tui.cli", "simulate", str(bad), "--out", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "bad.json" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists() and not list(tmp_path.glob(".out.csv*"))
    proc = subprocess.run([sys.executable, "-m", "tui.cli", "simulate", str(tmp_path / "none.json")],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "no such file" in proc.stderr


@pytest.mark.parametrize("content", [b"not a model at all", b""])
def test_select_with_a_file_that_is_not_a_model(tmp_path, content):
    bad = tmp_path / "weights.pt"
    bad.write_bytes(content)
    proc = subprocess.run([sys.executable, "-m", "tui.cli", "select", "sample_curves/fourbar_crank_rocker.csv",
                           "--model", str(bad)], capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert "weights.pt: not a smoothsynth model file" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "tui.cli", "select", "sample_curves/fourbar_crank_rocker.csv",
                           "--model", str(tmp_path / "missing.pt")], capture_output=True, text=True)
    assert proc.returncode == 2 and "missing.pt" in proc.stderr and "Traceback" not in proc.stderr
