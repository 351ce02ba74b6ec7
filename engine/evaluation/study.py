"""The aggregate evaluation study (paper Section 4.3, Table 1): `run_study`.

For each validation sample i < N (`engine.model.make_valset`; the target is the sample's curve,
its first n_valid points, canonical units) ONE combined pool is synthesized
(`engine.synthesize`, strategy 'combined', 112 grid points, seed ``seed + i``, dtw_mode
'plain' by default: a validation curve starts at its mechanism's initial pose). The affine and
crank pools are its subsets by strategy: the combined grid is the affine grid followed by the
crank grid, decoded with the same settings, so this halves the work of three separate pools
(112 candidates decoded, simulated and scored per sample instead of 56 + 56 + 112 = 224) and
gives exactly the paper's "combined pool that merges both" (its 56,000 evaluations are
500 x 112). Each subset is therefore the affine / crank pool of the same sampling draw, not
a second independent draw.

Conditions, per strategy, all within that strategy's own candidates (`sample_conditions`):
random (one uniform draw, ``np.random.default_rng([seed, i, k])`` with k the strategy's index
in STUDY_STRATEGIES), random_mean (the expectation of the random draw: the pool mean of DTW and
L_smooth, no draw noise), curve, balanced, smooth (`engine.selection.select` with the
presets' weights; min-max normalization over that strategy's candidates only).

Work is per sample and a pure function of (sample, settings): results never depend on the
number of workers. Backends (`engine.study_workers`): in-process (workers=1), a local
process pool (`concurrent.futures.ProcessPoolExecutor`, spawn; each worker unpickles the
generator once in its initializer and runs torch and numba on one thread), or a Dask
distributed cluster (`scheduler=ADDRESS`, `engine.study_dask`; the generator is shipped once
per worker by a WorkerPlugin).

Resume: each finished sample is appended to ``DIR/results.jsonl`` (one JSON line, flushed
and fsynced; the first line is a header with the settings that determine the results). A
run on a folder holding results of the same settings skips the samples already there; other
settings raise `StudyMismatch`. Every pool's raw candidate objectives are stored, so all
three strategies and conditions are recomputed from the file; the final tables
(`engine.study_report`) are computed from it sorted by sample.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from engine.pipeline import DTW_MODES, GENERATORS, MIN_POSES, synthesize
from engine.selection import PRESETS, select, weights_for

__all__ = ["ROW_CONDITIONS", "STUDY_STRATEGIES", "StudyMismatch", "StudyResult",
           "load_results", "load_valset", "run_study", "sample_conditions"]

STUDY_STRATEGIES = ("affine", "crank", "combined")
ROW_CONDITIONS = ("random", "random_mean", "curve", "balanced", "smooth")
"""Conditions of samples.csv and the table, in order (random_mean: the random expectation)."""
GRID_SIZE = 112  # grid points decoded and evaluated per sample (the combined grid)
RESULTS = "results.jsonl"
FORMAT = "smoothsynth-study-1"

Progress = Callable[[int, int, float, float | None], object]
"""progress(samples done, total, candidates per second, seconds left or None)."""


class StudyMismatch(ValueError):
    """The output folder holds results computed with other settings."""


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


def _valset_digest(valset: dict) -> str:
    h = hashlib.sha256()
    for key in ("curve", "n_valid"):
        a = np.ascontiguousarray(valset[key])
        h.update(f"{key}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def _generator_digest(gen) -> str:
    """sha256 (16 hex) of a generator's parameters, or of its class name without a model."""
    model = getattr(gen, "model", None)
    h = hashlib.sha256(type(gen).__name__.encode())
    if model is not None and hasattr(model, "state_dict"):
        for k, v in model.state_dict().items():
            a = v.detach().cpu().contiguous().numpy()
            h.update(f"{k}|{a.dtype.str}|{a.shape}|".encode())
            h.update(a.tobytes())
    return h.hexdigest()[:16]


# ---- per-sample work (runs in a worker: engine.study_workers) ----------------------------

def sample_pool(i: int, curve: np.ndarray, params: dict, gen):
    """Sample i's combined pool (`engine.synthesize`; params: seed, alpha, dtw_mode, steps)."""
    return synthesize(curve, strategy="combined", generator=gen, preset="curve",
                      alpha=params["alpha"], seed=params["seed"] + i, dtw_mode=params["dtw_mode"],
                      steps=params["steps"])


def compute_sample(i: int, curve: np.ndarray, params: dict, gen) -> dict:
    """The result record of sample i: its combined pool's raw objectives (module doc)."""
    t0 = time.perf_counter()
    try:
        pool = sample_pool(i, curve, params, gen)
    except ValueError as exc:  # a curve the pipeline cannot use: recorded, not retried
        return {"sample": i, "error": " ".join(str(exc).split()), "grid": GRID_SIZE,
                "seconds": time.perf_counter() - t0}
    c = pool.candidates
    return {"sample": i, "grid": pool.grid_size, "ids": [x.id for x in c],
            "strategy": [x.strategy for x in c], "dtw": [x.dtw for x in c],
            "l_smooth": [x.l_smooth for x in c], "cv_s": [x.cv_s for x in c],
            "j_hat": [x.j_hat for x in c], "dropped": {k: v for k, v in pool.dropped.items() if v},
            "seconds": time.perf_counter() - t0}


# ---- conditions -------------------------------------------------------------------------

def sample_conditions(rec: dict, strategy: str, seed: int) -> dict:
    """condition -> (dtw, l_smooth, candidate id or None) of one sample and strategy, and
    'candidates' -> the strategy's pool size. Values are None for an empty pool."""
    k = STUDY_STRATEGIES.index(strategy)
    if "error" in rec:
        ids, d, l = [], np.zeros(0), np.zeros(0)
    else:
        keep = [j for j, s in enumerate(rec["strategy"]) if strategy == "combined" or s == strategy]
        ids = [rec["ids"][j] for j in keep]
        d = np.asarray([rec["dtw"][j] for j in keep], np.float64)
        l = np.asarray([rec["l_smooth"][j] for j in keep], np.float64)
    out = {"candidates": len(ids)}
    if not ids:
        return out | dict.fromkeys(ROW_CONDITIONS, (None, None, None))
    r = int(np.random.default_rng([seed, int(rec["sample"]), k]).integers(len(ids)))
    out["random"] = (float(d[r]), float(l[r]), ids[r])
    out["random_mean"] = (float(d.mean()), float(l.mean()), None)
    for preset in PRESETS:
        j = select(d, l, weights_for(preset))
        out[preset] = (float(d[j]), float(l[j]), ids[j])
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


class _Appender:
    def __init__(self, path: Path, header: dict | None):
        self.fh = open(path, "a", encoding="utf-8")  # noqa: SIM115 (closed by run_study)
        if header is not None:
            self.write(header)

    def write(self, obj: dict) -> None:
        self.fh.write(json.dumps(obj, allow_nan=False, separators=(",", ":")) + "\n")
        self.fh.flush()
        os.fsync(self.fh.fileno())

    def close(self):
        self.fh.close()


# ---- the run ----------------------------------------------------------------------------

@dataclass
class StudyResult:
    """What `run_study` computed and wrote: records (sample order), the report's table and
    headlines (`engine.study_report`), run info (run.json) and the files written."""

    records: list[dict]
    table: list[dict]
    headlines: list[dict]
    run: dict
    files: dict[str, Path] = field(default_factory=dict)
    computed: list[int] = field(default_factory=list)


def _resolve(generator, model):
    """(generator object, label) of the run's generator argument."""
    if isinstance(generator, str):
        if generator not in GENERATORS:
            raise ValueError(f"generator {generator!r} is not available; choose one of: "
                             f"{', '.join(GENERATORS)}")
        from engine.pipeline import _resolve_generator, get_generator

        return (get_generator(model) if generator == "model" else _resolve_generator(generator)), generator
    return generator, "custom"


def _check_strategies(strategies) -> tuple[str, ...]:
    strategies = tuple(strategies)
    bad = [s for s in strategies if s not in STUDY_STRATEGIES]
    if bad or not strategies or len(set(strategies)) != len(strategies):
        raise ValueError(f"strategies must be distinct names among {', '.join(STUDY_STRATEGIES)}, "
                         f"got {', '.join(strategies) or 'none'}")
    return strategies


def _versions(extra=()) -> dict:
    from importlib import metadata

    out = {"python": platform.python_version()}
    for name in ("smoothsynth", "numpy", "scipy", "numba", "torch", *extra):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def run_study(out_dir, *, samples: int = 500, strategies=STUDY_STRATEGIES, generator="model",
              model=None, alpha: float = 0.5, seed: int = 0, dtw_mode: str = "plain",
              workers: int | None = None, scheduler=None, progress: Progress | None = None,
              valset=None, steps: int = 360) -> StudyResult:
    """Run (or resume) the study into `out_dir` and write its outputs (module doc).

    generator: 'model' (the weights at `model`, default the shipped ones) or a Generator.
    workers: local processes (default: the usable CPUs; 1 runs in this process). scheduler:
    a Dask scheduler address (or a distributed Client); workers is then ignored.
    progress: called as progress(done, total, candidates per second, seconds left or None).
    ValueError (StudyMismatch) on bad arguments or a folder of other settings; ImportError
    when a scheduler is given and dask.distributed is not installed.
    """
    from engine import study_report
    from engine.metrics import _check_alpha

    t_start = time.perf_counter()
    strategies = _check_strategies(strategies)
    alpha = _check_alpha(alpha)
    if dtw_mode not in DTW_MODES:
        raise ValueError(f"dtw_mode must be 'plain' or 'invariant', got {dtw_mode!r}")
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    seed = int(seed)
    if isinstance(steps, bool) or int(steps) != steps or steps < MIN_POSES:
        raise ValueError(f"steps must be an integer >= {MIN_POSES}, got {steps!r}")
    vs = load_valset(valset)
    n_total = len(vs["curve"])
    if isinstance(samples, bool) or int(samples) != samples or not 1 <= samples <= n_total:
        raise ValueError(f"samples must be an integer in [1, {n_total}], got {samples!r}")
    samples = int(samples)
    if workers is None:
        workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    if int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    workers = int(workers)
    gen, label = _resolve(generator, model)

    params = {"seed": seed, "alpha": alpha, "dtw_mode": dtw_mode, "steps": int(steps)}
    key = {**params, "generator": label, "generator_digest": _generator_digest(gen),
           "sampling": getattr(gen, "sampling", None),
           "valset_digest": _valset_digest(vs)}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    header, done = load_results(out / RESULTS)
    if header is not None and header["settings"] != key:
        diff = ", ".join(f"{k} {header['settings'].get(k)!r} (now {v!r})"
                         for k, v in key.items() if header["settings"].get(k) != v)
        raise StudyMismatch(f"{out}: holds a study with other settings ({diff}); "
                            "use another --out folder")
    resumed = sorted(i for i in done if i < samples)
    todo = [i for i in range(samples) if i not in done]
    appender = _Appender(out / RESULTS, None if header is not None else
                         {"format": FORMAT, "settings": key})
    backend = "dask" if scheduler is not None else ("process pool" if workers > 1 and len(todo) > 1
                                                    else "in-process")
    computed: list[int] = []
    t_work = time.perf_counter()
    state = {"candidates": 0}

    def report(rec):
        appender.write(rec)
        done[rec["sample"]] = rec
        computed.append(rec["sample"])
        state["candidates"] += rec["grid"]
        if progress is not None:
            el = time.perf_counter() - t_work
            rate = state["candidates"] / el if el > 0 else 0.0
            left = (len(todo) - len(computed)) * el / len(computed)
            progress(len(resumed) + len(computed), samples, rate, left)

    if progress is not None:
        progress(len(resumed), samples, 0.0, None)
    address = None
    try:
        if todo:
            from engine.study_workers import execute

            address = execute(backend, todo, vs, params, gen, workers, scheduler, report)
    finally:
        appender.close()
    t_end = time.perf_counter()

    records = [done[i] for i in range(samples)]
    work_s = t_end - t_work
    run = {
        "settings": {**key, "samples": samples, "strategies": list(strategies),
                     "model": None if model is None else str(model), "workers": workers,
                     "backend": backend,
                     "scheduler": None if scheduler is None else address or str(scheduler)},
        "pools": "one combined pool per sample (112 grid points); the affine and crank pools are "
                 "its subsets by strategy",
        "versions": _versions(("dask", "distributed") if scheduler is not None else ()),
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count()},
        "samples_resumed": len(resumed), "samples_computed": len(computed),
        "candidates_evaluated": sum(r["grid"] for r in records),
        "candidates_scored": sum(len(r.get("ids", ())) for r in records),
        "candidates_evaluated_this_run": state["candidates"],
        "compute_wall_s": work_s,
        "candidates_per_s": state["candidates"] / work_s if computed and work_s > 0 else None,
        "worker_seconds": sum(done[i]["seconds"] for i in computed),
        "errors": {r["sample"]: r["error"] for r in records if "error" in r},
    }
    res = study_report.write_report(out, records, strategies, seed, run, t_start)
    res.computed = computed
    return res
