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
L_smooth, no draw noise), curve, balanced, smooth (`engine.synthesis.selection.select` with the
presets' weights; min-max normalization over that strategy's candidates only).

Work is per sample and a pure function of (sample, settings): results never depend on the
number of workers. Backends (`engine.evaluation.backends`): in-process (workers=1), a local
process pool (`concurrent.futures.ProcessPoolExecutor`, spawn; each worker unpickles the
generator once in its initializer and runs torch and numba on one thread), or a Dask
distributed cluster (`scheduler=ADDRESS`, `engine.evaluation.dask_backend`; the generator is shipped once
per worker by a WorkerPlugin).

Resume: each finished sample is appended to ``DIR/results.jsonl`` (one JSON line, flushed
and fsynced; the first line is a header with the settings that determine the results). A
run on a folder holding results of the same settings skips the samples already there; other
settings raise `StudyMismatch`. Every pool's raw candidate objectives are stored, so all
three strategies and conditions are recomputed from the file; the final tables
(`engine.evaluation.report`) are computed from it sorted by sample.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from engine.evaluation.backends import execute
from engine.evaluation.report import write_report
from engine.evaluation.samples import (
    FORMAT,
    RESULTS,
    STUDY_STRATEGIES,
    StudyResult,
    check_stages,
    check_strategies,
    load_results,
    load_valset,
    resolve_generator,
)
from engine.evaluation.stages import STAGES
from engine.options import DEFAULT_GENERATOR, DTW_MODES, check_alpha, check_steps

__all__ = ["StudyMismatch", "run_study"]

Progress = Callable[[int, int, float, float | None], object]
"""progress(samples done, total, candidates per second, seconds left or None)."""


class StudyMismatch(ValueError):
    """The output folder holds results computed with other settings."""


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

def _versions(extra=()) -> dict:
    from importlib import metadata

    out = {"python": platform.python_version()}
    for name in ("smoothsynth", "numpy", "scipy", "numba", "torch", *extra):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def _check_args(samples, alpha, seed, dtw_mode, workers, steps, n_total) -> dict:
    """The run's checked arguments (ValueError naming the first bad one)."""
    alpha = check_alpha(alpha)
    if dtw_mode not in DTW_MODES:
        raise ValueError(f"dtw_mode must be 'plain' or 'invariant', got {dtw_mode!r}")
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    steps = check_steps(steps)
    if isinstance(samples, bool) or int(samples) != samples or not 1 <= samples <= n_total:
        raise ValueError(f"samples must be an integer in [1, {n_total}], got {samples!r}")
    if workers is None:
        workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    if int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    return {"samples": int(samples), "alpha": alpha, "seed": int(seed), "steps": steps,
            "workers": int(workers)}


def _open_results(out: Path, key: dict) -> tuple[dict, _Appender]:
    """(sample -> record already computed, the appender) of the results file in `out`;
    StudyMismatch when it holds results of other settings."""
    out.mkdir(parents=True, exist_ok=True)
    header, done = load_results(out / RESULTS)
    if header is not None and header["settings"] != key:
        diff = ", ".join(f"{k} {header['settings'].get(k)!r} (now {v!r})"
                         for k, v in key.items() if header["settings"].get(k) != v)
        raise StudyMismatch(f"{out}: holds a study with other settings ({diff}); "
                            "use another --out folder")
    appender = _Appender(out / RESULTS, None if header is not None else
                         {"format": FORMAT, "settings": key})
    return done, appender


def _run_info(key, args, strategies, model, backend, scheduler, address, records, done, computed,
              candidates, work_s) -> dict:
    """run.json's content: settings, versions, machine, counts and rates of the run."""
    return {
        "settings": {**key, "samples": args["samples"], "strategies": list(strategies),
                     "model": None if model is None else str(model), "workers": args["workers"],
                     "backend": backend,
                     "scheduler": None if scheduler is None else address or str(scheduler)},
        "pools": "one combined pool per sample (112 grid points); the affine and crank pools are "
                 "its subsets by strategy",
        "versions": _versions(("dask", "distributed") if scheduler is not None else ()),
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count()},
        "samples_resumed": len(records) - len(computed), "samples_computed": len(computed),
        "candidates_evaluated": sum(r["grid"] for r in records),
        "candidates_scored": sum(len(r.get("ids", ())) for r in records),
        "candidates_evaluated_this_run": candidates,
        "compute_wall_s": work_s,
        "candidates_per_s": candidates / work_s if computed and work_s > 0 else None,
        "worker_seconds": sum(done[i]["seconds"] for i in computed),
        "errors": {r["sample"]: r["error"] for r in records if "error" in r},
    }


def run_study(out_dir, *, samples: int = 500, strategies=STUDY_STRATEGIES, generator=DEFAULT_GENERATOR,
              model=None, alpha: float = 0.5, seed: int = 0, dtw_mode: str = "plain",
              workers: int | None = None, scheduler=None, progress: Progress | None = None,
              valset=None, steps: int = 360, stages=STAGES) -> StudyResult:
    """Run (or resume) the study into `out_dir` and write its outputs (module doc).

    generator: 'model' (the weights at `model`, default the shipped ones), 'retrieval',
    'hybrid' (both in one pool) or a Generator. stages: of `engine.evaluation.stages.STAGES`.
    workers: local processes (default: the usable CPUs; 1 runs in this process). scheduler:
    a Dask scheduler address (or a distributed Client); workers is then ignored.
    progress: called as progress(done, total, candidates per second, seconds left or None).
    ValueError (StudyMismatch) on bad arguments or a folder of other settings; ImportError
    when a scheduler is given and dask.distributed is not installed.
    """
    t_start = time.perf_counter()
    strategies = check_strategies(strategies)
    stages = check_stages(stages)
    vs = load_valset(valset)
    args = _check_args(samples, alpha, seed, dtw_mode, workers, steps, len(vs["curve"]))
    samples, workers = args["samples"], args["workers"]
    gen, label = resolve_generator(generator, model)
    params = {"seed": args["seed"], "alpha": args["alpha"], "dtw_mode": dtw_mode,
              "steps": args["steps"], "stages": list(stages)}
    key = {**params, "generator": label, "generator_digest": _generator_digest(gen),
           "sampling": getattr(gen, "sampling", None), "valset_digest": _valset_digest(vs)}
    out = Path(out_dir)
    done, appender = _open_results(out, key)
    resumed = sorted(i for i in done if i < samples)
    todo = [i for i in range(samples) if i not in done]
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
            elapsed = time.perf_counter() - t_work
            rate = state["candidates"] / elapsed if elapsed > 0 else 0.0
            left = (len(todo) - len(computed)) * elapsed / len(computed)
            progress(len(resumed) + len(computed), samples, rate, left)

    if progress is not None:
        progress(len(resumed), samples, 0.0, None)
    address = None
    try:
        if todo:
            address = execute(backend, todo, vs, params, gen, workers, scheduler, report)
    finally:
        appender.close()
    work_s = time.perf_counter() - t_work
    records = [done[i] for i in range(samples)]
    run = _run_info(key, args, strategies, model, backend, scheduler, address, records, done,
                    computed, state["candidates"], work_s)
    res = write_report(out, records, strategies, args["seed"], run, t_start, stages, label)
    res.computed = computed
    return res
