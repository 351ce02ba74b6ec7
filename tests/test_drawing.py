"""SVG, DXF and JSON take-away files: read back with independent parsers (xml.etree, ezdxf)."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from types import SimpleNamespace

import ezdxf
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import engine
from engine.kinematics.drawing import (
    path_is_closed,
    round_length,
    write_drawing,
    write_dxf,
    write_mechanisms_json,
    write_svg,
)
from engine.kinematics.linkage import linkage_geometry, linkage_points
from engine.kinematics.mechanism_io import load_mechanisms

SVG = "{http://www.w3.org/2000/svg}"


def _case(ref, mech_type, closed=True):
    i = int(np.flatnonzero((ref["type"] == mech_type) & (ref["closed"] == closed))[0])
    mech = engine.Mechanism(mech_type, ref["joints"][i, :engine.get_topology(mech_type).n_joints])
    motion = engine.simulate(mech)
    target = 1.05 * motion.coupler[::4] + 0.01
    return mech, motion, target


def _points(attr: str) -> np.ndarray:
    return np.array([[float(v) for v in p.split(",")] for p in attr.split()])


@pytest.mark.parametrize("mech_type", ["RRRR", "RRRP", "Watt1T1A1"])
def test_svg_to_scale_y_up_with_scale_bar_and_legend(ref, tmp_path, mech_type):
    mech, motion, target = _case(ref, mech_type)
    out = tmp_path / "m.svg"
    write_svg(out, mech, motion.coupler, target, title="A & <B>", units="mm")
    root = ET.parse(out).getroot()
    assert root.tag == f"{SVG}svg" and len(root.get("viewBox").split()) == 4
    by_id = {e.get("id"): e for e in root.iter() if e.get("id")}
    assert by_id["title"].text == "A & <B>"
    path_px = _points(by_id["coupler_path"].get("points"))
    assert by_id["coupler_path"].tag == f"{SVG}polygon"  # a closed motion
    # the map user -> SVG is X = a x + b, Y = c y + d with c = -a (equal axes, y flipped)
    fx = np.polyfit(motion.coupler[:, 0], path_px[:, 0], 1)
    fy = np.polyfit(motion.coupler[:, 1], path_px[:, 1], 1)
    assert fx[0] > 0 and fy[0] == pytest.approx(-fx[0], rel=1e-5)

    def to_px(xy):
        return np.column_stack([np.polyval(fx, xy[:, 0]), np.polyval(fy, xy[:, 1])])

    span = np.ptp(path_px, axis=0).max()
    np.testing.assert_allclose(_points(by_id["target"].get("points")), to_px(target), atol=1e-5 * span + 1e-3)
    circles = [e for e in by_id["linkage"] if e.get("class") == "joint"]
    centres = np.array([[float(c.get("cx")), float(c.get("cy"))] for c in circles])
    points = linkage_points(mech_type, mech.joints)
    np.testing.assert_allclose(centres, to_px(points), atol=1e-3)
    coupler = linkage_geometry(mech_type).coupler
    np.testing.assert_allclose(centres[coupler], to_px(motion.coupler[:1])[0], atol=1e-3)  # on the path
    ternary = [e for e in by_id["linkage"] if e.get("class") == "link ternary"]
    assert len(ternary) == len(linkage_geometry(mech_type).ternary)
    bar = _points(by_id["scale_bar"][0].get("points"))
    length = np.hypot(*(bar[1] - bar[0])) / fx[0]
    label = by_id["scale_bar"].find(f"{SVG}text").text
    assert label.endswith(" mm") and float(label.split()[0]) == pytest.approx(length, rel=1e-5)
    assert [t.text for t in by_id["legend"].iter(f"{SVG}text")] == ["target", "coupler path"]


def test_round_length_is_one_two_five():
    assert [round_length(s) for s in (4.0, 3.9, 0.21, 30.0, 1e-3)] == [1.0, 0.5, 0.05, 5.0, 0.0002]


def test_open_motion_is_an_open_path(ref, tmp_path):
    mech, motion, target = _case(ref, "RRRR", closed=False)
    _, closed_motion, _ = _case(ref, "RRRR")
    assert not path_is_closed(motion.coupler) and path_is_closed(closed_motion.coupler)
    write_svg(tmp_path / "o.svg", mech, motion.coupler, target)
    tags = {e.get("id"): e.tag for e in ET.parse(tmp_path / "o.svg").getroot().iter()}
    assert tags["coupler_path"] == f"{SVG}polyline"
    write_dxf(tmp_path / "o.dxf", mech, motion.coupler, target)
    (path,) = ezdxf.readfile(tmp_path / "o.dxf").modelspace().query("LWPOLYLINE[layer=='COUPLER_PATH']")
    assert not path.closed


@pytest.mark.parametrize("mech_type", ["RRRR", "RRPR", "Steph3T2A1"])
def test_dxf_layers_hold_links_joints_and_paths(ref, tmp_path, mech_type):
    mech, motion, target = _case(ref, mech_type)
    out = tmp_path / "m.dxf"
    write_dxf(out, mech, motion.coupler, target, units="mm")
    doc = ezdxf.readfile(out)
    assert doc.dxfversion == "AC1024" and doc.header["$INSUNITS"] == 4
    assert {"LINKS", "JOINTS", "GROUND", "COUPLER_PATH", "TARGET"} <= {layer.dxf.name for layer in doc.layers}
    msp = doc.modelspace()
    points = linkage_points(mech_type, mech.joints)
    drawn = []
    for e in msp.query("*[layer=='LINKS']"):
        if e.dxftype() == "LINE":
            drawn.append(np.array([tuple(e.dxf.start)[:2], tuple(e.dxf.end)[:2]]))
        else:
            assert e.dxftype() == "LWPOLYLINE" and e.closed
            drawn.append(np.array(e.get_points("xy")))
    links = linkage_geometry(mech_type).links
    assert len(drawn) == len(links)
    for got, link in zip(drawn, links):
        np.testing.assert_allclose(got, points[list(link)], rtol=0, atol=1e-12)
    circles = msp.query("CIRCLE[layer=='JOINTS']")
    assert len(circles) == len(points)
    assert circles[0].dxf.radius == pytest.approx(0.01 * mech.size())
    (path,) = msp.query("LWPOLYLINE[layer=='COUPLER_PATH']")
    np.testing.assert_array_equal(np.array(path.get_points("xy")), motion.coupler)
    assert path.closed
    (tgt,) = msp.query("LWPOLYLINE[layer=='TARGET']")
    np.testing.assert_array_equal(np.array(tgt.get_points("xy")), target)
    assert len(msp.query("*[layer=='GROUND']")) > 0


def test_dxf_units(ref, tmp_path):
    mech, motion, target = _case(ref, "RRRR")
    write_dxf(tmp_path / "u.dxf", mech, motion.coupler, target)
    assert ezdxf.readfile(tmp_path / "u.dxf").header["$INSUNITS"] == 0
    write_dxf(tmp_path / "i.dxf", mech, motion.coupler, target, units="in")
    assert ezdxf.readfile(tmp_path / "i.dxf").header["$INSUNITS"] == 1
    with pytest.raises(ValueError, match="unknown DXF units 'ft'"):
        write_dxf(tmp_path / "f.dxf", mech, motion.coupler, target, units="ft")
    assert not (tmp_path / "f.dxf").exists()


def test_json_round_trip_is_bit_exact(ref, tmp_path):
    rng = np.random.default_rng(7)
    mechs = []
    for t, joints in zip(ref["type"], ref["joints"]):
        n = engine.get_topology(str(t)).n_joints
        mechs.append(engine.Mechanism(str(t), joints[:n] * rng.uniform(0.1, 300.0) / 3.0))
    candidate = SimpleNamespace(mechanism=mechs[0], id=3, closed=True, dtw=0.5, l_smooth=float("inf"),
                                cv_s=0.1, j_hat=None, score=0.25, pareto=True, selected=True)
    out = tmp_path / "pool.json"
    write_mechanisms_json(out, [candidate] + mechs)
    items = json.loads(out.read_text())
    assert items[0]["id"] == 3 and items[0]["l_smooth"] is None and items[0]["selected"] is True
    back = load_mechanisms(out)
    assert [m.mech_type for m in back] == [m.mech_type for m in [mechs[0]] + mechs]
    for a, b in zip(back, [mechs[0]] + mechs):
        assert np.array_equal(a.joints, b.joints)  # bit for bit


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1e12, 1e12, allow_nan=False, allow_infinity=False), min_size=10, max_size=10))
def test_json_floats_round_trip_exactly(tmp_path_factory, values):
    joints = np.array(values).reshape(5, 2)
    try:
        mech = engine.Mechanism("RRRR", joints)
    except engine.MechanismError:
        return
    out = tmp_path_factory.mktemp("j") / "m.json"
    write_mechanisms_json(out, mech)
    (back,) = load_mechanisms(out)
    assert back.joints.tobytes() == mech.joints.tobytes()


def test_loader_prefers_exact_joints_over_a_dsl(tmp_path):
    joints = [[0, 0], [0.3, 0.01], [1, 0], [0.8, 0.9], [0.5, 1.2]]
    mech = engine.Mechanism("RRRR", joints)
    p = tmp_path / "m.json"
    p.write_text(json.dumps([{"type": "RRRR", "joints": joints, "dsl": engine.format_dsl(mech), "id": 1}]))
    (back,) = load_mechanisms(p)
    assert back == mech


def test_write_drawing_dispatches_on_extension(ref, tmp_path):
    mech, motion, target = _case(ref, "RRRR")
    for ext in (".svg", ".DXF", ".json"):
        write_drawing(tmp_path / f"m{ext}", mech, motion.coupler, target)
    ET.parse(tmp_path / "m.svg")
    assert len(ezdxf.readfile(tmp_path / "m.DXF").modelspace().query("CIRCLE")) == 5
    assert load_mechanisms(tmp_path / "m.json") == [mech]
    with pytest.raises(ValueError, match=r"'\.png'.*\.svg, \.dxf, \.json"):
        write_drawing(tmp_path / "m.png", mech, motion.coupler, target)
    with pytest.raises(ValueError, match="coupler path has non-finite points"):
        write_drawing(tmp_path / "n.svg", mech, np.full((3, 2), np.nan), target)
    with pytest.raises(ValueError, match="expected an engine.Mechanism"):
        write_drawing(tmp_path / "n.dxf", "RRRR", motion.coupler, target)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.DXF", "m.json", "m.svg"]


@pytest.mark.parametrize("ext", [".svg", ".dxf", ".json"])
def test_failed_write_leaves_no_file_and_keeps_the_old_one(ref, tmp_path, monkeypatch, ext):
    mech, motion, target = _case(ref, "RRRR")

    def fail(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr("engine.atomic.os.replace", fail)
    with pytest.raises(OSError, match="disk full"):
        write_drawing(tmp_path / f"new{ext}", mech, motion.coupler, target)
    old = tmp_path / f"old{ext}"
    old.write_text("previous")
    with pytest.raises(OSError, match="disk full"):
        write_drawing(old, mech, motion.coupler, target)
    assert [p.name for p in tmp_path.iterdir()] == [old.name] and old.read_text() == "previous"


def test_dxf_failing_half_way_leaves_no_temp_file(ref, tmp_path, monkeypatch):
    mech, motion, target = _case(ref, "RRRR")
    original = ezdxf.document.Drawing.write

    def half_then_fail(self, stream, fmt="asc"):
        original(self, stream, fmt)
        raise RuntimeError("interrupted")

    monkeypatch.setattr(ezdxf.document.Drawing, "write", half_then_fail)
    with pytest.raises(RuntimeError, match="interrupted"):
        write_dxf(tmp_path / "m.dxf", mech, motion.coupler, target)
    assert list(tmp_path.iterdir()) == []
