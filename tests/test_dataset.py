"""Training data of the sequence model: tokens, the canonical frame and batched B-spline fit,
the mechanism sampler's rules and seeds, augmentation, and the fixed validation set."""

from __future__ import annotations

import hashlib
import itertools

import numba
import numpy as np
import pytest

from engine.curves.geometry import fit_bspline, is_closed, resample_arclength
from engine.kinematics.simulation import simulate_batch
from engine.kinematics.topologies import TYPES, get_topology
from engine.model import dataset, screening, tokens
from engine.model.frame import (
    FIT_M,
    augment,
    canonical_frame,
    fit_batch,
    from_canonical,
    pseudo_inverse,
    resample_batch,
    to_canonical,
)
from engine.model.make_valset import KEYS, N_VALSET, PATH, digest, load

VALSET_SHA256 = "2b565f13bdb0c5216177757890650b72e86ce806c825d1bb12311b50820e48c1"
HALF_BIN = 0.5 * tokens.WIDTH


@pytest.fixture(scope="module")
def chunk():
    """One chunk of 600 samples with curves (every type, both kinds)."""
    return dataset.sample_chunk(dataset.chunk_rng(123, 0), 600, curves=True)


@pytest.fixture(scope="module")
def valset():
    return load(PATH)


def _random_joints(rng, per=20):
    rows = []
    for t in range(len(TYPES)):
        n = tokens.N_JOINTS[t]
        for _ in range(per):
            x = rng.uniform(-3.9, 3.9, (n, 2))
            x[1] = x[0] + rng.uniform(-1, 1, 2)  # the crank vector is in range too
            rows.append((t, x))
    return rows


def _padded(rows):
    j = np.full((len(rows), tokens.MAX_JOINTS, 2), np.nan)
    for i, (_, x) in enumerate(rows):
        j[i, :len(x)] = x
    return np.array([t for t, _ in rows]), j


# --- tokens ---------------------------------------------------------------------------------

def test_token_constants():
    assert (tokens.PAD, tokens.BOS, tokens.EOS) == (0, 1, 2)
    assert tokens.TYPE_OFFSET == 3 and tokens.COORD_OFFSET == 27 and tokens.VOCAB == 283
    assert tokens.NB == 256 and tokens.WIDTH == 1 / 32 and tokens.SEQ_LEN == 19
    assert list(tokens.bin_centre([0, 255])) == [-4 + 1 / 64, 4 - 1 / 64]
    assert set(tokens.SEQ_LENGTHS) == {13, 17, 19}


def test_tokens_round_trip():
    rng = np.random.default_rng(0)
    for t, x in _random_joints(rng):
        seq = tokens.encode_tokens(TYPES[t], x)
        assert seq[0] == tokens.BOS and seq[1] == 3 + t and seq[-1] == tokens.EOS
        assert len(seq) == 2 * len(x) + 3 and seq.dtype == np.int64
        name, back = tokens.decode_tokens(seq)
        assert name == TYPES[t] and back.shape == x.shape
        others = [0] + list(range(2, len(x)))
        assert np.abs(back[others] - x[others]).max() <= HALF_BIN + 1e-12
        crank = (back[1] - back[0]) - (x[1] - x[0])
        assert np.abs(crank).max() <= HALF_BIN + 1e-12  # the crank vector is what is binned
        assert np.array_equal(tokens.encode_tokens(t, back), seq)  # centres re-encode exactly


def test_decode_rejects_malformed():
    good = tokens.encode_tokens("RRRR", np.zeros((5, 2)) + np.arange(5)[:, None] * 0.1)
    for bad in (good[:-1], np.concatenate([good[:2], good[3:]]), np.r_[tokens.BOS, 40, 2],
                np.r_[good[:5], 5, good[6:]]):
        with pytest.raises(tokens.TokenError):
            tokens.decode_tokens(bad)
    assert tokens.decode_tokens(np.r_[good, [0, 0, 0]])[0] == "RRRR"  # padding ignored


def test_encode_batch_equals_scalar_and_decode_batch():
    rng = np.random.default_rng(1)
    rows = _random_joints(rng, per=5)
    t, j = _padded(rows)
    batch = tokens.encode_batch(t, j)
    assert batch.shape == (len(rows), tokens.SEQ_LEN) and batch.dtype == np.int64
    for i, (ti, x) in enumerate(rows):
        seq = tokens.encode_tokens(ti, x)
        assert np.array_equal(batch[i, :len(seq)], seq)
        assert np.all(batch[i, len(seq):] == tokens.PAD)
    ok, ti, back = tokens.decode_batch(batch)
    assert ok.all() and np.array_equal(ti, t)
    for i, (_, x) in enumerate(rows):
        assert np.allclose(back[i, :len(x)], tokens.decode_tokens(batch[i])[1], atol=1e-12)
        assert np.isnan(back[i, len(x):]).all()
    broken = batch.copy()
    broken[0, 3] = tokens.EOS  # early EOS
    broken[1, 1] = 50  # not a type
    ok2, ti2, _ = tokens.decode_batch(broken)
    assert not ok2[0] and not ok2[1] and ok2[2:].all() and ti2[1] == -1


# --- frame and fit --------------------------------------------------------------------------

def _curves(rng, b=60):
    t = np.linspace(0, 2 * np.pi, 360, endpoint=False)
    base = np.stack([np.cos(t) * (1 + 0.3 * np.sin(3 * t)), np.sin(2 * t) + 0.2 * np.cos(t)], -1)
    curves = base[None] * rng.uniform(0.2, 3, (b, 1, 1)) + rng.normal(size=(b, 1, 2))
    curves += 0.01 * rng.normal(size=curves.shape)
    n_valid = rng.integers(20, 361, b)
    closed = rng.random(b) < 0.5
    curves[0, 10:14] = curves[0, 9]  # zero-length segments, inside and at the end
    curves[1, n_valid[1] - 1] = curves[1, n_valid[1] - 2]
    for i in range(b):
        curves[i, n_valid[i]:] = np.nan
    return curves, n_valid, closed


def test_batched_fit_equals_fit_bspline():
    curves, nv, closed = _curves(np.random.default_rng(2), 30)
    ctrl = fit_batch(curves, nv, closed)
    samples = resample_batch(curves, nv, closed)
    pinv = {c: pseudo_inverse(c) for c in (True, False)}
    for i in range(len(curves)):
        pts = curves[i, :nv[i]]
        assert np.abs(samples[i] - resample_arclength(pts, FIT_M, closed[i])).max() < 1e-12
        assert np.abs(ctrl[i] - fit_bspline(pts, 64, bool(closed[i]))).max() < 1e-9
        assert np.abs(ctrl[i] - pinv[bool(closed[i])] @ samples[i]).max() < 1e-9


def test_canonical_frame():
    curves, nv, _ = _curves(np.random.default_rng(3), 4)
    norm = canonical_frame(curves[0])  # NaN padding dropped
    raw = curves[0, :nv[0]]
    c = to_canonical(norm, raw)
    even = resample_arclength(c, FIT_M, is_closed(raw))  # the frame is the arc-length one
    assert np.allclose(even.mean(axis=0), 0, atol=1e-12)
    assert np.isclose(np.sqrt(even.var(axis=0).sum()), 1.0)
    assert np.allclose(from_canonical(norm, c), raw)
    # a smooth closed curve sampled unevenly (dense on one side) has the frame of its even sampling
    u = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    uneven = np.concatenate([u[:1000:1], u[1000::25]])
    shape = lambda t: np.c_[3 + 2 * np.cos(t) + 0.3 * np.cos(3 * t), 1 + np.sin(t)]  # noqa: E731
    f_even, f_uneven = canonical_frame(shape(u)), canonical_frame(shape(uneven))
    assert np.allclose(f_uneven.mean, f_even.mean, atol=1e-3) and abs(f_uneven.rms - f_even.rms) < 1e-3
    assert abs(shape(uneven).mean(axis=0)[1] - f_even.mean[1]) > 0.1  # the raw mean is biased


def test_augment_is_a_rigid_motion_of_the_fit():
    curves, nv, closed = _curves(np.random.default_rng(4), 40)
    for i in range(len(curves)):  # canonical curves
        curves[i, :nv[i]] = to_canonical(canonical_frame(curves[i]), curves[i, :nv[i]])
    ctrl = fit_batch(curves, nv, closed)
    joints = np.full((len(curves), 8, 2), np.nan)
    joints[:, :5] = np.random.default_rng(5).uniform(-2, 2, (len(curves), 5, 2))
    new_ctrl, new_joints, theta, shift = augment(ctrl, joints, np.random.default_rng(6),
                                                 return_transform=True)
    assert new_ctrl.shape == ctrl.shape and new_joints.shape == joints.shape
    assert np.isnan(new_joints[:, 5:]).all() and np.all(np.abs(new_joints[:, :5]) <= 3.9)
    assert np.all(np.abs(shift) <= 0.3) and np.ptp(theta) > 1
    rot = np.stack([np.stack([np.cos(theta), -np.sin(theta)], -1),
                    np.stack([np.sin(theta), np.cos(theta)], -1)], -2)  # (B, 2, 2)
    moved = np.einsum("bij,btj->bti", rot, curves) + shift[:, None]
    assert np.abs(new_ctrl - fit_batch(moved, nv, closed)).max() < 1e-9
    for i in range(0, len(curves), 8):  # and so the engine's fit of the moved curve
        assert np.abs(new_ctrl[i] - fit_bspline(moved[i, :nv[i]], 64, bool(closed[i]))).max() < 1e-9
    assert np.allclose(new_joints[:, :5], np.einsum("bij,btj->bti", rot, joints[:, :5])
                       + shift[:, None])
    c32, j32 = augment(ctrl.astype(np.float32), joints.astype(np.float32),
                       np.random.default_rng(6))
    assert c32.dtype == np.float32 and j32.dtype == np.float32
    one_c, one_j = augment(ctrl[0], joints[0], np.random.default_rng(7))
    assert one_c.shape == (64, 2) and one_j.shape == (8, 2)


# --- sampler --------------------------------------------------------------------------------

def test_weights_and_sampler_tables():
    assert np.isclose(dataset.TYPE_WEIGHTS.sum(), 1) and dataset.TYPE_WEIGHTS.min() >= 0.02
    assert set(screening.SAMPLER) == set(TYPES) == set(dataset.ACCEPTANCE)
    assert len(dataset.NEWTON_TYPES) == 6


def test_chunk_shapes(chunk):
    ch, stats = chunk
    b = len(ch)
    assert b == 600 and stats.kept == 600
    assert ch.ctrl.shape == (b, 64, 2) and ch.ctrl.dtype == np.float32
    assert ch.tokens.shape == (b, 19) and ch.tokens.dtype == np.int64
    assert ch.joints.shape == (b, 8, 2) and ch.joints.dtype == np.float32
    assert ch.curve.shape == (b, 360, 2) and ch.closed.dtype == bool
    assert set(np.unique(ch.type_idx)) == set(range(24))
    assert np.array_equal(np.bincount(ch.type_idx, minlength=24), stats.per_type)
    assert stats.candidates == sum(stats.rejected.values()) + stats.valid - stats.rejected["balance"]
    for t in range(24):  # the closed window, per type
        sel = ch.closed[ch.type_idx == t]
        lo = int(np.floor(0.3 * len(sel) + 1e-9))
        assert lo <= sel.sum() <= len(sel) - lo
    assert 0.3 <= ch.closed.mean() <= 0.7


def test_every_sample_passes_the_rules(chunk):
    ch, _ = chunk
    for i in range(len(ch)):
        slow = i % 20 == 0  # the engine's own fit and closedness test on every 20th
        t = int(ch.type_idx[i])
        topo = get_topology(TYPES[t])
        n, nv = topo.n_joints, int(ch.n_valid[i])
        j = ch.joints[i, :n].astype(np.float64)
        curve = ch.curve[i, :nv].astype(np.float64)
        assert np.isnan(ch.joints[i, n:]).all() and np.isnan(ch.curve[i, nv:]).all()
        assert nv >= 60 and np.isfinite(curve).all() and np.isfinite(j).all()
        assert 0 <= ch.start[i] < nv
        if ch.closed[i]:
            assert nv == 360 and ch.start[i] == 0
        even = resample_arclength(curve, FIT_M, bool(ch.closed[i]))  # canonical frame
        assert np.allclose(even.mean(axis=0), 0, atol=1e-5)
        assert np.isclose(np.sqrt(even.var(axis=0).sum()), 1, atol=1e-5)
        assert np.abs(j).max() <= 3.9 + 1e-6 and np.abs(j[1] - j[0]).max() <= 3.9 + 1e-6
        assert np.allclose(j[topo.coupler], curve[ch.start[i]], atol=1e-5)  # the initial pose
        size = np.hypot(*(j - j[0]).T).max()
        assert 1.0 >= 0.02 * size  # curve rms (1 here) >= 2% of size
        d = [np.hypot(*(j[a] - j[b])) for a, b in itertools.combinations(range(n), 2)]
        assert min(d) >= 1e-3 * size * (1 - 1e-5)
        info = screening.type_info(t)
        links = np.hypot(*(j[info.link_pairs[:, 0]] - j[info.link_pairs[:, 1]]).T)
        assert links.max() <= 25 * links.min() * (1 + 1e-5)
        if slow:
            assert is_closed(curve) == bool(ch.closed[i])
            assert np.abs(ch.ctrl[i] - fit_bspline(curve, 64, bool(ch.closed[i]))).max() < 1e-5
        name, back = tokens.decode_tokens(ch.tokens[i])
        assert name == TYPES[t] and np.abs(back - j).max() <= 2 * HALF_BIN + 1e-5


def test_chunk_resimulates(chunk):
    """The canonical joints are a pose of a mechanism that traces the stored curve."""
    ch, _ = chunk
    for t in (0, 1, 2, TYPES.index("Watt1T1A1"), TYPES.index("Steph2T1A1")):
        idx = np.flatnonzero(ch.type_idx == t)[:10]
        n = get_topology(TYPES[t]).n_joints
        sim = simulate_batch(TYPES[t], ch.joints[idx, :n].astype(np.float64), check=False)
        for k, i in enumerate(idx):
            if sim.n_valid[k] == ch.n_valid[i]:  # float32 joints may lock a step apart
                assert np.abs(sim.coupler[k, :ch.n_valid[i]] - ch.curve[i, :ch.n_valid[i]]).max() < 1e-3


def test_reproducible_and_thread_independent():
    a, sa = dataset.sample_chunk(dataset.chunk_rng(5, 3), 120)
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        b, sb = dataset.sample_chunk(dataset.chunk_rng(5, 3), 120)
    finally:
        numba.set_num_threads(threads)
    c = next(dataset.stream(5, 120, start=3))
    for x in (b, c):
        for field in ("ctrl", "closed", "tokens", "type_idx", "joints", "n_valid", "start"):
            assert np.array_equal(getattr(a, field), getattr(x, field), equal_nan=True), field
    assert sa.candidates == sb.candidates and sa.rejected == sb.rejected
    assert np.array_equal(sa.per_type, sb.per_type)
    d = next(dataset.stream(6, 120))
    assert not np.array_equal(a.ctrl, d.ctrl)


def test_stream_yields_chunks():
    it = dataset.stream(9, 50)
    first, second = next(it), next(it)
    assert len(first) == len(second) == 50 and first.curve is None
    assert not np.array_equal(first.tokens, second.tokens)
    empty, stats = dataset.sample_chunk(np.random.default_rng(0), 0)
    assert len(empty) == 0 and empty.tokens.shape == (0, 19) and stats.candidates == 0


def test_stream_in_worker_processes_gives_the_same_chunks():
    here = list(itertools.islice(dataset.stream(4, 60, start=2), 5))
    src = dataset.stream(4, 60, start=2, workers=2)
    there = list(itertools.islice(src, 5))
    src.close()  # shuts the pool down
    for a, b in zip(here, there, strict=True):
        for field in ("ctrl", "closed", "tokens", "type_idx", "joints", "n_valid", "start"):
            assert np.array_equal(getattr(a, field), getattr(b, field), equal_nan=True), field


# --- validation set -------------------------------------------------------------------------

def test_valset_checksum_and_contents(valset):
    assert digest(valset) == VALSET_SHA256
    assert list(valset["types"]) == list(TYPES)
    assert PATH.stat().st_size < 3e6
    assert valset["ctrl"].shape == (N_VALSET, 64, 2) and valset["curve"].shape == (N_VALSET, 360, 2)
    counts = np.bincount(valset["type_idx"], minlength=24)
    assert counts.min() >= 15 and counts.sum() == N_VALSET
    assert 0.25 <= valset["closed"].mean() <= 0.75
    assert np.array_equal(tokens.encode_batch(valset["type_idx"], valset["joints"]),
                          valset["tokens"])
    for i in range(0, N_VALSET, 25):
        nv = valset["n_valid"][i]
        curve = valset["curve"][i, :nv].astype(np.float64)
        assert np.abs(valset["ctrl"][i] - fit_bspline(curve, 64, bool(valset["closed"][i]))).max() < 1e-5


def test_valset_resimulates(valset):
    """Curves compared on crank angle (aligned at the initial pose); a lock may move a step
    (the simulator's own tolerance for near-singular poses), for a handful at most."""
    moved = 0
    for t, name in enumerate(TYPES):
        idx = np.flatnonzero(valset["type_idx"] == t)
        n = get_topology(name).n_joints
        sim = simulate_batch(name, valset["joints"][idx, :n], check=False)
        assert np.array_equal(sim.closed, valset["closed"][idx]), name
        for k, i in enumerate(idx):
            nv, start = valset["n_valid"][i], valset["start"][i]
            snv, sstart = sim.n_valid[k], sim.n_backward[k]
            moved += (snv, sstart) != (nv, start)
            assert abs(snv - nv) <= 2 and abs(sstart - start) <= 2, (name, i)
            back, fwd = min(start, sstart), min(nv - start, snv - sstart)  # common angles
            ref = valset["curve"][i, start - back:start + fwd]
            got = sim.coupler[k, sstart - back:sstart + fwd]
            assert np.abs(got - ref).max() < 1e-5, (name, i)
    assert moved <= 5


def _keys(tok, ctrl):
    return {hashlib.sha1(a.tobytes() + b.astype(np.float32).tobytes()).digest()
            for a, b in zip(tok, ctrl)}


def test_valset_unseen_in_training(valset):
    """Disjoint seed spaces; and no valset (tokens, curve) in the first training chunks."""
    val = _keys(valset["tokens"], valset["ctrl"])
    val_ctrl = {c.astype(np.float32).tobytes() for c in valset["ctrl"]}
    for chunk in itertools.islice(dataset.stream(0, 512), 2):
        assert not val & _keys(chunk.tokens, chunk.ctrl)
        assert not val_ctrl & {c.tobytes() for c in chunk.ctrl}
    train = np.random.SeedSequence(0, spawn_key=(dataset.TRAIN_KEY, 0))
    assert dataset.VALSET_KEY != dataset.TRAIN_KEY and train.spawn_key[0] == dataset.TRAIN_KEY


def test_valset_keys_in_order():
    assert KEYS[0] == "types" and len(set(KEYS)) == len(KEYS)


def test_tuning_split_is_disjoint_from_validation_and_training(valset):
    """The tuning split (sampling settings are chosen on it) shares no sample with the
    validation set or the first training chunks, and is drawn from its own seed space."""
    from engine.model.make_valset import build

    tune = build("tune", 48)
    assert len(tune["curve"]) == 48 and len(set(tune["type_idx"].tolist())) == 24
    keys = _keys(tune["tokens"], tune["ctrl"])
    assert not keys & _keys(valset["tokens"], valset["ctrl"])
    for chunk in itertools.islice(dataset.stream(0, 512), 1):
        assert not keys & _keys(chunk.tokens, chunk.ctrl)
    assert len({dataset.TRAIN_KEY, dataset.VALSET_KEY, dataset.TUNE_KEY}) == 3


def test_generic_kernel_chunk_equals_fused_kernel_chunk():
    """sample_chunk(fused=False) (the retrieval build's) gives the fused kernels' samples bit
    for bit: the same accepted mechanisms, curves, tokens and statistics."""
    import dataclasses

    rng_seed = dataset.chunk_rng(20260404, 0, key=2)
    a, sa = dataset.sample_chunk(rng_seed, 1500, curves=True)
    b, sb = dataset.sample_chunk(dataset.chunk_rng(20260404, 0, key=2), 1500, curves=True, fused=False)
    for field in dataclasses.fields(a):
        np.testing.assert_array_equal(getattr(a, field.name), getattr(b, field.name), err_msg=field.name)
    assert sa.candidates == sb.candidates and sa.rejected == sb.rejected
