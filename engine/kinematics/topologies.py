"""The 24 single-DOF mechanism types as data, and the solve plan each one compiles to.

The table is `data/topologies_bsi.json` (MechaFormer's BSI dictionary, PRPR and eight-bars
removed): per type a link x joint incidence matrix `B` (row 0 is ground), prismatic rows `S`
(RRRP, RRPR only), the actuator `I` (always joint 1 turning about ground joint 0) and the
coupler marker `c`. One solver (`engine.simulate`) runs every type from the plan compiled here;
no type has code of its own except the two slider kinds.

Plan opcodes (rows of `Plan.ops`, int64 ``[op, target, a, b]``):
- ``OP_CRANK``: ``target`` turns rigidly with the crank about joint 0.
- ``OP_DYAD``: ``target`` is a circle-circle intersection about known joints ``a`` and ``b``.
- ``OP_RIGID``: ``target`` is placed rigidly with its link through known joints ``a``, ``b``.
- ``OP_BLOCK``: the joints of ``Plan.block_joints`` are solved together (Newton on the link
  lengths of ``Plan.block_pairs``), for types with no dyad order.
- ``OP_SLIDE``: RRRP: ``target`` (the slider pin) lies on line ``a``-``b`` at its initial
  distance from joint 1.
- ``OP_SLOT``: RRPR: the coupler slot through ground joint ``a`` places joints 3 and 4.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache, lru_cache
from importlib import resources
from itertools import combinations

import numpy as np

OP_CRANK, OP_DYAD, OP_RIGID, OP_BLOCK, OP_SLIDE, OP_SLOT = range(6)
OP_NAMES = ("crank", "dyad", "rigid", "block", "slide", "slot")


@dataclass(frozen=True)
class Topology:
    """One mechanism type, as its incidence table gives it.

    name: str, the type name (one of TYPES)
    n_joints: int, joints a user gives (5 for RRRP/RRPR, whose slider helper joints the
        solver adds itself)
    ground: tuple of joint indices fixed to the frame (row 0 of `B`)
    coupler: int, index of the coupler (tracer) joint
    links: tuple of joint-index tuples, the moving links (rows 1.. of `B`), helper joints
        included
    sliders: tuple of int tuples, the prismatic rows `S` (RRRP, RRPR only; empty otherwise)
    incidence: tuple of int tuples, the link x joint incidence matrix `B` (0/1, row 0 ground)
    """

    name: str
    n_joints: int
    ground: tuple[int, ...]
    coupler: int
    links: tuple[tuple[int, ...], ...]
    sliders: tuple[tuple[int, ...], ...]
    incidence: tuple[tuple[int, ...], ...]

    @property
    def kind(self) -> str:
        """'revolute', 'rrrp' or 'rrpr'."""
        if self.name == "RRRP":
            return "rrrp"
        if self.name == "RRPR":
            return "rrpr"
        return "revolute"

    @property
    def n_bars(self) -> int:
        """Number of links, ground included (4 or 6)."""
        return len(self.links) + 1

    @property
    def free_joints(self) -> tuple[int, ...]:
        """Given joints other than the two canonical ground pivots 0 and 2 (DSL order)."""
        return tuple(j for j in range(self.n_joints) if j not in (0, 2))


@dataclass(frozen=True)
class Plan:
    """A type's solve order, as arrays a numba kernel reads.

    ops: (n_ops, 4) int64, rows ``[op, target, a, b]`` (module docstring)
    n_internal: int, joints the solver tracks (given joints plus slider helpers)
    block_joints: (m,) int64, joints solved simultaneously (empty when a dyad order exists)
    block_pairs: (k, 2) int64, joint pairs whose distances the block holds, k == 2 m
    triangles: (t, 3) int64, ternary links whose orientation (sign of area) must never flip
    """

    ops: np.ndarray
    n_internal: int
    block_joints: np.ndarray
    block_pairs: np.ndarray
    triangles: np.ndarray


@lru_cache(maxsize=1)
def _raw_table() -> dict:
    text = resources.files("engine").joinpath("data/topologies_bsi.json").read_text()
    return json.loads(text)


def _build(name: str, entry: dict) -> Topology:
    B = [tuple(int(v) for v in row) for row in entry["B"]]
    n_total = len(B[0])
    ground = tuple(j for j in range(n_total) if B[0][j])
    links = tuple(tuple(j for j in range(n_total) if row[j]) for row in B[1:])
    coupler = int(np.argmax(entry["c"]))
    sliders = tuple(tuple(int(v) for v in s) for s in entry.get("S", []))
    n_given = 5 if sliders else n_total
    return Topology(name, n_given, ground, coupler, links, sliders, tuple(B))


@lru_cache(maxsize=1)
def _topologies() -> dict[str, Topology]:
    return {name: _build(name, entry) for name, entry in _raw_table().items()}


TYPES: tuple[str, ...] = tuple(sorted(_raw_table(), key=lambda n: (n[:4] != "RRRR", n[0] != "R", n)))


def get_topology(name: str) -> Topology:
    """The Topology called `name`; raises KeyError naming the known types otherwise."""
    table = _topologies()
    if name not in table:
        raise KeyError(f"unknown mechanism type {name!r}; known: {', '.join(TYPES)}")
    return table[name]


def _revolute_plan(topo: Topology) -> Plan:
    known = set(topo.ground)
    ops: list[list[int]] = []
    crank = next(link for link in topo.links if 0 in link and 1 in link)
    for j in crank:
        if j not in known:
            ops.append([OP_CRANK, j, 0, 0])
            known.add(j)
    n = topo.n_joints
    links = topo.links

    def propagate() -> None:
        progress = True
        while progress:
            progress = False
            for link in links:  # rigid placement on links with two known joints
                kn = [j for j in link if j in known]
                if len(kn) >= 2:
                    for j in link:
                        if j not in known:
                            ops.append([OP_RIGID, j, kn[0], kn[1]])
                            known.add(j)
                            progress = True
            for j in range(n):  # circle-circle on two links with a known joint each
                if j in known:
                    continue
                anchors = []
                for link in links:
                    if j in link:
                        kn = [k for k in link if k in known]
                        if kn:
                            anchors.append(kn[0])
                if len(anchors) >= 2:
                    ops.append([OP_DYAD, j, anchors[0], anchors[1]])
                    known.add(j)
                    progress = True
                    break

    propagate()
    block = np.zeros(0, np.int64)
    pairs = np.zeros((0, 2), np.int64)
    if len(known) < n:
        unknown = set(range(n)) - known
        # Joints on a single link are placed rigidly once the rest is known: leave them out.
        changed = True
        while changed:
            changed = False
            for j in sorted(unknown):
                if sum(1 for link in links if j in link) == 1 and len(unknown) > 1:
                    unknown.discard(j)
                    changed = True
        block = np.array(sorted(unknown), np.int64)
        pair_list = []
        for link in links:
            for a, b in combinations(link, 2):
                if (a in unknown or b in unknown) and (a in unknown or a in known) and (
                    b in unknown or b in known
                ):
                    pair_list.append((a, b))
        if len(pair_list) != 2 * len(block):
            raise AssertionError(f"{topo.name}: block of {len(block)} joints, {len(pair_list)} lengths")
        pairs = np.array(pair_list, np.int64)
        ops.append([OP_BLOCK, -1, 0, 0])
        known |= unknown
        propagate()
    if len(known) < n:
        raise AssertionError(f"{topo.name}: joints {sorted(set(range(n)) - known)} not solvable")
    tris = [link for link in links if len(link) == 3]
    return Plan(np.array(ops, np.int64), n, block, pairs, np.array(tris, np.int64).reshape(-1, 3))


@cache
def get_plan(name: str) -> Plan:
    """The compiled solve plan of type `name` (see the module docstring)."""
    topo = get_topology(name)
    empty_b, empty_p = np.zeros(0, np.int64), np.zeros((0, 2), np.int64)
    if topo.kind == "rrrp":
        # joint 5: slider pin on ground line 2-3, rigid with crank pin 1 and coupler point 4
        ops = [[OP_CRANK, 1, 0, 0], [OP_SLIDE, 5, 2, 3], [OP_RIGID, 4, 1, 5]]
        return Plan(np.array(ops, np.int64), 6, empty_b, empty_p, np.array([[1, 4, 5]], np.int64))
    if topo.kind == "rrpr":
        ops = [[OP_CRANK, 1, 0, 0], [OP_SLOT, 3, 2, 4]]
        return Plan(np.array(ops, np.int64), 5, empty_b, empty_p, np.zeros((0, 3), np.int64))
    return _revolute_plan(topo)
