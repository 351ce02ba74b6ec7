"""The ASCII Pareto plot: every candidate's (DTW, L_smooth) by strategy, the front as a line,
the selected candidate starred and the highlighted one marked.

Markers tell strategies apart without colour (NO_COLOR): affine `o`, crank `+`, dense `x`;
selected `*`, highlighted `@`. Colours come from the app's theme variables.
"""

from __future__ import annotations

from textual.color import Color, ColorParseError

from tui.widgets.cached_plot import CachedPlot

MARKERS = {"affine": "o", "crank": "+", "dense": "x"}
STRATEGY_COLORS = {"affine": "primary", "crank": "secondary", "dense": "accent"}


def theme_rgb(app, name: str, fallback: str = "foreground") -> tuple[int, int, int]:
    """A theme variable ($primary, ...) as plotext's (r, g, b). Under NO_COLOR (Textual's
    monochrome filter turns colours into greys, dark ones unreadable) every series gets the
    foreground: the markers tell them apart."""
    tv = app.theme_variables
    if app.no_color:
        name = "foreground"
    value = tv.get(name) or tv.get(fallback) or "white"
    try:
        return Color.parse(value).rgb
    except ColorParseError:  # a variable that is not a plain colour
        return Color.parse(tv.get(fallback, "white")).rgb


def thin(xs, ys, n: int):
    """At most about n points of the series (every k-th, keeping the last)."""
    k = max(1, len(xs) // max(1, n))
    if k == 1:
        return list(xs), list(ys)
    xs, ys = list(xs[::k]) + [xs[-1]], list(ys[::k]) + [ys[-1]]
    return xs, ys


class ParetoPlot(CachedPlot):
    """DTW (x) against L_smooth (y) of a pool."""

    def show(self, pool, highlighted_id: int | None) -> None:
        if pool is None or not len(pool):
            self.show_picture(None, self._draw_empty)
            return
        cands = pool.candidates
        hi = next((i for i, c in enumerate(cands) if c.id == highlighted_id and not c.selected), None)
        key = (tuple((c.strategy, c.dtw, c.l_smooth) for c in cands), tuple(pool.pareto_indices),
               hi, pool.selected_index)
        self.show_picture(key, lambda: self._draw_pool(pool, hi))

    def _draw_empty(self) -> None:
        plt = self.plt
        plt.xlabel("DTW")
        plt.ylabel("L_smooth")
        plt.title("no candidates")

    def _draw_pool(self, pool, hi: int | None) -> None:
        plt = self.plt
        plt.xlabel("DTW")
        plt.ylabel("L_smooth")
        present = {c.strategy for c in pool.candidates}
        legend = " ".join(f"{m} {n}" for n, m in MARKERS.items() if n in present)
        head = f"front {len(pool.pareto_indices)}/{len(pool)}"
        room = self.size.width - 12  # plotext keeps the title inside the plot area
        titles = (f"{head}  {legend}  * sel @ hi", f"{head}  {legend}", head)
        plt.title(next((t for t in titles if len(t) <= room), head))
        by: dict[str, tuple[list, list]] = {}
        for c in pool.candidates:
            xs, ys = by.setdefault(c.strategy, ([], []))
            xs.append(c.dtw)
            ys.append(c.l_smooth)
        for strategy, (xs, ys) in by.items():
            plt.scatter(xs, ys, marker=MARKERS.get(strategy, "."),
                        color=theme_rgb(self.app, STRATEGY_COLORS.get(strategy, "primary")))
        front = [pool.candidates[i] for i in pool.pareto_indices]
        if len(front) > 1:
            plt.plot([c.dtw for c in front], [c.l_smooth for c in front], marker="braille",
                     color=theme_rgb(self.app, "foreground"))
        if hi is not None:
            h = pool.candidates[hi]
            plt.scatter([h.dtw], [h.l_smooth], marker="@", color=theme_rgb(self.app, "success"))
        s = pool.selected
        if s is not None:
            plt.scatter([s.dtw], [s.l_smooth], marker="*", color=theme_rgb(self.app, "warning"))
