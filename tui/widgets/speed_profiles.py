"""Speed-profile sparklines: s_t / mean(s) over one crank turn for the selected and the
highlighted candidate, and the three presets' picks side by side.

Each row is labelled with the candidate id and the profile's peak (the sparkline itself scales
each profile to its own min..max, so the peak is what makes rows comparable).
"""

from __future__ import annotations

from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.widgets import Label, Sparkline

from engine.metrics.smoothness import speed_profile

ROWS = ("selected", "highlighted")
PRESET_ROWS = ("curve", "balanced", "smooth")


def profile(candidate) -> list[float]:
    """The candidate's s_t / mean(s) (empty if it never moves)."""
    if candidate is None:
        return []
    try:
        return speed_profile(candidate.trajectory).tolist()
    except ValueError:
        return []


def _label(name: str, candidate, data) -> str:
    if candidate is None:
        return f"{name} -"
    peak = f" max {max(data):.2f}" if data else ""
    return f"{name} #{candidate.id}{peak}"


class SpeedProfiles(Vertical):
    """`show(selected, highlighted, picks)`: picks maps preset name -> candidate."""

    def __init__(self, **kw) -> None:
        super().__init__(**kw)
        self._shown: dict[str, object] = {}  # row -> the candidate it shows

    def compose(self) -> ComposeResult:
        for name in ROWS:
            with Horizontal(classes="speed-row"):
                yield Label(name, id=f"label-{name}", classes="speed-label")
                yield Sparkline([], id=f"spark-{name}")
        with Horizontal(classes="speed-row", id="preset-row"):
            for name in PRESET_ROWS:
                yield Label(name, id=f"label-{name}", classes="preset-label")
                yield Sparkline([], id=f"spark-{name}", classes="preset-spark")

    def show(self, selected, highlighted, picks: dict) -> None:
        short = {"selected": "sel", "highlighted": "hi"}
        for name, cand in (("selected", selected), ("highlighted", highlighted),
                           *((p, picks.get(p)) for p in PRESET_ROWS)):
            if name in self._shown and _same(self._shown[name], cand):
                continue  # a re-selection moves some rows only: leave the others alone
            self._shown[name] = cand
            data = profile(cand)
            self.query_one(f"#spark-{name}", Sparkline).data = data
            text = _label(short.get(name, name), cand, data)
            if name in PRESET_ROWS:
                text = f"{name[:3]} " + (f"#{cand.id}" if cand is not None else "-")
            self.query_one(f"#label-{name}", Label).update(text)


def _same(a, b) -> bool:
    """The same candidate of the same pool (a re-selection copies candidates, not their paths)."""
    if a is None or b is None:
        return a is b
    return a.id == b.id and a.trajectory is b.trajectory
