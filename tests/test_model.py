"""The sequence model: KV-cache decoding, grammar-constrained sampling, training, files.

All on tiny randomly initialised models and synthetic data (fast, no data generation)."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import pytest
import torch

from engine.model.checkpoint import load_model
from engine.model.decoding import N_JOINTS, generate_tokens
from engine.model.network import MechTransformer, ModelConfig
from engine.model.objective import lr_factor
from engine.model.tokens import (
    BOS,
    COORD_OFFSET,
    EOS,
    PAD,
    SEQ_LEN,
    TYPE_OFFSET,
    decode_batch,
)
from engine.model.train import (
    CKPT_NAME,
    MODEL_NAME,
    _flush_denormal_on,
    train,
)

pytestmark = pytest.mark.usefixtures("torch_one_thread")


TINY = ModelConfig(d_model=32, n_heads=2, n_enc=1, n_dec=2, d_ff=64)


def tiny(seed=0, **kw) -> MechTransformer:
    torch.manual_seed(seed)
    return MechTransformer(ModelConfig(**{**TINY.to_dict(), **kw})).eval()


def curves(c, seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    base = np.stack([np.cos(t), np.sin(t)], -1)
    ctrl = base[None] * rng.uniform(0.5, 1.5, (c, 1, 2)) + 0.1 * rng.normal(size=(c, 64, 2))
    return ctrl.astype(np.float32), rng.random(c) < 0.5


# --- network ------------------------------------------------------------------------------

@pytest.mark.parametrize("patch", [1, 2])
def test_kv_cache_matches_full_forward(patch):
    model = tiny(patch=patch)
    ctrl, closed = curves(4)
    tok = torch.randint(0, 283, (4, SEQ_LEN))
    tok[:, 0] = BOS
    with torch.no_grad():
        mem = model.encode(torch.from_numpy(ctrl), torch.from_numpy(closed))
        full = model.decode(tok, mem)
        cache, steps = None, []
        for t in range(SEQ_LEN):
            logits, cache = model.decode_step(tok[:, t], cache, mem)
            steps.append(logits)
        assert torch.allclose(torch.stack(steps, 1), full, atol=1e-5, rtol=0)
        # rows sharing one encoder pass through the cache's gather index
        index = torch.tensor([2, 2, 0, 3, 3, 3])
        cache = model.init_cache(mem, index)
        for t in range(5):
            logits, cache = model.decode_step(tok[index, t], cache)
        assert torch.allclose(logits, full[index, 4], atol=1e-5, rtol=0)


def test_forward_shapes_and_config_dict():
    model = tiny()
    ctrl, closed = curves(3)
    out = model(torch.from_numpy(ctrl), torch.from_numpy(closed), torch.ones(3, 7, dtype=torch.long))
    assert out.shape == (3, 7, 283)
    assert ModelConfig.from_dict(TINY.to_dict()) == TINY
    with pytest.raises(ValueError):
        ModelConfig(d_model=30, n_heads=4)


# --- decoding -----------------------------------------------------------------------------

def check_well_formed(seq):
    seq = np.asarray(seq)
    assert seq.shape[1] == SEQ_LEN and seq.dtype == np.int64
    assert np.all(seq[:, 0] == BOS)
    t = seq[:, 1] - TYPE_OFFSET
    assert np.all((t >= 0) & (t < 24))
    n = 2 * N_JOINTS[t]
    pos = np.arange(SEQ_LEN)[None]
    coord = (pos >= 2) & (pos < 2 + n[:, None])
    assert np.all((seq >= COORD_OFFSET)[coord])
    assert np.all(seq[np.arange(len(seq)), 2 + n] == EOS)
    assert np.all(seq[pos > 2 + n[:, None]] == PAD)
    ok, _, _ = decode_batch(seq)
    assert ok.all()


@pytest.mark.parametrize("temperature,top_k", [(0.0, None), (1.0, None), (1.0, 5), (2.0, 1)])
def test_generate_well_formed(temperature, top_k):
    model = tiny(1)
    ctrl, closed = curves(3, seed=2)
    seq = generate_tokens(model, ctrl, closed, [4, 0, 7], temperature=temperature, top_k=top_k,
                          seed=3)
    assert seq.shape == (11, SEQ_LEN)
    check_well_formed(seq)


def test_generate_covers_types_at_high_temperature():
    model = tiny(1)
    ctrl, closed = curves(1)
    seq = generate_tokens(model, ctrl, closed, 400, temperature=5.0, seed=0)
    check_well_formed(seq)
    assert len(np.unique(seq[:, 1])) >= 20  # four-bars and six-bars alike


def test_prefixes_respected():
    model = tiny(2)
    ctrl, closed = curves(2, seed=5)
    # scalar prefixes for all rows
    seq = generate_tokens(model, ctrl, closed, 3, temperature=1.0, type_prefix=3,
                          crank_prefix=np.array([10, 250]), seed=0)
    check_well_formed(seq)
    assert np.all(seq[:, 1] == TYPE_OFFSET + 3)
    assert np.all(seq[:, 2:4] == COORD_OFFSET + np.array([10, 250]))
    # per-row prefixes, -1 free (each crank coordinate separately)
    types = np.array([0, -1, 23, 5, -1, 1])
    crank = np.array([[0, 255], [-1, -1], [128, -1], [-1, 7], [3, 4], [-1, -1]])
    for temperature in (0.0, 1.0):
        seq = generate_tokens(model, ctrl, closed, 3, temperature=temperature,
                              type_prefix=types, crank_prefix=crank, seed=1)
        check_well_formed(seq)
        forced = types >= 0
        assert np.all(seq[forced, 1] == TYPE_OFFSET + types[forced])
        for j in range(2):
            f = crank[:, j] >= 0
            assert np.all(seq[f, 2 + j] == COORD_OFFSET + crank[f, j])
    with pytest.raises(ValueError):
        generate_tokens(model, ctrl, closed, 3, type_prefix=24)
    with pytest.raises(ValueError):
        generate_tokens(model, ctrl, closed, 3, crank_prefix=[256, 0])
    with pytest.raises(ValueError):
        generate_tokens(model, ctrl, closed, 3, crank_prefix=np.zeros((5, 2), int))


def test_greedy_is_deterministic_and_argmax():
    model = tiny(3)
    ctrl, closed = curves(3, seed=1)
    a = generate_tokens(model, ctrl, closed, 2, temperature=0.0)
    b = generate_tokens(model, ctrl, closed, 2, temperature=0.0, seed=99)
    assert np.array_equal(a, b)
    assert np.array_equal(a[0::2], a[1::2])  # both samples of a curve agree
    # each token is the argmax of its class under a full teacher-forced pass
    rows = np.repeat(np.arange(3), 2)
    with torch.no_grad():
        logits = model(torch.from_numpy(ctrl[rows]), torch.from_numpy(closed[rows]),
                       torch.from_numpy(a))
    assert np.array_equal(a[:, 1], TYPE_OFFSET + logits[:, 0, TYPE_OFFSET:COORD_OFFSET].argmax(-1).numpy())
    n = 2 * N_JOINTS[a[:, 1] - TYPE_OFFSET]
    for i in range(len(a)):
        want = COORD_OFFSET + logits[i, 1:1 + n[i], COORD_OFFSET:].argmax(-1).numpy()
        assert np.array_equal(a[i, 2:2 + n[i]], want)


def test_same_seed_same_samples():
    model = tiny(4)
    ctrl, closed = curves(5, seed=3)
    a = generate_tokens(model, ctrl, closed, 4, temperature=1.0, seed=7)
    b = generate_tokens(model, ctrl, closed, 4, temperature=1.0, seed=7)
    c = generate_tokens(model, ctrl, closed, 4, temperature=1.0, seed=8)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_single_curve_input():
    model = tiny(5)
    ctrl, closed = curves(1)
    seq = generate_tokens(model, ctrl[0], bool(closed[0]), 3, temperature=1.0, seed=0)
    check_well_formed(seq)
    assert generate_tokens(model, ctrl, closed, 0).shape == (0, SEQ_LEN)


# --- training -----------------------------------------------------------------------------

@dataclass
class FakeChunk:
    ctrl: np.ndarray
    closed: np.ndarray
    type_idx: np.ndarray
    joints: np.ndarray

    def __len__(self):
        return len(self.closed)


def fake_chunk(rng, n):
    """Learnable synthetic samples: closed curves are RRRR, open ones Watt1T1A1; the joints
    are scaled copies of the first control points."""
    ctrl, _ = curves(n, seed=int(rng.integers(1 << 30)))
    closed = rng.random(n) < 0.5
    type_idx = np.where(closed, 0, 14)
    joints = np.full((n, 8, 2), np.nan, np.float32)
    for i in range(n):
        k = N_JOINTS[type_idx[i]]
        joints[i, :k] = 1.5 * ctrl[i, :k * 8:8]
    return FakeChunk(ctrl, closed, type_idx, joints)


def fake_source(seed, start):
    i = start
    while True:
        yield fake_chunk(np.random.default_rng([seed, i]), 100)
        i += 1


KW = {"batch_size": 32, "lr": 3e-3, "seed": 0, "config": TINY, "val_every": 10, "ckpt_every": 10,
      "log_every": 1, "warmup": 3, "data": fake_source, "threads": 1,
      "val_data": fake_chunk(np.random.default_rng(123), 64)}


def losses(rec, after=0):
    return [h["loss"] for h in rec["history"] if "loss" in h and h["step"] > after]


def test_train_loss_decreases_and_resume_is_bit_identical(tmp_path):
    full = train(tmp_path / "a", steps=30, prefetch=True, **KW)
    ls = losses(full)
    assert len(ls) == 30
    assert np.mean(ls[-5:]) < ls[0] - 0.5
    vals = [h["val"] for h in full["history"] if "val" in h]
    assert len(vals) == 3 and vals[-1]["loss"] < vals[0]["loss"]
    assert (tmp_path / "a" / MODEL_NAME).exists() and full["finished"]

    part = train(tmp_path / "b", steps=30, stop_at=17, prefetch=False, **KW)
    assert part["step"] == 17 and not part["finished"]
    assert not (tmp_path / "b" / MODEL_NAME).exists()
    assert (tmp_path / "b" / CKPT_NAME).exists()
    rest = train(tmp_path / "b", steps=30, prefetch=True, **KW)
    assert rest["step"] == 30 and rest["samples"] == 30 * 32
    assert losses(rest) == ls  # history carries over; steps 18..30 match exactly
    a = torch.load(tmp_path / "a" / MODEL_NAME, weights_only=True)["state_dict"]
    b = torch.load(tmp_path / "b" / MODEL_NAME, weights_only=True)["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    # a finished run resumes as a no-op
    again = train(tmp_path / "b", steps=30, prefetch=False, **KW)
    assert again["step"] == 30


def test_progress_callback_stops(tmp_path):
    seen = []

    def cb(info):
        seen.append(info["step"])
        return info["step"] >= 4

    rec = train(tmp_path, steps=50, progress=cb, prefetch=False, **KW)
    assert rec["step"] == 4 and seen == [1, 2, 3, 4]
    with pytest.raises(ValueError):  # another config does not resume this checkpoint
        train(tmp_path, steps=50, **{**KW, "config": ModelConfig(d_model=16, n_heads=2)})


def test_save_load_round_trip(tmp_path):
    train(tmp_path, steps=3, prefetch=False, **KW)
    assert not _flush_denormal_on()  # train() puts the process-wide CPU flush mode back
    path = tmp_path / MODEL_NAME
    obj = torch.load(path, map_location="cpu", weights_only=True)
    assert obj["config"] == TINY.to_dict() and obj["record"]["step"] == 3
    model = load_model(path)
    assert not model.training and model.config == TINY
    assert model.record["train_args"]["batch_size"] == 32
    ref = MechTransformer(TINY)
    ref.load_state_dict(obj["state_dict"])
    ctrl, closed = curves(2)
    tok = torch.randint(0, 283, (2, 9))
    with torch.no_grad():
        assert torch.equal(model(torch.from_numpy(ctrl), torch.from_numpy(closed), tok),
                           ref.eval()(torch.from_numpy(ctrl), torch.from_numpy(closed), tok))
    ckpt_model = load_model(tmp_path / CKPT_NAME)  # checkpoints load too
    assert ckpt_model.config == TINY


def test_lr_schedule():
    f = [lr_factor(s, 100, 10, 0.1) for s in range(100)]
    assert f[0] == pytest.approx(0.1) and f[9] == pytest.approx(1.0)
    assert all(a >= b for a, b in itertools.pairwise(f[10:]))
    assert f[-1] == pytest.approx(0.1, abs=1e-3)
