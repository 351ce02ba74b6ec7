"""The study's stages: each sample's pool as the paper makes it (`raw`), with every candidate
aligned (`aligned`), and with each condition's pick made as the product makes it (`refined`).

- raw: `engine.synthesize(..., align=False)`, the paper's pipeline exactly.
- aligned: the same candidates, each aligned to the target (`engine.synthesis.fidelity.align_parts`);
  L_smooth does not change, DTW never rises.
- refined: for each preset (curve, balanced, smooth), the aligned pool's top REFINE_K candidates
  by that preset's score refined for its weights (`engine.synthesis.fidelity.refine_pool`), the
  results added to the pool and the preset's pick selected again over all. The random draw
  is not refined (it is the aligned stage's). Only for REFINED_STRATEGIES (refinement costs a
  few seconds per sample and preset).
The floor: the DTW of each validation curve's own mechanism (the curve itself) against its
target, what an exact reconstruction scores.
"""

from __future__ import annotations

import numpy as np

from engine.metrics.dtw import dtw
from engine.options import PRESETS
from engine.synthesis.fidelity import DEFAULT_REFINE, align_parts, refine_pool

__all__ = ["REFINED_STRATEGIES", "REFINE_K", "STAGES", "stage_fields"]

STAGES = ("raw", "aligned", "refined")
REFINED_STRATEGIES = ("combined",)
REFINE_K = DEFAULT_REFINE


def stage_fields(pool, curve: np.ndarray, stages) -> dict:
    """A sample record's fields beyond the raw pool's: 'floor' (float), 'dtw_aligned' (per
    candidate, in the pool's order) when 'aligned' or 'refined' is asked for, and 'refined':
    preset -> {'dtw', 'l_smooth', 'parent'} lists of the refined candidates."""
    invariant = pool.dtw_mode == "invariant"
    out = {"floor": float(dtw(pool.target, curve, invariant=invariant))}
    if not ({"aligned", "refined"} & set(stages)) or not len(pool):
        return out
    aligned = pool.rebuilt(align_parts(pool.parts(), pool.target, invariant=invariant, steps=pool.steps),
                           aligned=True)
    out["dtw_aligned"] = [c.dtw for c in aligned.candidates]
    if "refined" not in stages:
        return out
    refined = {}
    for preset in PRESETS:
        grown = refine_pool(aligned.reweight(preset=preset), REFINE_K)
        new = [c for c in grown.candidates if c.strategy == "refined"]
        refined[preset] = {"dtw": [c.dtw for c in new], "l_smooth": [c.l_smooth for c in new],
                           "parent": [c.parent for c in new]}
    out["refined"] = refined
    return out
