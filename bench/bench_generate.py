"""Candidate generation latency: one `generate_tokens` call for the paper's 112-candidate pool.

The pool of Sections 3.2-3.3 for one target curve: 56 affine candidates (the canonical curve's
control points moved by the 8 rotations x 7 translations of the affine grid, one greedy-free
sample each) and 56 crank candidates (the canonical curve, 56 crank-vector prefixes p(r, theta)
of the crank grid), in one batched call (57 encoder inputs, 112 decoded rows). Also times the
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

from engine.curves import fit_bspline, load_curve, normalization
from engine.model.decoding import generate_tokens
from engine.model.network import MechTransformer, ModelConfig

ROOT = Path(__file__).resolve().parent.parent
ROTATIONS = np.deg2rad(np.arange(8) * 45.0)
TRANSLATIONS = np.array([(0, 0), (0.3, 0), (-0.3, 0), (0, 0.3), (0, -0.3), (0.3, 0.3), (-0.3, -0.3)])
RADII = np.array([0.125, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0])
ANGLES = np.deg2rad(np.arange(8) * 45.0)


def canonical_ctrl() -> tuple[np.ndarray, bool]:
    """The sample four-bar curve's 64 control points in its canonical frame."""
    pts = load_curve(ROOT / "sample_curves" / "fourbar_crank_rocker.csv")
    ctrl = fit_bspline(pts, 64, True)
    return normalization(ctrl).apply(ctrl).astype(np.float32), True


def affine_inputs(ctrl: np.ndarray) -> np.ndarray:
    """(56, 64, 2): R_theta ctrl + t over the affine grid."""
    out = []
    for th in ROTATIONS:
        r = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        for t in TRANSLATIONS:
            out.append(ctrl @ r.T + t)
    return np.asarray(out, np.float32)


def crank_bins() -> np.ndarray:
    """(56, 2) bin indices of the crank vectors p(r, theta) (bins of width 1/32 on [-4, 4])."""
    p = np.array([(r * np.cos(a), r * np.sin(a)) for r in RADII for a in ANGLES])
    return np.clip(np.floor((p + 4.0) * 32), 0, 255).astype(np.int64)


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
        from engine.model.train import load_model
        model = load_model(a.model)
    else:
        torch.manual_seed(0)
        model = MechTransformer(ModelConfig()).eval()
    ctrl, closed = canonical_ctrl()
    aff = affine_inputs(ctrl)
    both_ctrl = np.concatenate([aff, ctrl[None]])
    n = np.array([1] * 56 + [56])
    crank = np.concatenate([np.full((56, 2), -1), crank_bins()])
    print(f"model: {model.n_params():,} parameters, config {model.config.to_dict()}")
    print(f"torch threads: {a.threads}")

    def pool(temperature=1.0):
        return generate_tokens(model, both_ctrl, np.full(57, closed), n, temperature=temperature,
                               crank_prefix=crank, seed=0)

    out = pool()
    assert out.shape == (112, 19) and np.all(out[56:, 2:4] == crank[56:] + 27)
    rows = [
        ("pool, 112 candidates (56 affine + 56 crank), one call", lambda: pool()),
        ("pool, 112 candidates, greedy", lambda: pool(0.0)),
        ("affine only: 56 curves x 1 sample", lambda: generate_tokens(
            model, aff, np.full(56, closed), 1, temperature=1.0, seed=0)),
        ("crank only: 1 curve x 56 prefixed samples", lambda: generate_tokens(
            model, ctrl, closed, 56, temperature=1.0, crank_prefix=crank_bins(), seed=0)),
        ("RRRR-prefixed pool, 112 candidates", lambda: generate_tokens(
            model, both_ctrl, np.full(57, closed), n, temperature=1.0, type_prefix=0,
            crank_prefix=crank, seed=0)),
    ]
    for name, fn in rows:
        print(f"{name:58s} {best_ms(fn, a.repeats):8.1f} ms")


if __name__ == "__main__":
    main()
