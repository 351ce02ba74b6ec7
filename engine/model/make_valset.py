"""Write the fixed validation set: 500 target curves with their mechanisms, seeded.

Run ``python -m engine.model.make_valset [--out PATH]``; it writes `engine/data/valset.npz`
and prints its digest (`digest`: sha256 over the arrays' bytes in KEYS order, so zip
timestamps do not matter).

The samples come from the training distribution (`engine.model.dataset`) drawn from the
validation seed space (SeedSequence(VALSET_SEED, spawn_key=(1, 0)); training chunks use
spawn keys (0, i)), stratified by type: every type gets 500 // 24 = 20 samples and 20 types
drawn at random one more. Arrays (canonical units, the frame of each coupler curve):

- types (24,) str: engine.TYPES, the meaning of type_idx.
- type_idx (500,) int64; joints (500, 8, 2) float64, NaN past the type's joint count (the
  mechanism: simulate_batch(TYPES[t], joints[:n]) reproduces the curve).
- closed (500,) bool; n_valid (500,) int64; start (500,) int64 (index of the joints' pose in
  the curve).
- curve (500, 360, 2) float32, NaN past n_valid; ctrl (500, 64, 2) float32 (its B-spline
  fit, the model input); tokens (500, 19) int64.
"""

from __future__ import annotations

import argparse
import hashlib
from pathlib import Path

import numpy as np

from engine.kinematics.topologies import TYPES
from engine.model.dataset import TUNE_KEY, VALSET_KEY, chunk_rng, generate_quota
from engine.model.tokens import N_TYPES

VALSET_SEED = 20260101
N_VALSET = 500
PATH = Path(__file__).resolve().parents[1] / "data" / "valset.npz"
KEYS = ("types", "type_idx", "joints", "closed", "n_valid", "start", "curve", "ctrl", "tokens")


def build(split: str = "validation", n: int = N_VALSET) -> dict[str, np.ndarray]:
    """The validation set's arrays (module docstring); deterministic.

    split "tune": the tuning split instead, n samples drawn the same way from its own seed
    space (spawn key (2, 0)), disjoint from training and validation. Sampling settings are
    tuned on it (engine.evaluation.tune), never on the validation set.
    """
    key = {"validation": VALSET_KEY, "tune": TUNE_KEY}[split]
    rng = chunk_rng(VALSET_SEED, 0, key=key)
    quotas = np.full(N_TYPES, n // N_TYPES, np.int64)
    quotas[rng.permutation(N_TYPES)[:n % N_TYPES]] += 1
    data, _ = generate_quota(rng, quotas, want_curve=True)
    order = np.lexsort((np.arange(n), data["type_idx"]))  # by type, draw order within
    out = {
        "types": np.array(TYPES),
        "type_idx": data["type_idx"][order].astype(np.int64),
        "joints": data["joints"][order].astype(np.float64),
        "closed": data["closed"][order].astype(bool),
        "n_valid": data["n_valid"][order].astype(np.int64),
        "start": data["start"][order].astype(np.int64),
        "curve": data["curve"][order].astype(np.float32),
        "ctrl": data["ctrl"][order].astype(np.float32),
        "tokens": data["tokens"][order].astype(np.int64),
    }
    return out


def digest(arrays: dict[str, np.ndarray]) -> str:
    """sha256 hex digest of the arrays in KEYS order: each key, dtype, shape and C-order bytes."""
    h = hashlib.sha256()
    for key in KEYS:
        a = np.ascontiguousarray(arrays[key])
        h.update(f"{key}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def load(path: Path | str = PATH) -> dict[str, np.ndarray]:
    """The stored validation set's arrays."""
    with np.load(path) as f:
        return {key: f[key] for key in KEYS}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=PATH, help=f"output file (default {PATH})")
    args = parser.parse_args(argv)
    arrays = build()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.out, **arrays)
    print(f"{args.out}: {N_VALSET} samples, {int(arrays['closed'].sum())} closed, "
          f"{args.out.stat().st_size / 1e6:.2f} MB")
    print(f"sha256 {digest(arrays)}")


if __name__ == "__main__":
    main()
