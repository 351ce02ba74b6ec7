"""Training of the sequence model: AdamW, linear warmup + cosine decay, teacher-forced
cross-entropy, periodic validation, atomic resumable checkpoints, a shippable `model.pt`.

Data: `engine.model.dataset.stream(seed, chunk, start=i)` chunks (or any source with the same
signature and fields ctrl, closed, type_idx, joints), cut into batches of `batch_size`; each
batch is moved by `engine.model.frame.augment` (a rigid motion of the whole frame, rotation
uniform, translation +-max_shift) with a generator keyed by (seed, step), and re-tokenized with
`engine.model.tokens.encode_batch`. Batch k is therefore a pure function of (seed, k): a
background thread may prefetch batches, and a resumed run sees the very batches an
uninterrupted one would (the checkpoint stores the stream position: chunk index + offset).
A resumed run is bit-identical to an uninterrupted one on the same machine and thread count.

Loss: cross-entropy of logits[:, t] against tokens[:, t + 1] (BOS is input only, never a
target), PAD targets ignored.

Files in out_dir: ``ckpt.pt`` (resume state: weights, optimizer, scheduler, step, torch RNG,
stream position, history), written every `ckpt_every` steps and on stop; ``model.pt`` (the
final weights in float32, the config as a plain dict and a training record), written at the
end. Both load with ``torch.load(..., weights_only=True)``; `load_model` reads either.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from engine.atomic import atomic_open
from engine.model.generator import ModelFileError
from engine.model.network import MechTransformer, ModelConfig
from engine.model.tokens import COORD_OFFSET as COORD0
from engine.model.tokens import PAD

__all__ = [
    "CKPT_NAME",
    "MODEL_NAME",
    "evaluate",
    "ModelFileError",
    "load_model",
    "lr_factor",
    "measure_throughput",
    "save_model",
    "train",
]

CKPT_NAME = "ckpt.pt"
MODEL_NAME = "model.pt"
FORMAT = "smoothsynth-mechtransformer-1"
AUG_KEY = 7  # augmentation generator of step k: default_rng([seed, AUG_KEY, k])
VAL_AUG_KEY = 8  # the (fixed) augmentation of the validation set


# --- data -------------------------------------------------------------------------------

@dataclass
class _Batch:
    ctrl: np.ndarray  # (B, 64, 2) float32
    closed: np.ndarray  # (B,) bool
    tokens: np.ndarray  # (B, 19) int64
    pos: tuple[int, int]  # stream position after this batch: (chunk index, offset)
    step: int  # this batch is used by optimizer step `step` (0-based)


def _default_source(chunk: int) -> Callable[[int, int], Iterator]:
    def source(seed: int, start: int):
        from engine.model import dataset
        return dataset.stream(seed, chunk, start=start)
    return source


def _augment_encode(ctrl, closed, type_idx, joints, rng, max_shift):
    from engine.model.frame import augment
    from engine.model.tokens import encode_batch
    if max_shift is not None:
        ctrl, joints = augment(ctrl, joints, rng, max_shift=max_shift)
    tokens = encode_batch(type_idx, joints)
    return np.ascontiguousarray(ctrl, dtype=np.float32), np.asarray(closed, bool), tokens


def _batches(source, seed: int, batch_size: int, pos: tuple[int, int], step: int,
             max_shift: float | None, reuse: int = 1) -> Iterator[_Batch]:
    """Endless batches from stream position pos, the first one for optimizer step `step`.

    Each chunk is read `reuse` times (pass 0 in stream order, later passes permuted by a
    generator keyed by (seed, chunk index, pass)); pos offsets count within those passes."""
    chunk_idx, off = int(pos[0]), int(pos[1])
    it = iter(source(seed, chunk_idx))

    def load(c):
        n = len(c)
        order = [np.arange(n)] + [
            np.random.default_rng([int(seed), AUG_KEY, 1 + int(chunk_idx), p]).permutation(n)
            for p in range(1, reuse)]
        return c, np.concatenate(order)

    cur, order = load(next(it))
    while True:
        parts = []
        need = batch_size
        while need:
            avail = len(order) - off
            if avail <= 0:
                chunk_idx += 1
                off = 0
                cur, order = load(next(it))
                continue
            take = min(need, avail)
            parts.append((cur, order[off:off + take]))
            off += take
            need -= take

        def cat(name, parts=parts):
            return np.concatenate([getattr(c, name)[idx] for c, idx in parts])

        rng = np.random.default_rng([int(seed), AUG_KEY, int(step)])
        ctrl, closed, tokens = _augment_encode(cat("ctrl"), cat("closed"), cat("type_idx"),
                                               cat("joints"), rng, max_shift)
        after = (chunk_idx + 1, 0) if off >= len(order) else (chunk_idx, off)
        yield _Batch(ctrl, closed, tokens, after, step)
        step += 1


class _Prefetcher:
    """Runs a batch iterator in a daemon thread, `depth` batches ahead."""

    _END = object()

    def __init__(self, it: Iterator, depth: int = 3, numba_threads: int | None = None):
        self._q: queue.Queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._it = it
        self._numba_threads = numba_threads
        self._t = threading.Thread(target=self._run, daemon=True, name="smoothsynth-data")
        self._t.start()

    def _run(self):
        try:
            if self._numba_threads:
                import numba
                numba.set_num_threads(min(self._numba_threads, numba.config.NUMBA_NUM_THREADS))
            for item in self._it:
                while not self._stop.is_set():
                    try:
                        self._q.put(item, timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if self._stop.is_set():
                    return
        except BaseException as exc:  # noqa: BLE001 - handed to the consumer
            self._q.put(exc)

    def __iter__(self):
        return self

    def __next__(self):
        item = self._q.get()
        if isinstance(item, BaseException):
            raise item
        return item

    def close(self):
        self._stop.set()
        while True:  # unblock a pending put
            try:
                self._q.get_nowait()
            except queue.Empty:
                break
        self._t.join(timeout=5)


def _default_valset(seed: int, n: int):
    from engine.model import dataset
    return dataset.sample_chunk(dataset.chunk_rng(seed, 0, dataset.VALSET_KEY), n)[0]


def _val_batch(val, seed: int, max_shift: float | None):
    rng = np.random.default_rng([int(seed), VAL_AUG_KEY])
    return _augment_encode(val.ctrl, val.closed, val.type_idx, val.joints, rng, max_shift)


def _flush_denormal_on() -> bool:
    """Whether the CPU flushes subnormal floats (torch.set_flush_denormal has no getter)."""
    return float(torch.tensor([1e-39]) * torch.tensor([1.0])) == 0.0


# --- schedule, loss, evaluation -----------------------------------------------------------

def lr_factor(step: int, total: int, warmup: int, min_ratio: float) -> float:
    """Multiplier of the peak lr for optimizer step `step` (0-based): linear warmup over
    `warmup` steps, then cosine decay to min_ratio at `total`."""
    if warmup > 0 and step < warmup:
        return (step + 1) / warmup
    span = max(total - warmup, 1)
    frac = min(max(step - warmup, 0) / span, 1.0)
    return min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + math.cos(math.pi * frac))


def _loss(model, ctrl, closed, tokens):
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


# --- files --------------------------------------------------------------------------------

def _atomic_save(obj, path: Path):
    with atomic_open(path, "wb") as fh:
        torch.save(obj, fh)


def save_model(model: MechTransformer, path, record: dict | None = None):
    """The shippable file: float32 weights, config (plain dict), training record."""
    state = {k: v.detach().to("cpu", torch.float32).clone() for k, v in model.state_dict().items()}
    _atomic_save({"format": FORMAT, "config": model.config.to_dict(), "state_dict": state,
                  "record": dict(record or {})}, Path(path))


def load_model(path) -> MechTransformer:
    """A `model.pt` (or a training `ckpt.pt`) -> MechTransformer in eval mode on the CPU; its
    training record (if any) is `model.record`. FileNotFoundError for a missing file,
    ModelFileError for anything else that is not a model (torch and pickle errors included)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such model file")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
        state = obj.get("state_dict", obj.get("model")) if isinstance(obj, dict) else None
        if state is None or "config" not in obj:
            raise ValueError("no model state or config")
        model = MechTransformer(ModelConfig.from_dict(obj["config"]))
        model.load_state_dict(state)
    except Exception as exc:  # torch / pickle / shape errors of any kind
        text = str(exc)
        first = text.split(". ")[0].splitlines()[0][:120] if text else ""
        raise ModelFileError(f"{path}: not a smoothsynth model file "
                             f"({type(exc).__name__}: {first})") from None
    model.record = obj.get("record", {})
    return model.eval()


# --- training -----------------------------------------------------------------------------

def train(out_dir, *, steps: int, batch_size: int = 256, lr: float = 1e-3, seed: int = 0,
          config: ModelConfig | None = None, resume: bool = True, val_every: int = 500,
          ckpt_every: int = 500, log_every: int = 50, progress: Callable[[dict], object] | None = None,
          warmup: int | None = None, min_lr_ratio: float = 0.05, weight_decay: float = 0.01,
          betas: tuple[float, float] = (0.9, 0.98), clip: float = 1.0, chunk: int = 4096,
          max_shift: float | None = 0.3, data: Callable[[int, int], Iterator] | None = None,
          val_data=None, val_size: int = 1024, validate: Callable | None = None,
          stop_at: int | None = None, reuse: int = 1, prefetch: bool = False,
          threads: int = 2, data_threads: int | None = 1) -> dict:
    """Train (or resume training) a MechTransformer; returns the training record.

    out_dir: where ckpt.pt / model.pt go. steps: total optimizer steps (the schedule's length).
    config: ModelConfig (default ModelConfig()); when resuming it must match the checkpoint's
    (None takes the checkpoint's). resume: continue from out_dir/ckpt.pt if present.
    val_every / ckpt_every / log_every: in steps. progress(info) is called every log_every
    steps with {step, steps, loss (mean since last call), lr, grad_norm, samples_per_s,
    elapsed}, plus "val" (a dict of `evaluate` metrics, and `validate`'s) on validation steps;
    a truthy return stops training after a checkpoint. warmup: default min(1000, steps // 20).
    data: a chunk source `data(seed, start_chunk)` (default `dataset.stream(seed, chunk,
    start=...)`); val_data: a chunk-like held-out set (default: `val_size` samples from the
    dataset's validation seed space), fixed-augmented once. validate(model, step) -> dict of
    extra metrics (e.g. DTW) merged into "val". stop_at: stop (checkpointing) after this step
    without finishing (the schedule still runs to `steps`). max_shift None: no augmentation.
    reuse: read every generated chunk this many times (each time freshly augmented and
    reordered), dividing the data generation cost.
    prefetch: build batches in a background thread (numba `data_threads` threads). Off by
    default: on 2 cores the thread competes with torch's and costs more than it hides
    (measured: serial 840 samples/s, prefetch 710-760; the data costs ~0.3 ms CPU a
    sample against ~2 ms for the model step). threads: torch intra-op threads.
    """
    # subnormals (e.g. AdamW's second moments of rarely used embeddings) are slow on x86;
    # the flush mode is process-wide CPU state (it breaks e.g. hypothesis), so put it back
    flush_before = _flush_denormal_on()
    torch.set_flush_denormal(True)
    try:
        return _train(out_dir, steps=steps, batch_size=batch_size, lr=lr, seed=seed,
                      config=config, resume=resume, val_every=val_every, ckpt_every=ckpt_every,
                      log_every=log_every, progress=progress, warmup=warmup,
                      min_lr_ratio=min_lr_ratio, weight_decay=weight_decay, betas=betas,
                      clip=clip, chunk=chunk, max_shift=max_shift, data=data, val_data=val_data,
                      val_size=val_size, validate=validate, stop_at=stop_at, reuse=reuse,
                      prefetch=prefetch, threads=threads, data_threads=data_threads)
    finally:
        torch.set_flush_denormal(flush_before)


def _train(out_dir, *, steps, batch_size, lr, seed, config, resume, val_every, ckpt_every,
           log_every, progress, warmup, min_lr_ratio, weight_decay, betas, clip, chunk,
           max_shift, data, val_data, val_size, validate, stop_at, reuse, prefetch, threads,
           data_threads) -> dict:
    torch.set_num_threads(int(threads))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ckpt_path = out / CKPT_NAME
    warmup = min(1000, steps // 20) if warmup is None else int(warmup)
    source = data or _default_source(chunk)

    state = None
    if resume and ckpt_path.exists():
        state = torch.load(ckpt_path, map_location="cpu", weights_only=True)
        saved = ModelConfig.from_dict(state["config"])
        if config is not None and config != saved:
            raise ValueError(f"config {config} differs from the checkpoint's {saved}")
        config = saved
    config = config or ModelConfig()

    torch.manual_seed(int(seed))
    model = MechTransformer(config)
    decay = [p for n, p in model.named_parameters() if p.ndim >= 2 and "pos" not in n]
    no_decay = [p for n, p in model.named_parameters() if not (p.ndim >= 2 and "pos" not in n)]
    opt = torch.optim.AdamW([{"params": decay, "weight_decay": weight_decay},
                             {"params": no_decay, "weight_decay": 0.0}],
                            lr=lr, betas=betas, eps=1e-8)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: lr_factor(s, steps, warmup, min_lr_ratio))
    step, pos, history, samples, wall = 0, (0, 0), [], 0, 0.0
    if state is not None:
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
        torch.set_rng_state(state["torch_rng"])
        step = int(state["step"])
        pos = (int(state["data_pos"][0]), int(state["data_pos"][1]))
        history = list(state["history"])
        samples = int(state["samples"])
        wall = float(state["wall"])
        was = state["train_args"]
        for key, now in (("seed", seed), ("chunk", chunk), ("reuse", reuse)):
            if int(was.get(key, now)) != int(now):
                raise ValueError(f"resume with {key}={now}, the checkpoint's stream has {was[key]}")
        if step >= steps:  # already done: make sure model.pt exists
            record = _record(state["train_args"], config, step, samples, wall, history)
            if not (out / MODEL_NAME).exists():
                save_model(model, out / MODEL_NAME, record)
            return record

    train_args = {"steps": int(steps), "batch_size": int(batch_size), "lr": float(lr),
                  "seed": int(seed), "warmup": warmup, "min_lr_ratio": float(min_lr_ratio),
                  "weight_decay": float(weight_decay), "betas": [float(b) for b in betas],
                  "clip": float(clip), "chunk": int(chunk), "reuse": int(reuse),
                  "max_shift": None if max_shift is None else float(max_shift)}

    val = val_data if val_data is not None else _default_valset(seed, val_size)
    val_ctrl, val_closed, val_tokens = _val_batch(val, seed, max_shift)

    def save_ckpt():
        _atomic_save({"format": FORMAT, "config": config.to_dict(), "model": model.state_dict(),
                      "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
                      "torch_rng": torch.get_rng_state(), "step": step,
                      "data_pos": [int(pos[0]), int(pos[1])], "history": history,
                      "samples": samples, "wall": wall, "train_args": train_args}, ckpt_path)

    it = _batches(source, seed, batch_size, pos, step, max_shift, reuse)
    if prefetch:
        it = _Prefetcher(it, depth=3, numba_threads=data_threads)
    model.train()
    t_run = time.perf_counter()
    t_log, n_log, loss_sum, stopped = time.perf_counter(), 0, 0.0, False
    try:
        while step < steps:
            b = next(it)
            assert b.step == step, (b.step, step)
            loss = _loss(model, torch.from_numpy(b.ctrl), torch.from_numpy(b.closed),
                         torch.from_numpy(b.tokens))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            gnorm = torch.nn.utils.clip_grad_norm_(model.parameters(), clip)
            opt.step()
            sched.step()
            step += 1
            pos = b.pos
            samples += len(b.tokens)
            loss_sum += float(loss.detach())
            n_log += 1
            info = None
            if step % log_every == 0 or step == steps or step == stop_at:
                now = time.perf_counter()
                info = {"step": step, "steps": steps, "loss": loss_sum / n_log,
                        "lr": opt.param_groups[0]["lr"], "grad_norm": float(gnorm),
                        "samples_per_s": n_log * batch_size / max(now - t_log, 1e-9),
                        "elapsed": wall + now - t_run}
                history.append({"step": step, "loss": info["loss"], "lr": info["lr"]})
                t_log, n_log, loss_sum = now, 0, 0.0
            if step % val_every == 0 or step == steps:
                metrics = evaluate(model, val_ctrl, val_closed, val_tokens)
                if validate is not None:
                    metrics.update(validate(model, step) or {})
                model.train()
                history.append({"step": step, "val": metrics})
                info = info or {"step": step, "steps": steps}
                info["val"] = metrics
            if info is not None and progress is not None and progress(info):
                stopped = True
            if stop_at is not None and step >= stop_at:
                stopped = True
            if stopped or step % ckpt_every == 0 or step == steps:
                wall_now = wall + time.perf_counter() - t_run
                wall, t_run = wall_now, time.perf_counter()
                save_ckpt()
            if stopped:
                break
    finally:
        if prefetch:
            it.close()
    wall += time.perf_counter() - t_run
    record = _record(train_args, config, step, samples, wall, history)
    if step >= steps:
        save_model(model, out / MODEL_NAME, record)
    return record


def _record(train_args, config, step, samples, wall, history) -> dict:
    vals = [h["val"] for h in history if "val" in h]
    return {"format": FORMAT, "train_args": dict(train_args), "config": config.to_dict(),
            "step": int(step), "samples": int(samples), "wall_s": float(wall),
            "final_val": dict(vals[-1]) if vals else {}, "history": list(history),
            "torch": str(torch.__version__), "finished": int(step) >= int(train_args["steps"])}


# --- measurement --------------------------------------------------------------------------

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
        loss = _loss(model, ctrl, closed, tokens)
        opt.zero_grad(set_to_none=True)
        loss.backward()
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


def main(argv=None):
    import argparse
    import json
    p = argparse.ArgumentParser(description="Train smoothsynth's sequence model.")
    p.add_argument("out_dir")
    p.add_argument("--steps", type=int, default=20000)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--val-every", type=int, default=500)
    p.add_argument("--ckpt-every", type=int, default=500)
    p.add_argument("--no-resume", action="store_true")
    p.add_argument("--prefetch", action="store_true")
    p.add_argument("--reuse", type=int, default=1)
    p.add_argument("--stop-at", type=int, default=None,
                   help="stop (with a checkpoint) after this step; the schedule still runs to --steps")
    p.add_argument("--warmup", type=int, default=None,
                   help="warmup steps (default min(1000, steps // 20)); keep it when extending a run")
    p.add_argument("--config", type=json.loads, default=None,
                   help='ModelConfig fields as JSON, e.g. \'{"d_model": 96}\'')
    a = p.parse_args(argv)

    def show(info):
        msg = f"step {info['step']}/{info['steps']}"
        if "loss" in info:
            msg += f" loss {info['loss']:.4f} lr {info['lr']:.2e} {info['samples_per_s']:.0f}/s"
        if "val" in info:
            msg += " val " + " ".join(f"{k} {v:.4f}" for k, v in info["val"].items())
        print(msg, flush=True)

    cfg = ModelConfig(**a.config) if a.config else None
    rec = train(a.out_dir, steps=a.steps, batch_size=a.batch_size, lr=a.lr, seed=a.seed,
                config=cfg, resume=not a.no_resume, val_every=a.val_every,
                ckpt_every=a.ckpt_every, progress=show, prefetch=a.prefetch, reuse=a.reuse,
                warmup=a.warmup, stop_at=a.stop_at)
    print(json.dumps({k: v for k, v in rec.items() if k != "history"}, indent=1))


if __name__ == "__main__":
    main()
