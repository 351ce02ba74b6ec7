"""The path view: the target curve and the highlighted candidate's coupler path overlaid, the
path's points coloured (and shaped, for NO_COLOR) by normalized speed s_t / mean(s), the
paper's Fig. 5: dwell and rush show at a glance.

Speed bins (s_t / mean(s)): `.` < 0.5 (dwell), `:` < 0.8, `o` < 1.25, `O` < 2, `#` >= 2
(rush). Axes have equal scale (a terminal cell is about twice as tall as wide).
"""

from __future__ import annotations

import numpy as np

from engine.metrics.smoothness import speed_profile
from tui.widgets.cached_plot import CachedPlot
from tui.widgets.pareto_plot import theme_rgb, thin

BINS = (0.5, 0.8, 1.25, 2.0)
BIN_MARKERS = (".", ":", "o", "O", "#")
BIN_COLORS = ("primary", "success", "foreground", "warning", "error")
LEGEND = "speed/mean: .<0.5 :<0.8 o~1 O<2 #>2"


def speed_bins(trajectory: np.ndarray) -> np.ndarray:
    """(T, 2) -> (T-1,) bin index 0..4 of each step's normalized speed."""
    return np.digitize(speed_profile(trajectory), BINS)


class PathView(CachedPlot):
    """Target (line) and a candidate's trajectory (points by speed bin)."""

    def show(self, target: np.ndarray | None, candidate) -> None:
        if target is None:
            self.show_picture(None, lambda: self.plt.title("no curve"))
            return
        path = None if candidate is None else (candidate.id, candidate.trajectory.tobytes())
        self.show_picture((target.tobytes(), path), lambda: self._draw_path(target, candidate))

    def _draw_path(self, target: np.ndarray, candidate) -> None:
        plt = self.plt
        plt.title("target and " + ("no candidate" if candidate is None else f"#{candidate.id}"))
        width = max(self.size.width, 20)
        tx, ty = thin(target[:, 0], target[:, 1], 2 * width)
        plt.plot(tx, ty, marker="braille", color=theme_rgb(self.app, "secondary"))
        pts = [target]
        if candidate is not None:
            traj = candidate.trajectory
            try:
                bins = speed_bins(traj)
            except ValueError:
                bins = np.zeros(len(traj) - 1, int)
            mid = 0.5 * (traj[1:] + traj[:-1])  # a step's speed belongs between its poses
            step = max(1, len(mid) // (2 * width))
            idx = np.arange(0, len(mid), step)
            for b, (marker, color) in enumerate(zip(BIN_MARKERS, BIN_COLORS)):
                sel = idx[bins[idx] == b]
                if sel.size:
                    plt.scatter(mid[sel, 0].tolist(), mid[sel, 1].tolist(), marker=marker,
                                color=theme_rgb(self.app, color))
            pts.append(traj)
        self._equal_axes(np.vstack(pts))

    def _equal_axes(self, pts: np.ndarray) -> None:
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        c = 0.5 * (lo + hi)
        w = max(self.size.width - 10, 10)  # the plot area, less the y tick labels
        h = max(self.size.height - 4, 4)
        span = np.maximum(hi - lo, 1e-12) * 1.05
        unit = max(span[0] / w, span[1] / (2 * h))  # user units per column
        self.plt.xlim(c[0] - unit * w / 2, c[0] + unit * w / 2)
        self.plt.ylim(c[1] - unit * h, c[1] + unit * h)
