"""The smoothsynth TUI: bindings, reactives and the one engine worker.

State flows one way. Preset, weight (w_c) and alpha are reactives: their watchers re-select
from the cached pool on the UI thread (`Pool.reweight`, a few ms). Strategy, generator and
curve changes start the ONE exclusive thread worker (group "engine"), which posts
`RunProgress` and finally `PoolReady(run_id, ...)`; a stale run id (cancelled with escape, or
superseded) is dropped. Worker errors (a bad curve file, a missing model) become
notifications. The refinement (`r`) runs in the same worker group.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping
from pathlib import Path
from typing import ClassVar

from textual import work
from textual.app import App
from textual.binding import Binding, BindingType
from textual.reactive import var
from textual.worker import Worker, WorkerState, get_current_worker

from engine.synthesis.sampling import STRATEGIES
from engine.synthesis.selection import PRESETS
from tui.dialogs.confirm import Dialogs
from tui.messages import PoolReady, RefineReady, RunProgress, RunSettings
from tui.screens.main import MainScreen
from tui.widgets.candidate_table import CandidateTable

SAMPLE_CURVE = Path(__file__).resolve().parents[1] / "sample_curves" / "fourbar_crank_rocker.csv"
RETRIEVAL = type("Retrieval", (), {"__repr__": lambda self: "RETRIEVAL"})()
"""The generators' spec for engine.synthesis.retrieval (nearest neighbours; its database is built once)."""
_W = Binding.Group("preset")
_WC = Binding.Group("w_c", compact=True)
_AL = Binding.Group("alpha", compact=True)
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


class _Cancelled(Exception):
    """Raised inside a progress callback to stop a cancelled run's long build."""


class SmoothSynthApp(Dialogs, App):
    """Explore a curve's candidate pool.

    generator: 'model' or 'retrieval' (the one to start with; `g` cycles both; `model` is the
    weights file, default the shipped engine/data/generator.pt), a Generator (tests), or a
    mapping name -> Generator, weights path, None (the shipped weights) or RETRIEVAL.
    """

    CSS_PATH = "app.tcss"
    TITLE = "smoothsynth"
    HORIZONTAL_BREAKPOINTS: ClassVar[list[tuple[int, str]]] = [(0, "-narrow"), (100, "-wide")]
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("1", "preset('curve')", "preset curve (w_c 1)", group=_W, id="preset_curve"),
        Binding("2", "preset('balanced')", "preset balanced (w_c 0.5)", group=_W, id="preset_balanced"),
        Binding("3", "preset('smooth')", "preset smooth (w_c 0)", group=_W, id="preset_smooth"),
        Binding("left_square_bracket", "weight(-0.1)", "w_c -0.1 (custom weight)", key_display="[",
                group=_WC, id="w_c_down"),
        Binding("right_square_bracket", "weight(0.1)", "w_c +0.1 (custom weight)", key_display="]",
                group=_WC, id="w_c_up"),
        Binding("minus", "alpha(-0.1)", "alpha -0.1", key_display="-", group=_AL, id="alpha_down"),
        Binding("plus,equals_sign", "alpha(0.1)", "alpha +0.1", key_display="+", group=_AL, id="alpha_up"),
        Binding("s", "strategy", "strategy", id="strategy"),
        Binding("g", "generator", "generator", id="generator"),
        Binding("space", "pick", "pick", id="pick"),
        Binding("o", "open", "open", id="open"),
        Binding("e", "export", "export", id="export"),
        Binding("r", "refine", "refine", id="refine"),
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

    def __init__(self, curve=None, *, strategy: str = "combined", preset: str | None = "balanced",
                 weight: float | None = None, alpha: float = 0.5, generator="model",
                 model=None, seed: int | None = 0) -> None:
        super().__init__()
        self._t_created = time.perf_counter()
        if strategy not in STRATEGIES:
            raise ValueError(f"unknown strategy {strategy!r}")
        if isinstance(generator, str):  # the standard generators; `generator` starts
            self.generators: dict[str, object] = {"model": model, "retrieval": RETRIEVAL}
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
        self.base_pool = None  # the pool as synthesized (the reweight cache)
        self.pool = None  # what is shown: base_pool re-selected (and the user's pick)
        self.settings: RunSettings | None = None  # what the shown pool was made with
        self.user_pick: int | None = None
        self.refinement = None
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

    # ---- the engine worker ---------------------------------------------------------------

    def start_run(self, curve: Path | None = None) -> None:
        """Synthesize a pool for the curve (default: the current one) in the worker."""
        settings = RunSettings(Path(curve) if curve is not None else self.curve_path,
                               self.strategy, self.generator_name, self.seed)
        self.run_id += 1
        self.progress = "starting"
        self.running = True
        self._worker = self._synthesize(self.run_id, settings, self.generators[settings.generator],
                                        self.w_c, self.alpha)

    @work(thread=True, exclusive=True, group="engine", exit_on_error=False)
    def _synthesize(self, run_id: int, settings: RunSettings, spec, w_c: float, alpha: float):
        import engine
        from engine.synthesis.pipeline import get_generator

        worker = get_current_worker()
        t0 = time.perf_counter()
        self.post_message(RunProgress(run_id, f"loading {settings.curve.name}"))
        points = engine.load_curve(settings.curve)
        gen = spec if hasattr(spec, "decode") else None
        if gen is None and spec is RETRIEVAL:
            from engine.synthesis.retrieval import get_retrieval

            def progress(done: int, total: int) -> None:
                if worker.is_cancelled:
                    raise _Cancelled
                self.post_message(RunProgress(run_id, f"building the retrieval database {done}/{total}"))

            self.post_message(RunProgress(run_id, "loading the retrieval database"))
            gen = get_retrieval(progress=progress)
        elif gen is None:
            self.post_message(RunProgress(run_id, f"loading generator {settings.generator}"))
            gen = get_generator(spec)  # FileNotFoundError / ModelFileError: one line in the UI
        if worker.is_cancelled:
            return
        engine.warm_up(lambda phase: self.post_message(RunProgress(run_id, f"{phase} (first run only)")))
        if worker.is_cancelled:
            return
        self.post_message(RunProgress(run_id, f"synthesizing ({settings.strategy})"))
        pool = engine.synthesize(points, strategy=settings.strategy, generator=gen, weights=w_c,
                                 alpha=alpha, seed=settings.seed)
        if worker.is_cancelled:
            return
        self.post_message(PoolReady(run_id, pool, settings, time.perf_counter() - t0))

    @work(thread=True, exclusive=True, group="engine", exit_on_error=False)
    def _refine(self, run_id: int, pool):
        from engine.synthesis.pipeline import _refine

        self.post_message(RunProgress(run_id, f"refining #{pool.selected.id}"))
        report = _refine(pool)
        if not get_current_worker().is_cancelled:
            self.post_message(RefineReady(run_id, report))

    def on_run_progress(self, message: RunProgress) -> None:
        if message.run_id == self.run_id and self.running:
            self.progress = message.text
            self.main.set_busy(True, message.text)

    def on_pool_ready(self, message: PoolReady) -> None:
        if message.run_id != self.run_id:
            return  # stale: cancelled or superseded
        first = self.base_pool is None
        self.running = False
        self.base_pool, self.settings = message.pool, message.settings
        self.curve_path = message.settings.curve
        self.user_pick = None
        self.refinement = None
        self.timings["last_run"] = message.wall
        self.reselect(new=True)
        if first:
            self.call_after_refresh(self._record, "first_screen", self._t_created)
        if not len(message.pool):
            lost = ", ".join(f"{k} {v}" for k, v in message.pool.dropped.items() if v)
            self.notify(f"no candidate survived ({lost})", severity="warning")

    def on_refine_ready(self, message: RefineReady) -> None:
        if message.run_id != self.run_id:
            return
        self.running = False
        r = message.report
        self.refinement = r
        b, a = r["before"], r["after"]
        self.notify(f"#{r['candidate_id']} refined in {r['seconds']:.1f} s ({r['n_evals']} evals): "
                    f"score {b['score']:.4f} -> {a['score']:.4f}, DTW {b['dtw']:.3f} -> {a['dtw']:.3f}, "
                    f"L_smooth {b['l_smooth']:.4f} -> {a['l_smooth']:.4f} (enter: details)",
                    title="refined" if r["improved"] else "no improvement", timeout=10)

    def on_worker_state_changed(self, event: Worker.StateChanged) -> None:
        if event.worker is not self._worker:
            return
        if event.state == WorkerState.ERROR:
            self.running = False
            self._revert()
            exc = event.worker.error
            text = str(exc) if isinstance(exc, (ValueError, OSError)) else f"{type(exc).__name__}: {exc}"
            self.notify(" ".join(text.split()), title="engine", severity="error", timeout=10, markup=False)

    def _revert(self) -> None:
        """Back to the shown pool's strategy and generator (after a cancel or an error)."""
        if self.settings is not None:
            self.set_reactive(SmoothSynthApp.strategy, self.settings.strategy)
            self.set_reactive(SmoothSynthApp.generator_name, self.settings.generator)
        self.update_status()

    def watch_running(self, running: bool) -> None:
        self.main.set_busy(running, self.progress)
        self.update_status()
        self.refresh_bindings()

    # ---- re-selection (UI thread) --------------------------------------------------------

    def watch_preset(self, preset: str | None) -> None:
        if preset is not None:
            self.set_reactive(SmoothSynthApp.w_c, PRESETS[preset])
        self.reselect()

    def watch_w_c(self) -> None:
        self.reselect()

    def watch_alpha(self) -> None:
        self.reselect()

    def reselect(self, *, new: bool = False) -> None:
        """Re-select the cached pool at the current weights, alpha and pick; redraw."""
        if self.base_pool is None:
            self.update_status()
            return
        t0 = time.perf_counter()
        pool = self.base_pool.reweight(weights=self.w_c, alpha=self.alpha)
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
        parts = [self.curve_path.name, self.strategy, self.generator_name, w, f"alpha {self.alpha:g}"]
        if self.pool is not None:
            parts.append(f"{len(self.pool)} cand {sum(self.pool.dropped.values())} dropped")
        if self.user_pick is not None:
            parts.append(f"pick #{self.user_pick}")
        if self.running:
            parts.append("running")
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
            return self.running
        if action in ("play", "frame") and not self.main.mechanism.display:
            return False  # the mechanism view is hidden (m shows it)
        if action in ("export", "pick", "details") and self.pool is None:
            return None  # shown greyed out until there is a pool
        if action == "refine" and (self.pool is None or self.pool.selected is None or self.running):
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
        if not self.running:
            return
        if self._worker is not None:
            self._worker.cancel()
        self.run_id += 1  # whatever the thread still posts is stale now
        self.running = False
        self._revert()
        self.notify("run cancelled", severity="warning")

    def action_refine(self) -> None:
        if self.pool is None or self.pool.selected is None:
            return
        self.run_id += 1
        self.progress = "refining"
        self.running = True
        self._worker = self._refine(self.run_id, self.pool)


_MAIN_ACTIONS = {b.action.split("(")[0] for b in SmoothSynthApp.BINDINGS} | {"details"}
"""App actions that only make sense on the main screen (check_action hides them in dialogs)."""
