"""The study's per-sample work and its files: a leaf that the run (`engine.evaluation.study`),
the backends and the report all import.

Every function is a pure function of (sample, settings): results never depend on where they
run. A worker process of the process pool or of a Dask cluster holds one generator, set once
by `init_worker` (the process's own state, `WORKER`).
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from engine.evaluation.stages import STAGES, stage_fields
from engine.options import GENERATORS, PRESETS
from engine.synthesis.generators import generator_label, generator_members
from engine.synthesis.pipeline import synthesize
from engine.synthesis.selection import select, weights_for

__all__ = ["FORMAT", "GRID_SIZE", "RESULTS", "ROW_CONDITIONS", "STUDY_STRATEGIES", "StudyResult",
           "WORKER", "check_stages", "check_strategies", "compute_sample", "init_worker", "load_results",
           "load_valset", "one_torch_thread", "resolve_generator", "sample_conditions",
           "sample_pool", "set_threads", "target_of"]

STUDY_STRATEGIES = ("affine", "crank", "combined")
ROW_CONDITIONS = ("random", "random_mean", "curve", "balanced", "smooth")
"""Conditions of samples.csv and the table, in order (random_mean: the random expectation)."""
GRID_SIZE = 112  # grid points decoded and evaluated per sample (the combined grid)
RESULTS = "results.jsonl"
FORMAT = "smoothsynth-study-2"


# ---- inputs -----------------------------------------------------------------------------

def load_valset(valset=None) -> dict:
    """The validation set's arrays: `valset` itself when it is a dict, else
    `engine.model.make_valset.load(path)` (default: the shipped engine/data/valset.npz)."""
    if isinstance(valset, dict):
        return valset
    from engine.model import make_valset

    return make_valset.load() if valset is None else make_valset.load(valset)


@contextlib.contextmanager
def one_torch_thread():
    """Run the enclosed work with torch on one thread, as the study's workers do (so that
    every backend computes the same numbers); the caller's setting is restored after."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def target_of(valset: dict, i: int) -> np.ndarray:
    """Sample i's target curve: its first n_valid points, (n, 2) float64 (canonical units)."""
    return np.asarray(valset["curve"][i, : int(valset["n_valid"][i])], dtype=np.float64)


# ---- per-sample work (runs in a worker: engine.evaluation.backends) ----------------------------

def sample_pool(i: int, curve: np.ndarray, params: dict, gen):
    """Sample i's raw combined pool: the paper's pipeline (`engine.synthesize`, align=False;
    params: seed, alpha, dtw_mode, steps)."""
    return synthesize(curve, strategy="combined", generator=gen, preset="curve",
                      alpha=params["alpha"], seed=params["seed"] + i, dtw_mode=params["dtw_mode"],
                      steps=params["steps"], align=False)


def compute_sample(i: int, curve: np.ndarray, params: dict, gen) -> dict:
    """The result record of sample i: its combined pool's raw objectives (module doc)."""
    t0 = time.perf_counter()
    try:
        pool = sample_pool(i, curve, params, gen)
    except ValueError as exc:  # a curve the pipeline cannot use: recorded, not retried
        return {"sample": i, "error": " ".join(str(exc).split()), "grid": GRID_SIZE,
                "seconds": time.perf_counter() - t0}
    c = pool.candidates
    rec = {"sample": i, "grid": pool.grid_size, "ids": [x.id for x in c],
           "strategy": [x.strategy for x in c], "generator": [x.generator for x in c],
           "dtw": [x.dtw for x in c], "l_smooth": [x.l_smooth for x in c],
           "cv_s": [x.cv_s for x in c], "j_hat": [x.j_hat for x in c],
           "dropped": {k: v for k, v in pool.dropped.items() if v}}
    rec.update(stage_fields(pool, curve, params.get("stages", ("raw",))))
    rec["seconds"] = time.perf_counter() - t0
    return rec


# ---- conditions -------------------------------------------------------------------------

def _objectives(rec: dict, strategy: str, stage: str) -> tuple[list, np.ndarray, np.ndarray]:
    """(ids, dtw, l_smooth) of a sample's candidates of `strategy` at `stage` (the refined
    stage's pool before refinement: the aligned one)."""
    if "error" in rec:
        return [], np.zeros(0), np.zeros(0)
    keep = [j for j, s in enumerate(rec["strategy"]) if strategy == "combined" or s == strategy]
    dtw = rec["dtw"] if stage == "raw" else rec["dtw_aligned"]
    return ([rec["ids"][j] for j in keep], np.asarray([dtw[j] for j in keep], np.float64),
            np.asarray([rec["l_smooth"][j] for j in keep], np.float64))


def sample_conditions(rec: dict, strategy: str, seed: int, stage: str = "raw") -> dict:
    """condition -> (dtw, l_smooth, candidate id or None) of one sample, strategy and stage
    (`engine.evaluation.stages`), and 'candidates' -> the strategy's pool size. Values are None
    for an empty pool. A refined pick's id is the pool's grid size plus its index among the
    preset's refined candidates."""
    k = STUDY_STRATEGIES.index(strategy)
    ids, d, l = _objectives(rec, strategy, stage)
    out = {"candidates": len(ids)}
    if not ids:
        return out | dict.fromkeys(ROW_CONDITIONS, (None, None, None))
    r = int(np.random.default_rng([seed, int(rec["sample"]), k]).integers(len(ids)))
    out["random"] = (float(d[r]), float(l[r]), ids[r])
    out["random_mean"] = (float(d.mean()), float(l.mean()), None)
    for preset in PRESETS:
        pd, pl, pid = d, l, ids
        if stage == "refined":
            extra = rec["refined"][preset]
            pd, pl = np.r_[d, extra["dtw"]], np.r_[l, extra["l_smooth"]]
            pid = ids + [rec["grid"] + n for n in range(len(extra["dtw"]))]
        j = select(pd, pl, weights_for(preset))
        out[preset] = (float(pd[j]), float(pl[j]), pid[j])
    return out


# ---- results file -----------------------------------------------------------------------

def load_results(path) -> tuple[dict | None, dict[int, dict]]:
    """(header or None, sample -> record) of a results file; a torn last line (a run killed
    mid-write) is cut off the file. ValueError for a file that is not a study's results."""
    path = Path(path)
    if not path.exists():
        return None, {}
    raw = path.read_bytes()
    lines = raw.split(b"\n")
    good = len(raw) if raw.endswith(b"\n") or not raw else len(raw) - len(lines[-1])
    if good != len(raw):
        with open(path, "r+b") as fh:  # drop the torn line
            fh.truncate(good)
        lines = raw[:good].split(b"\n")
    header, records = None, {}
    for n, line in enumerate(x for x in lines if x.strip()):
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: line {n + 1} is not JSON ({exc.msg})") from None
        if n == 0:
            if obj.get("format") != FORMAT:
                raise ValueError(f"{path}: not a smoothsynth study results file")
            header = obj
        else:
            records[int(obj["sample"])] = obj
    return header, records


@dataclass
class StudyResult:
    """What `run_study` computed and wrote.

    records: list of dict, one per validation sample, in sample order
    table: list of dict, the Table 1 rows (`engine.evaluation.report.TABLE_COLUMNS`)
    headlines: list of dict, the paper's comparisons (`engine.evaluation.report.headlines`)
    run: dict, the run information written to run.json
    files: dict name -> Path, the files written (samples, table_csv, table_md, run, ...)
    computed: list of int, the sample indices this run computed (the rest were resumed)
    """

    records: list[dict]
    table: list[dict]
    headlines: list[dict]
    run: dict
    files: dict[str, Path] = field(default_factory=dict)
    computed: list[int] = field(default_factory=list)


def resolve_generator(generator, model):
    """(generator object, label) of the run's generator argument."""
    if isinstance(generator, str):
        if generator not in GENERATORS:
            raise ValueError(f"generator {generator!r} is not available; choose one of: "
                             f"{', '.join(GENERATORS)}")
        gens = [gen for _, gen in generator_members(generator, model)]
        return (gens[0] if len(gens) == 1 else gens), generator
    if isinstance(generator, (list, tuple)):
        return list(generator), "+".join(generator_label(g) for g in generator)
    return generator, generator_label(generator)


def check_stages(stages) -> tuple[str, ...]:
    """The study's stages in STAGES order; ValueError for an unknown or empty list."""
    stages = tuple(stages)
    bad = [s for s in stages if s not in STAGES]
    if bad or not stages:
        raise ValueError(f"stages must be names among {', '.join(STAGES)}, got {', '.join(stages) or 'none'}")
    return tuple(s for s in STAGES if s in stages)


def check_strategies(strategies) -> tuple[str, ...]:
    strategies = tuple(strategies)
    bad = [s for s in strategies if s not in STUDY_STRATEGIES]
    if bad or not strategies or len(set(strategies)) != len(strategies):
        raise ValueError(f"strategies must be distinct names among {', '.join(STUDY_STRATEGIES)}, "
                         f"got {', '.join(strategies) or 'none'}")
    return strategies



# ---- worker processes ------------------------------------------------------------------

WORKER: dict = {}
"""A worker process's own state: its generator ('gen'), set once by `init_worker`, and the Dask
plugin's token ('token')."""


def set_threads() -> None:
    """torch and numba on one thread in this process."""
    import torch

    torch.set_num_threads(1)
    try:
        import numba

        numba.set_num_threads(1)
    except (ImportError, ValueError):
        pass


def init_worker(gen_bytes: bytes) -> None:
    """Process-pool initializer / Dask plugin setup: one thread, the generator unpickled once."""
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    set_threads()
    WORKER["gen"] = pickle.loads(gen_bytes)
