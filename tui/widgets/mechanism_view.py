"""The mechanism view: the highlighted candidate's linkage, animated through its motion.

Ground pivots `▲`, joints `o`, the coupler joint `*`, slider joints `□`; every link is drawn
between its joints in line characters (`─ │ ╱ ╲`; a ternary link as its three sides), over
the coupler path (braille dots, 2 x 4 per cell) and the target curve (`·`). The characters
tell the parts apart without colour (NO_COLOR). The axes have equal scale (a braille dot is
as wide as it is tall: a cell is about twice as tall as wide) and are fitted, with a margin,
to the whole motion and the target, so the picture does not move between frames.

Which points are grounded and which form each link come from `engine.kinematics.linkage`
(`linkage_geometry`, `linkage_points`: the given joints plus the slider types' slot point).
The motion is simulated once per candidate (`STEPS` crank steps, cached) when the view first
shows it, and turned into drawing points once; a frame only indexes into them. A closed
motion runs round its crank cycle; an open (locking) one swings back and forth between its limits (`frame_pose`).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from itertools import pairwise

import numpy as np
from rich.segment import Segment
from rich.style import Style
from textual.color import Color, ColorParseError
from textual.strip import Strip
from textual.widget import Widget

FPS = 20
"""Frames per second while playing."""
STEPS = 120
"""Crank steps per revolution of the animation (3 degrees a frame)."""
MARGIN = 0.06
"""Fraction of the fitted bounds added on every side."""
GROUND, JOINT, COUPLER, SLIDER, TARGET_DOT = "▲", "o", "*", "□", "·"
LEGEND = f"{GROUND} ground {JOINT} joint {COUPLER} coupler ⠒ path {TARGET_DOT} target"

# braille dot bits by (row 0..3, column 0..1) inside a cell (Unicode U+2800 block)
BRAILLE_BITS = np.array([[0x01, 0x08], [0x02, 0x10], [0x04, 0x20], [0x40, 0x80]], np.uint8)
LINE_CHARS = np.array([ord(c) for c in "─╱│╲"], np.int32)

# layer ids: each cell shows its highest layer (drawn later wins)
EMPTY, TARGET, PATH, LINK, JOINT_L, GROUND_L, SLIDER_L, COUPLER_L = range(8)
LAYER_STYLES = {  # layer -> (theme variable, bold, dim)
    TARGET: ("secondary", False, True), PATH: ("primary", False, False),
    LINK: ("foreground", True, False), JOINT_L: ("warning", True, False),
    GROUND_L: ("accent", True, False), SLIDER_L: ("warning", True, False),
    COUPLER_L: ("error", True, False),
}


@dataclass(frozen=True)
class Viewport:
    """User units -> braille dots (x right, y down), equal scale.

    cols, rows: the drawing's size in cells (2 x 4 dots each). scale: dots per user unit.
    center: (2,) user units, drawn at the drawing's centre.
    """

    cols: int
    rows: int
    scale: float
    center: tuple[float, float]

    def to_dots(self, points: np.ndarray) -> np.ndarray:
        """points: (..., 2) user units -> (..., 2) float64 dot coordinates (x, y down)."""
        p = np.asarray(points, np.float64)
        x = (p[..., 0] - self.center[0]) * self.scale + self.cols  # dots: 2 per column
        y = (self.center[1] - p[..., 1]) * self.scale + 2 * self.rows  # 4 per row
        return np.stack([x, y], axis=-1)


def fit_viewport(points: np.ndarray, cols: int, rows: int, margin: float = MARGIN) -> Viewport:
    """The equal-scale viewport that shows every point of `points` ((m, 2) user units) with
    `margin` of the bounds' span on each side, centred, in a cols x rows cell drawing."""
    pts = np.asarray(points, np.float64).reshape(-1, 2)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if not len(pts):
        return Viewport(cols, rows, 1.0, (0.0, 0.0))
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = np.maximum((hi - lo) * (1 + 2 * margin), 1e-9)
    scale = float(min(2 * cols / span[0], 4 * rows / span[1]))
    c = 0.5 * (lo + hi)
    return Viewport(cols, rows, scale, (float(c[0]), float(c[1])))


def frame_count(n_poses: int, closed: bool) -> int:
    """Frames in one period of the animation: n for a closed motion, 2 n - 2 for an open one
    (there and back, each limit shown once)."""
    if closed or n_poses <= 2:
        return max(n_poses, 1)
    return 2 * n_poses - 2


def frame_pose(frame: int, n_poses: int, closed: bool) -> int:
    """The pose (0 .. n_poses - 1) that animation frame `frame` (any int) shows."""
    f = frame % frame_count(n_poses, closed)
    return f if f < n_poses else 2 * n_poses - 2 - f


def segment_samples(a: np.ndarray, b: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points every `spacing` (or closer) along segments a[i] -> b[i], both ends included.
    a, b: (k, 2) -> points (m, 2), segment (m,) int64 (which segment each point is on)."""
    a, b = np.asarray(a, np.float64).reshape(-1, 2), np.asarray(b, np.float64).reshape(-1, 2)
    if not len(a):
        return np.empty((0, 2)), np.empty(0, np.int64)
    length = np.abs(b - a).max(axis=1)
    n = np.minimum(np.ceil(np.nan_to_num(length) / spacing).astype(np.int64), 10_000) + 1
    seg = np.repeat(np.arange(len(a)), n)
    start = np.cumsum(n) - n
    t = (np.arange(n.sum()) - start[seg]) / np.maximum(n[seg] - 1, 1)
    return a[seg] + t[:, None] * (b[seg] - a[seg]), seg


def braille_bits(dots: np.ndarray, cols: int, rows: int) -> np.ndarray:
    """dots: (m, 2) dot coordinates -> (rows, cols) uint8 braille bits of the dots inside."""
    bits = np.zeros((rows, cols), np.uint8)
    d = np.floor(dots[np.isfinite(dots).all(axis=1)]).astype(np.int64)
    d = d[(d[:, 0] >= 0) & (d[:, 0] < 2 * cols) & (d[:, 1] >= 0) & (d[:, 1] < 4 * rows)]
    np.bitwise_or.at(bits, (d[:, 1] // 4, d[:, 0] // 2), BRAILLE_BITS[d[:, 1] % 4, d[:, 0] % 2])
    return bits


def put_cells(codes, layers, cells: np.ndarray, chars, layer: int) -> None:
    """Write chars ((m,) int32 code points or one) on cells ((m, 2) int (col, row)) of the
    codes/layers grids (rows, cols), where no higher layer is; cells outside are skipped."""
    rows, cols = codes.shape
    chars = np.broadcast_to(np.asarray(chars, np.int32), (len(cells),))
    inside = (cells[:, 0] >= 0) & (cells[:, 0] < cols) & (cells[:, 1] >= 0) & (cells[:, 1] < rows)
    c, r, ch = cells[inside, 0], cells[inside, 1], chars[inside]
    free = layers[r, c] <= layer
    codes[r[free], c[free]] = ch[free]
    layers[r[free], c[free]] = layer


def backdrop(view: Viewport, target: np.ndarray | None, path: np.ndarray | None,
             closed: bool) -> tuple[np.ndarray, np.ndarray]:
    """The frame-independent picture: the target (`·` per cell) under the coupler path
    (braille). -> codes (rows, cols) int32 code points, layers (rows, cols) int8."""
    codes = np.full((view.rows, view.cols), ord(" "), np.int32)
    layers = np.zeros((view.rows, view.cols), np.int8)
    if target is not None and len(target):
        cells = np.floor(view.to_dots(target) / (2, 4)).astype(np.int64)
        put_cells(codes, layers, np.unique(cells, axis=0), ord(TARGET_DOT), TARGET)
    if path is not None and len(path) > 1:
        d = view.to_dots(np.vstack([path, path[:1]]) if closed else path)
        bits = braille_bits(segment_samples(d[:-1], d[1:], 0.5)[0], view.cols, view.rows)
        r, c = np.nonzero(bits)
        put_cells(codes, layers, np.stack([c, r], axis=1), 0x2800 + bits[r, c].astype(np.int32), PATH)
    return codes, layers


def link_pairs(geometry) -> np.ndarray:
    """(k, 2) joint index pairs: each link's sides (a binary link one, a ternary three), then
    each slider's line."""
    pairs = []
    for link in geometry.links:
        if len(link) == 2:
            pairs.append(tuple(link))
        else:
            pairs += [(link[i], link[(i + 1) % len(link)]) for i in range(len(link))]
    pairs += [(a, b) for _, a, b in geometry.sliders]
    return np.array(pairs, np.int64).reshape(-1, 2)


def draw_frame(base: tuple[np.ndarray, np.ndarray], view: Viewport, pose: np.ndarray,
               geometry) -> tuple[np.ndarray, np.ndarray]:
    """The backdrop with one pose's linkage on top. pose: (n_points, 2) drawing points, user
    units (`engine.kinematics.linkage.linkage_points`); geometry: its `LinkageGeometry`. -> codes, layers."""
    codes, layers = base[0].copy(), base[1].copy()
    cells_xy = view.to_dots(pose) / (2, 4)  # cell coordinates, y down
    pairs = link_pairs(geometry)
    pairs = pairs[(pairs < len(pose)).all(axis=1)]
    if len(pairs):
        a, b = cells_xy[pairs[:, 0]], cells_xy[pairs[:, 1]]
        d = b - a
        angle = np.degrees(np.arctan2(-2 * d[:, 1], d[:, 0])) % 180  # a cell is 2:1 tall
        kind = ((angle + 22.5) // 45).astype(np.int64) % 4  # ─ ╱ │ ╲
        pts, seg = segment_samples(a, b, 0.3)
        put_cells(codes, layers, np.floor(pts).astype(np.int64), LINE_CHARS[kind[seg]], LINK)
    marks = [(range(len(pose)), JOINT, JOINT_L), (geometry.ground, GROUND, GROUND_L),
             ([s[0] for s in geometry.sliders], SLIDER, SLIDER_L),
             ((geometry.coupler,), COUPLER, COUPLER_L)]
    for joints, glyph, layer in marks:
        idx = np.array([j for j in joints if j < len(pose)], np.int64)
        if idx.size:
            put_cells(codes, layers, np.floor(cells_xy[idx]).astype(np.int64), ord(glyph), layer)
    return codes, layers


def to_strips(codes: np.ndarray, layers: np.ndarray, styles: dict, base: Style) -> list[Strip]:
    """One Strip per row: runs of cells on one layer become one segment in its style."""
    strips = []
    for row_codes, row_layers in zip(codes, layers):
        text = row_codes.astype("<u4").tobytes().decode("utf-32-le")
        cut = np.flatnonzero(np.diff(row_layers)) + 1
        bounds = [0, *cut.tolist(), len(text)]
        strips.append(Strip([Segment(text[s:e], base + styles.get(int(row_layers[s]), Style()))
                             for s, e in pairwise(bounds)], len(text)))
    return strips


def simulate_points(mech_type: str, joints: np.ndarray):
    """One mechanism's motion (`STEPS` steps) and its drawing points (n_valid, n_points, 2),
    or (None, None) when it cannot be simulated."""
    import engine
    from engine.kinematics.linkage import linkage_points

    try:
        motion = engine.simulate(mech_type, joints, STEPS)
    except engine.MechanismError:
        return None, None
    return motion, linkage_points(mech_type, joints, motion.poses)


def layer_styles(app) -> dict[int, Style]:
    """Layer -> Rich style from the app's theme (every layer the foreground under NO_COLOR:
    the characters tell them apart)."""
    variables = app.theme_variables
    styles = {}
    for layer, (name, bold, dim) in LAYER_STYLES.items():
        value = variables.get("foreground" if app.no_color else name) or "white"
        try:
            color = Color.parse(value).rich_color
        except ColorParseError:
            color = None
        styles[layer] = Style(color=color, bold=bold, dim=dim)
    return styles


class MechanismView(Widget):
    """The highlighted candidate's linkage, animated (a Textual timer at `FPS`).

    Attributes down: `show(target, candidate)`, `set_shown(shown)`, `toggle_play()`,
    `step(delta)`. State: `frame` (the animation frame, 0 .. frame_count - 1), `playing`,
    `animating` (the timer runs), `pose_index` (the pose shown).
    Row 0 is a caption; the drawing fills the rows below it.
    """

    KEEP = 32
    """Motions kept (by candidate id and mechanism)."""

    def __init__(self, **kw) -> None:
        super().__init__(**kw)
        self.target: np.ndarray | None = None
        self.candidate = None
        self.motion = None
        self.points: np.ndarray | None = None  # (n_valid, n_points, 2) the motion's drawing points
        self.geometry = None  # the shown type's engine.kinematics.linkage.LinkageGeometry
        self.frame = 0
        self.playing = True
        self.animating = False  # the timer runs (playing, shown, and a motion that moves)
        self._motions: OrderedDict = OrderedDict()
        self._scene = None  # (size, viewport, backdrop) for the shown candidate and target
        self._styles = None  # ((theme, no_color), styles)
        self._lines = None  # (what the frame shows, its strips)
        self._shown = 0  # counts changes of the scene (candidate, target, motion)
        self._timer = None

    def on_mount(self) -> None:
        self._timer = self.set_interval(1 / FPS, self.advance, pause=True)
        self._sync_timer()

    # ---- attributes down ----------------------------------------------------------------

    def show(self, target: np.ndarray | None, candidate) -> None:
        """Show `candidate` (a pool Candidate or None) over `target` ((n, 2) or None)."""
        if target is self.target and candidate is self.candidate:
            return
        if candidate is None or self.candidate is None or candidate.id != self.candidate.id:
            self.frame = 0
        self.target, self.candidate, self.motion = target, candidate, None
        self.points = self.geometry = None
        self._scene = None
        self._shown += 1
        if self.display:
            self._load_motion()
        self.refresh()

    def toggle_play(self) -> None:
        self.playing = not self.playing
        self._sync_timer()
        self.refresh()

    def step(self, delta: int) -> None:
        """Pause, then move `delta` frames (round the cycle, or there and back when open)."""
        self.playing = False
        self._sync_timer()
        self.frame = (self.frame + delta) % self.frame_count
        self.refresh()

    def advance(self) -> None:
        """The timer's tick: the next frame."""
        self.frame = (self.frame + 1) % self.frame_count
        self.refresh()

    @property
    def frame_count(self) -> int:
        if self.motion is None:
            return 1
        return frame_count(self.motion.n_valid, self.motion.closed)

    @property
    def pose_index(self) -> int:
        if self.motion is None:
            return 0
        return frame_pose(self.frame, self.motion.n_valid, self.motion.closed)

    # ---- motion and timer ----------------------------------------------------------------

    @staticmethod
    def _motion_key(cand) -> tuple:
        return cand.id, cand.mech_type, np.asarray(cand.joints).tobytes()

    def _load_motion(self) -> None:
        """Simulate the shown candidate once (kept for the last KEEP candidates)."""
        cand = self.candidate
        if cand is None or self.motion is not None:
            return
        key = self._motion_key(cand)
        if key not in self._motions:
            self._motions[key] = simulate_points(cand.mech_type, cand.joints)
            if len(self._motions) > self.KEEP:
                self._motions.popitem(last=False)
        self._motions.move_to_end(key)
        motion, self.points = self._motions[key]
        self.motion = motion
        if motion is not None:
            from engine.kinematics.linkage import linkage_geometry

            self.geometry = linkage_geometry(cand.mech_type)
        self._scene, self._shown = None, self._shown + 1
        self.frame %= self.frame_count
        self._sync_timer()

    def _sync_timer(self) -> None:
        if self._timer is None:
            return
        run = self.playing and self.display and self.motion is not None and self.motion.n_valid > 1
        self.animating = run
        if run:
            self._timer.resume()
        else:
            self._timer.pause()

    def set_shown(self, shown: bool) -> None:
        """Show (simulating the candidate if it is new) or hide the view; hidden, it does not
        animate."""
        self.display = shown
        if shown:
            self._load_motion()
        self._sync_timer()
        self.refresh()

    # ---- drawing -------------------------------------------------------------------------

    def _ensure_scene(self):
        size = (self.size.width, max(self.size.height - 1, 1))
        if self._scene is None or self._scene[0] != size:
            motion, target = self.motion, self.target
            pts = [p for p in (target, None if motion is None else self.points.reshape(-1, 2))
                   if p is not None]
            view = fit_viewport(np.vstack(pts) if pts else np.zeros((1, 2)), *size)
            path = None if motion is None else motion.coupler
            base = backdrop(view, target, path, bool(motion is not None and motion.closed))
            self._scene = (size, view, base)
        return self._scene

    def _caption(self) -> str:
        cand, motion = self.candidate, self.motion
        if cand is None:
            return " no candidate"
        if motion is None:
            failed = self.display and self._motions.get(self._motion_key(cand)) == (None, None)
            return f" #{cand.id} {cand.mech_type}" + (": cannot be simulated" if failed else "")
        state = "playing" if self.playing and motion.n_valid > 1 else "paused"
        kind = "crank cycle" if motion.closed else "open: swings"
        return f" {state} #{cand.id} {cand.mech_type} pose {self.pose_index + 1}/{motion.n_valid} {kind}"

    def frame_strips(self) -> list[Strip]:
        """The current frame as one Strip per widget row (caption first)."""
        theme = (self.app.theme, self.app.no_color)
        if self._styles is None or self._styles[0] != theme:
            self._styles = (theme, layer_styles(self.app))
        styles, base = self._styles[1], self.rich_style
        width = self.size.width
        caption = Strip([Segment(self._caption()[:width].ljust(width), base + Style(bold=True))], width)
        _, view, scene = self._ensure_scene()
        if self.motion is None:
            codes, layers = scene
        else:
            codes, layers = draw_frame(scene, view, self.points[self.pose_index], self.geometry)
        return [caption, *to_strips(codes, layers, styles, base)]

    def render_line(self, y: int) -> Strip:
        key = (self._shown, self.frame, self.playing, self.size, self.app.theme, self.rich_style)
        if self._lines is None or self._lines[0] != key:
            self._lines = (key, self.frame_strips())
        lines = self._lines[1]
        return lines[y] if y < len(lines) else Strip.blank(self.size.width, self.rich_style)
