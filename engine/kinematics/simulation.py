"""Forward kinematics of the 24 types: `simulate` one mechanism, `simulate_batch` many.

The kernels live in `engine.kinematics.kernel` (the generic plan interpreter, every type) and
`engine.kinematics.generated` (a fused kernel per type, generated from its plan, bit-identical
to the generic one and 1.3-3.5x as fast); this module turns
joints into the solver's internal pose (adding the RRRP slider pin), picks the kernel and
wraps results in frozen dataclasses. A batch of at least FUSED_MIN_BATCH mechanisms runs on
the fused kernel; smaller ones (single motions, candidate pools) on the generic kernel, which
is as fast at that size and spares each type's first call its own compilation (seconds,
once per machine: numba caches it), in its serial form (`simulate_serial`: one compilation
for every type, several times faster to compile than the parallel `simulate_many`, which a
large batch with fused=False runs).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from engine.kinematics.kernel import simulate_many, simulate_serial
from engine.kinematics.mechanism import Mechanism, MechanismError, valid_mask, validate
from engine.kinematics.topologies import get_plan, get_topology

FUSED_MIN_BATCH = 256


@dataclass(frozen=True)
class Motion:
    """A simulated motion.

    poses: (n_valid, n_joints, 2) float64, user units, ordered by crank angle.
    crank_angles: (n_valid,) float64, radians, counter-clockwise, 0 at the initial pose.
    closed: True when the crank turned a full revolution (then n_valid == steps).
    coupler: (n_valid, 2) the coupler joint's path (the coupler curve).
    """

    mech_type: str
    poses: np.ndarray
    crank_angles: np.ndarray
    closed: bool

    @property
    def coupler(self) -> np.ndarray:
        return self.poses[:, get_topology(self.mech_type).coupler]

    @property
    def n_valid(self) -> int:
        return int(self.poses.shape[0])

    @property
    def moves(self) -> bool:
        """True when the mechanism reached at least 4 crank angles (enough to score)."""
        return self.n_valid >= 4


@dataclass(frozen=True)
class BatchMotion:
    """Many motions of one type.

    poses: (N, steps, k, 2) float64 of the joints `joint_ids` (all n_joints by default, the
    coupler alone with coupler_only), NaN past n_valid[i] (and for invalid inputs).
    n_valid: (N,) int64, 0 for an input that failed validation. n_backward: (N,) int64, the
    poses before the initial one (pose k of mechanism i has crank angle
    (k - n_backward[i]) * 2 pi / steps). closed: (N,) bool.
    """

    mech_type: str
    poses: np.ndarray
    n_valid: np.ndarray
    n_backward: np.ndarray
    closed: np.ndarray
    joint_ids: tuple[int, ...]

    @property
    def coupler(self) -> np.ndarray:
        """(N, steps, 2) coupler paths, NaN past n_valid."""
        return self.poses[:, :, self.joint_ids.index(get_topology(self.mech_type).coupler)]

    def motion(self, i: int) -> Motion:
        """Mechanism i's motion as a Motion (needs all joints: not with coupler_only)."""
        if len(self.joint_ids) != get_topology(self.mech_type).n_joints:
            raise ValueError("motion() needs every joint; simulate without coupler_only")
        nv, steps = int(self.n_valid[i]), self.poses.shape[1]
        angles = (np.arange(nv) - self.n_backward[i]) * (2 * np.pi / steps)
        return Motion(self.mech_type, self.poses[i, :nv].copy(), angles, bool(self.closed[i]))


@lru_cache(maxsize=8)
def _angle_table(steps: int) -> tuple[np.ndarray, np.ndarray]:
    k = np.arange(steps) * (2 * np.pi / steps)
    c, s = np.cos(k), np.sin(k)
    c.setflags(write=False)
    s.setflags(write=False)
    return c, s


def internal_pose(mech_type: str, joints: np.ndarray) -> np.ndarray:
    """The solver's initial pose (..., n_internal, 2): joints plus the RRRP slider pin."""
    plan = get_plan(mech_type)
    n = get_topology(mech_type).n_joints
    if plan.n_internal == n:
        return np.ascontiguousarray(joints, dtype=np.float64)
    out = np.empty(joints.shape[:-2] + (plan.n_internal, 2))
    out[..., :n, :] = joints
    out[..., 5, :] = 0.5 * (joints[..., 2, :] + joints[..., 3, :])  # slider starts mid-slot
    return out


def _check_steps(steps: int) -> int:
    if int(steps) != steps or steps < 4:
        raise ValueError(f"steps must be an integer >= 4, got {steps!r}")
    return int(steps)


def simulate(mech_type: str | Mechanism, joints: np.ndarray | None = None, steps: int = 360) -> Motion:
    """Simulate one mechanism over its input motion.

    mech_type: a type name with joints (n, 2) in user units, or a Mechanism (joints None).
    steps: poses per crank revolution (the crank turns 360/steps degrees per step).
    Raises MechanismError for invalid joints. A mechanism that cannot move returns a Motion
    with only its initial pose (`moves` False).
    """
    steps = _check_steps(steps)
    if isinstance(mech_type, Mechanism):  # validated when it was constructed
        mech_type, joints = mech_type.mech_type, mech_type.joints
    else:
        joints = np.asarray(joints, dtype=np.float64)
        validate(mech_type, joints)
    batch = simulate_batch(mech_type, joints[None], steps, check=False)
    nv, nb, closed = int(batch.n_valid[0]), int(batch.n_backward[0]), bool(batch.closed[0])
    poses = batch.poses[0]
    angles = (np.arange(nv) - nb) * (2 * np.pi / steps)
    return Motion(mech_type, poses[:nv].copy(), angles, bool(closed))


def _fused_kernel(mech_type: str):
    """The type's fused kernel; the module loads on first use."""
    from engine.kinematics.generated import KERNELS

    return KERNELS[mech_type]


def simulate_batch(mech_type: str, joints: np.ndarray, steps: int = 360, *,
                   check: bool = True, coupler_only: bool = False,
                   fused: bool | None = None) -> BatchMotion:
    """Simulate N mechanisms of one type in one numba call (parallel from FUSED_MIN_BATCH rows).

    joints: (N, n, 2) float64, user units. Rows that fail validation get n_valid 0 (no
    exception; the rules of `engine.mechanism.validate`, vectorized). check=False checks only
    finiteness (the caller guarantees distinct joints). coupler_only=True records only the
    coupler joint (a fifth of the output for a four-bar: faster when only paths are needed).
    fused: run the type's fused kernel (True), the generic one (False), or choose by batch
    size (None: fused from FUSED_MIN_BATCH rows); the results are identical.
    """
    try:
        n = get_topology(mech_type).n_joints
    except KeyError as exc:
        raise MechanismError(str(exc.args[0])) from None
    steps = _check_steps(steps)
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (n, 2):
        raise MechanismError(f"{mech_type}: joints must be (N, {n}, 2), got {joints.shape}")
    plan = get_plan(mech_type)
    ok = valid_mask(mech_type, joints) if check else np.isfinite(joints).all(axis=(1, 2))
    inits = internal_pose(mech_type, np.where(ok[:, None, None], joints, 0.0))
    ids = (get_topology(mech_type).coupler,) if coupler_only else tuple(range(n))
    poses = np.empty((joints.shape[0], steps, len(ids), 2))  # the kernel writes every element
    cos_t, sin_t = _angle_table(steps)
    inits, out_idx = np.ascontiguousarray(inits), np.array(ids, np.int64)
    if fused is None:
        fused = joints.shape[0] >= FUSED_MIN_BATCH
    if fused:
        n_valid, n_back, closed = _fused_kernel(mech_type)(
            plan.ops, plan.block_pairs, plan.triangles, inits, ok, cos_t, sin_t, out_idx, poses)
    else:
        generic = simulate_serial if joints.shape[0] < FUSED_MIN_BATCH else simulate_many
        n_valid, n_back, closed = generic(plan.ops, plan.block_joints, plan.block_pairs,
                                          plan.triangles, inits, ok, cos_t, sin_t, out_idx, poses)
    return BatchMotion(mech_type, poses, n_valid, n_back, closed, ids)
