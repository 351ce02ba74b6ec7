"""How to draw a linkage: which points are fixed, which form links, where the slots run.

`linkage_geometry(mech_type)` depends only on the type (its topology); `linkage_points` turns
a pose of the given joints into the points the geometry's indices refer to. Every view of a
mechanism (SVG, DXF, the TUI's mechanism view) draws from these two.

Drawing points are the type's given joints (`Topology.n_joints`) followed, for the two slider
types, by one helper point 5, rigid with the coupler (joints 1 and 4) and starting at the
midpoint of joints 2 and 3:
- RRRP: point 5 is the slider pin; it slides on the ground line through joints 2 and 3.
  The coupler is the ternary link (1, 4, 5); (2, 3) is the slider's guide, fixed to the frame.
- RRPR: point 5 is a point of the coupler's slot; the slot always runs through ground joint 2
  (the pivoting block) and joint 3 (carried by the block), so point 5 stays on the line
  through joints 2 and 3. The coupler is (1, 4, 5); the block is the link (2, 3).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from engine.kinematics.topologies import get_topology

SLIDER_POINT = 5  # the helper point of RRRP and RRPR (module docstring)


@dataclass(frozen=True)
class LinkageGeometry:
    """A type's drawing: indices into the drawing points of `linkage_points`.

    ground: tuple of int, joints fixed to the frame (drawn with a ground symbol)
    links: tuple of int tuples, each link's points, 2 for a binary link (a bar), 3 for a
        ternary one (a triangle); the frame itself is not a link
    coupler: int, the coupler (tracer) joint
    sliders: tuple of (slider point, line point a, line point b): the slider point stays on
        the straight line through a and b (draw the slot from a to b); empty for revolute types
    """

    ground: tuple[int, ...]
    links: tuple[tuple[int, ...], ...]
    coupler: int
    sliders: tuple[tuple[int, int, int], ...]

    @property
    def n_points(self) -> int:
        """Number of drawing points (given joints plus helper points)."""
        return 1 + max(max(link) for link in self.links)

    @property
    def ternary(self) -> tuple[tuple[int, ...], ...]:
        """The links with three points."""
        return tuple(link for link in self.links if len(link) == 3)


@cache
def linkage_geometry(mech_type: str) -> LinkageGeometry:
    """The drawing of type `mech_type`; raises KeyError naming the known types otherwise."""
    topo = get_topology(mech_type)
    if topo.kind == "revolute":
        return LinkageGeometry(topo.ground, topo.links, topo.coupler, ())
    links = []
    for link in topo.links:  # the coupler keeps one helper point, the slot point 5
        kept = tuple(j for j in link if j < topo.n_joints or j == SLIDER_POINT)
        links.append(kept)
    return LinkageGeometry(topo.ground, tuple(links), topo.coupler, ((SLIDER_POINT, 2, 3),))


def linkage_points(mech_type: str, joints: np.ndarray, poses: np.ndarray | None = None) -> np.ndarray:
    """Drawing points (..., n_points, 2) of poses (..., n_joints, 2), user units.

    joints: (n_joints, 2) the mechanism's initial pose (it fixes where helper points sit on
    the coupler). poses: (..., n_joints, 2) any poses of the same mechanism (e.g.
    `Motion.poses`); None means the initial pose. Revolute types return the poses as they are.
    """
    joints = np.asarray(joints, dtype=np.float64)
    poses = joints if poses is None else np.asarray(poses, dtype=np.float64)
    topo = get_topology(mech_type)
    if topo.kind == "revolute":
        return poses.copy()
    # the helper point in the coupler's frame (origin joint 1, axis towards joint 4)
    axis0 = joints[4] - joints[1]
    axis0 = axis0 / np.hypot(*axis0)
    rel = 0.5 * (joints[2] + joints[3]) - joints[1]
    along = rel @ axis0
    across = axis0[0] * rel[1] - axis0[1] * rel[0]
    axis = poses[..., 4, :] - poses[..., 1, :]
    axis = axis / np.hypot(axis[..., 0], axis[..., 1])[..., None]
    normal = np.stack([-axis[..., 1], axis[..., 0]], axis=-1)
    helper = poses[..., 1, :] + along * axis + across * normal
    return np.concatenate([poses, helper[..., None, :]], axis=-2)
