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

import dataclasses
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import torch

from engine.model.batches import Prefetcher, batches, default_source, default_valset, val_batch
from engine.model.checkpoint import FORMAT, atomic_save, save_model
from engine.model.network import MechTransformer, ModelConfig
from engine.model.objective import evaluate, loss, lr_factor

__all__ = [
    "CKPT_NAME",
    "MODEL_NAME",
    "TrainSettings",
    "train",
]

CKPT_NAME = "ckpt.pt"
MODEL_NAME = "model.pt"


def _flush_denormal_on() -> bool:
    """Whether the CPU flushes subnormal floats (torch.set_flush_denormal has no getter)."""
    return float(torch.tensor([1e-39]) * torch.tensor([1.0])) == 0.0


@dataclass(frozen=True)
class TrainSettings:
    """How a run trains (the record's `train_args` are its first twelve fields).

    steps: total optimizer steps (the schedule's length).
    batch_size: samples per step.
    lr: the peak learning rate.
    seed: the data stream's and the initialization's seed.
    warmup: linear warmup steps (None: min(1000, steps // 20)).
    min_lr_ratio: the cosine decay's end, a fraction of lr.
    weight_decay: AdamW's, on matrices other than positional tables.
    betas: AdamW's.
    clip: the gradient norm clip.
    chunk: samples per generated data chunk.
    reuse: reads of every generated chunk (each freshly augmented and reordered).
    max_shift: augmentation translation bound (None: no augmentation).
    val_every: steps between validations.
    ckpt_every: steps between checkpoints.
    log_every: steps between progress calls.
    val_size: samples of the default validation set.
    stop_at: stop (checkpointing) after this step without finishing (None: run to `steps`).
    prefetch: build batches in a background thread (on 2 cores it competes with torch).
    threads: torch intra-op threads.
    data_threads: numba threads of the prefetch thread.
    """

    steps: int
    batch_size: int = 256
    lr: float = 1e-3
    seed: int = 0
    warmup: int | None = None
    min_lr_ratio: float = 0.05
    weight_decay: float = 0.01
    betas: tuple[float, float] = (0.9, 0.98)
    clip: float = 1.0
    chunk: int = 4096
    reuse: int = 1
    max_shift: float | None = 0.3
    val_every: int = 500
    ckpt_every: int = 500
    log_every: int = 50
    val_size: int = 1024
    stop_at: int | None = None
    prefetch: bool = False
    threads: int = 2
    data_threads: int | None = 1

    def warmup_steps(self) -> int:
        """The warmup in steps (the default's value when `warmup` is None)."""
        return min(1000, self.steps // 20) if self.warmup is None else int(self.warmup)

    def train_args(self) -> dict:
        """The settings that determine the weights, as recorded in checkpoints and model.pt."""
        return {"steps": int(self.steps), "batch_size": int(self.batch_size), "lr": float(self.lr),
                "seed": int(self.seed), "warmup": self.warmup_steps(),
                "min_lr_ratio": float(self.min_lr_ratio),
                "weight_decay": float(self.weight_decay), "betas": [float(b) for b in self.betas],
                "clip": float(self.clip), "chunk": int(self.chunk), "reuse": int(self.reuse),
                "max_shift": None if self.max_shift is None else float(self.max_shift)}


def train(out_dir, settings: TrainSettings | None = None, *, config: ModelConfig | None = None,
          resume: bool = True, progress: Callable[[dict], object] | None = None,
          data: Callable[[int, int], Iterator] | None = None, val_data=None,
          validate: Callable | None = None, **overrides) -> dict:
    """Train (or resume training) a MechTransformer; returns the training record.

    out_dir: where ckpt.pt / model.pt go. settings: a TrainSettings; keyword `overrides` (its
    field names, e.g. steps=1000) replace its fields (`train(out, steps=...)` alone works).
    config: ModelConfig (default ModelConfig()); when resuming it must match the checkpoint's
    (None takes the checkpoint's). resume: continue from out_dir/ckpt.pt if present.
    progress(info) is called every log_every steps with {step, steps, loss (mean since last
    call), lr, grad_norm, samples_per_s, elapsed}, plus "val" (a dict of `evaluate` metrics,
    and `validate`'s) on validation steps; a truthy return stops training after a checkpoint.
    data: a chunk source `data(seed, start_chunk)` (default `dataset.stream(seed, chunk,
    start=...)`); val_data: a chunk-like held-out set (default: `val_size` samples from the
    dataset's validation seed space), fixed-augmented once. validate(model, step) -> dict of
    extra metrics (e.g. DTW) merged into "val".
    """
    if settings is None:
        settings = TrainSettings(**overrides)
    elif overrides:
        settings = dataclasses.replace(settings, **overrides)
    # subnormals (e.g. AdamW's second moments of rarely used embeddings) are slow on x86;
    # the flush mode is process-wide CPU state (it breaks e.g. hypothesis), so put it back
    flush_before = _flush_denormal_on()
    torch.set_flush_denormal(True)
    try:
        return _train(Path(out_dir), settings, config, resume, progress, data, val_data, validate)
    finally:
        torch.set_flush_denormal(flush_before)


@dataclass
class _Run:
    """The state of a run: model, optimizer, schedule and stream position."""

    model: MechTransformer
    opt: torch.optim.Optimizer
    sched: torch.optim.lr_scheduler.LambdaLR
    config: ModelConfig
    step: int = 0
    pos: tuple[int, int] = (0, 0)
    history: list = dataclasses.field(default_factory=list)
    samples: int = 0
    wall: float = 0.0

    def checkpoint(self, train_args: dict) -> dict:
        return {"format": FORMAT, "config": self.config.to_dict(), "model": self.model.state_dict(),
                "optimizer": self.opt.state_dict(), "scheduler": self.sched.state_dict(),
                "torch_rng": torch.get_rng_state(), "step": self.step,
                "data_pos": [int(self.pos[0]), int(self.pos[1])], "history": self.history,
                "samples": self.samples, "wall": self.wall, "train_args": train_args}


def _start(s: TrainSettings, config: ModelConfig | None, state: dict | None) -> _Run:
    """A new run, or the run a checkpoint `state` holds (ValueError if it does not match)."""
    if state is not None:
        saved = ModelConfig.from_dict(state["config"])
        if config is not None and config != saved:
            raise ValueError(f"config {config} differs from the checkpoint's {saved}")
        config = saved
    config = config or ModelConfig()
    torch.manual_seed(int(s.seed))
    model = MechTransformer(config)
    decay = [p for n, p in model.named_parameters() if p.ndim >= 2 and "pos" not in n]
    no_decay = [p for n, p in model.named_parameters() if not (p.ndim >= 2 and "pos" not in n)]
    opt = torch.optim.AdamW([{"params": decay, "weight_decay": s.weight_decay},
                             {"params": no_decay, "weight_decay": 0.0}],
                            lr=s.lr, betas=s.betas, eps=1e-8)
    warmup = s.warmup_steps()
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda k: lr_factor(k, s.steps, warmup, s.min_lr_ratio))
    run = _Run(model, opt, sched, config)
    if state is None:
        return run
    model.load_state_dict(state["model"])
    opt.load_state_dict(state["optimizer"])
    sched.load_state_dict(state["scheduler"])
    torch.set_rng_state(state["torch_rng"])
    run.step = int(state["step"])
    run.pos = (int(state["data_pos"][0]), int(state["data_pos"][1]))
    run.history = list(state["history"])
    run.samples = int(state["samples"])
    run.wall = float(state["wall"])
    was = state["train_args"]
    for key in ("seed", "chunk", "reuse"):
        now = getattr(s, key)
        if int(was.get(key, now)) != int(now):
            raise ValueError(f"resume with {key}={now}, the checkpoint's stream has {was[key]}")
    return run


def _train(out: Path, s: TrainSettings, config, resume, progress, data, val_data, validate) -> dict:
    torch.set_num_threads(int(s.threads))
    out.mkdir(parents=True, exist_ok=True)
    ckpt_path = out / CKPT_NAME
    state = None
    if resume and ckpt_path.exists():
        state = torch.load(ckpt_path, map_location="cpu", weights_only=True)
    run = _start(s, config, state)
    if state is not None and run.step >= s.steps:  # already done: make sure model.pt exists
        record = _record(state["train_args"], run.config, run.step, run.samples, run.wall, run.history)
        if not (out / MODEL_NAME).exists():
            save_model(run.model, out / MODEL_NAME, record)
        return record
    train_args = s.train_args()
    val = val_data if val_data is not None else default_valset(s.seed, s.val_size)
    val_set = val_batch(val, s.seed, s.max_shift)
    it = batches(data or default_source(s.chunk), s.seed, s.batch_size, run.pos, run.step,
                 s.max_shift, s.reuse)
    if s.prefetch:
        it = Prefetcher(it, depth=3, numba_threads=s.data_threads)
    try:
        _loop(run, it, s, val_set, validate, progress, lambda: atomic_save(run.checkpoint(train_args), ckpt_path))
    finally:
        if s.prefetch:
            it.close()
    record = _record(train_args, run.config, run.step, run.samples, run.wall, run.history)
    if run.step >= s.steps:
        save_model(run.model, out / MODEL_NAME, record)
    return record


def _loop(run: _Run, it, s: TrainSettings, val_set, validate, progress, save_ckpt) -> None:
    """Optimizer steps until `s.steps`, `s.stop_at` or a truthy progress(); checkpoints by
    `save_ckpt()` every `s.ckpt_every` steps and at the end; run.wall counts the time."""
    model, opt, sched = run.model, run.opt, run.sched
    model.train()
    t_run = time.perf_counter()
    t_log, n_log, loss_sum, stopped = time.perf_counter(), 0, 0.0, False
    while run.step < s.steps:
        b = next(it)
        assert b.step == run.step, (b.step, run.step)
        value = loss(model, torch.from_numpy(b.ctrl), torch.from_numpy(b.closed),
                     torch.from_numpy(b.tokens))
        opt.zero_grad(set_to_none=True)
        value.backward()
        gnorm = torch.nn.utils.clip_grad_norm_(model.parameters(), s.clip)
        opt.step()
        sched.step()
        run.step += 1
        step = run.step
        run.pos = b.pos
        run.samples += len(b.tokens)
        loss_sum += float(value.detach())
        n_log += 1
        info = None
        if step % s.log_every == 0 or step == s.steps or step == s.stop_at:
            now = time.perf_counter()
            info = {"step": step, "steps": s.steps, "loss": loss_sum / n_log,
                    "lr": opt.param_groups[0]["lr"], "grad_norm": float(gnorm),
                    "samples_per_s": n_log * s.batch_size / max(now - t_log, 1e-9),
                    "elapsed": run.wall + now - t_run}
            run.history.append({"step": step, "loss": info["loss"], "lr": info["lr"]})
            t_log, n_log, loss_sum = now, 0, 0.0
        if step % s.val_every == 0 or step == s.steps:
            metrics = evaluate(model, *val_set)
            if validate is not None:
                metrics.update(validate(model, step) or {})
            model.train()
            run.history.append({"step": step, "val": metrics})
            info = info or {"step": step, "steps": s.steps}
            info["val"] = metrics
        if info is not None and progress is not None and progress(info):
            stopped = True
        if s.stop_at is not None and step >= s.stop_at:
            stopped = True
        if stopped or step % s.ckpt_every == 0 or step == s.steps:
            run.wall, t_run = run.wall + time.perf_counter() - t_run, time.perf_counter()
            save_ckpt()
        if stopped:
            break
    run.wall += time.perf_counter() - t_run


def _record(train_args, config, step, samples, wall, history) -> dict:
    vals = [h["val"] for h in history if "val" in h]
    return {"format": FORMAT, "train_args": dict(train_args), "config": config.to_dict(),
            "step": int(step), "samples": int(samples), "wall_s": float(wall),
            "final_val": dict(vals[-1]) if vals else {}, "history": list(history),
            "torch": str(torch.__version__), "finished": int(step) >= int(train_args["steps"])}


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
