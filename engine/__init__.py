"""smoothsynth's engine: all computation, no user interface.

The public API below is lazy (PEP 562): `import engine` loads no numba, torch or textual; a
name's module is imported the first time the name is used (`engine.simulate` loads the
simulator, `engine.synthesize` the pipeline, ...).

Layers, each importing only from the ones below it (checked by import-linter, pyproject.toml):
evaluation > synthesis > model > kinematics, curves, metrics > options, atomic.
"""

from __future__ import annotations

import importlib

from engine.runtime import use_source_keyed_cache

use_source_keyed_cache()  # numba's cache, keyed by the engine's sources (engine.runtime)

_EXPORTS = {
    "engine.kinematics.topologies": ("TYPES", "get_topology"),
    "engine.kinematics.mechanism": ("Mechanism", "MechanismError", "format_dsl", "parse_dsl"),
    "engine.kinematics.simulation": ("BatchMotion", "Motion", "simulate", "simulate_batch"),
    "engine.curves.geometry": (
        "Affine", "Normalization", "eval_bspline", "fit_bspline", "is_closed", "normalization",
        "resample_arclength", "target_points",
    ),
    "engine.curves.io": ("load_curve",),
    "engine.curves.errors": ("CurveError",),
    "engine.metrics.dtw": ("dtw", "dtw_align", "dtw_batch"),
    "engine.metrics.smoothness": (
        "Smoothness", "smoothness", "smoothness_batch", "smoothness_loss", "sparc", "speed_metric",
        "speed_profile", "transmission_angle",
    ),
    "engine.synthesis.selection": ("PRESETS", "Weights", "pareto_front", "scores", "select", "weights_for"),
    "engine.synthesis.pool": ("Candidate", "Pool"),
    "engine.synthesis.sampling": ("AFFINE_GRID", "CRANK_GRID", "DENSE_GRID", "GridPoint"),
    "engine.synthesis.pipeline": ("get_generator", "synthesize"),
    "engine.synthesis.warmup": ("WarmUp", "warm_up"),
    "engine.model.generator": ("load_generator",),
}

_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = sorted(_WHERE)


def __getattr__(name: str):
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'engine' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later lookups skip __getattr__
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
