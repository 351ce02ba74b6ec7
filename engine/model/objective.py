"""The training objective and its measurements: the learning-rate schedule, the teacher-forced
loss, held-out metrics and the model step's throughput.

Loss: cross-entropy of logits[:, t] against tokens[:, t + 1] (BOS is input only, never a
target), PAD targets ignored.
"""

from __future__ import annotations

import math
import time

import torch
import torch.nn.functional as F

from engine.model.network import MechTransformer, ModelConfig
from engine.model.tokens import COORD_OFFSET as COORD0
from engine.model.tokens import PAD

__all__ = ["evaluate", "loss", "lr_factor", "measure_throughput"]


def lr_factor(step: int, total: int, warmup: int, min_ratio: float) -> float:
    """Multiplier of the peak lr for optimizer step `step` (0-based): linear warmup over
    `warmup` steps, then cosine decay to min_ratio at `total`."""
    if warmup > 0 and step < warmup:
        return (step + 1) / warmup
    span = max(total - warmup, 1)
    frac = min(max(step - warmup, 0) / span, 1.0)
    return min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + math.cos(math.pi * frac))


def loss(model, ctrl, closed, tokens):
    """Teacher-forced cross-entropy of logits[:, t] against tokens[:, t + 1], PAD ignored."""
    logits = model(ctrl, closed, tokens[:, :-1])
    return F.cross_entropy(logits.reshape(-1, logits.shape[-1]), tokens[:, 1:].reshape(-1),
                           ignore_index=PAD)


def evaluate(model: MechTransformer, ctrl, closed, tokens, batch_size: int = 512) -> dict:
    """Teacher-forced metrics on a held-out set: loss (mean CE per non-PAD target), acc
    (argmax token accuracy), type_acc, coord_acc (exact bin), coord_acc1 (within one bin)
    and seq_acc (every token of the sequence right)."""
    ctrl = torch.as_tensor(ctrl)
    closed = torch.as_tensor(closed)
    tokens = torch.as_tensor(tokens)
    was_training = model.training
    model.eval()
    tot = {"nll": 0.0, "n": 0, "hit": 0, "type_hit": 0, "coord_n": 0, "coord_hit": 0,
           "coord_hit1": 0, "seq_hit": 0}
    with torch.inference_mode():
        for a in range(0, len(tokens), batch_size):
            tok = tokens[a:a + batch_size]
            logits = model(ctrl[a:a + batch_size], closed[a:a + batch_size], tok[:, :-1])
            tgt = tok[:, 1:]
            mask = tgt != PAD
            nll = F.cross_entropy(logits.reshape(-1, logits.shape[-1]), tgt.reshape(-1),
                                  ignore_index=PAD, reduction="sum")
            pred = logits.argmax(-1)
            hit = (pred == tgt) & mask
            coord = tgt >= COORD0
            tot["nll"] += float(nll)
            tot["n"] += int(mask.sum())
            tot["hit"] += int(hit.sum())
            tot["type_hit"] += int(hit[:, 0].sum())
            tot["coord_n"] += int(coord.sum())
            tot["coord_hit"] += int((hit & coord).sum())
            tot["coord_hit1"] += int((((pred - tgt).abs() <= 1) & coord & (pred >= COORD0)).sum())
            tot["seq_hit"] += int((hit | ~mask).all(dim=1).sum())
    model.train(was_training)
    n_seq = max(len(tokens), 1)
    return {"loss": tot["nll"] / max(tot["n"], 1), "acc": tot["hit"] / max(tot["n"], 1),
            "type_acc": tot["type_hit"] / n_seq,
            "coord_acc": tot["coord_hit"] / max(tot["coord_n"], 1),
            "coord_acc1": tot["coord_hit1"] / max(tot["coord_n"], 1),
            "seq_acc": tot["seq_hit"] / n_seq}


# --- training -----------------------------------------------------------------------------

def measure_throughput(config: ModelConfig | None = None, batch_size: int = 256,
                       steps: int = 6, repeats: int = 3, threads: int = 2) -> dict:
    """Training samples/s of the model step alone (random tokens, no data generation): best of
    `repeats` timings of `steps` steps each, after two warm-up steps. samples_per_cpu_s
    divides by the process's CPU time instead of wall time: with threads=1 it is the rate of
    one core, robust against other jobs on a shared machine."""
    torch.set_num_threads(int(threads))
    torch.manual_seed(0)
    model = MechTransformer(config or ModelConfig()).train()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    ctrl = torch.randn(batch_size, model.config.n_ctrl, 2)
    closed = torch.rand(batch_size) < 0.5
    tokens = torch.randint(3, model.config.vocab, (batch_size, model.config.max_len))

    def one():
        value = loss(model, ctrl, closed, tokens)
        opt.zero_grad(set_to_none=True)
        value.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()

    one()
    one()
    best, best_cpu = math.inf, math.inf
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        for _ in range(steps):
            one()
        best = min(best, (time.perf_counter() - t) / steps)
        best_cpu = min(best_cpu, (time.process_time() - c) / steps)
    return {"params": model.n_params(), "samples_per_s": batch_size / best,
            "samples_per_cpu_s": batch_size / best_cpu, "step_s": best,
            "batch_size": batch_size, "threads": threads}
