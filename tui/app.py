"""The smoothsynth TUI: bindings, reactives and the views' state.

State flows one way. Preset, weight (w_c), alpha and the alignment switch are reactives: their
watchers re-select from the cached pools on the UI thread (`Pool.reweight`, a few ms).
Strategy, generator and curve changes start the engine worker (`tui.workers.EngineRuns`),
which posts progress, the pools (`PoolReady`) and the refinements (`Refined`) as they finish.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping
from pathlib import Path
from typing import ClassVar

from textual.app import App
from textual.binding import Binding, BindingType
from textual.reactive import var
from textual.worker import Worker

from engine.options import DEFAULT_GENERATOR, PRESETS, STRATEGIES
from tui.dialog_actions import Dialogs
from tui.messages import RunSettings
from tui.screens.main import MainScreen
from tui.widgets.candidate_table import CandidateTable
from tui.workers import HYBRID, REFINE_K, RETRIEVAL, EngineRuns

SAMPLE_CURVE = Path(__file__).resolve().parents[1] / "sample_curves" / "fourbar_crank_rocker.csv"
PRESET_KEYS = Binding.Group("preset")
WEIGHT_KEYS = Binding.Group("w_c", compact=True)
ALPHA_KEYS = Binding.Group("alpha", compact=True)
_FR = Binding.Group("frame", compact=True)


def with_pick(pool, cid: int):
    """The pool with candidate `cid` as its selection (the user's pick)."""
    idx = next(i for i, c in enumerate(pool.candidates) if c.id == cid)
    cands = list(pool.candidates)
    if pool.selected_index is not None:
        cands[pool.selected_index] = dataclasses.replace(cands[pool.selected_index], selected=False)
    cands[idx] = dataclasses.replace(cands[idx], selected=True)
    return dataclasses.replace(pool, candidates=tuple(cands), selected_index=idx)


def _clamp01(x: float) -> float:
    return min(1.0, max(0.0, round(x, 10)))


class SmoothSynthApp(EngineRuns, Dialogs, App):
    """Explore a curve's candidate pool.

    generator: 'model', 'retrieval' or 'hybrid' (the one to start with; `g` cycles them;
    `model` is the weights file, default the shipped engine/data/generator.pt), a Generator
    (tests), or a mapping name -> Generator, weights path, None (the shipped weights),
    RETRIEVAL or HYBRID. refine: candidates refined in the background after each pool.
    """

    CSS_PATH = "app.tcss"
    TITLE = "smoothsynth"
    HORIZONTAL_BREAKPOINTS: ClassVar[list[tuple[int, str]]] = [(0, "-narrow"), (100, "-wide")]
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("1", "preset('curve')", "preset curve (w_c 1)", group=PRESET_KEYS, id="preset_curve"),
        Binding("2", "preset('balanced')", "preset balanced (w_c 0.5)", group=PRESET_KEYS, id="preset_balanced"),
        Binding("3", "preset('smooth')", "preset smooth (w_c 0)", group=PRESET_KEYS, id="preset_smooth"),
        Binding("left_square_bracket", "weight(-0.1)", "w_c -0.1 (custom weight)", key_display="[",
                group=WEIGHT_KEYS, id="w_c_down"),
        Binding("right_square_bracket", "weight(0.1)", "w_c +0.1 (custom weight)", key_display="]",
                group=WEIGHT_KEYS, id="w_c_up"),
        Binding("minus", "alpha(-0.1)", "alpha -0.1", key_display="-", group=ALPHA_KEYS, id="alpha_down"),
        Binding("plus,equals_sign", "alpha(0.1)", "alpha +0.1", key_display="+", group=ALPHA_KEYS, id="alpha_up"),
        Binding("s", "strategy", "strategy", id="strategy"),
        Binding("g", "generator", "generator", id="generator"),
        Binding("space", "pick", "pick", id="pick"),
        Binding("o", "open", "open", id="open"),
        Binding("e", "export", "export", id="export"),
        Binding("r", "refine", "refine", id="refine"),
        Binding("a", "align", "align on/off", id="align"),
        # the mechanism view (tui.widgets.mechanism_view)
        Binding("m", "mechanism", "mechanism view", id="mechanism"),
        Binding("p", "play", "play/pause", id="play"),
        Binding("comma", "frame(-1)", "frame back (pauses)", key_display=",", group=_FR, id="frame_back"),
        Binding("full_stop", "frame(1)", "frame on (pauses)", key_display=".", group=_FR, id="frame_on"),
        Binding("escape", "cancel", "cancel", id="cancel"),
        Binding("question_mark", "help", "help", key_display="?", id="help"),
        Binding("q", "quit", "quit", id="quit"),
    ]

    # vars: reactives that do not repaint the whole screen (the watchers redraw what changes)
    preset: var[str | None] = var("balanced")
    w_c: var[float] = var(0.5)
    alpha: var[float] = var(0.5)
    strategy: var[str] = var("combined", init=False)
    generator_name: var[str] = var("model", init=False)
    highlighted: var[int | None] = var(None, init=False)
    running: var[bool] = var(False, init=False)
    aligned: var[bool] = var(True, init=False)

    def __init__(self, curve=None, *, strategy: str = "combined", preset: str | None = "balanced",
                 weight: float | None = None, alpha: float = 0.5, generator=DEFAULT_GENERATOR,
                 model=None, seed: int | None = 0, refine: int = REFINE_K) -> None:
        super().__init__()
        self._t_created = time.perf_counter()
        if strategy not in STRATEGIES:
            raise ValueError(f"unknown strategy {strategy!r}")
        if isinstance(generator, str):  # the standard generators; `generator` starts
            self.generators: dict[str, object] = {"model": model, "retrieval": RETRIEVAL, "hybrid": HYBRID}
            if generator not in self.generators:
                raise ValueError(f"unknown generator {generator!r}")
            start = generator
        elif isinstance(generator, Mapping):
            self.generators = dict(generator)
            start = next(iter(self.generators))
        else:
            self.generators = {"custom": generator}
            start = "custom"
        self.curve_path = Path(curve) if curve is not None else SAMPLE_CURVE
        self.seed = seed
        self.set_reactive(SmoothSynthApp.strategy, strategy)
        self.set_reactive(SmoothSynthApp.generator_name, start)
        name = None if weight is not None else (preset or "balanced")
        self.set_reactive(SmoothSynthApp.preset, name)
        self.set_reactive(SmoothSynthApp.w_c, _clamp01(weight if weight is not None else PRESETS[name]))
        self.set_reactive(SmoothSynthApp.alpha, _clamp01(alpha))
        self.base_pools: dict = {}  # 'raw' / 'aligned' -> the pool as synthesized and refined
        self.pool = None  # what is shown: the mode's base pool re-selected (and the user's pick)
        self.settings: RunSettings | None = None  # what the shown pool was made with
        self.user_pick: int | None = None
        self.refining = ""  # the background refinement's progress ('' when none runs)
        self.refine_k = int(refine)  # candidates refined in the background after each pool
        self.run_id = 0
        self.progress = ""
        self.timings: dict[str, float] = {}  # last_run, reselect, redraw, first_screen (s)
        self._worker: Worker | None = None

    def get_default_screen(self) -> MainScreen:
        return MainScreen(id="main")

    @property
    def main(self) -> MainScreen:
        return self.screen_stack[0]

    def on_main_screen_ready(self) -> None:
        self.update_status()
        self.start_run()

    @property
    def mode(self) -> str:
        """The shown pool: 'aligned' (every candidate aligned to the target) or 'raw'; 'raw'
        while the aligned pool is not there yet (a first run compiling the alignment)."""
        want = "aligned" if self.aligned else "raw"
        return want if want in self.base_pools or "raw" not in self.base_pools else "raw"

    # ---- re-selection (UI thread) --------------------------------------------------------

    def watch_preset(self, preset: str | None) -> None:
        if preset is not None:
            self.set_reactive(SmoothSynthApp.w_c, PRESETS[preset])
        self.reselect()

    def watch_w_c(self) -> None:
        self.reselect()

    def watch_alpha(self) -> None:
        self.reselect()

    def watch_aligned(self) -> None:
        self.user_pick = None
        self.reselect(new=True)

    def reselect(self, *, new: bool = False) -> None:
        """Re-select the cached pool at the current weights, alpha and pick; redraw."""
        if self.mode not in self.base_pools:
            self.update_status()
            return
        t0 = time.perf_counter()
        pool = self.base_pools[self.mode].reweight(weights=self.w_c, alpha=self.alpha)
        if self.user_pick is not None:
            pool = with_pick(pool, self.user_pick)
        self.pool = pool
        if pool.selected is not None:
            self.set_reactive(SmoothSynthApp.highlighted, pool.selected.id)
        self.main.show_pool(pool, self.user_pick, new=new)
        self.show_views()
        self.update_status()
        if new:
            self.refresh_bindings()  # export, pick, refine need a pool
        self.timings["reselect"] = time.perf_counter() - t0
        self.call_after_refresh(self._record, "redraw", t0)

    def _record(self, name: str, t0: float) -> None:
        self.timings[name] = time.perf_counter() - t0

    def preset_picks(self) -> dict:
        """Preset name -> the candidate it selects (at the current alpha)."""
        from engine.synthesis.selection import select

        pool = self.pool
        if pool is None or not len(pool):
            return {}
        loss = [c.l_smooth for c in pool.candidates]
        return {p: pool.candidates[select(pool.dtw, loss, w)] for p, w in PRESETS.items()}

    def show_views(self) -> None:
        pool = self.pool
        cand = None
        if pool is not None:
            cand = next((c for c in pool.candidates if c.id == self.highlighted), pool.selected)
        self.main.show_highlight(pool, None if pool is None else pool.target, cand, self.preset_picks())

    def on_candidate_table_highlighted(self, message: CandidateTable.Highlighted) -> None:
        self.highlighted = message.cid

    def watch_highlighted(self) -> None:
        self.show_views()

    def update_status(self) -> None:
        w = f"{self.preset} w_c {self.w_c:g}" if self.preset else f"custom w_c {self.w_c:g}"
        parts = [self.curve_path.name, self.strategy, self.generator_name, w, f"alpha {self.alpha:g}",
                 self.mode if self.base_pools else ("aligned" if self.aligned else "raw")]
        if self.pool is not None:
            parts.append(f"{len(self.pool)} cand {sum(self.pool.dropped.values())} dropped")
        if self.user_pick is not None:
            parts.append(f"pick #{self.user_pick}")
        if self.running:
            parts.append(self.progress or "running")
        elif self.refining:
            parts.append(self.refining)
        elif "last_run" in self.timings:
            parts.append(f"run {self.timings['last_run']:.2f} s")
        self.main.show_status(" · ".join(parts))

    # ---- actions -------------------------------------------------------------------------

    def check_action(self, action: str, parameters) -> bool | None:
        if action == "quit":
            return True
        if not isinstance(self.screen, MainScreen) and action in _MAIN_ACTIONS:
            return False  # a dialog is open
        if action == "cancel":
            return self.running or bool(self.refining)
        if action in ("play", "frame") and not self.main.mechanism.display:
            return False  # the mechanism view is hidden (m shows it)
        if action in ("export", "pick", "details") and self.pool is None:
            return None  # shown greyed out until there is a pool
        if action == "refine" and (self.pool is None or not len(self.pool) or self.running):
            return None
        return True

    def action_preset(self, name: str) -> None:
        self.user_pick = None
        if self.preset == name:
            self.reselect()
        else:
            self.preset = name

    def action_weight(self, delta: float) -> None:
        self.user_pick = None
        value = _clamp01(self.w_c + delta)
        self.set_reactive(SmoothSynthApp.preset, None)
        if value == self.w_c:
            self.reselect()
        else:
            self.w_c = value

    def action_alpha(self, delta: float) -> None:
        self.alpha = _clamp01(self.alpha + delta)

    def action_strategy(self) -> None:
        self.strategy = STRATEGIES[(STRATEGIES.index(self.strategy) + 1) % len(STRATEGIES)]

    def watch_strategy(self) -> None:
        self.start_run()

    def action_generator(self) -> None:
        names = list(self.generators)
        if len(names) == 1:
            self.notify(f"only one generator: {names[0]}", severity="warning")
            return
        self.generator_name = names[(names.index(self.generator_name) + 1) % len(names)]

    def watch_generator_name(self) -> None:
        self.start_run()

    def action_pick(self) -> None:
        if self.pool is None or self.highlighted is None:
            return
        self.user_pick = self.highlighted
        self.reselect()

    def action_mechanism(self) -> None:
        self.main.toggle_mechanism()
        self.refresh_bindings()  # p , . apply while the view is shown

    def action_play(self) -> None:
        self.main.mechanism.toggle_play()

    def action_frame(self, delta: int) -> None:
        self.main.mechanism.step(delta)

    def action_cancel(self) -> None:
        if not (self.running or self.refining):
            return
        self.workers.cancel_group(self, "engine")
        self.workers.cancel_group(self, "refine")
        if self.running:
            self.run_id += 1  # whatever the threads still post is stale now
            self.running = False
            self._revert()
            self.notify("run cancelled", severity="warning")
        else:  # only refinements ran: the pools stay, their later rows do not come
            self.run_id += 1
            self.notify("refinement cancelled", severity="warning")
        self.refining = ""
        self.update_status()

    def action_refine(self) -> None:
        if self.pool is None or not len(self.pool):
            return
        self.refine_highlighted()

    def action_align(self) -> None:
        self.aligned = not self.aligned


_MAIN_ACTIONS = {b.action.split("(")[0] for b in SmoothSynthApp.BINDINGS} | {"details"}
"""App actions that only make sense on the main screen (check_action hides them in dialogs)."""
