"""Tests of engine.curves.io (through engine.curves.geometry.load_curve): loading every format and
every user error, one line naming the file, line and problem."""

from __future__ import annotations

import json
import math
import os
import pickle
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from engine.curves.geometry import (
    CurveError,
    is_closed,
    load_curve,
)

FAST = settings(max_examples=30, deadline=None)


SQUARE = np.array([[0, 0], [1, 0], [2, 0], [2, 1], [2, 2], [1, 2], [0, 2], [0, 1]], float)


def write(tmp_path: Path, name: str, content) -> Path:
    p = tmp_path / name
    (p.write_bytes if isinstance(content, bytes) else p.write_text)(content)
    return p


# ---------------------------------------------------------------- loading: formats


def test_csv_header_picks_named_columns(tmp_path):
    rows = "\n".join(f"{i},{y},{x}" for i, (x, y) in enumerate(SQUARE))
    pts = load_curve(write(tmp_path, "c.csv", "id,Y,x\n" + rows + "\n"))
    np.testing.assert_array_equal(pts, SQUARE)
    assert pts.dtype == np.float64 and pts.shape == (8, 2)


def test_quoted_header_and_cells(tmp_path):
    body = '"x, mm","y, mm"\n' + "\n".join(f'"{x}",{y}' for x, y in SQUARE)
    np.testing.assert_array_equal(load_curve(write(tmp_path, "q.csv", body)), SQUARE)


def test_csv_without_header_comments_blank_lines(tmp_path):
    body = "# a comment\n\n" + "\n".join(f"{x}, {y}" for x, y in SQUARE) + "\n\n# end\n"
    np.testing.assert_array_equal(load_curve(write(tmp_path, "c.csv", body)), SQUARE)


def test_header_without_xy_uses_first_two_numeric_columns(tmp_path):
    body = "name,a,b,c\n" + "\n".join(f"p{i},{x},{y},9" for i, (x, y) in enumerate(SQUARE))
    np.testing.assert_array_equal(load_curve(write(tmp_path, "c.txt", body)), SQUARE)


def test_labelled_rows_without_header(tmp_path):
    body = "\n".join(f"p{i} {x} {y}" for i, (x, y) in enumerate(SQUARE))
    np.testing.assert_array_equal(load_curve(write(tmp_path, "c.txt", body)), SQUARE)


@pytest.mark.parametrize(
    "name, fmt",
    [("c.tsv", "{}\t{}"), ("c.txt", "{}   {}"), ("c.dat", "{} \t {}"), ("c", "{};{}"),
     ("c.csv", "{},{},")],
)
def test_delimiters(tmp_path, name, fmt):
    body = "x y\n" if "\t" in fmt else ""
    body += "\r\n".join(fmt.format(x, y) for x, y in SQUARE)
    np.testing.assert_array_equal(load_curve(write(tmp_path, name, body)), SQUARE)


def test_semicolon_with_decimal_comma(tmp_path):
    body = "x;y\n" + "\n".join(f"{x + 0.5};{y}".replace(".", ",") for x, y in SQUARE)
    np.testing.assert_allclose(load_curve(write(tmp_path, "eu.csv", body)), SQUARE + [0.5, 0])


def test_bom_and_utf16(tmp_path):
    body = "x,y\n" + "\n".join(f"{x},{y}" for x, y in SQUARE)
    bom = write(tmp_path, "a.csv", b"\xef\xbb\xbf" + body.encode())
    np.testing.assert_array_equal(load_curve(bom), SQUARE)
    np.testing.assert_array_equal(load_curve(write(tmp_path, "b.txt", body.encode("utf-16"))), SQUARE)


def test_json_forms(tmp_path):
    pairs = write(tmp_path, "a.json", json.dumps(SQUARE.tolist()))
    np.testing.assert_array_equal(load_curve(pairs), SQUARE)
    obj = {"x": SQUARE[:, 0].tolist(), "y": SQUARE[:, 1].astype(int).tolist()}
    np.testing.assert_array_equal(load_curve(write(tmp_path, "b.json", json.dumps(obj))), SQUARE)
    # content sniffing without the extension
    np.testing.assert_array_equal(load_curve(write(tmp_path, "c.curve", json.dumps(obj))), SQUARE)


def test_npy(tmp_path):
    np.save(tmp_path / "a.npy", SQUARE)
    np.testing.assert_array_equal(load_curve(tmp_path / "a.npy"), SQUARE)
    np.save(tmp_path / "b.npy", SQUARE.astype(np.int32))
    np.testing.assert_array_equal(load_curve(str(tmp_path / "b.npy")), SQUARE)
    os.rename(tmp_path / "b.npy", tmp_path / "b.bin")  # detected by its magic
    np.testing.assert_array_equal(load_curve(tmp_path / "b.bin"), SQUARE)


def test_consecutive_duplicates_removed(tmp_path):
    pts = np.repeat(SQUARE, 3, axis=0)
    path = write(tmp_path, "d.csv", "\n".join(f"{x},{y}" for x, y in pts))
    np.testing.assert_array_equal(load_curve(path), SQUARE)


SVG = '<?xml version="1.0" encoding="UTF-8"?>\n<svg xmlns="http://www.w3.org/2000/svg">{}</svg>'


def test_svg_polyline_polygon_flip_y(tmp_path):
    pts = " ".join(f"{x},{y}" for x, y in SQUARE)
    got = load_curve(write(tmp_path, "a.svg", SVG.format(f'<polyline points="{pts}"/>')))
    np.testing.assert_array_equal(got, SQUARE * [1, -1])
    got = load_curve(write(tmp_path, "b.svg", SVG.format(f'<polygon points="{pts}"/>')))
    np.testing.assert_array_equal(got, np.vstack([SQUARE, SQUARE[:1]]) * [1, -1])


def test_svg_path_lines_absolute_relative_and_defs_skipped(tmp_path):
    d_abs = "M0 0 L1 0 L2 0 V1 V2 H1 H0 L0 1 Z"
    d_rel = "m0,0 l1,0 1,0 v1 1 h-1-1 l0-1 z"
    defs = '<defs><path d="M9 9 L10 10"/></defs>'
    a = load_curve(write(tmp_path, "a.svg", SVG.format(f'{defs}<g><path d="{d_abs}"/></g>')))
    b = load_curve(write(tmp_path, "b.svg", SVG.format(f'<path d="{d_rel}"/><path d="M5 5 L6 6"/>')))
    np.testing.assert_array_equal(a, np.vstack([SQUARE, SQUARE[:1]]) * [1, -1])
    np.testing.assert_array_equal(b, a)


def test_svg_cubic_and_smooth_segments(tmp_path):
    d = "M0 0 C1 2 3 2 4 0 S7 -2 8 0"
    got = load_curve(write(tmp_path, "c.svg", SVG.format(f'<path d="{d}"/>'))) * [1, -1]
    assert got.shape == (33, 2)  # start + 16 samples per cubic
    t = np.arange(1, 17)[:, None] / 16

    def bez(p0, p1, p2, p3):
        return (1 - t) ** 3 * p0 + 3 * t * (1 - t) ** 2 * p1 + 3 * t**2 * (1 - t) * p2 + t**3 * p3

    want = np.vstack([[0, 0], bez(*np.array([[0, 0], [1, 2], [3, 2], [4, 0]])),
                      bez(*np.array([[4, 0], [5, -2], [7, -2], [8, 0]]))])
    np.testing.assert_allclose(got, want, atol=1e-12)
    rel = load_curve(write(tmp_path, "r.svg", SVG.format('<path d="m0 0 c1 2 3 2 4 0 s3-2 4 0"/>')))
    np.testing.assert_allclose(rel * [1, -1], want, atol=1e-12)


def test_svg_quadratic_and_smooth_quadratic(tmp_path):
    got = load_curve(write(tmp_path, "q.svg", SVG.format('<path d="M0 0 Q1 2 2 0 T4 0"/>'))) * [1, -1]
    t = np.arange(1, 17)[:, None] / 16

    def bez(p0, p1, p2):
        return (1 - t) ** 2 * np.array(p0) + 2 * t * (1 - t) * np.array(p1) + t**2 * np.array(p2)

    want = np.vstack([[0, 0], bez([0, 0], [1, 2], [2, 0]), bez([2, 0], [3, -2], [4, 0])])
    np.testing.assert_allclose(got, want, atol=1e-12)


@pytest.mark.parametrize(
    "tf, matrix",
    [
        ("rotate(90)", [[0, -1, 0], [1, 0, 0]]),
        ("matrix(0 1 -1 0 0 0)", [[0, -1, 0], [1, 0, 0]]),
        ("rotate(90, 1, 1)", [[0, -1, 2], [1, 0, 0]]),
        ("translate(3) scale(2, 3)", [[2, 0, 3], [0, 3, 0]]),
        ("skewX(45)", [[1, 1, 0], [0, 1, 0]]),
        ("skewY(45),translate(1 1)", [[1, 0, 1], [1, 1, 2]]),
    ],
)
def test_svg_transforms(tmp_path, tf, matrix):
    pts = " ".join(f"{x},{y}" for x, y in SQUARE)
    svg = SVG.format(f'<polyline transform="{tf}" points="{pts}"/>')
    got = load_curve(write(tmp_path, "t.svg", svg))
    m = np.array(matrix, float)
    np.testing.assert_allclose(got, (SQUARE @ m[:, :2].T + m[:, 2]) * [1, -1], atol=1e-12)


def test_svg_arcs_and_transform(tmp_path):
    d = "M-3 0 A3 3 0 1 0 3 0 A3 3 0 1 0 -3 0 Z"  # a circle of radius 3 about the origin
    svg = SVG.format(f'<g transform="translate(10,20)"><path transform="scale(2)" d="{d}"/></g>')
    got = load_curve(write(tmp_path, "a.svg", svg))
    np.testing.assert_allclose(np.hypot(got[:, 0] - 10, got[:, 1] + 20), 6.0, atol=1e-9)
    assert is_closed(got) and len(got) > 60
    # arc flags written without separators (as svgo does) parse the same
    svg = SVG.format('<path d="M-3 0a3 3 0 10 6 0a3 3 0 10-6 0z"/>')
    compact = load_curve(write(tmp_path, "b.svg", svg))
    np.testing.assert_allclose(compact, (got - [10, -20]) / 2, atol=1e-9)


# ---------------------------------------------------------------- loading: errors

GOOD = "\n".join(f"{x:g},{y:g}" for x, y in SQUARE)  # lines: 0,0 1,0 2,0 2,1 2,2 1,2 0,2 0,1

ERRORS = [
    # (file name, content, words the problem must contain, line)
    ("empty.csv", b"", "empty", None),
    ("blank.csv", b"  \n \n", "empty", None),
    ("comments.csv", b"# just\n# comments\n", "no data", None),
    ("bin.csv", b"1,2\n3,\x00\x01\n", "binary", 2),
    ("latin.csv", "x,y\n1,2\n3,\xb5\n".encode("latin-1"), "UTF-8", 3),
    ("one.csv", b"x\n1\n2\n3\n4\n5\n6\n7\n8\n", "one column", 2),
    ("bad.csv", ("x,y\n" + GOOD.replace("2,2", "2,2\nabc,3")).encode(), "non-numeric cell 'abc'", 7),
    ("typo1.csv", ("1,abc\n" + GOOD).encode(), "non-numeric cell 'abc'", 1),
    ("empty_cell.csv", (GOOD + "\n1,\n").encode(), "empty cell, column 2", 9),
    ("short.txt", (GOOD.replace(",", " ") + "\n5\n").encode(), "missing value in column 2", 9),
    ("nan.csv", ("# c\n" + GOOD.replace("2,0", "nan,0")).encode(), "NaN or inf", 4),
    ("inf.tsv", GOOD.replace(",", "\t").replace("1\t2", "1\t-inf").encode(), "NaN or inf", 6),
    ("header_only.csv", b"x,y\n", "no data rows", 1),
    ("words.csv", b"a,b\nc,d\ne,f\n", "numeric columns", None),
    ("few.csv", b"0,0\n1,0\n1,1\n0,1\n0,0\n1,0\n", "distinct", None),
    ("dup.csv", b"0,0\n1,0\n0,0\n1,0\n0,0\n1,0\n0,0\n1,0\n0,0\n", "distinct", None),
    ("tiny.csv", "\n".join(f"1,{1 + i * 1e-15}" for i in range(10)).encode(), "degenerate", None),
    ("huge.csv", ("1e200,0\n" + GOOD).encode(), "magnitude", None),
    ("bad.json", b'[[0, 0],\n [1, 2],\n [3 4]]', "malformed JSON", 3),
    ("shape.json", b"[[0, 0, 0], [1, 1, 1]]", "[x, y] pair", None),
    ("obj.json", b'{"a": [1], "b": [2]}', '"x" and "y"', None),
    ("len.json", b'{"x": [1, 2], "y": [1]}', "2 values", None),
    ("str.json", b'[[0, "a"], [1, 1]]', "non-numeric", None),
    ("scalar.json", b"3", "not a curve", None),
    ("nan.json", json.dumps(SQUARE.tolist() + [[float("nan"), 1]]).encode(), "NaN or inf", None),
    ("bigint.json", b"[[1" + b"0" * 5000 + b", 1]]", "JSON", None),
    ("garbage.npy", b"not numpy at all", "not a .npy", None),
    ("trunc.npy", b"\x93NUMPY\x01\x00v\x00{'descr': '<f8', 'fortran_order': False, 'shape': (8, 2), }",
     ".npy", None),
    ("nopath.svg", SVG.format("<circle r='3'/>").encode(), "no <path>", None),
    ("xml.svg", b"<svg>\n<path d='M0 0'>\n</svg>", "malformed SVG", 3),
    ("d.svg", SVG.format('<path d="M0 0 L1 x"/>').encode(), "bad SVG <path>", None),
    ("start.svg", SVG.format('<path d="L0 0 L1 1"/>').encode(), "must start with M", None),
    ("odd.svg", SVG.format('<polyline points="0,0 1,1 2"/>').encode(), "pairs", None),
    ("tf.svg", SVG.format('<path transform="spin(3)" d="M0 0 L1 1"/>').encode(), "transform", None),
    ("short.svg", SVG.format('<path d="M0 0 L1 1 L2 0 Z"/>').encode(), "distinct", None),
]


def check_error(err: CurveError, path, words, line):
    msg = str(err)
    assert "\n" not in msg and "\r" not in msg
    assert Path(err.path).name == Path(path).name and Path(path).name in msg
    assert words.lower() in err.problem.lower(), msg
    assert err.line == line, msg
    prefix = f"{os.fspath(path)}:{line}: " if line is not None else f"{os.fspath(path)}: "
    assert msg == prefix + err.problem


@pytest.mark.parametrize("name, content, words, line", ERRORS, ids=[e[0] for e in ERRORS])
def test_error_cases(tmp_path, name, content, words, line):
    path = write(tmp_path, name, content)
    with pytest.raises(CurveError) as info:
        load_curve(path)
    check_error(info.value, path, words, line)


def test_npy_wrong_shape_and_dtype(tmp_path):
    for name, arr, words in [("t.npy", SQUARE.T, "transpose"), ("v.npy", np.zeros(16), "(n, 2)"),
                             ("c.npy", SQUARE.astype(complex), "dtype"), ("o.npy", None, ".npy")]:
        p = tmp_path / name
        if arr is None:
            np.save(p, np.array([[1, "a"]] * 8, dtype=object), allow_pickle=True)
        else:
            np.save(p, arr)
        with pytest.raises(CurveError) as info:
            load_curve(p)
        check_error(info.value, p, words, None)
    np.save(tmp_path / "n.npy", np.vstack([SQUARE, [[np.inf, 0]]]))
    with pytest.raises(CurveError, match="row 8"):
        load_curve(tmp_path / "n.npy")


def test_missing_and_directory(tmp_path):
    with pytest.raises(CurveError) as info:
        load_curve(tmp_path / "missing.csv")
    check_error(info.value, tmp_path / "missing.csv", "no such file", None)
    with pytest.raises(CurveError) as info:
        load_curve(tmp_path)
    check_error(info.value, tmp_path, "directory", None)
    with pytest.raises(CurveError, match="no such file"):
        load_curve(tmp_path / "missing.csv" / "below")


def test_unreadable(tmp_path, monkeypatch):
    p = write(tmp_path, "locked.csv", GOOD)

    def denied(self):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(Path, "read_bytes", denied)
    with pytest.raises(CurveError) as info:
        load_curve(p)
    check_error(info.value, p, "cannot read file: permission denied", None)


def test_curve_error_is_value_error_and_pickles():
    err = CurveError("bad.csv", "non-numeric cell 'abc'", line=7)
    assert isinstance(err, ValueError) and str(err) == "bad.csv:7: non-numeric cell 'abc'"
    assert str(CurveError(Path("missing.csv"), "no such file")) == "missing.csv: no such file"
    again = pickle.loads(pickle.dumps(err))
    assert (again.path, again.line, again.problem, str(again)) == (err.path, 7, err.problem, str(err))
    assert "\n" not in str(CurveError("a.csv", "two\nlines"))


TEXTY = st.text(alphabet="0123456789.,;\t -+eE#\nxyXYnaNIif\"'[]{}<>:/", max_size=300)


@pytest.mark.parametrize("ext", [".csv", ".json", ".svg", ".npy", ".dat"])
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.one_of(st.binary(max_size=200), TEXTY.map(str.encode)))
def test_fuzz_only_curve_errors(tmp_path, ext, data):
    """Whatever the bytes, the loader returns a valid curve or raises CurveError."""
    p = tmp_path / f"fuzz{ext}"
    p.write_bytes(data)
    try:
        pts = load_curve(p)
    except CurveError as err:
        assert "\n" not in str(err) and p.name in str(err)
    else:
        assert pts.dtype == np.float64 and pts.ndim == 2 and pts.shape[1] == 2 and len(pts) >= 8
        assert np.isfinite(pts).all()


finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)


@FAST
@given(pts=hnp.arrays(np.float64, st.tuples(st.integers(8, 40), st.just(2)), elements=finite),
       fmt=st.sampled_from(["csv", "tsv", "json", "npy"]))
def test_roundtrip_property(pts, fmt):
    """Points written in any format load back exactly (modulo consecutive duplicates)."""
    keep = np.concatenate(([True], np.any(pts[1:] != pts[:-1], axis=1)))
    want = pts[keep]
    spread = math.sqrt(np.mean(np.sum((want - want.mean(0)) ** 2, 1)))
    if len(np.unique(want, axis=0)) < 8 or not spread > 1e-12 * np.abs(want).max():
        return
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / f"c.{fmt}"
        if fmt == "npy":
            np.save(p, pts)
        elif fmt == "json":
            p.write_text(json.dumps(pts.tolist()))
        else:
            np.savetxt(p, pts, fmt="%.17g", delimiter="," if fmt == "csv" else "\t", header="x y")
        np.testing.assert_array_equal(load_curve(p), want)
