"""The sampling grids of the candidate pool (paper Sections 3.2-3.3), as data.

A `GridPoint` is one query of the generator: its `strategy` name, its grid `params` (what a
table or CSV shows), an `affine` placement of the canonical input curve (or None: the curve as
it is) and a `crank` prefix (r, theta) (or None: the crank pin is sampled freely).

- `AFFINE_GRID` (56): rotations 0, 45, ..., 315 degrees (outer) x translations (0, 0),
  (0.3, 0), (-0.3, 0), (0, 0.3), (0, -0.3), (0.3, 0.3), (-0.3, -0.3) (inner) of the input in
  the canonical frame: ``C~ = R_theta C + t`` (`engine.curves.geometry.Affine`); the decoded mechanism
  is mapped back by the inverse transform. params: rotation_deg, tx, ty.
- `CRANK_GRID` (56): crank prefixes p(r, theta) = (r cos theta, r sin theta) (canonical units,
  relative to the crank's ground pivot) over radii 0.125, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0
  (outer) x angles 0, 45, ..., 315 degrees (inner), decoded from the untransformed curve.
  params: crank_r, crank_theta_deg.
- `combined` (112): `AFFINE_GRID` then `CRANK_GRID`; each point keeps its own strategy name.
- `DENSE_GRID` (224): every affine placement (outer, in `AFFINE_GRID` order) x the crank
  prefixes p(r, 0) for r in `DENSE_RADII` = 0.25, 0.5, 1.0, 2.0 (inner). Why this subset:
  a prefix's angle is measured in the transformed frame, so rotation phi with crank angle
  theta is, relative to the curve, the crank angle theta - phi; the 8 rotations already sweep
  all 8 relative crank angles, and a second angle axis would mostly repeat queries. The crank
  length is the dimension the affine grid lacks; four radii a factor of 2 apart span the
  paper's range [0.125, 2] closely at 4 x 56 = 224 queries (twice the combined pool's
  decoding cost, against 56 x 56 = 3136 for the full product). params: rotation_deg, tx, ty,
  crank_r, crank_theta_deg.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from engine.curves.geometry import Affine

__all__ = [
    "AFFINE_GRID", "CRANK_GRID", "COMBINED_GRID", "DENSE_GRID", "DENSE_RADII", "GRIDS",
    "PARAM_NAMES", "RADII", "ROTATIONS_DEG", "ANGLES_DEG", "STRATEGIES", "TRANSLATIONS",
    "GridPoint", "grid",
]

ROTATIONS_DEG = (0, 45, 90, 135, 180, 225, 270, 315)
TRANSLATIONS = ((0.0, 0.0), (0.3, 0.0), (-0.3, 0.0), (0.0, 0.3), (0.0, -0.3), (0.3, 0.3),
                (-0.3, -0.3))
RADII = (0.125, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0)
ANGLES_DEG = (0, 45, 90, 135, 180, 225, 270, 315)
DENSE_RADII = (0.25, 0.5, 1.0, 2.0)

PARAM_NAMES = ("rotation_deg", "tx", "ty", "crank_r", "crank_theta_deg")
"""Every grid parameter any strategy records, in CSV column order."""


@dataclass(frozen=True)
class GridPoint:
    """One generator query of a sampling grid.

    strategy: str, 'affine', 'crank' or 'dense'
    params: read-only mapping name -> float, the grid parameters (names from PARAM_NAMES;
        rotation_deg and crank_theta_deg in degrees, tx, ty and crank_r canonical units)
    affine: Affine placement of the canonical input curve, or None (the curve as it is)
    crank: (r, theta) crank prefix, r canonical units, theta radians, or None (sampled freely)
    """

    strategy: str
    params: Mapping[str, float]
    affine: Affine | None = None
    crank: tuple[float, float] | None = None

    def __post_init__(self):
        object.__setattr__(self, "params", MappingProxyType(dict(self.params)))

    def __hash__(self):
        return hash((self.strategy, tuple(self.params.items()), self.affine, self.crank))

    def __eq__(self, other):
        if not isinstance(other, GridPoint):
            return NotImplemented
        return (self.strategy == other.strategy and dict(self.params) == dict(other.params)
                and self.affine == other.affine and self.crank == other.crank)


def _affine(rot_deg: float, t: tuple[float, float]) -> Affine:
    return Affine(math.radians(rot_deg), t)


def _affine_params(rot_deg, t) -> dict:
    return {"rotation_deg": float(rot_deg), "tx": float(t[0]), "ty": float(t[1])}


def _crank_params(r, theta_deg) -> dict:
    return {"crank_r": float(r), "crank_theta_deg": float(theta_deg)}


AFFINE_GRID: tuple[GridPoint, ...] = tuple(
    GridPoint("affine", _affine_params(rot, t), _affine(rot, t), None)
    for rot in ROTATIONS_DEG for t in TRANSLATIONS)

CRANK_GRID: tuple[GridPoint, ...] = tuple(
    GridPoint("crank", _crank_params(r, a), None, (float(r), math.radians(a)))
    for r in RADII for a in ANGLES_DEG)

COMBINED_GRID: tuple[GridPoint, ...] = AFFINE_GRID + CRANK_GRID

DENSE_GRID: tuple[GridPoint, ...] = tuple(
    GridPoint("dense", {**_affine_params(rot, t), **_crank_params(r, 0)}, _affine(rot, t),
              (float(r), 0.0))
    for rot in ROTATIONS_DEG for t in TRANSLATIONS for r in DENSE_RADII)

GRIDS: Mapping[str, tuple[GridPoint, ...]] = MappingProxyType({
    "affine": AFFINE_GRID, "crank": CRANK_GRID, "combined": COMBINED_GRID, "dense": DENSE_GRID,
})
STRATEGIES = tuple(GRIDS)

assert (len(AFFINE_GRID), len(CRANK_GRID), len(COMBINED_GRID), len(DENSE_GRID)) == (56, 56, 112, 224)


def grid(strategy: str) -> tuple[GridPoint, ...]:
    """The grid of a strategy name ('affine', 'crank', 'combined', 'dense'); ValueError else."""
    try:
        return GRIDS[strategy]
    except (KeyError, TypeError):
        raise ValueError(f"unknown strategy {strategy!r}; choose one of: {', '.join(STRATEGIES)}") from None


def describe(params) -> str:
    """A grid point in a few characters: R<rotation deg> (tx,ty) for affine, r<radius>@<deg>
    for a crank prefix (both for a dense point)."""
    parts = []
    if "rotation_deg" in params:
        parts.append(f"R{params['rotation_deg']:g} ({params['tx']:g},{params['ty']:g})")
    if "crank_r" in params:
        parts.append(f"r{params['crank_r']:g}@{params['crank_theta_deg']:g}")
    return " ".join(parts)
