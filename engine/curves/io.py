"""Loading a target curve from a user's file: (n, 2) float64 points, in the file's own units.

Formats, by extension and then by content:
- text tables (.csv, .tsv, .txt, .dat, anything else that is text): delimiter sniffed among
  tab, ``;``, ``,`` and whitespace (``;`` files may use decimal commas); blank lines and lines
  starting with ``#`` are skipped; an optional header line picks columns named ``x`` and ``y``,
  otherwise the first two numeric columns are used.
- JSON: ``[[x, y], ...]`` or ``{"x": [...], "y": [...]}``.
- ``.npy``: an (n, 2) real array (no pickles).
- SVG: the first ``<path>``, ``<polyline>`` or ``<polygon>`` in document order (outside
  ``<defs>`` and the like), its first subpath only; transforms are applied; Bezier and arc
  segments are sampled. SVG's y axis points down, so y is flipped (y -> -y) to keep the curve
  unmirrored in the engine's y-up frame.

Every user mistake raises `CurveError`, whose text is one printable line ``file[:line]: problem``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
from pathlib import Path

import numpy as np

from engine.curves.errors import CurveError
from engine.curves.svg import load_svg as _load_svg

MIN_POINTS = 8  # distinct points a curve needs
MAX_BYTES = 256 * 2**20  # larger files are refused rather than read
MAX_COORD = 1e100  # beyond this, squared distances overflow downstream
_TABLE_EXTS = {".csv", ".tsv", ".txt", ".dat", ".xy"}



def load_curve(path) -> np.ndarray:
    """Read a curve file -> (n, 2) float64 points, file units (SVG: user units, y flipped up).

    Consecutive duplicate points are dropped. Raises `CurveError` (never another exception
    type for a bad file) for: a missing, unreadable, empty or binary file; a table with one
    column, a non-numeric cell, NaN or inf (naming the line); malformed JSON; a wrong .npy
    shape; an SVG without a path; fewer than 8 distinct points; a degenerate curve (RMS radius
    about the centroid <= 1e-12 x the coordinates' magnitude).
    """
    name = os.fsdecode(path)
    p = Path(name)
    try:
        if not p.exists():
            raise CurveError(name, "no such file")
        if p.is_dir():
            raise CurveError(name, "is a directory, not a curve file")
        if not p.is_file():
            raise CurveError(name, "not a regular file")
        if p.stat().st_size > MAX_BYTES:
            raise CurveError(name, f"file too large (over {MAX_BYTES // 2**20} MiB)")
        data = p.read_bytes()
    except OSError as e:
        raise CurveError(name, f"cannot read file: {e.strerror or e}") from None
    if not data:
        raise CurveError(name, "empty file")
    ext = p.suffix.lower()
    if ext == ".npy" or data.startswith(b"\x93NUMPY"):
        return _finish(name, _load_npy(name, data))
    text = _decode(name, data)
    head = text.lstrip()
    if not head:
        raise CurveError(name, "empty file (only whitespace)")
    if ext == ".svg" or (ext not in _TABLE_EXTS and ext != ".json" and head.startswith("<")):
        with np.errstate(all="ignore"):  # overflow to inf is reported by _finish
            return _finish(name, _load_svg(name, text))
    if ext == ".json" or (ext not in _TABLE_EXTS and head[0] in "[{"):
        return _finish(name, _load_json(name, text))
    return _finish(name, _load_table(name, text))


def _decode(name: str, data: bytes) -> str:
    """Bytes of a text format -> str (UTF-8, BOM allowed; UTF-16 only with a BOM)."""
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        try:
            return data.decode("utf-16")
        except UnicodeDecodeError:
            raise CurveError(name, "binary file: bad UTF-16 text") from None
    if b"\x00" in data:
        line = data.count(b"\n", 0, data.index(b"\x00")) + 1
        raise CurveError(name, "binary file (NUL byte); expected text, JSON, SVG or .npy", line)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        problem = f"binary or non-UTF-8 file (byte 0x{data[e.start]:02x})"
        raise CurveError(name, problem, line) from None


def _finish(name: str, pts) -> np.ndarray:
    """Checks common to all formats; drops consecutive duplicates -> (n, 2) float64."""
    pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
    bad = np.flatnonzero(~np.isfinite(pts).all(axis=1))
    if bad.size:
        raise CurveError(name, f"NaN or inf in point {bad[0] + 1}")
    if pts.size and np.abs(pts).max() > MAX_COORD:
        raise CurveError(name, f"coordinate magnitude over {MAX_COORD:g}")
    if len(pts) > 1:
        pts = pts[np.concatenate(([True], np.any(pts[1:] != pts[:-1], axis=1)))]
    distinct = len(np.unique(pts, axis=0)) if len(pts) else 0
    if distinct < MIN_POINTS:
        raise CurveError(name, f"only {distinct} distinct point(s); a curve needs {MIN_POINTS}")
    rms = math.sqrt(np.mean(np.sum((pts - pts.mean(axis=0)) ** 2, axis=1)))
    if not rms > 1e-12 * np.abs(pts).max():
        raise CurveError(name, "degenerate curve: all points (nearly) coincide, zero extent")
    return np.ascontiguousarray(pts)


# ---------------------------------------------------------------- text tables


def _sniff(lines: list[str]) -> str | None:
    """Table lines -> their delimiter: tab, ';' or ',' if used consistently, else None (spaces)."""
    for d in ("\t", ";", ","):
        counts = {ln.count(d) for ln in lines}
        if len(counts) == 1 and 0 not in counts:
            return d
    for d in (";", ","):
        if 2 * sum(d in ln for ln in lines) > len(lines):
            return d
    return None


def _cell_float(cell: str, decimal_comma: bool) -> float | None:
    """A cell's number, or None when it is not numeric (NaN and inf count as numeric)."""
    c = cell.strip().strip("\"'").strip()
    try:
        return float(c)
    except ValueError:
        if decimal_comma and c.count(",") == 1 and "." not in c:
            try:
                return float(c.replace(",", "."))
            except ValueError:
                pass
        return None


def _is_name(h: str, axis: str) -> bool:
    """Whether header cell `h` names coordinate `axis` ('x', 'X', 'x_mm', 'x (mm)', ...)."""
    h = h.strip().strip("\"'").strip().lower()
    return h == axis or re.match(rf"{axis}[\s_\-(\[]", h) is not None


def _load_table(name: str, text: str) -> np.ndarray:
    """A delimited text table -> (n, 2) points: columns named x, y, else the first numeric two."""
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    rows = [(i, ln.strip()) for i, ln in enumerate(lines, 1)]
    rows = [(i, s) for i, s in rows if s and not s.startswith("#")]
    if not rows:
        raise CurveError(name, "no data: only blank or comment lines")
    delim = _sniff([s for _, s in rows[1:201]] or [rows[0][1]])
    comma = delim == ";"

    def split(s: str) -> list[str]:
        if delim is None:
            return s.split()
        cells = next(csv.reader([s], delimiter=delim)) if '"' in s else s.split(delim)
        return [c.strip() for c in cells]

    def num(c: str) -> bool:
        return _cell_float(c, comma) is not None

    first = split(rows[0][1])
    named = [[j for j, h in enumerate(first) if _is_name(h, a)] for a in "xy"]
    nxt = split(rows[1][1]) if len(rows) > 1 else []
    # a header: x and y named, or no numeric cell where the next line has numbers
    header = bool(named[0] and named[1]) or (
        not any(num(c) for c in first) and (not nxt or any(num(c) for c in nxt))
    )
    data = rows[1:] if header else rows
    if not data:
        raise CurveError(name, "no data rows after the header", line=rows[0][0])
    table = [split(s) for _, s in data]
    if max(len(r) for r in table) < 2:
        raise CurveError(name, "only one column; need x and y columns", line=data[0][0])
    if header and named[0] and named[1]:
        cols = (named[0][0], named[1][0])
    else:
        sample = table[:200]
        ncol = max(len(r) for r in sample)
        share = [sum(j < len(r) and num(r[j]) for r in sample) / len(sample) for j in range(ncol)]
        numeric = [j for j, f in enumerate(share) if f >= 0.5]
        if len(numeric) < 2:
            raise CurveError(name, f"need two numeric columns (x, y), found {len(numeric)}")
        cols = tuple(numeric[:2])
    out = np.empty((len(table), 2))
    for r, ((line, _), cells) in enumerate(zip(data, table)):
        for a, j in enumerate(cols):
            if j >= len(cells):
                raise CurveError(name, f"missing value in column {j + 1}", line=line)
            v = _cell_float(cells[j], comma)
            if v is None:
                what = f"non-numeric cell {cells[j]!r}" if cells[j] else f"empty cell, column {j + 1}"
                raise CurveError(name, what, line)
            if not math.isfinite(v):
                raise CurveError(name, f"NaN or inf value {cells[j]!r}", line=line)
            out[r, a] = v
    return out


# ---------------------------------------------------------------- JSON and .npy


def _load_json(name: str, text: str) -> np.ndarray:
    """``[[x, y], ...]`` or ``{"x": [...], "y": [...]}`` -> (n, 2) points."""
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as e:
        raise CurveError(name, f"malformed JSON: {e.msg}", line=e.lineno) from None
    except (ValueError, RecursionError) as e:  # e.g. an integer with too many digits
        raise CurveError(name, f"malformed JSON: {e}") from None
    shape = 'expected [[x, y], ...] or {"x": [...], "y": [...]}'
    if isinstance(obj, dict):
        keys = {k.lower(): k for k in obj}
        if "x" not in keys or "y" not in keys:
            raise CurveError(name, f"JSON object has no \"x\" and \"y\" lists; {shape}")
        xs, ys = obj[keys["x"]], obj[keys["y"]]
        if not (isinstance(xs, list) and isinstance(ys, list)):
            raise CurveError(name, '"x" and "y" must be lists of numbers')
        if len(xs) != len(ys):
            raise CurveError(name, f'"x" has {len(xs)} values but "y" has {len(ys)}')
        pairs = list(zip(xs, ys))
    elif isinstance(obj, list):
        pairs = obj
        for i, item in enumerate(pairs):
            if not (isinstance(item, list) and len(item) == 2):
                raise CurveError(name, f"item {i} is not an [x, y] pair; {shape}")
    else:
        raise CurveError(name, f"JSON {type(obj).__name__} is not a curve; {shape}")
    out = np.empty((len(pairs), 2))
    for i, pair in enumerate(pairs):
        for a, v in enumerate(pair):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise CurveError(name, f"non-numeric value {v!r} in point {i}")
            try:
                out[i, a] = float(v)
            except OverflowError:
                raise CurveError(name, f"value too large in point {i}") from None
            if not math.isfinite(out[i, a]):
                raise CurveError(name, f"NaN or inf in point {i}")
    return out


def _load_npy(name: str, data: bytes) -> np.ndarray:
    """A .npy file's bytes -> (n, 2) points (a real, non-object array of shape (n, 2))."""
    if not data.startswith(b"\x93NUMPY"):
        raise CurveError(name, "not a .npy file (no NumPy header)")
    try:
        arr = np.lib.format.read_array(io.BytesIO(data), allow_pickle=False)
    except Exception as e:  # any failure to parse means a corrupt file; MemoryError included
        raise CurveError(name, f"corrupt .npy file ({type(e).__name__}: {e})") from None
    if arr.ndim != 2 or arr.shape[1] != 2:
        hint = "; transpose it" if arr.ndim == 2 and arr.shape[0] == 2 else ""
        raise CurveError(name, f"expected an (n, 2) array, got shape {arr.shape}{hint}")
    if arr.dtype.kind not in "iuf":
        raise CurveError(name, f"expected a real numeric array, got dtype {arr.dtype}")
    arr = arr.astype(np.float64)
    bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
    if bad.size:
        raise CurveError(name, f"NaN or inf in row {bad[0]}")
    return arr
