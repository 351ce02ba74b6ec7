"""Candidate generation latency: one `generate_tokens` call for the paper's 112-candidate pool.

The pool of Sections 3.2-3.3 for one target curve, built as the pipeline builds it
(`engine.synthesis.pipeline.grid_batch` of `engine.synthesis.sampling.COMBINED_GRID` on `prepare_curve`): 56
affine candidates (the canonical curve's control points moved by the 8 rotations x 7
translations of the affine grid, one sample each) and 56 crank candidates (the canonical
curve, 56 crank-vector prefixes p(r, theta) of the crank grid), in one batched call (57
encoder inputs, 112 decoded rows). Also times the
two halves as separate calls, and greedy decoding. Prints milliseconds (best of repeats) on two
torch threads. The model is the default-size `ModelConfig()` randomly initialised (latency does
not depend on the weights, except through the types it picks: a random model picks six-bars,
the longest sequences, 20 of 24 times), or a trained one with --model PATH.

Run: python bench/bench_generate.py [--model PATH] [--threads 2] [--repeats 7]
"""

from __future__ import annotations

import os

# Before torch loads (see engine/model/network.py): idle OpenMP threads sleep instead of spin.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from engine.curves.geometry import load_curve
from engine.model.decoding import generate_tokens
from engine.model.generator import prepare_curve
from engine.model.network import MechTransformer, ModelConfig
from engine.synthesis.pipeline import grid_batch
from engine.synthesis.sampling import AFFINE_GRID, COMBINED_GRID, CRANK_GRID

ROOT = Path(__file__).resolve().parent.parent


def best_ms(fn, repeats: int) -> float:
    fn()
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best * 1e3


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", type=Path, default=None)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=7)
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    if a.model:
        from engine.model.checkpoint import load_model
        model = load_model(a.model)
    else:
        torch.manual_seed(0)
        model = MechTransformer(ModelConfig()).eval()
    inp = prepare_curve(load_curve(ROOT / "sample_curves" / "fourbar_crank_rocker.csv"))
    both_ctrl, both_closed, n, crank = grid_batch(inp, COMBINED_GRID)  # 57 inputs, 112 rows
    aff, aff_closed, aff_n, _ = grid_batch(inp, AFFINE_GRID)
    ctrl, closed, crank_n, crank_only = grid_batch(inp, CRANK_GRID)
    print(f"model: {model.n_params():,} parameters, config {model.config.to_dict()}")
    print(f"torch threads: {a.threads}")

    def pool(temperature=1.0):
        return generate_tokens(model, both_ctrl, both_closed, n, temperature=temperature,
                               crank_prefix=crank, seed=0)

    out = pool()
    assert out.shape == (112, 19) and np.all(out[56:, 2:4] == crank[56:] + 27)
    rows = [
        ("pool, 112 candidates (56 affine + 56 crank), one call", lambda: pool()),
        ("pool, 112 candidates, greedy", lambda: pool(0.0)),
        ("affine only: 56 curves x 1 sample", lambda: generate_tokens(
            model, aff, aff_closed, aff_n, temperature=1.0, seed=0)),
        ("crank only: 1 curve x 56 prefixed samples", lambda: generate_tokens(
            model, ctrl, closed, crank_n, temperature=1.0, crank_prefix=crank_only, seed=0)),
        ("RRRR-prefixed pool, 112 candidates", lambda: generate_tokens(
            model, both_ctrl, both_closed, n, temperature=1.0, type_prefix=0,
            crank_prefix=crank, seed=0)),
    ]
    for name, fn in rows:
        print(f"{name:58s} {best_ms(fn, a.repeats):8.1f} ms")


if __name__ == "__main__":
    main()
