"""Mechanism values, validation, and the MechaFormer DSL."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import engine
from engine.kinematics.mechanism import (
    DSL_BINS,
    Mechanism,
    MechanismError,
    dequantize,
    dsl_frame,
    format_dsl,
    parse_dsl,
    parse_dsl_bins,
    quantize,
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
