"""The fused per-type kernels (engine.kinematics.generated) against the generic kernel."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import engine.kinematics.generated as generated
from engine.kinematics.codegen import TARGET, generate, generated_types
from engine.kinematics.simulation import FUSED_MIN_BATCH, simulate_batch
from engine.kinematics.topologies import TYPES, get_plan, get_topology

NEWTON = ("Steph2T1A1", "Steph2T1A2", "Steph2T2A1", "Steph2T2A2", "Steph3T1A2", "Steph3T2A2")


def test_generated_file_is_current():
    assert TARGET.read_text() == generate(), "run: python -m engine.kinematics.codegen"


def test_every_type_has_a_fused_kernel():
    assert set(generated_types()) == set(TYPES) == set(generated.KERNELS)
    assert len(generated.KERNELS) == 24
    assert {name for name in TYPES if get_plan(name).block_joints.size > 0} == set(NEWTON)


def _mechanisms(ref, name: str, seed: int) -> np.ndarray:
    """The reference mechanisms of a type, perturbed copies of them (many lock, some do not
    assemble) and random ones, plus a row with coincident joints and one with a NaN."""
    n = get_topology(name).n_joints
    base = np.stack([ref["joints"][i][:n] for i in range(len(ref["type"])) if ref["type"][i] == name])
    rng = np.random.default_rng(seed)
    size = np.abs(base - base[:, :1]).max()
    perturbed = np.repeat(base, 12, axis=0)
    perturbed = perturbed + rng.normal(0.0, 0.15 * size, perturbed.shape)
    random = rng.uniform(-1.0, 1.0, (23, n, 2))
    bad = base[:2].copy()
    bad[0, 1] = bad[0, 0]
    bad[1, 3, 0] = np.nan
    return np.concatenate([base, perturbed, random, bad])


@pytest.mark.parametrize("name", generated_types())
def test_fused_equals_generic(ref, name):
    joints = _mechanisms(ref, name, seed=TYPES.index(name))
    for coupler_only in (False, True):
        a = simulate_batch(name, joints, coupler_only=coupler_only, fused=False)
        b = simulate_batch(name, joints, coupler_only=coupler_only, fused=True)
        np.testing.assert_array_equal(a.poses, b.poses)  # bit for bit, NaN where NaN
        np.testing.assert_array_equal(a.n_valid, b.n_valid)
        np.testing.assert_array_equal(a.n_backward, b.n_backward)
        np.testing.assert_array_equal(a.closed, b.closed)
    # the sample exercises both runs: full turns, and motions that lock both ways
    assert a.closed.any() and (~a.closed & (a.n_backward > 0)).any()
    assert (a.n_valid == 0).sum() >= 2


def test_fused_equals_generic_rrrp_passing_joint_2():
    """The six RRRP mechanisms whose slider passes joint 2 before they lock, and perturbed
    copies of them."""
    with np.load(Path(__file__).with_name("data") / "rrrp_locking_extra.npz") as data:
        base = data["joints"]
    rng = np.random.default_rng(11)
    size = np.abs(base - base[:, :1]).max()
    perturbed = np.repeat(base, 20, axis=0)
    perturbed = perturbed + rng.normal(0.0, 0.02 * size, perturbed.shape)
    joints = np.concatenate([base, perturbed])
    for coupler_only in (False, True):
        a = simulate_batch("RRRP", joints, coupler_only=coupler_only, fused=False)
        b = simulate_batch("RRRP", joints, coupler_only=coupler_only, fused=True)
        np.testing.assert_array_equal(a.poses, b.poses)
        np.testing.assert_array_equal(a.n_valid, b.n_valid)
        np.testing.assert_array_equal(a.n_backward, b.n_backward)
        np.testing.assert_array_equal(a.closed, b.closed)
    np.testing.assert_array_equal(a.n_valid[:6], [41, 28, 22, 76, 26, 56])


@pytest.mark.parametrize("name", ["Watt1T2A2", "Steph3T2A2"])
def test_fused_other_step_counts(ref, name):
    joints = _mechanisms(ref, name, seed=5)
    for steps in (37, 720):
        a = simulate_batch(name, joints, steps, fused=False)
        b = simulate_batch(name, joints, steps, fused=True)
        np.testing.assert_array_equal(a.poses, b.poses)
        np.testing.assert_array_equal(a.n_valid, b.n_valid)


def test_batch_size_picks_the_kernel(monkeypatch):
    calls = []
    real = generated.KERNELS["RRRR"]

    def spy(*args):
        calls.append(args[3].shape[0])
        return real(*args)

    monkeypatch.setitem(generated.KERNELS, "RRRR", spy)
    joints = np.array([[0, 0], [0.3, 0], [1, 0], [0.8, 0.9], [0.5, 1.2]], float)
    simulate_batch("RRRR", np.repeat(joints[None], FUSED_MIN_BATCH - 1, axis=0))
    assert calls == []
    res = simulate_batch("RRRR", np.repeat(joints[None], FUSED_MIN_BATCH, axis=0))
    assert calls == [FUSED_MIN_BATCH] and res.closed.all()
    res = simulate_batch("RRRR", np.repeat(joints[None], 3, axis=0), fused=True)
    assert calls == [FUSED_MIN_BATCH, 3] and res.closed.all()


@pytest.mark.parametrize("name", ["RRRR", "RRRP", "Steph2T1A1", "Watt2T2A2"])
def test_serial_generic_equals_parallel_generic(ref, name):
    """Below FUSED_MIN_BATCH rows the generic kernel runs serially (simulate_serial), from it
    in parallel (simulate_many): the same motions bit for bit."""
    joints = _mechanisms(ref, name, seed=TYPES.index(name))
    big = np.concatenate([joints] * (FUSED_MIN_BATCH // len(joints) + 1))
    assert len(big) >= FUSED_MIN_BATCH
    par = simulate_batch(name, big, fused=False)
    parts = [simulate_batch(name, big[k:k + 100], fused=False) for k in range(0, len(big), 100)]
    np.testing.assert_array_equal(par.poses, np.concatenate([p.poses for p in parts]))
    for field in ("n_valid", "n_backward", "closed"):
        np.testing.assert_array_equal(getattr(par, field),
                                      np.concatenate([getattr(p, field) for p in parts]))
