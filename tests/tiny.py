"""A tiny randomly initialised model, for tests that need a generator but not a good one."""

from __future__ import annotations

import torch

from engine.model.network import MechTransformer, ModelConfig

TINY = ModelConfig(d_model=32, n_heads=2, n_enc=1, n_dec=2, d_ff=64)


def tiny_model(seed: int = 0) -> MechTransformer:
    """A TINY MechTransformer with weights drawn from `seed`, in eval mode."""
    torch.manual_seed(seed)
    return MechTransformer(TINY).eval()
