"""A PlotextPlot that draws when it is rendered and keeps what it rendered.

Drawing a plotext canvas and turning its ANSI text into lines is most of a plot's redraw.
`show_picture(key, draw)` names what the plot shows by `key` (plain values: the same key, the
same picture) and gives `draw()`, the plotext calls that draw it. Showing the key already
shown does nothing (no refresh); otherwise the plot is drawn at its size when it is next
rendered (so a resize redraws it to fit), and its rendered lines are kept for the last few
(key, size): a state shown again (a preset's pick highlighted again, an alpha step undone)
comes back without plotext.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable

from textual_plotext import PlotextPlot


class CachedPlot(PlotextPlot):
    """`show_picture(key, draw)`: show the picture `draw()` makes (after `plt.clf()`), named
    by `key`."""

    KEEP = 8
    """Rendered pictures kept (each a few dozen lines)."""

    def __init__(self, **kw) -> None:
        super().__init__(**kw)
        self._key: Hashable = None
        self._draw: Callable[[], None] | None = None
        self._drawn = None  # the (key, size, theme) that plt holds
        self._lines: OrderedDict = OrderedDict()  # (key, size, crop, theme) -> lines

    def show_picture(self, key: Hashable, draw: Callable[[], None]) -> None:
        if self._draw is not None and key == self._key:
            return
        self._key, self._draw = key, draw
        self.refresh()

    def render(self):
        want = (self._key, self.size, self.app.theme)  # the colours come from the theme
        if self._draw is not None and self._drawn != want:
            self.plt.clf()
            self._draw()
            self._drawn = want
        return super().render()

    def render_lines(self, crop):
        key = (self._key, self.size, crop, self.app.theme)
        lines = self._lines.get(key)
        if lines is None:
            lines = self._lines[key] = super().render_lines(crop)
            if len(self._lines) > self.KEEP:
                self._lines.popitem(last=False)
        else:
            self._lines.move_to_end(key)
        return lines

    def notify_style_update(self) -> None:
        self._lines.clear()  # the CSS changed: the kept lines hold the old colours
        super().notify_style_update()
