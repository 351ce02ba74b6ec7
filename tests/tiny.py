"""A tiny randomly initialised model, for tests that need a generator but not a good one."""

from __future__ import annotations

import torch

from engine.model.network import MechTransformer, ModelConfig

TINY = ModelConfig(d_model=32, n_heads=2, n_enc=1, n_dec=2, d_ff=64)


def tiny_model(seed: int = 0) -> MechTransformer:
    """A TINY MechTransformer with weights drawn from `seed`, in eval mode."""
    torch.manual_seed(seed)
    return MechTransformer(TINY).eval()


class StandInGenerator:
    """A generator with `Generator.decode`'s contract and no model: row r of a call is the
    stored tokens of validation mechanism (7 r) mod 500 (all 24 types), with the crank prefix
    written in where one is given. No floating-point model numerics, so what it produces is
    the same on every machine (for screenshots kept across machines)."""

    def __init__(self):
        from engine.model.make_valset import load

        self.tokens = load()["tokens"]

    def decode(self, ctrl, closed, n=1, *, temperature=None, top_k=None, type_prefix=None,
               crank_prefix=None, seed=None):
        import numpy as np

        from engine.model import tokens as tk

        if type_prefix is not None:
            raise ValueError("StandInGenerator has no type prefix")
        rows = int(np.broadcast_to(np.asarray(n), (len(ctrl),)).sum())
        seq = self.tokens[(7 * np.arange(rows)) % len(self.tokens)].copy()
        _, crank = tk.per_row_prefixes(rows, None, crank_prefix)
        free = crank[:, 0] < 0
        seq[~free, 2:4] = crank[~free] + tk.COORD_OFFSET
        ok, type_idx, joints = tk.decode_batch(seq)
        assert ok.all()
        return seq, type_idx, joints
