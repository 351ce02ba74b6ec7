"""Ship a training checkpoint: weights to engine/data/generator.pt, its record to generator.json.

``python -m engine.evaluation.export train_runs/gen5/ckpt.pt [--eval N]`` copies the weights (float32,
config, training record: command, steps, samples, wall time, data settings, loss history) and
measures the quality figures of `engine.evaluation.quality` on the first N validation curves; the
figures go into both files' records.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

import torch

from engine.atomic import atomic_open
from engine.evaluation.quality import evaluate
from engine.model.checkpoint import load_model, save_model
from engine.model.generator import DEFAULT_PATH, Generator
from engine.model.make_valset import load as load_valset

# How the shipped weights were made: train_runs/gen1.sh runs the first three in order (each
# resumes bit-identically from train_runs/gen1/ckpt.pt; the schedule was extended twice,
# keeping the 700 warmup steps of the first command), then train_runs/gen2.sh the next two
# (gen1's step-20,000 checkpoint copied and trained on under a 30,000-step schedule), then
# train_runs/gen3.sh the next two (gen2's step-30,000 checkpoint trained on under a 50,000-step
# schedule), then train_runs/gen4.sh the next two (gen3's step-50,000 checkpoint trained on
# under a 70,000-step schedule), then train_runs/gen5.sh the last two (gen4's step-70,000
# checkpoint trained on under an 80,000-step schedule).
COMMANDS = (
    "python -m engine.model.train train_runs/gen1 --steps 14000 --stop-at 9000 --batch-size 256 "
    "--lr 1e-3 --seed 0 --val-every 1000 --ckpt-every 250",
    "python -m engine.model.train train_runs/gen1 --steps 24000 --warmup 700 --stop-at 10000 "
    "--batch-size 256 --lr 1e-3 --seed 0 --val-every 1000 --ckpt-every 250",
    "python -m engine.model.train train_runs/gen1 --steps 20000 --warmup 700 --batch-size 256 "
    "--lr 1e-3 --seed 0 --val-every 1000 --ckpt-every 250",
    "mkdir -p train_runs/gen2 && cp train_runs/gen1/ckpt.pt train_runs/gen2/ckpt.pt",
    "python -m engine.model.train train_runs/gen2 --steps 30000 --warmup 700 --batch-size 256 "
    "--lr 1e-3 --seed 0 --val-every 1000 --ckpt-every 250",
    "mkdir -p train_runs/gen3 && cp train_runs/gen2/ckpt.pt train_runs/gen3/ckpt.pt",
    "python -m engine.model.train train_runs/gen3 --steps 50000 --warmup 700 --batch-size 256 "
    "--lr 1e-3 --seed 0 --val-every 1000 --ckpt-every 250",
    "mkdir -p train_runs/gen4 && cp train_runs/gen3/ckpt.pt train_runs/gen4/ckpt.pt",
    "python -m engine.model.train train_runs/gen4 --steps 70000 --warmup 700 --batch-size 256 "
    "--lr 1e-3 --seed 0 --val-every 1000 --ckpt-every 250",
    "mkdir -p train_runs/gen5 && cp train_runs/gen4/ckpt.pt train_runs/gen5/ckpt.pt",
    "python -m engine.model.train train_runs/gen5 --steps 80000 --warmup 700 --batch-size 256 "
    "--lr 1e-3 --seed 0 --val-every 1000 --ckpt-every 250",
)


def export(ckpt: Path, out: Path = DEFAULT_PATH, n_eval: int = 100) -> dict:
    """Write out (weights + record) and out.with_suffix('.json') (the record); returns it."""
    state = torch.load(ckpt, map_location="cpu", weights_only=True)
    model = load_model(ckpt)
    vals = [h for h in state.get("history", []) if "val" in h]
    record = {
        "commands": list(COMMANDS), "step": int(state["step"]), "schedule_steps": state["train_args"]["steps"],
        "samples": int(state["samples"]), "wall_s": float(state["wall"]),
        "train_args": state["train_args"], "config": model.config.to_dict(),
        "params": model.n_params(), "last_val": vals[-1] if vals else None,
        "torch": str(torch.__version__), "machine": f"{platform.machine()} {os.cpu_count()} CPUs",
    }
    if n_eval:
        record["quality"] = evaluate(Generator(model, record), load_valset(), n_curves=n_eval)
    save_model(model, out, record)
    with atomic_open(out.with_suffix(".json")) as f:
        f.write(json.dumps(record, indent=1) + "\n")
    return record


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("ckpt", type=Path)
    p.add_argument("--out", type=Path, default=DEFAULT_PATH)
    p.add_argument("--eval", type=int, default=100, help="validation curves to score (0: none)")
    a = p.parse_args(argv)
    rec = export(a.ckpt, a.out, a.eval)
    print(json.dumps({k: rec[k] for k in ("step", "samples", "quality") if k in rec}, indent=1))


if __name__ == "__main__":
    main()
