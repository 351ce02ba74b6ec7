"""Speed-profile sparklines: s_t / mean(s) over one crank turn for the selected and the
highlighted candidate, and the three presets' picks side by side.

Each row is labelled with the candidate id and the profile's peak (the sparkline itself scales
each profile to its own min..max, so the peak is what makes rows comparable).
"""

from __future__ import annotations

from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.widgets import Label, Sparkline

from engine.metrics import speed_profile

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
            data = profile(cand)
            self.query_one(f"#spark-{name}", Sparkline).data = data
            text = _label(short.get(name, name), cand, data)
            if name in PRESET_ROWS:
                text = f"{name[:3]} " + (f"#{cand.id}" if cand is not None else "-")
            self.query_one(f"#label-{name}", Label).update(text)
