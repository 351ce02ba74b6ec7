"""MechaFormer-style Transformer encoder-decoder (paper Section 3.1).

The encoder reads the K = 64 B-spline control points of the canonical target curve (centroid
0, RMS radius 1): each run of `ModelConfig.patch` consecutive control points (default 2, i.e.
32 encoder tokens; 1 gives one token per point) is embedded linearly from its coordinates and
the closed flag, ``(x_i, y_i, ..., x_{i+p-1}, y_{i+p-1}, closed)``, plus a learned positional
embedding, and passes pre-norm self-attention layers. The decoder generates the mechanism token
sequence (``engine.model.tokens``: BOS, type, coordinate bins, EOS, PAD) with causal
self-attention and cross-attention to the encoder memory, and outputs logits over the vocabulary.

Attention is written out here (on top of ``scaled_dot_product_attention``) so that decoding
can run incrementally: `MechTransformer.encode` gives the memory once per curve,
`MechTransformer.init_cache` precomputes the cross-attention K/V of every decoder layer (and
may gather them per output row, so that many samples of one curve share one encoder pass) and
`MechTransformer.decode_step` feeds one token per row, appending to preallocated self-attention
K/V buffers. `MechTransformer.forward` is the full teacher-forced pass used in training; in
eval mode the two agree to float32 round-off.

Threads: the package (engine/model/__init__.py) sets OMP_WAIT_POLICY=PASSIVE unless the
environment already says otherwise, which only takes effect if torch is not imported yet. With
torch's default (spinning) OpenMP threads, a 2-thread run on 2 cores that other jobs also use
stalls at every op's barrier; passive threads keep the contended rates close to one core's
and cost little when the cores are free.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["DecodeCache", "MechTransformer", "ModelConfig"]


@dataclass(frozen=True)
class ModelConfig:
    """Network hyper-parameters; the defaults are sized for training on a few CPU cores.

    d_model: int, width of every token embedding and attention layer
    n_heads: int, attention heads per layer (must divide d_model)
    n_enc: int, encoder layers
    n_dec: int, decoder layers
    d_ff: int, hidden width of each feed-forward block
    dropout: float in [0, 1), dropout rate in training
    vocab: int, token vocabulary size; must match `engine.model.tokens` (283)
    max_len: int, decoder sequence length; must match `engine.model.tokens` (19)
    n_ctrl: int, B-spline control points of the input curve (the paper's K)
    patch: int, consecutive control points per encoder token (must divide n_ctrl; 1: one
        token per control point; 2 halves the encoder's sequence, which dominates its cost)
    """

    d_model: int = 128
    n_heads: int = 4
    n_enc: int = 2
    n_dec: int = 2
    d_ff: int = 256
    dropout: float = 0.0
    vocab: int = 283
    max_len: int = 19
    n_ctrl: int = 64
    patch: int = 2

    def __post_init__(self):
        if self.d_model % self.n_heads:
            raise ValueError(f"d_model {self.d_model} not divisible by n_heads {self.n_heads}")
        for name in ("d_model", "n_heads", "n_enc", "n_dec", "d_ff", "vocab", "max_len", "n_ctrl"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1")
        if self.patch < 1 or self.n_ctrl % self.patch:
            raise ValueError(f"patch {self.patch} must divide n_ctrl {self.n_ctrl}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError("dropout must be in [0, 1)")

    def to_dict(self) -> dict:
        """Plain dict (ints/floats only): safe under ``torch.load(weights_only=True)``."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


@dataclass
class DecodeCache:
    """Incremental decoding state for a batch of B rows (H heads of width d_head).

    self_k: per decoder layer, (B, H, max_len, d_head) float32 self-attention keys; positions
        < pos are filled
    self_v: per decoder layer, (B, H, max_len, d_head) float32 self-attention values, as self_k
    cross_k: per decoder layer, (B, H, n_mem, d_head) float32 cross-attention keys,
        precomputed from the encoder memory of n_mem tokens
    cross_v: per decoder layer, (B, H, n_mem, d_head) float32 cross-attention values
    pos: int, index of the next token to feed
    """

    self_k: list[torch.Tensor]
    self_v: list[torch.Tensor]
    cross_k: list[torch.Tensor]
    cross_v: list[torch.Tensor]
    pos: int = 0


class _Attention(nn.Module):
    """Multi-head attention with separate query and key/value projections."""

    def __init__(self, d: int, h: int, dropout: float):
        super().__init__()
        self.h = h
        self.dh = d // h
        self.q = nn.Linear(d, d)
        self.kv = nn.Linear(d, 2 * d)
        self.out = nn.Linear(d, d)
        self.dropout = dropout

    def _split(self, x: torch.Tensor) -> torch.Tensor:
        """(B, T, d) -> (B, H, T, dh)."""
        b, t, _ = x.shape
        return x.view(b, t, self.h, self.dh).transpose(1, 2)

    def _merge(self, x: torch.Tensor) -> torch.Tensor:
        b, _, t, _ = x.shape
        return x.transpose(1, 2).reshape(b, t, self.h * self.dh)

    def project_kv(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, T, d) -> K, V each (B, H, T, dh)."""
        k, v = self.kv(x).chunk(2, dim=-1)
        return self._split(k), self._split(v)

    def attend(self, q_in: torch.Tensor, k: torch.Tensor, v: torch.Tensor,
               causal: bool = False) -> torch.Tensor:
        q = self._split(self.q(q_in))
        p = self.dropout if self.training else 0.0
        y = F.scaled_dot_product_attention(q, k, v, dropout_p=p, is_causal=causal)
        return self.out(self._merge(y))

    def forward(self, x: torch.Tensor, causal: bool = False) -> torch.Tensor:
        k, v = self.project_kv(x)
        return self.attend(x, k, v, causal=causal)


class _FeedForward(nn.Module):
    """Position-wise feed-forward block: (B, T, d) -> (B, T, d)."""

    def __init__(self, d: int, d_ff: int, dropout: float):
        super().__init__()
        self.fc1 = nn.Linear(d, d_ff)
        self.fc2 = nn.Linear(d_ff, d)
        self.drop = nn.Dropout(dropout)

    def forward(self, x):
        return self.fc2(self.drop(F.gelu(self.fc1(x))))


class _EncoderLayer(nn.Module):
    """Pre-norm encoder layer: self-attention then feed-forward, (B, T, d) -> (B, T, d)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        d = cfg.d_model
        self.ln1 = nn.LayerNorm(d)
        self.attn = _Attention(d, cfg.n_heads, cfg.dropout)
        self.ln2 = nn.LayerNorm(d)
        self.ff = _FeedForward(d, cfg.d_ff, cfg.dropout)
        self.drop = nn.Dropout(cfg.dropout)

    def forward(self, x):
        x = x + self.drop(self.attn(self.ln1(x)))
        return x + self.drop(self.ff(self.ln2(x)))


class _DecoderLayer(nn.Module):
    """Pre-norm decoder layer: causal self-attention, cross-attention to the memory, feed-forward."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        d = cfg.d_model
        self.ln1 = nn.LayerNorm(d)
        self.self_attn = _Attention(d, cfg.n_heads, cfg.dropout)
        self.ln2 = nn.LayerNorm(d)
        self.cross_attn = _Attention(d, cfg.n_heads, cfg.dropout)
        self.ln3 = nn.LayerNorm(d)
        self.ff = _FeedForward(d, cfg.d_ff, cfg.dropout)
        self.drop = nn.Dropout(cfg.dropout)

    def forward(self, x, mem_k, mem_v, self_kv=None, t: int = 0):
        """x (B, T, d) -> (B, T, d), causal over T. With self_kv = (K, V) cache tensors
        (B, H, max_len, dh), x is the single position t (T = 1): its keys and values are
        written at t and it attends to positions 0 .. t."""
        h = self.ln1(x)
        if self_kv is None:
            a = self.self_attn(h, causal=True)
        else:
            sk, sv = self_kv
            sk[:, :, t:t + 1], sv[:, :, t:t + 1] = self.self_attn.project_kv(h)
            a = self.self_attn.attend(h, sk[:, :, :t + 1], sv[:, :, :t + 1])
        x = x + self.drop(a)
        x = x + self.drop(self.cross_attn.attend(self.ln2(x), mem_k, mem_v))
        return x + self.drop(self.ff(self.ln3(x)))


class MechTransformer(nn.Module):
    """Control points (B, 64, 2) + closed flag (B,) -> token logits (B, T, vocab)."""

    def __init__(self, config: ModelConfig | None = None):
        super().__init__()
        cfg = config or ModelConfig()
        self.config = cfg
        d = cfg.d_model
        self.in_proj = nn.Linear(2 * cfg.patch + 1, d)
        self.enc_pos = nn.Parameter(torch.zeros(1, cfg.n_ctrl // cfg.patch, d))
        self.enc_layers = nn.ModuleList(_EncoderLayer(cfg) for _ in range(cfg.n_enc))
        self.enc_ln = nn.LayerNorm(d)
        self.tok_emb = nn.Embedding(cfg.vocab, d)
        self.dec_pos = nn.Parameter(torch.zeros(1, cfg.max_len, d))
        self.dec_layers = nn.ModuleList(_DecoderLayer(cfg) for _ in range(cfg.n_dec))
        self.dec_ln = nn.LayerNorm(d)
        self.head = nn.Linear(d, cfg.vocab)
        self.drop = nn.Dropout(cfg.dropout)
        self._init_weights()

    def _init_weights(self):
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.normal_(m.weight, std=0.02)
                nn.init.zeros_(m.bias)
            elif isinstance(m, nn.Embedding):
                nn.init.normal_(m.weight, std=0.02)
        nn.init.normal_(self.enc_pos, std=0.02)
        nn.init.normal_(self.dec_pos, std=0.02)
        # scale residual output projections by depth (GPT-2 style)
        scale = 1.0 / math.sqrt(2 * max(self.config.n_enc, self.config.n_dec))
        for layer in [*self.enc_layers, *self.dec_layers]:
            for m in layer.modules():
                if isinstance(m, (_Attention,)):
                    m.out.weight.data.mul_(scale)
                elif isinstance(m, _FeedForward):
                    m.fc2.weight.data.mul_(scale)

    def n_params(self) -> int:
        return sum(p.numel() for p in self.parameters())

    # ---- encoder -------------------------------------------------------------------------

    def encode(self, ctrl: torch.Tensor, closed: torch.Tensor) -> torch.Tensor:
        """ctrl (B, n_ctrl, 2) float32, closed (B,) bool -> memory (B, n_ctrl / patch, d_model)."""
        cfg = self.config
        if ctrl.ndim != 3 or ctrl.shape[1:] != (cfg.n_ctrl, 2):
            raise ValueError(f"ctrl must be (B, {cfg.n_ctrl}, 2), got {tuple(ctrl.shape)}")
        n_tok = cfg.n_ctrl // cfg.patch
        ctrl = ctrl.to(self.enc_pos.dtype).reshape(ctrl.shape[0], n_tok, 2 * cfg.patch)
        flag = closed.to(ctrl.dtype).view(-1, 1, 1).expand(-1, n_tok, 1)
        x = self.in_proj(torch.cat([ctrl, flag], dim=-1)) + self.enc_pos
        x = self.drop(x)
        for layer in self.enc_layers:
            x = layer(x)
        return self.enc_ln(x)

    # ---- decoder, full (teacher forcing) -------------------------------------------------

    def decode(self, tokens: torch.Tensor, memory: torch.Tensor) -> torch.Tensor:
        """tokens (B, T) int64, T <= max_len, memory (B, n_mem, d) -> logits (B, T, vocab).

        logits[:, t] predicts token t + 1 from tokens[:, :t + 1] (causal).
        """
        t = tokens.shape[1]
        if t > self.config.max_len:
            raise ValueError(f"sequence length {t} > max_len {self.config.max_len}")
        x = self.drop(self.tok_emb(tokens) + self.dec_pos[:, :t])
        for layer in self.dec_layers:
            mk, mv = layer.cross_attn.project_kv(memory)
            x = layer(x, mk, mv)
        return self.head(self.dec_ln(x))

    def forward(self, ctrl: torch.Tensor, closed: torch.Tensor,
                tokens: torch.Tensor) -> torch.Tensor:
        """Teacher-forced pass: (B, 64, 2), (B,), (B, T) -> logits (B, T, vocab)."""
        return self.decode(tokens, self.encode(ctrl, closed))

    # ---- decoder, incremental ------------------------------------------------------------

    def init_cache(self, memory: torch.Tensor, index: torch.Tensor | None = None) -> DecodeCache:
        """Precompute cross-attention K/V from memory (C, n_mem, d).

        index: optional (B,) int64 row -> memory row map (e.g. `repeat_interleave` of curve
        ids), so that B decoded rows share C encoder passes; the gather happens on the
        projected K/V, which costs less than projecting repeated memory.
        """
        cfg = self.config
        ck, cv, sk, sv = [], [], [], []
        for layer in self.dec_layers:
            k, v = layer.cross_attn.project_kv(memory)
            if index is not None:
                k, v = k.index_select(0, index), v.index_select(0, index)
            ck.append(k)
            cv.append(v)
        b = ck[0].shape[0]
        h, dh = cfg.n_heads, cfg.d_model // cfg.n_heads
        for _ in self.dec_layers:
            sk.append(memory.new_zeros(b, h, cfg.max_len, dh))
            sv.append(memory.new_zeros(b, h, cfg.max_len, dh))
        return DecodeCache(sk, sv, ck, cv, 0)

    def decode_step(self, tokens_t: torch.Tensor, cache: DecodeCache | None,
                    memory: torch.Tensor | None = None) -> tuple[torch.Tensor, DecodeCache]:
        """Feed one token per row at position ``cache.pos``.

        tokens_t: (B,) int64. cache: from `init_cache` (or None: built from memory, whose
        batch must then be B). Returns logits (B, vocab) for the next token and the cache,
        advanced in place by one position. Use in eval mode (no dropout).
        """
        if cache is None:
            if memory is None:
                raise ValueError("decode_step needs a cache or the encoder memory")
            cache = self.init_cache(memory)
        t = cache.pos
        if t >= self.config.max_len:
            raise ValueError(f"cache full (max_len {self.config.max_len})")
        x = self.tok_emb(tokens_t).unsqueeze(1) + self.dec_pos[:, t:t + 1]
        for i, layer in enumerate(self.dec_layers):
            x = layer(x, cache.cross_k[i], cache.cross_v[i], (cache.self_k[i], cache.self_v[i]), t)
        cache.pos = t + 1
        return self.head(self.dec_ln(x[:, 0])), cache
