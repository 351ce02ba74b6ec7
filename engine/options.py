"""The shared vocabulary of the engine and its interfaces, and the checks of user arguments.

The bottom layer: imports nothing of the engine. Every check raises ValueError with a message
fit to print as it is (one line, naming the argument and the accepted values).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from types import MappingProxyType

__all__ = [
    "DEFAULT_GENERATOR", "DEFAULT_PRESET", "DTW_MODES", "GENERATORS", "MIN_POSES", "PRESETS", "STRATEGIES",
    "check_alpha", "check_choice", "check_steps", "check_w_c",
]

STRATEGIES = ("affine", "crank", "combined", "dense")
"""Sampling strategies (`engine.synthesis.sampling.grid`): the paper's affine (8 rotations x 7
translations), crank (7 radii x 8 angles), both combined, and dense (affine x 4 crank radii)."""

PRESETS: Mapping[str, float] = MappingProxyType({"curve": 1.0, "balanced": 0.5, "smooth": 0.0})
"""Preset name -> w_c (w_s = 1 - w_c), as in the paper's preset table. Read-only."""

DEFAULT_PRESET = "balanced"

GENERATORS = ("model", "retrieval", "hybrid")
"""Mechanism generators: the trained Transformer, the retrieval database, both in one pool."""

DEFAULT_GENERATOR = "hybrid"
"""The product's generator (the CLI's, the TUI's and the study's default): the one whose curve
pick has the lowest median DTW after alignment and refinement on the tuning split
(`engine.evaluation.choose_generator`, record in engine/data/generator_choice.json)."""

DTW_MODES = ("plain", "invariant")
"""DTW as the paper (ends pinned), or minimized over start shifts and directions."""

MIN_POSES = 8
"""Poses a candidate needs to be scored (and the fewest crank steps a simulation may take)."""


def check_choice(name: str, value: object, choices) -> str:
    """`value` when it is one of `choices`; ValueError listing them otherwise."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"unknown {name} {value!r}; choose one of: {', '.join(choices)}")
    return value


def check_alpha(alpha: object) -> float:
    """L_smooth's CV_s weight as a float in [0, 1]; ValueError otherwise (NaN included)."""
    a = float(alpha)
    if not 0.0 <= a <= 1.0:
        raise ValueError(f"alpha must lie in [0, 1], got {alpha!r}")
    return a


def check_w_c(w_c: object) -> float:
    """The curve weight w_c as a float in [0, 1]; ValueError otherwise."""
    if isinstance(w_c, bool) or not isinstance(w_c, numbers.Real):
        raise ValueError(f"w_c must be a real number in [0, 1], got {w_c!r}")
    value = float(w_c)
    if not math.isfinite(value) or not 0.0 <= value <= 1.0:
        raise ValueError(f"w_c must be a finite number in [0, 1], got {w_c!r}")
    return value


def check_steps(steps: object) -> int:
    """Crank steps per revolution as an int >= MIN_POSES; ValueError otherwise."""
    if isinstance(steps, bool) or not isinstance(steps, numbers.Real) or int(steps) != steps \
            or steps < MIN_POSES:
        raise ValueError(f"steps must be an integer >= {MIN_POSES}, got {steps!r}")
    return int(steps)
