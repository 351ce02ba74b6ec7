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
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

MIN_POINTS = 8  # distinct points a curve needs
MAX_BYTES = 256 * 2**20  # larger files are refused rather than read
MAX_COORD = 1e100  # beyond this, squared distances overflow downstream
BEZIER_SAMPLES = 16  # points per Bezier segment (its start excluded)
ARC_SAMPLES = 64  # points per full turn of an SVG arc
_TABLE_EXTS = {".csv", ".tsv", ".txt", ".dat", ".xy"}
_SKIP_SVG = {"defs", "clipPath", "mask", "marker", "symbol", "pattern", "metadata", "title", "desc"}
_NUM_RE = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
_SEP_RE = re.compile(r"[\s,]*")
_CMD_RE = re.compile(r"[MmLlHhVvCcSsQqTtAaZz]")
_FLAG_RE = re.compile(r"[01]")
_TF_RE = re.compile(r"\s*(matrix|translate|scale|rotate|skewX|skewY)\s*\(([^)]*)\)\s*,?")


class CurveError(ValueError):
    """A user mistake in a curve file: `path` (str), `line` (1-based int or None), `problem`.

    ``str(err)`` is one line fit to print as is, e.g. ``bad.csv:7: non-numeric cell 'abc'``.
    """

    def __init__(self, path, problem: str, line: int | None = None):
        self.path = os.fsdecode(path)
        self.line = line
        self.problem = re.sub(r"[\r\n]+", " ", str(problem)).strip()
        where = re.sub(r"[\r\n]+", " ", self.path)
        where += f":{line}" if line is not None else ""
        super().__init__(f"{where}: {self.problem}")

    def __reduce__(self):
        return (type(self), (self.path, self.problem, self.line))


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


# ---------------------------------------------------------------- SVG


class _Scanner:
    """Reads numbers, arc flags and command letters, in order, from SVG path or points data."""

    def __init__(self, s: str):
        self.s, self.i = s, 0

    def _take(self, pattern: re.Pattern, what: str) -> str:
        self.i = _SEP_RE.match(self.s, self.i).end()
        m = pattern.match(self.s, self.i)
        if m is None:
            raise ValueError(f"expected {what} near {self.s[self.i:self.i + 12]!r}")
        self.i = m.end()
        return m.group()

    def more(self) -> bool:
        """Whether a number (not a command letter or the end) comes next."""
        self.i = _SEP_RE.match(self.s, self.i).end()
        return self.i < len(self.s) and not self.s[self.i].isalpha()

    def command(self) -> str | None:
        """The next command letter, or None at the end."""
        self.i = _SEP_RE.match(self.s, self.i).end()
        return None if self.i >= len(self.s) else self._take(_CMD_RE, "a path command")

    def number(self) -> float:
        return float(self._take(_NUM_RE, "a number"))

    def flag(self) -> bool:
        return self._take(_FLAG_RE, "an arc flag 0 or 1") == "1"


def _bezier(ctrl: list) -> list:
    """Bezier (quadratic or cubic) from its control points -> samples at t = 1/16 .. 1."""
    c = np.asarray(ctrl, dtype=np.float64)
    t = np.arange(1, BEZIER_SAMPLES + 1)[:, None] / BEZIER_SAMPLES
    deg = len(c) - 1
    coef = [math.comb(deg, i) * t**i * (1 - t) ** (deg - i) for i in range(deg + 1)]
    return list(map(tuple, sum(b * p for b, p in zip(coef, c))))


def _arc(p0, rx, ry, phi_deg, large, sweep, p1) -> list:
    """SVG elliptical arc (endpoint form, SVG 1.1 F.6.5) -> samples after p0, ending at p1."""
    if p0 == p1:
        return []
    rx, ry = abs(rx), abs(ry)
    if rx == 0 or ry == 0:
        return [p1]
    phi = math.radians(phi_deg % 360)
    c, s = math.cos(phi), math.sin(phi)
    dx, dy = (p0[0] - p1[0]) / 2, (p0[1] - p1[1]) / 2
    x1, y1 = c * dx + s * dy, -s * dx + c * dy
    lam = (x1 / rx) ** 2 + (y1 / ry) ** 2
    if lam > 1:
        rx, ry = rx * math.sqrt(lam), ry * math.sqrt(lam)
    num = (rx * ry) ** 2 - (rx * y1) ** 2 - (ry * x1) ** 2
    den = (rx * y1) ** 2 + (ry * x1) ** 2
    k = math.sqrt(max(0.0, num / den)) * (-1 if large == sweep else 1)
    cx1, cy1 = k * rx * y1 / ry, -k * ry * x1 / rx
    cx = c * cx1 - s * cy1 + (p0[0] + p1[0]) / 2
    cy = s * cx1 + c * cy1 + (p0[1] + p1[1]) / 2
    th1 = math.atan2((y1 - cy1) / ry, (x1 - cx1) / rx)
    dth = math.atan2((-y1 - cy1) / ry, (-x1 - cx1) / rx) - th1
    if sweep and dth < 0:
        dth += 2 * math.pi
    elif not sweep and dth > 0:
        dth -= 2 * math.pi
    m = max(4, math.ceil(abs(dth) / (2 * math.pi) * ARC_SAMPLES))
    t = th1 + dth * np.arange(1, m) / m
    xs = cx + rx * c * np.cos(t) - ry * s * np.sin(t)
    ys = cy + rx * s * np.cos(t) + ry * c * np.sin(t)
    return list(zip(xs.tolist(), ys.tolist())) + [p1]


def _path_points(d: str) -> list:
    """SVG path data -> the points of its first subpath (curves sampled, Z closes to the start)."""
    sc = _Scanner(d)
    out: list = []
    x = y = 0.0
    ctrl = None  # last Bezier control point, for S/T reflection
    last = ""
    cmd = sc.command()
    if cmd not in ("M", "m"):
        raise ValueError("path data must start with M")
    while cmd is not None:
        C, rel = cmd.upper(), cmd.islower()
        if C == "Z":  # closes, and ends, the first subpath
            if (x, y) != (sx, sy):
                out.append((sx, sy))
            return out
        first = True
        while first or sc.more():
            ox, oy = (x, y) if rel else (0.0, 0.0)
            if C == "M":
                if len(out) > 1:
                    return out  # a second subpath starts: keep the first only
                x, y = ox + sc.number(), oy + sc.number()
                sx, sy, out, C = x, y, [(x, y)], "L"
            elif C == "L":
                x, y = ox + sc.number(), oy + sc.number()
                out.append((x, y))
            elif C in "HV":
                if C == "H":
                    x = ox + sc.number()
                else:
                    y = oy + sc.number()
                out.append((x, y))
            elif C in "CSQT":
                cubic = C in "CS"
                if C in "CQ":
                    c1 = (ox + sc.number(), oy + sc.number())
                elif ctrl is not None and last in (("C", "S") if cubic else ("Q", "T")):
                    c1 = (2 * x - ctrl[0], 2 * y - ctrl[1])  # reflect the previous control point
                else:
                    c1 = (x, y)
                pts = [(x, y), c1]
                if cubic:
                    pts.append((ox + sc.number(), oy + sc.number()))
                end = (ox + sc.number(), oy + sc.number())
                ctrl = pts[-1]
                out.extend(_bezier(pts + [end]))
                x, y = end
            else:  # "A"
                rx, ry, phi = sc.number(), sc.number(), sc.number()
                large, sweep = sc.flag(), sc.flag()
                end = (ox + sc.number(), oy + sc.number())
                out.extend(_arc((x, y), rx, ry, phi, large, sweep, end))
                x, y = end
            last, first = C, False
        cmd = sc.command()
    return out


def _transform(attr: str | None) -> np.ndarray:
    """An SVG transform attribute -> (3, 3) float64 homogeneous matrix."""
    m = np.eye(3)
    if not attr or not attr.strip():
        return m
    pos = 0
    for match in _TF_RE.finditer(attr):
        if match.start() != pos:
            break
        pos = match.end()
        kind, a = match.group(1), [float(v) for v in _NUM_RE.findall(match.group(2))]
        n = {"matrix": (6,), "translate": (1, 2), "scale": (1, 2), "rotate": (1, 3)}.get(kind, (1,))
        if len(a) not in n:
            raise ValueError(f"bad transform {match.group().strip()!r}")
        t = np.eye(3)
        if kind == "matrix":
            t[:2] = np.array(a).reshape(3, 2).T
        elif kind == "translate":
            t[:2, 2] = a[0], a[1] if len(a) > 1 else 0.0
        elif kind == "scale":
            t[0, 0], t[1, 1] = a[0], a[1] if len(a) > 1 else a[0]
        elif kind == "rotate":
            c, s = math.cos(math.radians(a[0])), math.sin(math.radians(a[0]))
            cx, cy = (a[1], a[2]) if len(a) == 3 else (0.0, 0.0)
            t[:2, :2] = [[c, -s], [s, c]]
            t[:2, 2] = cx - c * cx + s * cy, cy - s * cx - c * cy
        else:
            t[(0, 1) if kind == "skewX" else (1, 0)] = math.tan(math.radians(a[0]))
        m = m @ t
    if pos != len(attr):
        raise ValueError(f"bad transform {attr.strip()!r}")
    return m


def _load_svg(name: str, text: str) -> np.ndarray:
    """The first path/polyline/polygon of an SVG -> (n, 2) points, transforms applied, y flipped."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise CurveError(name, f"malformed SVG: {str(e).split(':')[0]}", e.position[0]) from None
    stack = [(root, np.eye(3))]
    try:
        while stack:
            elem, parent_m = stack.pop()
            tag = elem.tag.rsplit("}", 1)[-1] if isinstance(elem.tag, str) else ""
            if tag in _SKIP_SVG:
                continue
            m = parent_m @ _transform(elem.get("transform"))
            if tag in ("path", "polyline", "polygon"):
                break
            stack.extend((child, m) for child in reversed(elem))
        else:
            raise CurveError(name, "SVG has no <path>, <polyline> or <polygon>")
        if tag == "path":
            pts = _path_points(elem.get("d") or "")
        else:
            sc, nums = _Scanner(elem.get("points") or ""), []
            while sc.more():
                nums.append(sc.number())
            if sc.command() is not None or len(nums) % 2:
                raise ValueError(f"<{tag}> points must be pairs of numbers")
            pts = list(zip(nums[::2], nums[1::2]))
            if tag == "polygon" and pts:
                pts.append(pts[0])
    except (ValueError, OverflowError, ZeroDivisionError) as e:
        if isinstance(e, CurveError):
            raise
        raise CurveError(name, f"bad SVG <{tag}>: {e}") from None
    if not pts:
        raise CurveError(name, f"SVG <{tag}> has no points")
    p = np.asarray(pts, dtype=np.float64) @ m[:2, :2].T + m[:2, 2]
    return np.column_stack([p[:, 0], 0.0 - p[:, 1]])  # y up; 0.0 - y avoids -0.0
