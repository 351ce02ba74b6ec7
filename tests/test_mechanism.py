"""Mechanism values, validation, and the MechaFormer DSL."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import engine
from engine.kinematics.mechanism import (
    DSL_BINS,
    Mechanism,
    MechanismError,
    coincidence_pairs,
    dequantize,
    dsl_frame,
    format_dsl,
    parse_dsl,
    parse_dsl_bins,
    quantize,
    valid_mask,
    validate,
)
from engine.kinematics.topologies import get_plan, get_topology


def test_types_are_data():
    assert len(engine.TYPES) == 24 and engine.TYPES[0] == "RRRR"
    rrrr = get_topology("RRRR")
    assert rrrr.n_joints == 5 and rrrr.ground == (0, 2) and rrrr.coupler == 4
    assert set(rrrr.links) == {(0, 1), (2, 3), (1, 3, 4)}
    assert get_topology("RRRP").n_joints == 5 and get_topology("RRRP").sliders
    six = [t for t in engine.TYPES if get_topology(t).n_bars == 6]
    assert len(six) == 21
    for t in engine.TYPES:  # every type compiles to a plan that places every joint
        plan = get_plan(t)
        assert plan.ops.shape[1] == 4


def test_block_types_are_exactly_the_iterative_ones():
    blocks = {t for t in engine.TYPES if len(get_plan(t).block_joints)}
    assert blocks == {"Steph2T1A1", "Steph2T1A2", "Steph2T2A1", "Steph2T2A2",
                      "Steph3T1A2", "Steph3T2A2"}


def test_validation():
    good = np.array([[0, 0], [0.3, 0], [1, 0], [0.8, 0.9], [0.5, 1.2]])
    m = Mechanism("RRRR", good)
    assert m.joints.dtype == np.float64 and not m.joints.flags.writeable
    assert m == Mechanism("RRRR", good.copy()) and hash(m) == hash(Mechanism("RRRR", good))
    with pytest.raises(MechanismError, match="unknown mechanism type"):
        Mechanism("FOO", good)
    with pytest.raises(MechanismError, match="5 joints"):
        Mechanism("RRRR", good[:4])
    bad = good.copy()
    bad[3] = np.inf
    with pytest.raises(MechanismError, match="not finite"):
        Mechanism("RRRR", bad)
    bad = good.copy()
    bad[4] = bad[3]
    with pytest.raises(MechanismError, match="coincide"):
        Mechanism("RRRR", bad)
    lengths = m.link_lengths()
    assert lengths[(0, 1)] == pytest.approx(0.3)


def _rule_per_row(mech_type, joints):
    """(N,) bool: which rows `validate` accepts, one call per row."""
    ok = np.zeros(len(joints), bool)
    for i, row in enumerate(joints):
        try:
            validate(mech_type, np.asarray(row))
            ok[i] = True
        except MechanismError:
            pass
    return ok


def _rule_brute_force(mech_type, joints):
    """(N,) bool from the incidence matrix: finite, and no two joints of a moving link, nor the
    ground pivots 0 and 2 (nor a slider's slot ends 2 and 3), within 1e-9 max(1, max|x|)."""
    topo = get_topology(mech_type)
    n = topo.n_joints
    rows = [[j for j in range(len(r)) if r[j] and j < n] for r in topo.incidence[1:]]
    ok = np.zeros(len(joints), bool)
    for i, row in enumerate(joints):
        if not np.isfinite(row).all():
            continue
        tol = 1e-9 * max(1.0, max(abs(float(v)) for v in row.ravel()))
        ok[i] = True
        for a in range(n):
            for b in range(a + 1, n):
                tied = any(a in r and b in r for r in rows) or (a, b) == (0, 2) or (
                    topo.kind != "revolute" and (a, b) == (2, 3))
                if tied and np.hypot(*(row[a] - row[b])) <= tol:
                    ok[i] = False
    return ok


def _message_pair_by_pair(mech_type, joints):
    """validate's message as its per-pair loop wrote it before it was vectorized ('' if valid):
    the first coinciding pair in `coincidence_pairs` order (whose set the brute-force rule
    above checks)."""
    if not np.all(np.isfinite(joints)):
        return f"{mech_type}: joint {int(np.argwhere(~np.isfinite(joints))[0, 0])} is not finite"
    tol = 1e-9 * max(1.0, float(np.max(np.abs(joints))))
    for a, b in coincidence_pairs(mech_type):
        if np.hypot(*(joints[a] - joints[b])) <= tol:
            return f"{mech_type}: joints {a} and {b} coincide (zero-length link)"
    return ""


def _message(mech_type, joints):
    try:
        validate(mech_type, joints)
    except MechanismError as exc:
        return str(exc)
    return ""


def _random_rows(mech_type, rng, count=300):
    """Random poses (count, n, 2) at scales 1e-3..1e4, a third left valid, the rest broken:
    NaN or inf at a random place, or two random joints moved together (exactly, or within a
    fraction or a small multiple of the coincidence tolerance)."""
    n = get_topology(mech_type).n_joints
    scale = 10.0 ** rng.uniform(-3, 4, (count, 1, 1))
    joints = rng.uniform(-1, 1, (count, n, 2)) * scale
    for i in range(count):
        kind = rng.integers(0, 6)
        a, b = rng.choice(n, 2, replace=False)
        tol = 1e-9 * max(1.0, np.abs(joints[i]).max())
        if kind == 1:
            joints[i, a, rng.integers(2)] = rng.choice([np.nan, np.inf, -np.inf])
        elif kind == 2:
            joints[i, b] = joints[i, a]
        elif kind in (3, 4):
            offset = tol * rng.choice([0.3, 0.99, 1.01, 3.0])
            joints[i, b] = joints[i, a] + offset * np.array([np.cos(a), np.sin(a)])
    return joints


@pytest.mark.parametrize("mech_type", engine.TYPES)
def test_valid_mask_is_the_per_row_rule(mech_type):
    rng = np.random.default_rng(sum(map(ord, mech_type)))
    joints = _random_rows(mech_type, rng)
    mask = valid_mask(mech_type, joints)
    assert mask.dtype == bool and mask.shape == (len(joints),)
    np.testing.assert_array_equal(mask, _rule_per_row(mech_type, joints))
    np.testing.assert_array_equal(mask, _rule_brute_force(mech_type, joints))
    assert 0.2 < mask.mean() < 0.8  # both outcomes are exercised
    for row in joints:
        assert _message(mech_type, row) == _message_pair_by_pair(mech_type, row)
    several = joints[mask][0].copy()  # two pairs coincide at once: the first one is named
    several[1] = several[0]
    several[-1] = several[-2]
    assert _message(mech_type, several) == _message_pair_by_pair(mech_type, several) != ""
    n = joints.shape[1]
    for bad in (joints[:, :-1], np.concatenate([joints, joints[:, :1]], 1),
                np.concatenate([joints, joints[..., :1]], 2), joints[..., 0], joints[:, 0]):
        assert not valid_mask(mech_type, bad).any()
        assert not _rule_per_row(mech_type, bad).any()
    assert not valid_mask("NOPE", joints).any()
    assert valid_mask(mech_type, np.zeros((0, n, 2))).shape == (0,)


@settings(max_examples=60, deadline=None)
@given(mech_type=st.sampled_from(engine.TYPES), data=st.data())
def test_valid_mask_property(mech_type, data):
    n = get_topology(mech_type).n_joints
    values = st.floats(allow_nan=True, allow_infinity=True, width=64) | st.sampled_from(
        [0.0, 1.0, -1.0, 1e-10])
    joints = data.draw(hnp.arrays(np.float64, (data.draw(st.integers(0, 6)), n, 2),
                                  elements=values))
    np.testing.assert_array_equal(valid_mask(mech_type, joints), _rule_per_row(mech_type, joints))


def test_dsl_known_string():
    text = ("<SOS> MECH_TYPE: RRRR POINTS: P0 X: BIN_103 Y: BIN_100 P1 X: BIN_108 Y: BIN_109 "
            "P2 X: BIN_105 Y: BIN_112 <EOS>")
    m = parse_dsl(text)
    np.testing.assert_allclose(m.joints[0], (0, 0))
    np.testing.assert_allclose(m.joints[2], (1, 0))
    np.testing.assert_allclose(m.joints[1], (0.35, 0.05))  # bin centres: -10 + 0.1 (i + 0.5)
    assert format_dsl(m) == text


def test_dsl_errors():
    for text in ["hello", "<SOS> MECH_TYPE: FOO POINTS: <EOS>",
                 "<SOS> MECH_TYPE: RRRR POINTS: P0 X: BIN_1 Y: BIN_2 <EOS>",
                 "<SOS> MECH_TYPE: RRRR POINTS: P0 X: BIN_1 Y: BIN_2 P1 X: BIN_1 Y: BIN_9 "
                 "P2 X: BIN_300 Y: BIN_2 <EOS>"]:
        with pytest.raises(MechanismError):
            parse_dsl(text)


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(engine.TYPES), st.integers(0, 2**32 - 1))
def test_dsl_roundtrip_same_bins(mech_type, seed):
    rng = np.random.default_rng(seed)
    n_free = len(get_topology(mech_type).free_joints)
    bins = rng.integers(0, DSL_BINS, (n_free, 2))
    joints = np.zeros((get_topology(mech_type).n_joints, 2))
    joints[2] = (1, 0)
    joints[list(get_topology(mech_type).free_joints)] = dequantize(bins)
    try:
        m = Mechanism(mech_type, joints)
    except MechanismError:
        return  # two bins coincide: not a mechanism
    text = format_dsl(m)
    t2, bins2 = parse_dsl_bins(text)
    assert t2 == mech_type
    np.testing.assert_array_equal(bins2, bins)
    assert format_dsl(parse_dsl(text)) == text


@settings(max_examples=60, deadline=None)
@given(st.floats(-9.99, 9.99))
def test_quantize_inverts_to_within_half_a_bin(x):
    assert abs(dequantize(quantize(np.array([x])))[0] - x) <= 0.05 + 1e-12


def test_dsl_frame_is_a_similarity():
    j = np.array([[2.0, 1.0], [2.5, 1.0], [2.0, 3.0], [1.0, 2.0], [0.0, 0.0]])
    f = dsl_frame(j)
    np.testing.assert_allclose(f[0], (0, 0), atol=1e-12)
    np.testing.assert_allclose(f[2], (1, 0), atol=1e-12)
    ratio = np.hypot(*(f[3] - f[4])) / np.hypot(*(j[3] - j[4]))
    assert ratio == pytest.approx(0.5)
