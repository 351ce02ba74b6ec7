"""smoothsynth's engine: all computation, no user interface.

The public API is re-exported here; later modules build on these names.
"""

from engine.curves import (
    Affine,
    CurveError,
    Normalization,
    eval_bspline,
    fit_bspline,
    is_closed,
    load_curve,
    normalization,
    resample_arclength,
    target_points,
)
from engine.dtw import dtw, dtw_align, dtw_batch
from engine.mechanism import Mechanism, MechanismError, format_dsl, parse_dsl
from engine.metrics import (
    Smoothness,
    smoothness,
    smoothness_batch,
    smoothness_loss,
    sparc,
    speed_metric,
    speed_profile,
    transmission_angle,
)
from engine.selection import PRESETS, Weights, pareto_front, scores, select, weights_for
from engine.pool import Candidate, Pool
from engine.model.generator import load_generator
from engine.pipeline import get_generator, synthesize
from engine.sampling import AFFINE_GRID, CRANK_GRID, DENSE_GRID, GridPoint
from engine.simulation import BatchMotion, Motion, simulate, simulate_batch
from engine.topologies import TYPES, get_topology

__all__ = [
    "TYPES", "get_topology", "Mechanism", "MechanismError", "format_dsl", "parse_dsl",
    "Motion", "BatchMotion", "simulate", "simulate_batch",
    "CurveError", "load_curve", "resample_arclength", "is_closed", "fit_bspline", "eval_bspline",
    "target_points", "Normalization", "normalization", "Affine",
    "dtw", "dtw_batch", "dtw_align", "Smoothness", "smoothness", "smoothness_batch",
    "smoothness_loss", "speed_profile", "speed_metric", "sparc", "transmission_angle",
    "PRESETS", "Weights", "weights_for", "scores", "select", "pareto_front",
    "synthesize", "get_generator", "load_generator", "Pool", "Candidate", "GridPoint",
    "AFFINE_GRID", "CRANK_GRID", "DENSE_GRID",
]
