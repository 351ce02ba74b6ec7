"""A DataTable of one-line text cells that updates and re-renders fast.

A re-selection changes most visible cells (rank, score), so a redraw re-renders every visible
row. DataTable renders each cell through rich (Padding, Styled, console.render_lines), looks
the row's CSS styles up again for every line and refreshes once per `update_cell`. FastTable
renders a row of `Cell`s as one Segment per cell, looks styles up once per render pass, and
`set_cells` replaces many cells with one refresh. It uses DataTable's private rendering
hooks of the pinned textual (8.2.8, the same styles, cache keys and click metadata);
anything that is not a plain body row of `Cell`s (the header, fixed or labelled rows and
columns, another cursor type) goes through DataTable's own code.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

from rich.measure import Measurement
from rich.segment import Segment
from rich.style import Style
from textual.widgets import DataTable
from textual.widgets.data_table import ColumnKey, RowKey

_BOLD = Style(bold=True)


class Cell:
    """A one-line table cell: plain text, left or right aligned, bold for the selection.

    Cheaper to render than rich Text; `cid` is the candidate id (the sort key's handle)."""

    __slots__ = ("bold", "cid", "right", "text")

    def __init__(self, text: str, right: bool = False, bold: bool = False, cid: int = -1) -> None:
        self.text, self.right, self.bold, self.cid = text, right, bold, cid

    def __rich_console__(self, console, options):
        w = options.max_width
        t = self.text[:w]
        yield Segment(t.rjust(w) if self.right else t.ljust(w), _BOLD if self.bold else None)

    def __rich_measure__(self, console, options) -> Measurement:
        return Measurement(len(self.text), len(self.text))

    def __str__(self) -> str:
        return self.text


class FastTable(DataTable):
    """DataTable with `set_cells` and a fast rendering path for rows of `Cell`s."""

    def __init__(self, **kw) -> None:
        super().__init__(**kw)
        self._pass: dict | None = None  # styles and settings looked up in this render pass
        self._styles: dict[tuple[Style, int, int], Style] = {}  # _with_meta's memo

    def set_cells(self, cells: Iterable[tuple[str, str, object]]) -> None:
        """Replace cells, given as (row key, column key, value), with one refresh. Column
        widths stay as they are (as `update_cell(..., update_width=False)`)."""
        data = self._data
        changed = False
        for row, column, value in cells:
            data[RowKey(row)][ColumnKey(column)] = value
            changed = True
        if changed:
            self._update_count += 1
            self.refresh()

    def _update_dimensions(self, new_rows) -> None:
        # New rows widen the columns on idle, but textual keeps the lines and cells it had
        # rendered at the old widths (cached under the same update count): a table filled
        # and drawn before its idle showed truncated columns until the next cell update.
        super()._update_dimensions(new_rows)
        self._update_count += 1
        self.refresh()

    def clear(self, columns: bool = False):
        self._styles.clear()
        return super().clear(columns)

    # ---- rendering -----------------------------------------------------------------------

    def render_lines(self, crop):
        self._pass = {}
        try:
            return super().render_lines(crop)
        finally:
            self._pass = None

    def _per_pass(self, key, make: Callable[[], object]):
        """`make()`, once per render pass (styles and settings cannot change within one)."""
        memo = self._pass
        if memo is None:
            return make()
        value = memo.get(key)
        if value is None:
            value = memo[key] = make()
        return value

    @property
    def rich_style(self) -> Style:
        # DataTable.render_line asks for it once per line; it walks every ancestor's styles
        return self._per_pass("table", lambda: DataTable.rich_style.fget(self))

    def _get_row_style(self, row_index: int, base_style: Style) -> Style:
        if row_index < self.fixed_rows or not self.zebra_stripes:
            return super()._get_row_style(row_index, base_style)
        name = "datatable--odd-row" if row_index % 2 else "datatable--even-row"
        return self._per_pass(name, lambda: self.get_component_styles(name).rich_style)

    def _body_styles(self, row_style: Style, cursor: bool, hover: bool):
        """(cell, bold cell, the space right of the last column): a body row's styles, less
        their click metadata, composed as DataTable composes them."""

        def make() -> tuple[Style, Style, Style]:
            args = (False, False, False, hover, cursor, self.show_cursor, self._show_hover_cursor)
            css_fg = self.cursor_foreground_priority == "css"
            css_bg = self.cursor_background_priority == "css"
            component, post = self._get_styles_to_render_cell(*args, css_fg, css_bg)
            extend, _ = self._get_styles_to_render_cell(*args, False, False)
            return (row_style + component + post, row_style + component + _BOLD + post,
                    row_style + extend)

        return self._per_pass((row_style, cursor, hover), make)

    def _with_meta(self, style: Style, row: int, column: int) -> Style:
        """`style` with the click metadata of cell (row, column) (memoized: the same few
        styles recur on every redraw)."""
        key = (style, row, column)
        out = self._styles.get(key)
        if out is None:
            if len(self._styles) > 50_000:
                self._styles.clear()
            meta = {"row": row, "column": column} if column >= 0 else {
                "row": row, "column": 0, "out_of_bounds": True}
            out = self._styles[key] = style + Style.from_meta(meta)
        return out

    def _render_line_in_row(self, row_key, line_no, base_style, cursor_location, hover_location):
        """A body row of `Cell`s under a row cursor as one Segment per cell (DataTable renders
        each through rich's Padding and Styled, and looks styles up again for every line);
        any other row goes through DataTable's code."""
        row_index = self._row_locations.get(row_key)
        if (row_index is None or row_key is self._header_row_key or line_no or self.fixed_rows
                or self.fixed_columns or self.cursor_type != "row"
                or (self._labelled_row_exists and self.show_row_labels)):
            return super()._render_line_in_row(row_key, line_no, base_style, cursor_location,
                                               hover_location)
        cache_key = (row_key, line_no, base_style, cursor_location, hover_location, "row",
                     self.show_cursor, self._show_hover_cursor, self._update_count,
                     self._pseudo_class_state)
        hit = self._row_render_cache.get(cache_key)
        if hit is not None:
            return hit
        data = self._data[row_key]
        columns, pad, extra = self._per_pass("layout", self._layout)
        cells = [data.get(key) for key, _ in columns]
        if not all(isinstance(cell, Cell) for cell in cells):
            return super()._render_line_in_row(row_key, line_no, base_style, cursor_location,
                                               hover_location)
        row_style = self._get_row_style(row_index, base_style)
        plain, bold, extend = self._body_styles(row_style, cursor_location.row == row_index,
                                                hover_location.row == row_index)
        spaces = " " * pad
        row = []
        for column_index, (cell, (_, inner)) in enumerate(zip(cells, columns)):
            t = cell.text[:inner]
            t = t.rjust(inner) if cell.right else t.ljust(inner)
            style = self._with_meta(bold if cell.bold else plain, row_index, column_index)
            row.append([Segment(spaces + t + spaces, style)])
        row.append([Segment(" " * extra, self._with_meta(extend, row_index, -1))])
        pair = ([], row)
        self._row_render_cache[cache_key] = pair
        return pair

    def _layout(self) -> tuple[list[tuple[ColumnKey, int]], int, int]:
        """(column key, text width) in display order, the cell padding, and the width of the
        space right of the last column."""
        pad = self.cell_padding
        widths = [(c.key, c.get_render_width(self)) for c in self.ordered_columns]
        extra = max(0, self.size.width - sum(w for _, w in widths) - self._row_label_column_width)
        return [(k, max(0, w - 2 * pad)) for k, w in widths], pad, extra
