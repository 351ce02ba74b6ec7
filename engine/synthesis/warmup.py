"""Compile, or load from numba's cache, the kernels a candidate pool runs, before it runs.

numba compiles each `@njit(cache=True)` kernel on its first call on a machine (seconds to tens
of seconds each, about a minute in all for a pool) and loads it from the cache after that
(milliseconds). `warm_up(progress)` runs `engine.synthesis.pipeline.synthesize` once on a
tiny problem (a 64-point circle, `STEPS` poses per revolution, two stored validation
mechanisms and no model: torch is not imported), so every kernel a pool's simulation,
scoring, alignment and refinement call is compiled with the argument types the pipeline gives it; a
user interface calls it first to say what the wait is. On a cold cache the DTW and
alignment kernels compile in a second process meanwhile (`compile_scoring`), so two cores
share the work. With a warm cache it costs milliseconds beyond the cache loads the first
pool would make anyway. `WarmUp` splits the same work in two stages (what a raw pool needs,
then alignment and refinement), so the TUI shows its first pool before the alignment's kernels
are ready.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

__all__ = ["DTW_READY", "PHASES", "STEPS", "WarmUp", "WarmUpGenerator", "compile_scoring", "warm_up"]

STEPS = 24  # poses per revolution of the warm-up run (kernel signatures do not depend on it)
PHASES = {"simulating": "compiling the simulator",
          "scoring": "compiling DTW",
          "aligning": "compiling the alignment",
          "refining": "compiling the refinement"}
"""synthesize's phase -> the phase name `warm_up` reports (each is first-run only)."""


class WarmUpGenerator:
    """`Generator.decode`'s contract without a model: rows 0 and 1 of every call are the
    stored tokens of validation mechanisms 0 and 1, the other rows are invalid (dropped)."""

    def __init__(self):
        from engine.model.make_valset import load

        self.tokens = load()["tokens"][:2]

    def decode(self, ctrl, closed, n=1, *, temperature=None, top_k=None, type_prefix=None,
               crank_prefix=None, seed=None):
        from engine.model import tokens

        rows = int(np.broadcast_to(np.asarray(n), (len(ctrl),)).sum())
        seq = np.repeat(self.tokens[:1], rows, axis=0)
        seq[:min(rows, 2)] = self.tokens[:min(rows, 2)]
        _, type_idx, joints = tokens.decode_batch(seq)
        joints[2:] = np.nan  # invalid joints: dropped before simulation
        return seq, type_idx, joints


DTW_READY = "dtw compiled"
"""The line `compile_scoring` prints once the DTW kernels are in the cache (it goes on with the
alignment's): the waiting process loads DTW from then on."""


def compile_scoring() -> None:
    """Compile (or load) the retrieval generator's distance and selection kernels, then the DTW and alignment
    kernels of a closed target's pool, with the argument types the pipeline gives them, on
    tiny inputs and without the simulator (what `warm_up` runs in a second process while it
    compiles the simulator). Prints DTW_READY before the alignment's."""
    from engine.metrics.dtw import dtw_batch
    from engine.synthesis.alignment import align_batch
    from engine.synthesis.nearest import smallest
    from engine.synthesis.pool import read_only
    from engine.synthesis.turning import turned_distances

    ones = np.ones((1, 2), np.float32)
    turned_distances(ones, ones, ones[0], np.empty_like(ones))  # a hybrid pool's first decode
    smallest(ones[0], 1)

    target = read_only(_circle())
    traj = read_only(_circle()[::3] * np.array([1.2, 0.8]) + 0.1)
    joints = np.array([[0.0, 0.0], [0.3, 0.0], [1.0, 0.9], [1.2, 0.0], [0.6, 1.4]])
    dtw_batch(target, [traj], invariant=True, closed=np.array([True]))
    print(DTW_READY, flush=True)
    align_batch(["RRRR"], [joints], [traj], [True], target, invariant=True, steps=STEPS)


class WarmUp:
    """`warm_up` in two stages, for a user interface that shows a pool before it is aligned.

    `pool()` compiles (or loads) what `synthesize(..., align=False, refine=0)` runs: the
    simulator and the scoring ("compiling the simulator", "compiling DTW"); `fidelity()` then
    what alignment and refinement add ("compiling the alignment", "compiling the
    refinement"). On a cold cache a second process (`compile_scoring`) compiles DTW and then
    the alignment while this one compiles the simulator; `pool()` waits for its DTW only.
    progress, processes: as `warm_up`'s. Each stage returns {phase name: seconds}. `cold`:
    the simulator was not in the cache (a first run on this machine: the stages compile). The
    second process starts at construction, so a caller can load its model meanwhile; used as
    a context manager, it is stopped on the way out if the stages did not end it.
    """

    def __init__(self, progress: Callable[[str], None] | None = None, *, processes: int = 2):
        from engine.kinematics.kernel import simulate_block

        self.progress = progress
        self.cold = _cold(simulate_block)  # nothing compiled yet: the stages take seconds
        self.helper = _start_helper() if processes > 1 and self.cold else None

    def close(self) -> None:
        """Stop the second process if it still runs (a caller that gives up before the stages)."""
        self._release(kill=True)

    def __enter__(self) -> WarmUp:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _release(self, kill: bool) -> None:
        """Wait for the second process to end (or stop it) and let it go."""
        if self.helper is None:
            return
        if kill:
            self.helper.kill()
        self.helper.wait()
        self.helper.stdout.close()
        self.helper = None

    def _say(self, marks: list, report: tuple[str, ...], phase: str) -> None:
        if phase == "scoring" and self.helper is not None:
            self.helper.stdout.readline()  # DTW_READY (or "" if it ended): DTW is in the cache
        if phase == "aligning":
            self._release(kill=False)  # the alignment's kernels are in the cache too
        if phase in PHASES:
            marks.append((phase, time.perf_counter()))
            if self.progress is not None and phase in report:
                self.progress(PHASES[phase])

    def _run(self, report: tuple[str, ...], **kw) -> dict[str, float]:
        from engine.synthesis.pipeline import synthesize

        marks: list[tuple[str, float]] = []
        synthesize(_circle(), strategy="affine", generator=WarmUpGenerator(), steps=STEPS,
                   progress=lambda phase: self._say(marks, report, phase), **kw)
        end = time.perf_counter()
        return {PHASES[name]: (marks[k + 1][1] if k + 1 < len(marks) else end) - t
                for k, (name, t) in enumerate(marks) if name in report}

    def pool(self) -> dict[str, float]:
        """Compile or load the simulator and the scoring (a raw pool's kernels)."""
        return self._run(("simulating", "scoring"), align=False, refine=0)

    def fidelity(self) -> dict[str, float]:
        """Compile or load the alignment and the refinement (after `pool`: the simulator and
        the scoring run again, loaded, unreported)."""
        return self._run(("aligning", "refining"), align=True, refine=1)


def warm_up(progress: Callable[[str], None] | None = None, *, processes: int = 2) -> dict[str, float]:
    """Compile or load every kernel of a pool's simulation, scoring, alignment and refinement.

    progress: called as progress(name) as each phase starts (the values of PHASES).
    processes: 2 compiles the DTW and alignment kernels (`compile_scoring`) in a second
    process (a child interpreter) while this one compiles the simulator, the numba cache handing them
    over; 1 compiles everything here. A second process is started only when the simulator's
    kernel is not in the cache yet (a cold cache).
    Returns {phase name: seconds}.
    """
    stages = WarmUp(progress, processes=processes)
    return {**stages.pool(), **stages.fidelity()}


def _circle(n: int = 64) -> np.ndarray:
    """(n, 2) points of the unit circle: the warm-up's tiny target."""
    angle = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return np.stack([np.cos(angle), np.sin(angle)], axis=1)


def _start_helper():
    """A child interpreter running compile_scoring (not multiprocessing: that would import
    the caller's __main__ again), with this process's environment and engine on its path."""
    import os
    import subprocess
    import sys

    root = str(Path(__file__).resolve().parents[2])
    path = os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)
    return subprocess.Popen([sys.executable, "-c", "from engine.synthesis.warmup import compile_scoring; "
                             "compile_scoring()"], env={**os.environ, "PYTHONPATH": path},
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)


def _cold(dispatcher) -> bool:
    """True when numba's cache holds no compiled version of the kernel (its index file)."""
    try:
        return not Path(dispatcher._cache._cache_file._index_path).exists()
    except AttributeError:  # a numba without this layout: assume warm (no second process)
        return False
