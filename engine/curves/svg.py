"""The SVG loader: the first path, polyline or polygon of an SVG file as (n, 2) points.

Transforms are applied, Bezier and arc segments sampled, and y flipped (SVG's y points down).
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET

import numpy as np

from engine.curves.errors import CurveError

BEZIER_SAMPLES = 16  # points per Bezier segment (its start excluded)
ARC_SAMPLES = 64  # points per full turn of an SVG arc
_SKIP_SVG = {"defs", "clipPath", "mask", "marker", "symbol", "pattern", "metadata", "title", "desc"}
_NUM_RE = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
_SEP_RE = re.compile(r"[\s,]*")
_CMD_RE = re.compile(r"[MmLlHhVvCcSsQqTtAaZz]")
_FLAG_RE = re.compile(r"[01]")
_TF_RE = re.compile(r"\s*(matrix|translate|scale|rotate|skewX|skewY)\s*\(([^)]*)\)\s*,?")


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
    x = y = sx = sy = 0.0  # sx, sy: the subpath's start (set by its M)
    ctrl = None  # last Bezier control point, for S/T reflection
    last = ""
    cmd = sc.command()
    if cmd not in ("M", "m"):
        raise ValueError("path data must start with M")
    while cmd is not None:
        letter, rel = cmd.upper(), cmd.islower()
        if letter == "Z":  # closes, and ends, the first subpath
            if (x, y) != (sx, sy):
                out.append((sx, sy))
            return out
        first = True
        while first or sc.more():
            ox, oy = (x, y) if rel else (0.0, 0.0)
            if letter == "M":
                if len(out) > 1:
                    return out  # a second subpath starts: keep the first only
                x, y = ox + sc.number(), oy + sc.number()
                sx, sy, out, letter = x, y, [(x, y)], "L"
            elif letter == "L":
                x, y = ox + sc.number(), oy + sc.number()
                out.append((x, y))
            elif letter in "HV":
                if letter == "H":
                    x = ox + sc.number()
                else:
                    y = oy + sc.number()
                out.append((x, y))
            elif letter in "CSQT":
                cubic = letter in "CS"
                if letter in "CQ":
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
            last, first = letter, False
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


def load_svg(name: str, text: str) -> np.ndarray:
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
