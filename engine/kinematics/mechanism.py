"""Mechanism values (type + joint coordinates), their validation, and the MechaFormer DSL.

DSL grammar (shared/reference/README.md):
``<SOS> MECH_TYPE: <type> POINTS: P0 X: BIN_i Y: BIN_j P1 X: ... <EOS>`` where the points are
the joints other than the ground pivots 0 and 2 in joint order, each coordinate one of 200
uniform bins on [-10, 10] decoded to its centre, and ground joints 0 and 2 sit at (0, 0) and
(1, 0). Formatting a mechanism first moves it into that frame by the similarity transform
taking joint 0 to (0, 0) and joint 2 to (1, 0).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from functools import cache

import numpy as np
from numba import njit

from engine.kinematics.topologies import TYPES, get_topology

DSL_BINS = 200
DSL_RANGE = (-10.0, 10.0)
DSL_WIDTH = (DSL_RANGE[1] - DSL_RANGE[0]) / DSL_BINS


class MechanismError(ValueError):
    """A mechanism a user gave that cannot be simulated; the message is one printable line."""


@dataclass(frozen=True, eq=False)
class Mechanism:
    """A validated mechanism.

    mech_type: str, one of engine.TYPES
    joints: (n, 2) float64 read-only, user units, in column order of the type's incidence
        matrix (n the type's joint count)

    Construction validates: known type, the type's joint count, finite values, and no two
    joints of one link (or the two ground pivots) coincident; otherwise MechanismError.
    """

    mech_type: str
    joints: np.ndarray

    def __post_init__(self) -> None:
        joints = np.array(self.joints, dtype=np.float64)
        validate(self.mech_type, joints)
        joints.setflags(write=False)
        object.__setattr__(self, "joints", joints)

    def __eq__(self, other: object) -> bool:
        return (isinstance(other, Mechanism) and other.mech_type == self.mech_type
                and np.array_equal(other.joints, self.joints))

    def __hash__(self) -> int:
        return hash((self.mech_type, self.joints.tobytes()))

    @property
    def topology(self):
        return get_topology(self.mech_type)

    def link_lengths(self) -> dict[tuple[int, int], float]:
        """Distance between every pair of joints that share a link, in user units."""
        topo = self.topology
        out = {}
        for link in topo.links:
            given = [j for j in link if j < topo.n_joints]
            for i, a in enumerate(given):
                for b in given[i + 1:]:
                    out[(a, b)] = float(np.hypot(*(self.joints[a] - self.joints[b])))
        return out

    def size(self) -> float:
        """The largest distance of any joint from joint 0 (the mechanism's scale)."""
        return float(np.max(np.hypot(*(self.joints - self.joints[0]).T)))


@cache
def coincidence_pairs(mech_type: str) -> np.ndarray:
    """(k, 2) int64, read-only: the joint pairs of `mech_type` that must not coincide.

    In checking order: the two ground pivots (0, 2), every pair of given joints that share a
    link, and for the slider types the slot's ends (2, 3). Raises KeyError for an unknown type.
    """
    topo = get_topology(mech_type)
    pairs = [(0, 2)]
    for link in topo.links:
        given = [j for j in link if j < topo.n_joints]
        pairs += [(a, b) for i, a in enumerate(given) for b in given[i + 1:]]
    if topo.kind != "revolute":
        pairs.append((2, 3))
    out = np.array(pairs, np.int64).reshape(-1, 2)
    out.setflags(write=False)
    return out


_COINCIDENT = 1e-9  # two joints coincide within this x max(1, max |joint|) (`coincidence_tolerance`)


def coincidence_tolerance(joints: np.ndarray) -> np.ndarray:
    """Distance (user units) at or below which two joints coincide: _COINCIDENT x max(1, max |joint|).

    joints: (..., n, 2) float64; returns (...) float64 (one tolerance per mechanism).
    """
    return _COINCIDENT * np.maximum(1.0, np.max(np.abs(joints), axis=(-2, -1)))


def validate(mech_type: str, joints: np.ndarray) -> None:
    """Raise MechanismError unless `joints` (n, 2) is a valid pose of `mech_type`."""
    if mech_type not in TYPES:
        raise MechanismError(f"unknown mechanism type {mech_type!r} (known: {', '.join(TYPES)})")
    topo = get_topology(mech_type)
    if joints.ndim != 2 or joints.shape[1] != 2:
        raise MechanismError(f"{mech_type}: joints must be an (n, 2) array, got shape {joints.shape}")
    if joints.shape[0] != topo.n_joints:
        raise MechanismError(f"{mech_type} has {topo.n_joints} joints, got {joints.shape[0]}")
    if not np.all(np.isfinite(joints)):
        bad = int(np.argwhere(~np.isfinite(joints))[0, 0])
        raise MechanismError(f"{mech_type}: joint {bad} is not finite")
    pairs = coincidence_pairs(mech_type)
    delta = joints[pairs[:, 0]] - joints[pairs[:, 1]]
    with np.errstate(over="ignore"):  # an overflowing distance is inf: apart
        close = np.flatnonzero(np.hypot(delta[:, 0], delta[:, 1]) <= coincidence_tolerance(joints))
    if close.size:  # the first pair in checking order names the error
        a, b = (int(v) for v in pairs[close[0]])
        raise MechanismError(f"{mech_type}: joints {a} and {b} coincide (zero-length link)")


def valid_mask(mech_type: str, joints: np.ndarray) -> np.ndarray:
    """(N,) bool: which rows of joints (N, ...) pass `validate` (the same rules, compiled).

    Every row fails for an unknown type or when a row is not (n_joints, 2); otherwise a row
    fails when a value is not finite or two joints of `coincidence_pairs` coincide.
    """
    joints = np.asarray(joints)
    n_rows = joints.shape[0]
    if mech_type not in TYPES:
        return np.zeros(n_rows, bool)
    if joints.ndim != 3 or joints.shape[1:] != (get_topology(mech_type).n_joints, 2):
        return np.zeros(n_rows, bool)
    out = np.empty(n_rows, dtype=np.bool_)
    _valid_rows(np.ascontiguousarray(joints, dtype=np.float64), coincidence_pairs(mech_type), out)
    return out


@njit(cache=True, nogil=True)
def _valid_rows(joints, pairs, out):
    """out[r] = whether row r of joints (N, n, 2) is finite with no pair of `pairs` (k, 2)
    within `coincidence_tolerance` of each other (`validate`'s rules; compiled, because
    callers such as the refinement's finite differences check a few rows at a time)."""
    for r in range(joints.shape[0]):
        ok = True
        big = 1.0
        for j in range(joints.shape[1]):
            for d in range(2):
                v = joints[r, j, d]
                ok = ok and np.isfinite(v)
                big = max(big, abs(v))
        tol = _COINCIDENT * big  # coincidence_tolerance of the row
        for q in range(pairs.shape[0]):
            if not ok:
                break
            a, b = pairs[q, 0], pairs[q, 1]
            ok = math.hypot(joints[r, a, 0] - joints[r, b, 0], joints[r, a, 1] - joints[r, b, 1]) > tol
        out[r] = ok


def dsl_frame(joints: np.ndarray) -> np.ndarray:
    """Joints (n, 2) moved by the similarity transform taking joint 0 to (0,0), joint 2 to (1,0)."""
    joints = np.asarray(joints, dtype=np.float64)
    e = joints[2] - joints[0]
    scale = np.hypot(*e)
    c, s = e / scale
    rot = np.array([[c, s], [-s, c]])
    return (joints - joints[0]) @ rot.T / scale


def quantize(values: np.ndarray) -> np.ndarray:
    """Bin indices (int64, 0..199) of coordinates, clipped to the DSL range."""
    idx = np.floor((np.asarray(values) - DSL_RANGE[0]) / DSL_WIDTH).astype(np.int64)
    return np.clip(idx, 0, DSL_BINS - 1)


def dequantize(bins: np.ndarray) -> np.ndarray:
    """Bin centres (float64) of bin indices."""
    return DSL_RANGE[0] + (np.asarray(bins, dtype=np.float64) + 0.5) * DSL_WIDTH


def format_dsl(mech: Mechanism) -> str:
    """The MechaFormer DSL string of `mech` (moved into the DSL frame, then quantized)."""
    topo = mech.topology
    frame = dsl_frame(mech.joints)
    parts = ["<SOS>", "MECH_TYPE:", mech.mech_type, "POINTS:"]
    for k, j in enumerate(topo.free_joints):
        bx, by = quantize(frame[j])
        parts += [f"P{k}", "X:", f"BIN_{bx}", "Y:", f"BIN_{by}"]
    parts.append("<EOS>")
    return " ".join(parts)


_POINT = re.compile(r"P(\d+)\s+X:\s*BIN_(\d+)\s+Y:\s*BIN_(\d+)")


def parse_dsl_bins(text: str) -> tuple[str, np.ndarray]:
    """(type, bins (n_free, 2) int64) of a DSL string; MechanismError when malformed."""
    m = re.fullmatch(r"\s*(?:<SOS>\s*)?MECH_TYPE:\s*(\S+)\s+POINTS:(.*?)(?:<EOS>)?\s*", text, re.S)
    if not m:
        raise MechanismError(f"not a DSL string: {text[:60]!r}")
    mech_type, body = m.group(1), m.group(2)
    if mech_type not in TYPES:
        raise MechanismError(f"unknown mechanism type {mech_type!r} in DSL string")
    points = _POINT.findall(body)
    if _POINT.sub("", body).strip():
        raise MechanismError(f"malformed points in DSL string: {body.strip()[:60]!r}")
    n_free = len(get_topology(mech_type).free_joints)
    if len(points) != n_free or [int(p[0]) for p in points] != list(range(n_free)):
        raise MechanismError(f"{mech_type} needs points P0..P{n_free - 1}, got {len(points)}")
    bins = np.array([[int(p[1]), int(p[2])] for p in points], dtype=np.int64).reshape(-1, 2)
    if np.any(bins >= DSL_BINS):
        raise MechanismError(f"DSL bin out of range 0..{DSL_BINS - 1}")
    return mech_type, bins


def parse_dsl(text: str) -> Mechanism:
    """The Mechanism of a DSL string, in the DSL frame (bin centres, ground at (0,0), (1,0))."""
    mech_type, bins = parse_dsl_bins(text)
    topo = get_topology(mech_type)
    joints = np.zeros((topo.n_joints, 2))
    joints[2] = (1.0, 0.0)
    joints[list(topo.free_joints)] = dequantize(bins)
    return Mechanism(mech_type, joints)
