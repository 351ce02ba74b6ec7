"""Grammar-constrained, batched sampling of mechanism token sequences (paper Sections 3.2-3.3).

`generate_tokens` decodes many rows at once with the KV cache of `MechTransformer`: one encoder
pass per distinct curve, the cross-attention K/V gathered per row. Rows are laid out
curve-major: curve c owns rows ``sum(n[:c]) .. sum(n[:c + 1]) - 1``. With ``n`` per curve the
two sampling strategies fit one call, e.g. affine sampling (56 transformed curves, ``n=1``
each) together with crank sampling (the original curve, ``n=56``, a crank prefix per row).

The grammar (token layout of `engine.model.tokens`): position 0 BOS; position 1 a type token;
positions 2 .. 1 + 2 n_t coordinate tokens (n_t the chosen type's joint count); position
2 + 2 n_t EOS; PAD after. Each sampled position is restricted to its token class, so every
returned row is well formed. Prefixes (Section 3.3) are literal: the type token at position 1
and/or the crank-vector bins at positions 2, 3 are written instead of sampled and fed to the
decoder, the remaining tokens sampled conditioned on them.
"""

from __future__ import annotations

import numpy as np
import torch

from engine.model.tokens import (
    BOS,
    EOS,
    N_JOINTS,
    PAD,
    SEQ_LEN,
    VOCAB,
    per_row_prefixes,
)
from engine.model.tokens import COORD_OFFSET as COORD0
from engine.model.tokens import TYPE_OFFSET as TYPE0

assert (PAD, BOS, EOS, TYPE0, COORD0, VOCAB, SEQ_LEN) == (0, 1, 2, 3, 27, 283, 19)

__all__ = ["N_JOINTS", "generate_tokens", "per_row_prefixes"]


def _choose(logits: torch.Tensor, temperature: float, top_k: int | None,
            rng: torch.Generator | None) -> torch.Tensor:
    """logits (B, V) over one token class -> (B,) int64 class-local indices."""
    if temperature == 0:
        return logits.argmax(dim=-1)
    logits = logits.float() / temperature
    if top_k is not None and top_k < logits.shape[-1]:
        vals, idx = logits.topk(top_k, dim=-1)
        pick = torch.multinomial(torch.softmax(vals, dim=-1), 1, generator=rng)
        return idx.gather(1, pick).squeeze(1)
    return torch.multinomial(torch.softmax(logits, dim=-1), 1, generator=rng).squeeze(1)


def generate_tokens(model, ctrl, closed, n=1, *, temperature: float = 1.0,
                    top_k: int | None = None, type_prefix=None, crank_prefix=None,
                    seed: int | None = None) -> np.ndarray:
    """Sample well-formed token sequences for C curves.

    model: `MechTransformer` (put in eval mode here). ctrl: (C, 64, 2) or (64, 2) canonical
    control points; closed: (C,) bool or a bool. n: samples per curve, an int or (C,) ints;
    n_total = sum. Rows are curve-major (the n[0] samples of curve 0 first).
    temperature: 0 = greedy (argmax), else softmax temperature. top_k: sample among the k most
    likely tokens of the allowed class (None / 0 = all).
    type_prefix: None, a type index (all rows) or (n_total,) per-row indices, -1 = free.
    crank_prefix: None, (2,) bin indices of the crank vector (x1 - x0, y1 - y0) for all rows,
    or (n_total, 2) per row, -1 = free (each coordinate separately).
    seed: seeds a private torch.Generator (deterministic); None draws from torch's global RNG.
    Returns (n_total, 19) int64 tokens.
    """
    if temperature < 0:
        raise ValueError("temperature must be >= 0")
    if top_k is not None and top_k < 0:
        raise ValueError("top_k must be >= 0")
    top_k = top_k or None
    ctrl_t = torch.as_tensor(np.asarray(ctrl, dtype=np.float32))
    if ctrl_t.ndim == 2:
        ctrl_t = ctrl_t.unsqueeze(0)
    n_curves = ctrl_t.shape[0]
    closed_t = torch.as_tensor(np.broadcast_to(np.asarray(closed, dtype=bool), (n_curves,)).copy())
    counts = np.broadcast_to(np.asarray(n, dtype=np.int64), (n_curves,))
    if np.any(counts < 0):
        raise ValueError("n must be >= 0")
    n_total = int(counts.sum())
    type_pre, crank_pre = per_row_prefixes(n_total, type_prefix, crank_prefix)
    seq = np.full((n_total, SEQ_LEN), PAD, dtype=np.int64)
    if n_total == 0:
        return seq
    seq[:, 0] = BOS
    rng = None if seed is None else torch.Generator().manual_seed(int(seed))

    keep = counts > 0  # encode only curves that have rows
    row_curve = np.repeat(np.arange(int(keep.sum())), counts[keep])
    model.eval()
    with torch.inference_mode():
        memory = model.encode(ctrl_t[torch.as_tensor(keep)], closed_t[torch.as_tensor(keep)])
        index = None if len(row_curve) == memory.shape[0] else torch.as_tensor(row_curve)
        cache = model.init_cache(memory, index)

        type_free = torch.as_tensor(type_pre < 0)
        tok = torch.full((n_total,), BOS, dtype=torch.int64)
        # position 1: type token
        logits, cache = model.decode_step(tok, cache)
        if bool(type_free.any()):
            choice = _choose(logits[:, TYPE0:COORD0], temperature, top_k, rng) + TYPE0
            tok = torch.where(type_free, choice, torch.as_tensor(type_pre + TYPE0))
        else:
            tok = torch.as_tensor(type_pre + TYPE0)
        seq[:, 1] = tok.numpy()
        last = 1 + 2 * N_JOINTS[seq[:, 1] - TYPE0]  # last coordinate position per row
        last_t = torch.as_tensor(last)
        crank_free = [torch.as_tensor(crank_pre[:, j] < 0) for j in range(2)]
        crank_tok = [torch.as_tensor(crank_pre[:, j] + COORD0) for j in range(2)]
        for p in range(2, int(last.max()) + 1):
            logits, cache = model.decode_step(tok, cache)
            tok = _choose(logits[:, COORD0:], temperature, top_k, rng) + COORD0
            if p <= 3:
                tok = torch.where(crank_free[p - 2], tok, crank_tok[p - 2])
            tok = torch.where(last_t >= p, tok, torch.as_tensor(EOS))  # ended rows: inert input
            seq[:, p] = tok.numpy()
    seq = np.where(np.arange(SEQ_LEN)[None, :] <= last[:, None], seq, PAD)
    seq[np.arange(n_total), last + 1] = EOS
    return seq
