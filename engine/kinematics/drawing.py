"""Drawings and files to take a mechanism away: SVG, DXF, and JSON that `load_mechanisms` reads.

Every writer takes a `Mechanism` (joints (n, 2), user units), its coupler path (T, 2) and the
target curve (m, 2), all in the input curve's units, and draws the linkage at its initial pose
from `engine.kinematics.linkage` (the one place that knows how a type is drawn). Every file is written
atomically (`engine.atomic.atomic_open`): a failed write leaves neither a file nor a
temporary file behind. `write_drawing` picks the format from the file's extension.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np

from engine.atomic import atomic_open
from engine.kinematics.linkage import LinkageGeometry, linkage_geometry, linkage_points
from engine.kinematics.mechanism import Mechanism

DXF_UNITS = {None: 0, "in": 1, "mm": 4, "cm": 5, "m": 6}
"""`write_dxf`'s unit names -> DXF $INSUNITS codes (0: unitless)."""

DXF_LAYERS = {"LINKS": 7, "JOINTS": 1, "GROUND": 8, "SLIDERS": 3, "COUPLER_PATH": 5, "TARGET": 2}
"""Layer name -> ACI colour of the DXF drawing."""

JOINT_RADIUS = 0.01  # of the mechanism's size (the largest joint distance from joint 0)
MARGIN = 0.06  # of the drawing's larger span, on every side of the SVG
SVG_WIDTH_PX = 800


@dataclass(frozen=True)
class Scene:
    """What a drawing shows, in user units (y up).

    points: (n_points, 2) float64, the linkage's drawing points at the initial pose
    geometry: LinkageGeometry, the type's links, ground joints, coupler and sliders
    coupler_path: (T, 2) float64, the coupler joint's path over the motion
    target: (m, 2) float64, the target curve
    closed: bool, draw the coupler path as a closed curve
    radius: float, joint circle radius, user units
    """

    points: np.ndarray
    geometry: LinkageGeometry
    coupler_path: np.ndarray
    target: np.ndarray
    closed: bool
    radius: float

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of everything drawn, ground marks included."""
        parts = [self.points, self.coupler_path, self.target]
        parts += [p for pivot in self.geometry.ground for p in ground_mark(self.points[pivot], self.radius)]
        allp = np.concatenate(parts)
        return (*allp.min(axis=0), *allp.max(axis=0))


def _curve(name: str, points) -> np.ndarray:
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 1:
        raise ValueError(f"{name} must be a non-empty (n, 2) array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} has non-finite points")
    return arr


def path_is_closed(coupler_path: np.ndarray) -> bool:
    """True when the path's last point is as near its first as its largest step (a full turn)."""
    if len(coupler_path) < 4:
        return False
    steps = np.hypot(*np.diff(coupler_path, axis=0).T)
    return bool(np.hypot(*(coupler_path[-1] - coupler_path[0])) <= 1.5 * steps.max())


def scene(mechanism: Mechanism, coupler_path, target, closed: bool | None = None) -> Scene:
    """The Scene of a drawing; `closed` None infers it (`path_is_closed`). ValueError on bad input."""
    if not isinstance(mechanism, Mechanism):
        raise ValueError(f"expected an engine.Mechanism, got {type(mechanism).__name__}")
    path = _curve("coupler path", coupler_path)
    tgt = _curve("target", target)
    closed = path_is_closed(path) if closed is None else bool(closed)
    points = linkage_points(mechanism.mech_type, mechanism.joints)
    radius = JOINT_RADIUS * mechanism.size()
    return Scene(points, linkage_geometry(mechanism.mech_type), path, tgt, closed, radius)


def ground_mark(pivot: np.ndarray, radius: float) -> list[np.ndarray]:
    """Polylines (k, 2) of the hatched-ground symbol under `pivot`: triangle, base, hatches."""
    s = 2.5 * radius
    x, y = float(pivot[0]), float(pivot[1])
    base = y - 1.6 * s
    marks = [np.array([[x, y], [x - s, base], [x + s, base], [x, y]]),
             np.array([[x - 1.6 * s, base], [x + 1.6 * s, base]])]
    for k in range(5):
        hx = x - 1.6 * s + (k + 1) * 0.64 * s
        marks.append(np.array([[hx, base], [hx - 0.6 * s, base - 0.6 * s]]))
    return marks


def slider_block(points: np.ndarray, slider: tuple[int, int, int], radius: float) -> np.ndarray:
    """(5, 2) closed rectangle of a slider block at the slider point, along its line."""
    s, a, b = slider
    u = points[b] - points[a]
    u = u / np.hypot(*u)
    n = np.array([-u[1], u[0]])
    c, along, across = points[s], 2.5 * radius * u, 1.5 * radius * n
    return np.array([c - along - across, c + along - across, c + along + across,
                     c - along + across, c - along - across])


def round_length(span: float) -> float:
    """A round length (1, 2 or 5 times a power of ten) near a quarter of `span`, at most it."""
    raw = max(span, 1e-300) / 4
    power = 10.0 ** math.floor(math.log10(raw))
    return max(m for m in (1, 2, 5) if m * power <= raw) * power


# ---- SVG ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class SvgFrame:
    """Maps user coordinates (y up) to SVG pixels (y down): X = k (x - left), Y = k (top - y).

    left: float, user x shown at pixel X = 0
    top: float, user y shown at pixel Y = 0
    scale: float > 0, k, SVG pixels per user unit

    One uniform scale k for both axes keeps the drawing to scale; pixel-sized coordinates
    keep text legible in every renderer (fonts of a fraction of a unit are not).
    """

    left: float
    top: float
    scale: float

    def xy(self, point) -> tuple[str, str]:
        return self.len(float(point[0]) - self.left), self.len(self.top - float(point[1]))

    def len(self, length: float) -> str:
        """A length in user units, in SVG pixels."""
        return _fmt(self.scale * length)

    def points(self, xy) -> str:
        return " ".join(",".join(self.xy(p)) for p in np.asarray(xy))


def _fmt(v: float) -> str:
    return f"{v:.7g}"


def svg_text(mechanism: Mechanism, coupler_path, target, *, title: str | None = None,
             units: str | None = None, closed: bool | None = None) -> str:
    """The SVG document `write_svg` writes, as a string."""
    sc = scene(mechanism, coupler_path, target, closed)
    xmin, ymin, xmax, ymax = sc.bounds()
    span = max(xmax - xmin, ymax - ymin, 1e-12)
    pad, band = MARGIN * span, 0.14 * span  # band: below the data, scale bar and legend
    xmax = max(xmax, xmin + span)  # room for the legend beside the scale bar
    left, top = xmin - pad, ymax + pad + (0.08 * span if title else 0.0)
    width, height = xmax + pad - left, top - (ymin - pad - band)
    frame = SvgFrame(left, top, SVG_WIDTH_PX / width)
    stroke, font = 0.004 * span, 0.035 * span
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {frame.len(width)} {frame.len(height)}" '
           f'width="{SVG_WIDTH_PX}" height="{_fmt(SVG_WIDTH_PX * height / width)}" '
           f'font-family="sans-serif" font-size="{frame.len(font)}">',
           f'<rect width="{frame.len(width)}" height="{frame.len(height)}" fill="white"/>']
    if title:
        out.append(f'<text id="title" x="{frame.len(pad)}" y="{frame.len(pad + font)}" '
                   f'font-size="{frame.len(1.3 * font)}">{escape(title)}</text>')
    out.append(f'<polyline id="target" points="{frame.points(sc.target)}" fill="none" '
               f'{_target_style(frame, stroke)}/>')
    tag = "polygon" if sc.closed else "polyline"
    out.append(f'<{tag} id="coupler_path" points="{frame.points(sc.coupler_path)}" fill="none" '
               f'{_path_style(frame, stroke)}/>')
    out += _svg_linkage(sc, frame, stroke)
    out += _svg_scale_bar(frame, xmin, ymin - pad - 0.05 * span, span, stroke, units)
    out += _svg_legend(frame, xmin + 0.4 * span, ymin - pad - 0.05 * span, span, stroke)
    out.append("</svg>")
    return "\n".join(out) + "\n"


def _target_style(frame: SvgFrame, stroke: float) -> str:
    return (f'stroke="#888888" stroke-width="{frame.len(2 * stroke)}" '
            f'stroke-dasharray="{frame.len(4 * stroke)} {frame.len(3 * stroke)}"')


def _path_style(frame: SvgFrame, stroke: float) -> str:
    return f'stroke="#1f77b4" stroke-width="{frame.len(1.5 * stroke)}"'


def _svg_linkage(sc: Scene, frame: SvgFrame, stroke: float) -> list[str]:
    geo, p, r = sc.geometry, sc.points, sc.radius
    w = frame.len(stroke)
    out = ['<g id="linkage" stroke="black" stroke-linejoin="round">']
    for _, a, b in geo.sliders:
        out.append(f'<polyline class="slot" points="{frame.points(p[[a, b]])}" fill="none" '
                   f'stroke="#555555" stroke-width="{frame.len(2.5 * stroke)}"/>')
    for pivot in geo.ground:
        for k, mark in enumerate(ground_mark(p[pivot], r)):
            fill = "#bbbbbb" if k == 0 else "none"
            out.append(f'<polyline class="ground" points="{frame.points(mark)}" fill="{fill}" '
                       f'stroke-width="{w}"/>')
    for link in geo.links:
        if len(link) == 3:
            out.append(f'<polygon class="link ternary" points="{frame.points(p[list(link)])}" '
                       f'fill="#f4c27a" fill-opacity="0.85" stroke-width="{frame.len(2 * stroke)}"/>')
        else:
            out.append(f'<polyline class="link binary" points="{frame.points(p[list(link)])}" fill="none" '
                       f'stroke-width="{frame.len(3 * stroke)}" stroke-linecap="round"/>')
    for slider in geo.sliders:
        out.append(f'<polygon class="slider" points="{frame.points(slider_block(p, slider, r)[:4])}" '
                   f'fill="#dddddd" stroke-width="{w}"/>')
    for j, point in enumerate(p):
        cx, cy = frame.xy(point)
        fill = "#d62728" if j == geo.coupler else "white"
        out.append(f'<circle class="joint" cx="{cx}" cy="{cy}" r="{frame.len(1.5 * r)}" fill="{fill}" '
                   f'stroke-width="{w}"/>')
    out.append("</g>")
    return out


def _svg_scale_bar(frame: SvgFrame, x: float, y: float, span: float, stroke: float,
                   units: str | None) -> list[str]:
    """A bar of a round length from (x, y) (user units) with end ticks and its label."""
    length, tick = round_length(span), 0.015 * span
    label = f"{length:g}" + (f" {units}" if units else "")
    out = [f'<g id="scale_bar" stroke="black" stroke-width="{frame.len(1.5 * stroke)}" fill="none">']
    for seg in ([[x, y], [x + length, y]], [[x, y - tick], [x, y + tick]],
                [[x + length, y - tick], [x + length, y + tick]]):
        out.append(f'<polyline points="{frame.points(seg)}"/>')
    tx, ty = frame.xy((x + 0.5 * length, y - 0.055 * span))
    out.append(f'<text x="{tx}" y="{ty}" text-anchor="middle" stroke="none" fill="black">'
               f'{escape(label)}</text>')
    out.append("</g>")
    return out


def _svg_legend(frame: SvgFrame, x: float, y: float, span: float, stroke: float) -> list[str]:
    """Two legend entries side by side from (x, y), user units: target, coupler path."""
    sample, gap = 0.08 * span, 0.02 * span
    entries = (("target", _target_style(frame, stroke)), ("coupler path", _path_style(frame, stroke)))
    out = ['<g id="legend">']
    for k, (label, style) in enumerate(entries):
        x_k = x + k * 0.26 * span
        out.append(f'<polyline points="{frame.points([[x_k, y], [x_k + sample, y]])}" fill="none" {style}/>')
        tx, ty = frame.xy((x_k + sample + gap, y - 0.012 * span))
        out.append(f'<text x="{tx}" y="{ty}">{label}</text>')
    out.append("</g>")
    return out


def write_svg(path, mechanism: Mechanism, coupler_path, target, *, title: str | None = None,
              units: str | None = None, closed: bool | None = None) -> None:
    """Write an SVG drawing: the linkage at its initial pose, its coupler path and the target.

    mechanism: joints (n, 2) in the input curve's units; coupler_path (T, 2), target (m, 2) in
    the same units. Drawn to scale with y up, with a scale bar (labelled with `units` when
    given) and a legend; `closed` None infers whether the path is a full turn. Atomic.
    """
    text = svg_text(mechanism, coupler_path, target, title=title, units=units, closed=closed)
    with atomic_open(path, "w", encoding="utf-8") as fh:
        fh.write(text)


# ---- DXF ---------------------------------------------------------------------------------


def dxf_document(mechanism: Mechanism, coupler_path, target, *, units: str | None = None,
                 closed: bool | None = None):
    """The ezdxf R2010 document `write_dxf` writes (layers in DXF_LAYERS)."""
    import ezdxf  # a DXF file is the only thing that needs it

    if units not in DXF_UNITS:
        raise ValueError(f"unknown DXF units {units!r}; known: {', '.join(str(u) for u in DXF_UNITS)}")
    sc = scene(mechanism, coupler_path, target, closed)
    doc = ezdxf.new("R2010", units=DXF_UNITS[units])
    for name, color in DXF_LAYERS.items():
        doc.layers.add(name, color=color)
    msp = doc.modelspace()
    geo, p, r = sc.geometry, sc.points, sc.radius
    for link in geo.links:
        if len(link) == 3:
            msp.add_lwpolyline(p[list(link)].tolist(), format="xy", close=True, dxfattribs={"layer": "LINKS"})
        else:
            msp.add_line(p[link[0]].tolist(), p[link[1]].tolist(), dxfattribs={"layer": "LINKS"})
    for point in p:
        msp.add_circle(point.tolist(), r, dxfattribs={"layer": "JOINTS"})
    for pivot in geo.ground:
        for mark in ground_mark(p[pivot], r):
            msp.add_lwpolyline(mark.tolist(), format="xy", dxfattribs={"layer": "GROUND"})
    for slider in geo.sliders:
        msp.add_line(p[slider[1]].tolist(), p[slider[2]].tolist(), dxfattribs={"layer": "SLIDERS"})
        msp.add_lwpolyline(slider_block(p, slider, r)[:4].tolist(), format="xy", close=True,
                           dxfattribs={"layer": "SLIDERS"})
    msp.add_lwpolyline(sc.coupler_path.tolist(), format="xy", close=sc.closed,
                       dxfattribs={"layer": "COUPLER_PATH"})
    msp.add_lwpolyline(sc.target.tolist(), format="xy", dxfattribs={"layer": "TARGET"})
    return doc


def write_dxf(path, mechanism: Mechanism, coupler_path, target, *, units: str | None = None,
              closed: bool | None = None) -> None:
    """Write a DXF (R2010) drawing of the linkage at its initial pose, its path and the target.

    Coordinates are the input curve's, unscaled; `units` ('mm', 'cm', 'm', 'in' or None for
    unitless) sets $INSUNITS. Layers: LINKS (binary links as LINEs, ternary ones as closed
    LWPOLYLINE triangles), JOINTS (circles, radius 1% of the mechanism's size), GROUND (hatched
    marks at ground pivots), SLIDERS (slot lines and blocks), COUPLER_PATH (an LWPOLYLINE,
    closed for a full turn; `closed` None infers it), TARGET (an LWPOLYLINE). Atomic.
    """
    doc = dxf_document(mechanism, coupler_path, target, units=units, closed=closed)
    with atomic_open(path, "w", encoding=doc.output_encoding, errors="dxfreplace") as fh:
        doc.write(fh)


# ---- JSON --------------------------------------------------------------------------------


def _finite_or_none(value):
    return None if value is None or not math.isfinite(value) else float(value)


def _mechanism_item(item) -> dict:
    """{"type", "joints"} of a Mechanism, plus id and scores of a pool Candidate."""
    if isinstance(item, Mechanism):
        return {"type": item.mech_type, "joints": item.joints.tolist()}
    mech = getattr(item, "mechanism", None)
    if not isinstance(mech, Mechanism):
        raise ValueError(f"expected a Mechanism, a pool Candidate or a Pool, got {type(item).__name__}")
    out = {"id": item.id, "type": mech.mech_type, "joints": mech.joints.tolist()}
    for key in ("closed", "dtw", "l_smooth", "cv_s", "j_hat", "score", "pareto", "selected"):
        value = getattr(item, key)
        out[key] = value if isinstance(value, bool) else _finite_or_none(value)
    return out


def mechanism_json(mechanisms) -> str:
    """JSON text of mechanisms in the format `engine.mech_io.load_mechanisms` reads back.

    mechanisms: a Mechanism, a pool Candidate, a Pool (all its candidates), or an iterable of
    Mechanisms and Candidates. Each item is ``{"type": T, "joints": [[x, y], ...]}`` (user
    units; floats written repr-exact, so they read back bit for bit), with a candidate's
    ``id``, ``closed`` and scores beside them (the reader ignores those keys).
    """
    if isinstance(mechanisms, Mechanism) or hasattr(mechanisms, "mechanism"):
        mechanisms = [mechanisms]
    elif hasattr(mechanisms, "candidates"):
        mechanisms = mechanisms.candidates
    if not isinstance(mechanisms, Iterable):
        raise ValueError(f"expected mechanisms, got {type(mechanisms).__name__}")
    items = [_mechanism_item(m) for m in mechanisms]
    if not items:
        raise ValueError("no mechanisms to write")
    return json.dumps(items, indent=1, allow_nan=False) + "\n"


def write_mechanisms_json(path, items) -> None:
    """Write `mechanism_json(items)` to `path` atomically (`smoothsynth simulate` reads it)."""
    text = mechanism_json(items)
    with atomic_open(path, "w", encoding="utf-8") as fh:
        fh.write(text)


# ---- dispatch ----------------------------------------------------------------------------


DRAWING_FORMATS = (".svg", ".dxf", ".json")


def write_drawing(path, mechanism: Mechanism, coupler_path, target, **kw) -> None:
    """Write `mechanism` to `path` in the format its extension names (DRAWING_FORMATS).

    .svg: `write_svg` (keywords title, units, closed); .dxf: `write_dxf` (units, closed);
    .json: `write_mechanisms_json` of the mechanism alone (the curves are not stored).
    ValueError naming the extension for any other.
    """
    suffix = Path(path).suffix.lower()
    if suffix == ".svg":
        write_svg(path, mechanism, coupler_path, target, **kw)
    elif suffix == ".dxf":
        write_dxf(path, mechanism, coupler_path, target, **kw)
    elif suffix == ".json":
        scene(mechanism, coupler_path, target)  # the same input checks as the drawings
        write_mechanisms_json(path, mechanism)
    else:
        raise ValueError(f"cannot write a drawing as {suffix or 'a file without extension'!r}; "
                         f"use one of {', '.join(DRAWING_FORMATS)}")
