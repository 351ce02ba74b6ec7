"""The app's engine work: one exclusive thread worker per kind, messages up, state on the app.

- `start_run` synthesizes a pool in the "engine" worker: the raw pool (the generator's
  placements, the paper's pipeline) and the aligned one, posted together as `PoolReady`; then,
  in the same worker, `refine_k` of the aligned pool's best candidates are refined for the
  weights of the moment (`engine.synthesis.fidelity.refine_top`: six screened per refined
  one), each posting `Refined` as it finishes (the rows appear one by one).
- `refine_highlighted` (`r`) refines one candidate in the "refine" worker and selects the
  result if it scores better.
Every message carries the run id; the app drops those of a stale run (cancelled with
escape, or superseded by another run). Worker errors become notifications.
"""

from __future__ import annotations

import contextlib
import time
from pathlib import Path

from textual import work
from textual.worker import Worker, WorkerState, get_current_worker

from tui.messages import PoolReady, Refined, RunProgress, RunSettings

REFINE_K = 3


def retrieval_ready() -> bool:
    """Whether the default retrieval database is built (cached on disk or loaded)."""
    from engine.synthesis import retrieval

    return retrieval.cache_path().is_file() or bool(retrieval.loaded())
RETRIEVAL = type("Retrieval", (), {"__repr__": lambda self: "RETRIEVAL"})()
"""The generators' spec for engine.synthesis.retrieval (nearest neighbours; its database is built once)."""
HYBRID = type("Hybrid", (), {"__repr__": lambda self: "HYBRID"})()
"""The generators' spec for the model and the retrieval database in one pool."""


class Cancelled(Exception):
    """Raised inside a progress callback to stop a cancelled run's long build."""


class EngineRuns:
    """A mixin of `SmoothSynthApp` (tui.app): the workers and their message handlers."""

    # ---- synthesis -----------------------------------------------------------------------

    def start_run(self, curve: Path | None = None) -> None:
        """Synthesize a pool for the curve (default: the current one) in the worker."""
        settings = RunSettings(Path(curve) if curve is not None else self.curve_path,
                               self.strategy, self.generator_name, self.seed)
        self.run_id += 1
        self.progress = "starting"
        self.refining = ""
        self.running = True
        self._worker = self._synthesize(self.run_id, settings, self.generators[settings.generator],
                                        self.w_c, self.alpha)

    def _retrieval(self, run_id: int, worker, background: bool = False):
        """The retrieval generator, its database built (first use only) or loaded, with progress."""
        from engine.synthesis.retrieval import get_retrieval

        def progress(done: int, total: int) -> None:
            if worker.is_cancelled:
                raise Cancelled
            self.post_message(RunProgress(run_id, f"building the retrieval database (once) {done}/{total}",
                                          background))

        self.post_message(RunProgress(run_id, "loading the retrieval database", background))
        return get_retrieval(progress=progress)

    def _resolve(self, run_id: int, spec, worker):
        """The generator (or list of generators) of a spec, built or loaded with progress; for
        HYBRID while the retrieval database is not built yet, the model alone (the caller
        adds the database's candidates when it is there)."""
        from engine.synthesis.generators import get_generator

        if hasattr(spec, "decode"):
            return spec
        if spec is RETRIEVAL:
            return self._retrieval(run_id, worker)
        self.post_message(RunProgress(run_id, "loading the model"))
        model = get_generator(None if spec is HYBRID else spec)  # FileNotFoundError / ModelFileError
        if spec is not HYBRID:
            return model
        if not retrieval_ready():
            return model
        return [model, self._retrieval(run_id, worker)]

    @work(thread=True, exclusive=True, group="engine", exit_on_error=False)
    def _synthesize(self, run_id: int, settings: RunSettings, spec, w_c: float, alpha: float):
        import engine

        worker = get_current_worker()
        t0 = time.perf_counter()
        self.post_message(RunProgress(run_id, f"loading {settings.curve.name}"))
        points = engine.load_curve(settings.curve)
        warm = None
        if not getattr(self, "kernels_ready", False):  # the first run compiles or loads them;
            # on a cold cache a second process starts compiling DTW while the model loads
            warm = engine.WarmUp(lambda phase: self.post_message(RunProgress(run_id, f"{phase} (first run only)")))
        with warm if warm is not None else contextlib.nullcontext():
            gen = self._resolve(run_id, spec, worker)
            if warm is not None and not worker.is_cancelled:
                warm.pool()
            if worker.is_cancelled:
                return
            staged = spec is HYBRID and not isinstance(gen, list)
            run = (run_id, t0, settings, worker)
            pools = self._pools(run, points, gen, w_c, alpha, staged, warm)
        if pools is None:
            return
        wait = "the model's candidates; waiting for the retrieval database" if staged else ""
        self.post_message(PoolReady(run_id, pools, settings, time.perf_counter() - t0, partial=wait))
        if staged:  # the model's candidates are on screen: now the database, then both
            gen = [gen, self._retrieval(run_id, worker, background=True)]
            pools = self._pools(run, points, gen, w_c, alpha, True, None)
            if pools is None:
                return
            self.post_message(PoolReady(run_id, pools, settings, time.perf_counter() - t0))
        self._refine_top(run_id, pools["aligned"], worker)

    def _pools(self, run, points, gen, w_c, alpha, background, warm) -> dict | None:
        """{'raw': the synthesized pool, 'aligned': it aligned}, or None once cancelled.

        run: (run_id, start time, settings, worker). warm: None, or the first run's
        `engine.WarmUp` with its `pool` stage done; on a cold cache the raw pool then goes on
        screen first (PoolReady, partial) while the alignment's kernels compile."""
        import engine
        from engine.synthesis.fidelity import align_parts

        run_id, t0, settings, worker = run
        raw = engine.synthesize(points, strategy=settings.strategy, generator=gen, weights=w_c,
                                alpha=alpha, seed=settings.seed, align=False,
                                progress=lambda phase: self.post_message(RunProgress(run_id, phase, background)))
        if worker.is_cancelled:
            return None
        if warm is not None:
            if warm.cold:  # seconds to compile: the raw pool goes on screen meanwhile
                self.post_message(PoolReady(run_id, {"raw": raw}, settings, time.perf_counter() - t0,
                                            partial="aligning (first run: compiling the alignment)"))
                warm.progress = lambda phase: self.post_message(
                    RunProgress(run_id, f"aligning: {phase} (first run only)", True))
                background = True
            warm.fidelity()  # on a warm cache: loaded, milliseconds
            self.kernels_ready = True
            if worker.is_cancelled:
                return None
        self.post_message(RunProgress(run_id, "aligning", background))
        aligned = raw.rebuilt(align_parts(raw.parts(), raw.target, invariant=raw.dtw_mode == "invariant",
                                          steps=raw.steps), aligned=True)
        return None if worker.is_cancelled else {"raw": raw, "aligned": aligned}

    def _refine_top(self, run_id: int, pool, worker) -> None:
        """Refine the pool's `refine_k` most promising candidates (`refine_top`: screened,
        then refined), posting each result as it finishes (worker thread)."""
        from engine.synthesis.fidelity import refine_order, refine_top

        total = min(self.refine_k, len(refine_order(pool)))
        if not total:  # nothing to refine: say so, so the status line stops waiting
            self.post_message(Refined(run_id, "aligned", -1, None, 0, 0, pick=False))
            return
        done = 0
        for done, (index, refined) in enumerate(
                refine_top(pool, self.refine_k, cancelled=lambda: worker.is_cancelled), 1):
            self.post_message(Refined(run_id, "aligned", pool.candidates[index].id, refined, done,
                                      total, pick=False))
        if done < total and not worker.is_cancelled:  # fewer starts could be refined: finish
            self.post_message(Refined(run_id, "aligned", -1, None, total, total, pick=False))

    # ---- one refinement (r) ----------------------------------------------------------------

    def refine_highlighted(self) -> None:
        """Refine the highlighted candidate of the shown pool in the "refine" worker."""
        pool = self.pool
        index = next((i for i, c in enumerate(pool.candidates) if c.id == self.highlighted), None)
        if index is None:
            return
        self.refining = f"refining #{pool.candidates[index].id}"
        self.update_status()
        self._refine_one(self.run_id, self.mode, pool, index)

    @work(thread=True, exclusive=True, group="refine", exit_on_error=False)
    def _refine_one(self, run_id: int, mode: str, pool, index: int):
        from engine.synthesis.fidelity import refine_one

        refined = refine_one(pool, index)
        if not get_current_worker().is_cancelled:
            self.post_message(Refined(run_id, mode, pool.candidates[index].id, refined, 1, 1, pick=True))

    # ---- messages --------------------------------------------------------------------------

    def on_run_progress(self, message: RunProgress) -> None:
        if message.run_id != self.run_id:
            return
        if message.background:  # a pool is on screen; more work for this run goes on
            self.refining = message.text
            self.update_status()
        elif self.running:
            self.progress = message.text
            self.main.set_busy(True, message.text)
            self.update_status()

    def on_pool_ready(self, message: PoolReady) -> None:
        if message.run_id != self.run_id:
            return  # stale: cancelled or superseded
        first = not self.base_pools
        self.running = False
        self.base_pools, self.settings = dict(message.pools), message.settings
        self.curve_path = message.settings.curve
        self.user_pick = None
        if message.partial:
            self.refining = message.partial
        else:
            self.refining = (f"refining 0/{self.refine_k}" if self.refine_k and len(message.pools["aligned"])
                             else "")
        self.timings["last_run"] = message.wall
        self.reselect(new=True)
        if first:
            self.call_after_refresh(self._record, "first_screen", self._t_created)
        if not len(message.pools["raw"]):
            lost = ", ".join(f"{k} {v}" for k, v in message.pools["raw"].dropped.items() if v)
            self.notify(f"no candidate survived ({lost})", severity="warning")

    def on_refined(self, message: Refined) -> None:
        if message.run_id != self.run_id or message.mode not in self.base_pools:
            return
        base = self.base_pools[message.mode]
        done = message.done == message.total
        self.refining = "" if done else f"refining {message.done}/{message.total}"
        new_id = None
        if message.refined is not None:
            from engine.synthesis.fidelity import add_refined

            self.base_pools[message.mode], new = add_refined(base, message.refined)
            new_id = new.id
        if message.pick:
            self._picked_refinement(message, new_id)
        if message.mode == self.mode and new_id is not None:
            self.reselect(new=True)
        else:
            self.update_status()

    def _picked_refinement(self, message: Refined, new_id: int | None) -> None:
        """`r`'s result: selected if it scores better than the candidate it started from."""
        if new_id is None:
            self.notify(f"#{message.parent}: refinement found no better mechanism", title="refine")
            return
        pool = self.base_pools[message.mode].reweight(weights=self.w_c, alpha=self.alpha)
        score = {c.id: c.score for c in pool.candidates}
        if score[new_id] < score[message.parent]:
            self.user_pick = new_id
        new = next(c for c in pool.candidates if c.id == new_id)
        self.notify(f"#{message.parent} -> #{new_id}: DTW {new.dtw:.3f}, L_smooth {new.l_smooth:.4f}",
                    title="refined", markup=False)

    def on_worker_state_changed(self, event: Worker.StateChanged) -> None:
        if event.state != WorkerState.ERROR or event.worker.group not in ("engine", "refine"):
            return
        if event.worker is self._worker:
            self.running = False
            self._revert()
        self.refining = ""
        exc = event.worker.error
        if isinstance(exc, Cancelled):
            return
        text = str(exc) if isinstance(exc, (ValueError, OSError)) else f"{type(exc).__name__}: {exc}"
        self.notify(" ".join(text.split()), title="engine", severity="error", timeout=10, markup=False)
        self.update_status()

    def _revert(self) -> None:
        """Back to the shown pool's strategy and generator (after a cancel or an error)."""
        if self.settings is not None:
            self.set_reactive(type(self).strategy, self.settings.strategy)
            self.set_reactive(type(self).generator_name, self.settings.generator)
        self.update_status()

    def watch_running(self, running: bool) -> None:
        self.main.set_busy(running, self.progress)
        self.update_status()
        self.refresh_bindings()
