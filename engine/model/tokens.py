"""The token sequence of a mechanism: its type, then its quantized joints in canonical units.

Vocabulary (283 tokens): PAD = 0, BOS = 1, EOS = 2, type tokens 3..26 (3 + index in
engine.TYPES), coordinate tokens 27..282 (27 + bin). A coordinate is one of NB = 256 uniform
bins on [-4, 4] (width 1/32, values outside clip to the end bins), decoded to its bin centre
-4 + (i + 0.5) / 32.

Sequence of an n-joint mechanism (joints (n, 2) in the canonical frame of its coupler curve,
`engine.model.frame`): ``[BOS, type, bin(x1 - x0), bin(y1 - y0), bin(x0), bin(y0), bin(x2),
bin(y2), ..., bin(x_{n-1}), bin(y_{n-1}), EOS]``: the crank vector first (so a crank prefix
can be forced when decoding), then every joint but the crank pin, which decodes as joint 0
plus the crank vector. Length 2 n + 3: 13 for the 5-joint types, 17 or 19 for six-bars;
batches pad with PAD to SEQ_LEN = 19.
"""

from __future__ import annotations

import numpy as np

from engine.kinematics.topologies import TYPES, get_topology

PAD, BOS, EOS = 0, 1, 2
TYPE_OFFSET = 3
N_TYPES = len(TYPES)  # 24
COORD_OFFSET = TYPE_OFFSET + N_TYPES  # 27
NB = 256
LO, HI = -4.0, 4.0
WIDTH = (HI - LO) / NB  # 1/32
VOCAB = COORD_OFFSET + NB  # 283
MAX_JOINTS = 8
SEQ_LEN = 2 + 2 + 2 * (MAX_JOINTS - 1) + 1  # 19

# (24,) joints per type index, and sequence length per type index (EOS included)
N_JOINTS = np.array([get_topology(t).n_joints for t in TYPES], np.int64)
SEQ_LENGTHS = 2 * N_JOINTS + 3
N_JOINTS.setflags(write=False)
SEQ_LENGTHS.setflags(write=False)


class TokenError(ValueError):
    """A token sequence that is not a well-formed mechanism (e.g. a model's bad sample)."""


def type_index(mech_type: str | int) -> int:
    """Index in engine.TYPES of a type name (an int passes through, range-checked)."""
    if isinstance(mech_type, (int, np.integer)):
        if not 0 <= int(mech_type) < N_TYPES:
            raise KeyError(f"type index {mech_type} outside 0..{N_TYPES - 1}")
        return int(mech_type)
    return TYPES.index(get_topology(mech_type).name)


def to_bin(values) -> np.ndarray:
    """Coordinates (any shape, canonical units) -> bin indices 0..NB-1 (int64), clipped."""
    idx = np.floor((np.asarray(values, dtype=np.float64) - LO) / WIDTH)
    return np.clip(np.nan_to_num(idx, nan=0.0), 0, NB - 1).astype(np.int64)


def bin_centre(bins) -> np.ndarray:
    """Bin indices -> their centres (float64)."""
    return LO + (np.asarray(bins, dtype=np.float64) + 0.5) * WIDTH


def _order(n: int) -> list[int]:
    return [0] + list(range(2, n))


def encode_tokens(mech_type: str | int, joints) -> np.ndarray:
    """(type name or index, joints (n, 2) canonical units) -> (2 n + 3,) int64 tokens."""
    t = type_index(mech_type)
    j = np.asarray(joints, dtype=np.float64)
    n = int(N_JOINTS[t])
    if j.shape != (n, 2):
        raise ValueError(f"{TYPES[t]} needs joints of shape ({n}, 2), got {j.shape}")
    coords = np.concatenate([j[1] - j[0], j[_order(n)].reshape(-1)])
    return np.concatenate([[BOS, TYPE_OFFSET + t], COORD_OFFSET + to_bin(coords), [EOS]]).astype(np.int64)


def decode_tokens(tokens) -> tuple[str, np.ndarray]:
    """Tokens (with or without BOS; anything after EOS, e.g. PAD, ignored) -> (type name,
    joints (n, 2) float64 bin centres). Raises TokenError when malformed."""
    seq = [int(v) for v in np.asarray(tokens).reshape(-1)]
    if seq and seq[0] == BOS:
        seq = seq[1:]
    if EOS not in seq:
        raise TokenError("token sequence has no EOS")
    seq = seq[:seq.index(EOS)]
    if not seq or not TYPE_OFFSET <= seq[0] < COORD_OFFSET:
        raise TokenError("token sequence does not start with a type token")
    t = seq[0] - TYPE_OFFSET
    n = int(N_JOINTS[t])
    coords = np.array(seq[1:], np.int64)
    if len(coords) != 2 * n or np.any((coords < COORD_OFFSET) | (coords >= VOCAB)):
        raise TokenError(f"{TYPES[t]} needs {2 * n} coordinate tokens, got {seq[1:]}")
    v = bin_centre(coords - COORD_OFFSET)
    joints = np.empty((n, 2))
    joints[_order(n)] = v[2:].reshape(-1, 2)
    joints[1] = joints[0] + v[:2]
    return TYPES[t], joints


# Coordinate pair k of a sequence is joint _POS[k] (pair 0, joint 1: the crank vector).
_POS = np.array([1, 0, 2, 3, 4, 5, 6, 7])


def encode_batch(type_idx, joints) -> np.ndarray:
    """type_idx (B,) ints, joints (B, 8, 2) canonical units, NaN (or anything) past each
    type's joint count -> (B, 19) int64 tokens, PAD-padded. Equals `encode_tokens` per row."""
    t = np.asarray(type_idx, dtype=np.int64).reshape(-1)
    j = np.asarray(joints, dtype=np.float64)
    if j.shape != (len(t), MAX_JOINTS, 2):
        raise ValueError(f"joints must be ({len(t)}, {MAX_JOINTS}, 2), got {j.shape}")
    pairs = j[:, _POS].copy()
    pairs[:, 0] -= j[:, 0]  # crank vector
    coords = COORD_OFFSET + to_bin(pairs.reshape(len(t), 2 * MAX_JOINTS))
    out = np.full((len(t), SEQ_LEN), PAD, np.int64)
    out[:, 0] = BOS
    out[:, 1] = TYPE_OFFSET + t
    n_coord = 2 * N_JOINTS[t]  # (B,)
    slot = np.arange(2 * MAX_JOINTS)
    out[:, 2:2 + 2 * MAX_JOINTS] = np.where(slot < n_coord[:, None], coords, PAD)
    out[np.arange(len(t)), 2 + n_coord] = EOS
    return out


def decode_batch(tokens) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """tokens (B, T) int64, BOS first -> (ok (B,) bool, type_idx (B,) int64 (-1 where not ok),
    joints (B, 8, 2) float64, NaN past the joint count and where not ok). A row is ok when it
    is BOS, a type token, exactly that type's coordinate tokens, then EOS."""
    tok = np.asarray(tokens, dtype=np.int64)
    b, width = tok.shape
    full = np.full((b, SEQ_LEN + 1), PAD, np.int64)
    full[:, :min(width, SEQ_LEN + 1)] = tok[:, :SEQ_LEN + 1]
    t = full[:, 1] - TYPE_OFFSET
    ok = (full[:, 0] == BOS) & (t >= 0) & (t < N_TYPES)
    tt = np.where(ok, t, 0)
    n_coord = 2 * N_JOINTS[tt]
    slot = np.arange(2 * MAX_JOINTS)
    coords = full[:, 2:2 + 2 * MAX_JOINTS]
    is_coord = (coords >= COORD_OFFSET) & (coords < VOCAB)
    ok &= np.all(is_coord | (slot >= n_coord[:, None]), axis=1)
    ok &= full[np.arange(b), 2 + n_coord] == EOS
    v = bin_centre(coords - COORD_OFFSET).reshape(b, MAX_JOINTS, 2)
    joints = np.full((b, MAX_JOINTS, 2), np.nan)
    joints[:, _POS] = v
    joints[:, 1] = joints[:, 0] + v[:, 0]  # joint 0 + crank vector
    joints[np.arange(MAX_JOINTS)[None, :] >= N_JOINTS[tt][:, None]] = np.nan
    joints[~ok] = np.nan
    return ok, np.where(ok, t, -1), joints


def _per_row(value, n_total: int, width: int | None, hi: int, name: str) -> np.ndarray:
    """None / scalar (or (width,) vector) / per-row array -> per-row int64, -1 = free."""
    shape = (n_total,) if width is None else (n_total, width)
    if value is None:
        return np.full(shape, -1, dtype=np.int64)
    a = np.asarray(value)
    if a.dtype.kind not in "iu":
        if a.dtype.kind == "f" and np.all(a == np.round(a)):
            a = a.astype(np.int64)
        else:
            raise TypeError(f"{name} must hold integers, got dtype {a.dtype}")
    a = a.astype(np.int64)
    single = () if width is None else (width,)
    if a.shape == single:
        a = np.broadcast_to(a, shape)
    elif a.shape != shape:
        raise ValueError(f"{name} must have shape {single or 'scalar'} or {shape}, got {a.shape}")
    if np.any((a < -1) | (a >= hi)):
        raise ValueError(f"{name} values must be -1 (free) or in [0, {hi})")
    return np.ascontiguousarray(a)


def per_row_prefixes(n_total: int, type_prefix=None, crank_prefix=None):
    """Normalize prefixes to arrays: type (n_total,) and crank (n_total, 2), -1 = free."""
    t = _per_row(type_prefix, n_total, None, N_TYPES, "type_prefix")
    c = _per_row(crank_prefix, n_total, 2, NB, "crank_prefix")
    return t, c
