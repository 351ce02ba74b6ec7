"""The simulator against the independent MotionGen reference (tests/data, copied from shared/reference)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import engine
from engine.kinematics.mechanism import MechanismError
from engine.kinematics.simulation import simulate, simulate_batch
from engine.kinematics.topologies import get_topology

RRRP_LOCKING = Path(__file__).with_name("data") / "rrrp_locking_extra.npz"
ITERATIVE = {"Steph2T1A1", "Steph2T1A2", "Steph2T2A1", "Steph2T2A2", "Steph3T1A2", "Steph3T2A2"}
SLIDERS = {"RRRP", "RRPR"}


def _case(ref, i):
    t = str(ref["type"][i])
    n = get_topology(t).n_joints
    joints = ref["joints"][i][:n]
    return t, joints, ref["poses"][i][: ref["n_steps"][i], :n]


def _crank_degrees(poses, joints):
    """Crank angle (integer degrees, relative to the initial pose) of each reference pose."""
    v = poses[:, 1] - poses[:, 0]
    v0 = joints[1] - joints[0]
    rel = np.arctan2(v[:, 1], v[:, 0]) - np.arctan2(v0[1], v0[0])
    rel = np.unwrap(rel)
    k0 = np.argmin(np.abs((rel + np.pi) % (2 * np.pi) - np.pi))  # the initial pose
    rel -= 2 * np.pi * np.round(rel[k0] / (2 * np.pi))
    return np.round(np.degrees(rel)).astype(int)


def _cross(u, v):
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def test_reference_covers_all_types(ref):
    assert set(ref["type"]) == set(engine.TYPES)
    assert len(engine.TYPES) == 24


@pytest.mark.parametrize("i", range(139))
def test_matches_reference(ref, i):
    t, joints, expected = _case(ref, i)
    motion = engine.simulate(t, joints)
    assert motion.closed == bool(ref["closed"][i])
    assert np.all(np.isfinite(motion.poses))
    size = float(np.hypot(*(joints.max(0) - joints.min(0))))  # bounding-box diagonal
    if t not in ITERATIVE | SLIDERS:
        assert motion.n_valid == len(expected)
        np.testing.assert_allclose(motion.poses, expected, rtol=0, atol=1e-6)
        return
    tol = 5e-3 if t in SLIDERS else 1e-3
    assert abs(motion.n_valid - len(expected)) <= 2
    ours = np.round(np.degrees(motion.crank_angles)).astype(int)
    theirs = _crank_degrees(expected, joints)
    common, iu, ir = np.intersect1d(ours, theirs, return_indices=True)
    assert len(common) >= len(expected) - 2
    err = np.max(np.abs(motion.poses[iu] - expected[ir]))
    assert err <= tol * size, f"{t}: max error {err:.3g} > {tol} x size {size:.3g}"


@pytest.fixture(scope="module")
def rrrp_locking():
    """Six RRRP mechanisms whose slider passes joint 2 before they lock (tests/data)."""
    with np.load(RRRP_LOCKING) as data:
        return {k: data[k] for k in data.files}


def _slider_fraction(poses, joints):
    """(n,) signed position of the RRRP slider pin along joint 2 -> joint 3, as a fraction of
    |joint 3 - joint 2|: the pin (at first midway between joints 2 and 3) moves rigidly with
    joints 1 and 4."""
    pin0 = 0.5 * (joints[2] + joints[3])
    e0, r0 = joints[4] - joints[1], pin0 - joints[1]
    along, across = np.dot(r0, e0) / np.dot(e0, e0), _cross(e0, r0) / np.dot(e0, e0)
    e = poses[:, 4] - poses[:, 1]
    pin = poses[:, 1] + along * e + across * np.stack([-e[:, 1], e[:, 0]], axis=-1)
    slot = joints[3] - joints[2]
    return (pin - joints[2]) @ slot / np.dot(slot, slot)


@pytest.mark.parametrize("i", range(6))
def test_rrrp_locking_matches_exact_reference(rrrp_locking, i):
    joints = rrrp_locking["joints"][i]
    expected = rrrp_locking["poses"][i][: rrrp_locking["n_steps"][i]]
    motion = engine.simulate("RRRP", joints)
    assert not motion.closed and not rrrp_locking["closed"][i]
    assert motion.n_valid == len(expected)
    size = float(np.hypot(*(joints.max(0) - joints.min(0))))
    err = np.max(np.abs(motion.poses - expected))
    assert err <= 5e-3 * size, f"max error {err:.3g} > 5e-3 x size {size:.3g}"
    # the case the set is for: the pin passes joint 2; its unsigned distance stays in the slot
    frac = _slider_fraction(motion.poses, joints)
    assert frac.min() < 0.0 < frac.max()
    assert np.all((np.abs(frac) >= 0.01 - 1e-9) & (np.abs(frac) <= 0.99 + 1e-9))


@pytest.mark.parametrize("i", range(0, 139, 3))
def test_links_rigid_and_angles_ordered(ref, i):
    t, joints, _ = _case(ref, i)
    motion = engine.simulate(t, joints)
    topo = get_topology(t)
    for link in topo.links:
        given = [j for j in link if j < topo.n_joints]
        for a_i, a in enumerate(given):
            for b in given[a_i + 1:]:
                lengths = np.hypot(*(motion.poses[:, a] - motion.poses[:, b]).T)
                np.testing.assert_allclose(lengths, np.hypot(*(joints[a] - joints[b])),
                                           rtol=0, atol=1e-9)
    if topo.kind == "rrpr":  # joint 3 rides the block at its initial distance from joint 2
        d = np.hypot(*(motion.poses[:, 3] - motion.poses[:, 2]).T)
        np.testing.assert_allclose(d, np.hypot(*(joints[3] - joints[2])), atol=1e-9)
    for q in topo.links:  # ternary links are never mirrored
        if len([j for j in q if j < topo.n_joints]) == 3:
            a, b, c = q
            area = _cross(motion.poses[:, b] - motion.poses[:, a], motion.poses[:, c] - motion.poses[:, a])
            a0 = _cross(joints[b] - joints[a], joints[c] - joints[a])
            assert np.all(np.sign(area) == np.sign(a0))
    steps = np.diff(np.degrees(motion.crank_angles))
    np.testing.assert_allclose(steps, 1.0, atol=1e-9)
    k0 = int(np.argmin(np.abs(motion.crank_angles)))
    np.testing.assert_array_equal(motion.poses[k0], joints)  # the initial pose is inside


def test_batch_equals_single(ref):
    idx = [i for i in range(139) if ref["type"][i] == "Watt1T1A1"]
    joints = np.stack([_case(ref, i)[1] for i in idx])
    batch = simulate_batch("Watt1T1A1", joints)
    for k in range(len(idx)):
        single = simulate("Watt1T1A1", joints[k])
        m = batch.motion(k)
        np.testing.assert_array_equal(m.poses, single.poses)
        assert m.closed == single.closed
        assert np.all(np.isnan(batch.poses[k, m.n_valid:]))


@pytest.mark.parametrize("name", ["RRRR", "RRRP", "RRPR", "Watt1T1A1", "Steph2T1A1", "Steph3T2A2"])
def test_single_equals_its_row_of_a_batch(ref, name):
    """A batch under 32 runs one block of that many lanes: the rows match a 40-row batch's."""
    idx = [i for i in range(139) if ref["type"][i] == name]
    joints = np.stack([_case(ref, i)[1] for i in idx] * (40 // len(idx) + 1))[:40]
    big = simulate_batch(name, joints, fused=False)
    for k in range(len(idx)):
        single = simulate(name, joints[k])
        np.testing.assert_array_equal(big.motion(k).poses, single.poses)
        np.testing.assert_array_equal(big.motion(k).crank_angles, single.crank_angles)
    few = simulate_batch(name, joints[:3], fused=False)
    np.testing.assert_array_equal(few.poses, big.poses[:3])
    np.testing.assert_array_equal(few.n_valid, big.n_valid[:3])


def test_steps_parameter():
    joints = np.array([[0, 0], [0.3, 0], [1, 0], [0.8, 0.9], [0.5, 1.2]], float)
    m = simulate("RRRR", joints, steps=90)
    assert m.closed and m.n_valid == 90
    np.testing.assert_allclose(np.diff(m.crank_angles), 2 * np.pi / 90)
    np.testing.assert_allclose(m.coupler[0], joints[4])


@pytest.mark.parametrize("bad, match", [
    (np.array([[0, 0], [0, 0], [1, 0], [0.8, 0.9], [0.5, 1.2]], float), "coincide"),
    (np.array([[0, 0], [0.3, 0], [0, 0], [0.8, 0.9], [0.5, 1.2]], float), "coincide"),
    (np.array([[0, 0], [0.3, 0], [1, 0], [0.8, np.nan], [0.5, 1.2]], float), "not finite"),
    (np.zeros((4, 2)), "5 joints"),
])
def test_degenerate_input_errors(bad, match):
    with pytest.raises(MechanismError, match=match):
        simulate("RRRR", bad)


def test_unknown_type():
    with pytest.raises(MechanismError, match="unknown mechanism type"):
        simulate("RRRX", np.zeros((5, 2)))
    with pytest.raises(MechanismError, match="unknown mechanism type"):
        simulate_batch("RRRX", np.zeros((1, 5, 2)))


def test_locked_mechanism_is_an_empty_motion():
    # crank pin at the dead centre of a fully stretched dyad: it cannot turn either way
    joints = np.array([[0, 0], [1, 0], [3, 0], [2, 0], [1.5, 0.5]], float)
    m = simulate("RRRR", joints)
    assert m.n_valid == 1 and not m.moves and not m.closed
    assert np.all(np.isfinite(m.poses))


def test_batch_marks_invalid_rows_without_raising():
    good = np.array([[0, 0], [0.3, 0], [1, 0], [0.8, 0.9], [0.5, 1.2]], float)
    bad = good.copy()
    bad[1] = bad[0]
    res = simulate_batch("RRRR", np.stack([good, bad, good]))
    assert list(res.n_valid) == [360, 0, 360]
    assert np.all(np.isnan(res.poses[1]))


def test_coupler_only_equals_full(ref):
    idx = [i for i in range(139) if ref["type"][i] == "Steph3T1A2"]
    joints = np.stack([_case(ref, i)[1] for i in idx])
    full = simulate_batch("Steph3T1A2", joints)
    only = simulate_batch("Steph3T1A2", joints, coupler_only=True)
    assert only.poses.shape[2] == 1
    np.testing.assert_array_equal(only.coupler, full.coupler)
    np.testing.assert_array_equal(only.n_valid, full.n_valid)
    with pytest.raises(ValueError):
        only.motion(0)
