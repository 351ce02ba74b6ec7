"""The candidate table: one row per candidate, keyed by candidate id, updated in place.

The cursor row is the "highlighted" candidate (posted up as `CandidateTable.Highlighted`).
Sorting: click a header (again: reverse) or `c` / `C` (next column / reverse order). After
every refresh and sort the cursor goes back to the selected row, by key, so it stays visible.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from rich.text import Text
from textual.binding import Binding, BindingType
from textual.message import Message
from textual.widgets import DataTable

from engine.synthesis.sampling import describe
from tui.widgets.fast_table import Cell, FastTable

# (key, label, numeric); numeric columns are right-aligned
COLUMNS = (
    ("sel", "sel", False), ("rank", "rank", True), ("id", "id", True), ("dtw", "DTW", True),
    ("dtw_raw", "raw", True), ("l_smooth", "L_smooth", True), ("score", "score", True),
    ("pareto", "P", False), ("type", "type", False), ("cv_s", "CV_s", True), ("j_hat", "J_hat", True),
    ("strategy", "strategy", False), ("params", "grid point", False), ("generator", "gen", False),
)
"""(key, label, numeric): the most telling first, so a narrow terminal shows them; numeric
columns are right-aligned. 'raw' is the DTW where the generator put the candidate (blank when
the pool is not aligned); a refined candidate's grid point names its parent."""
SORTABLE = tuple(k for k, _, _ in COLUMNS)
# the columns a re-weighting changes (the others are fixed per pool)
CHANGING = ("sel", "rank", "l_smooth", "score", "pareto")


fmt_params = describe  # the table's parameter column


def ranks(pool) -> dict[int, int]:
    """Candidate id -> 1-based rank by score (ties: lower DTW, lower L_smooth, lower id)."""
    c = pool.candidates
    if not c:
        return {}
    order = np.lexsort(([x.id for x in c], [x.l_smooth for x in c], pool.dtw, [x.score for x in c]))
    return {c[i].id: r + 1 for r, i in enumerate(order)}


@dataclass
class _Sort:
    column: str = "rank"
    reverse: bool = False


class CandidateTable(FastTable):
    """The pool as a table. `show(pool, pick, new=...)` fills (new pool) or updates it."""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("enter", "app.details", "details", id="details"),
        Binding("c", "sort_next", "sort", show=False, id="sort_next"),
        Binding("C", "sort_reverse", "reverse sort", show=False, id="sort_reverse"),
    ]

    class Highlighted(Message):
        """The cursor moved to candidate `cid`."""

        def __init__(self, cid: int) -> None:
            super().__init__()
            self.cid = cid

    def __init__(self, **kw) -> None:
        super().__init__(cursor_type="row", zebra_stripes=True, **kw)
        self.sort_state = _Sort()
        self._pool = None
        self._values: dict[int, dict[str, object]] = {}  # id -> sortable values
        self._texts: dict[int, dict[str, str]] = {}  # id -> shown texts
        self._bold: dict[int, bool] = {}
        self._aligned = False

    def on_mount(self) -> None:
        for key, label, numeric in COLUMNS:
            self.add_column(Text(label, justify="right" if numeric else "left"), key=key,
                            width=4 if key == "sel" else None)

    # ---- filling -------------------------------------------------------------------------

    def _cells(self, c, rank: int, pick: int | None, keys) -> dict[str, object]:
        mark = ("pick" if pick is not None else "*") if c.selected else ""
        out = {}
        for k in keys:
            if k == "sel":
                v, txt = (0 if c.selected else 1), mark
            elif k == "rank":
                v, txt = rank, str(rank)
            elif k == "id":
                v, txt = c.id, c.id
            elif k == "strategy":
                v, txt = c.strategy, c.strategy
            elif k == "params":
                v, txt = c.id, (f"from #{c.parent}" if c.parent is not None else fmt_params(c.params))
            elif k == "generator":
                v, txt = c.generator, c.generator
            elif k == "dtw_raw":
                v = c.dtw if c.dtw_raw is None else c.dtw_raw
                txt = f"{v:.4g}" if self._aligned else ""
            elif k == "type":
                v, txt = c.mech_type, c.mech_type
            elif k == "pareto":
                v, txt = (0 if c.pareto else 1), ("P" if c.pareto else "")
            else:
                v = getattr(c, k)
                txt = f"{v:.4g}" if k == "dtw" else f"{v:.4f}" if k in ("l_smooth", "score") else f"{v:.3f}"
            out[k] = (v, str(txt))
        return out

    def _cell(self, c, key: str, text: str) -> Cell:
        return Cell(text, key in _NUMERIC, c.selected, c.id)

    def show(self, pool, pick: int | None = None, *, new: bool = False) -> None:
        """Fill the table from `pool` (new=True: another pool) or update the changing cells."""
        rk = ranks(pool)
        if self._aligned != pool.aligned:
            new, self._aligned = True, pool.aligned
        if new or self._pool is None or len(self._values) != len(pool):
            self.clear()
            self._values, self._texts, self._bold = {}, {}, {}
            for c in pool.candidates:
                cells = self._cells(c, rk[c.id], pick, SORTABLE)
                self._values[c.id] = {k: v for k, (v, _) in cells.items()}
                self._texts[c.id] = {k: t for k, (_, t) in cells.items()}
                self._bold[c.id] = c.selected
                self.add_row(*(self._cell(c, k, t) for k, (_, t) in cells.items()), key=str(c.id))
        else:
            changed = []
            for c in pool.candidates:
                restyle = self._bold[c.id] != c.selected  # the selection's row is bold
                self._bold[c.id] = c.selected
                cells = self._cells(c, rk[c.id], pick, SORTABLE if restyle else CHANGING)
                texts = self._texts[c.id]
                for k, (v, t) in cells.items():
                    self._values[c.id][k] = v
                    if restyle or texts[k] != t:  # only what changed
                        texts[k] = t
                        changed.append((str(c.id), k, self._cell(c, k, t)))
            self.set_cells(changed)  # one refresh
        self._pool = pool
        self._sort()
        self.show_selected()

    def show_selected(self) -> None:
        """Move the cursor to the selected row (by key) and post the highlight."""
        pool = self._pool
        if pool is None or pool.selected is None:
            return
        row = self.get_row_index(str(pool.selected.id))
        self.move_cursor(row=row, animate=False)
        self.post_message(self.Highlighted(pool.selected.id))

    # ---- sorting -------------------------------------------------------------------------

    def _sort(self) -> None:
        col = self.sort_state.column
        vals = self._values
        if not vals:
            return
        self.sort("id", key=lambda cell: (vals[cell.cid][col], vals[cell.cid]["rank"]),
                  reverse=self.sort_state.reverse)

    def sort_by(self, column: str, reverse: bool | None = None) -> None:
        """Sort by `column` (a key of COLUMNS); reverse None: toggle when it is the same."""
        if column not in SORTABLE:
            raise ValueError(f"unknown column {column!r}")
        if reverse is None:
            reverse = (not self.sort_state.reverse) if column == self.sort_state.column else False
        self.sort_state = _Sort(column, reverse)
        self._sort()
        self.show_selected()

    def action_sort_next(self) -> None:
        i = SORTABLE.index(self.sort_state.column)
        self.sort_by(SORTABLE[(i + 1) % len(SORTABLE)], reverse=False)

    def action_sort_reverse(self) -> None:
        self.sort_by(self.sort_state.column, reverse=not self.sort_state.reverse)

    def on_data_table_header_selected(self, event: DataTable.HeaderSelected) -> None:
        event.stop()
        self.sort_by(str(event.column_key.value))

    def on_data_table_row_highlighted(self, event: DataTable.RowHighlighted) -> None:
        event.stop()
        current = self.highlighted_id  # drop stale events (posted before a sort or refill)
        if event.row_key is None or current is None or str(current) != event.row_key.value:
            return
        self.post_message(self.Highlighted(current))

    def on_data_table_row_selected(self, event: DataTable.RowSelected) -> None:
        event.stop()

    @property
    def highlighted_id(self) -> int | None:
        """The candidate id under the cursor (None for an empty table)."""
        if not self.row_count:
            return None
        key, _ = self.coordinate_to_cell_key(self.cursor_coordinate)
        return int(key.value)

    def row_ids(self) -> list[int]:
        """Candidate ids in display order."""
        return [int(r.key.value) for r in self.ordered_rows]


_NUMERIC = {k for k, _, n in COLUMNS if n}
