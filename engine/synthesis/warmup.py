"""Compile, or load from numba's cache, the kernels a candidate pool runs, before it runs.

numba compiles each `@njit(cache=True)` kernel on its first call on a machine (seconds to tens
of seconds each, about a minute in all for a pool) and loads it from the cache after that
(milliseconds). `warm_up(progress)` runs `engine.synthesis.pipeline.synthesize` once on a
tiny problem (a 64-point circle, `STEPS` poses per revolution, two stored validation
mechanisms and no model: torch is not imported), so every kernel a pool's simulation,
scoring, alignment and refinement call is compiled with the argument types the pipeline gives it; a
user interface calls it first to say what the wait is. With a warm cache it costs
milliseconds beyond the cache loads the first pool would make anyway.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

__all__ = ["PHASES", "STEPS", "WarmUpGenerator", "warm_up"]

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


def warm_up(progress: Callable[[str], None] | None = None) -> dict[str, float]:
    """Compile or load every kernel of a pool's simulation, scoring, alignment and refinement.

    progress: called as progress(name) as each phase starts (the values of PHASES).
    Returns {phase name: seconds}.
    """
    from engine.synthesis.pipeline import synthesize

    seconds: dict[str, float] = {}
    marks: list[tuple[str, float]] = []

    def say(phase: str) -> None:
        if phase in PHASES:
            marks.append((PHASES[phase], time.perf_counter()))
            if progress is not None:
                progress(PHASES[phase])

    angle = np.linspace(0.0, 2.0 * np.pi, 64, endpoint=False)
    circle = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    synthesize(circle, strategy="affine", generator=WarmUpGenerator(), steps=STEPS, refine=1,
               progress=say)
    end = time.perf_counter()
    for k, (name, t) in enumerate(marks):
        seconds[name] = (marks[k + 1][1] if k + 1 < len(marks) else end) - t
    return seconds
