"""Where the study's samples run (`engine.evaluation.study.run_study`): in this process, in a local
process pool, or on a Dask cluster (`engine.evaluation.dask_backend`).

Workers are spawned (not forked: torch's thread pools do not survive a fork); each one
unpickles the generator ONCE in its initializer (`engine.evaluation.samples.init_worker`) and runs torch and numba on
one thread, as the in-process backend does, so every backend computes the same numbers.
"""

from __future__ import annotations

import pickle

from engine.evaluation.samples import (
    WORKER,
    compute_sample,
    init_worker,
    one_torch_thread,
    target_of,
)

__all__ = ["execute"]


def pool_task(i, curve, params):
    """One sample in a process-pool worker, with the generator its initializer loaded."""
    return compute_sample(i, curve, params, WORKER["gen"])


def execute(backend, todo, vs, params, gen, workers, scheduler, report) -> str | None:
    """Compute the samples `todo`, calling report(record) for each as it finishes (in the
    order they finish); returns the Dask scheduler's address (None for local backends)."""
    if backend == "in-process":
        with one_torch_thread():  # the workers' setting: the same numbers everywhere
            for i in todo:
                report(compute_sample(i, target_of(vs, i), params, gen))
        return None
    gen_bytes = pickle.dumps(gen, protocol=pickle.HIGHEST_PROTOCOL)
    if backend == "process pool":
        import multiprocessing as mp
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

        n = min(workers, len(todo))
        with ProcessPoolExecutor(n, mp_context=mp.get_context("spawn"), initializer=init_worker,
                                 initargs=(gen_bytes,)) as ex:
            pending, queue = set(), list(todo)
            try:
                while queue or pending:
                    while queue and len(pending) < 2 * n:
                        i = queue.pop(0)
                        pending.add(ex.submit(pool_task, i, target_of(vs, i), params))
                    finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for f in sorted(finished, key=lambda f: f.result()["sample"]):
                        report(f.result())
            except BaseException:
                for f in pending:
                    f.cancel()
                raise
        return None
    try:
        from engine.evaluation import dask_backend as study_dask
    except ImportError as exc:
        raise ImportError("--scheduler needs dask.distributed: pip install 'smoothsynth[dist]'") from exc
    return study_dask.execute(scheduler, todo, vs, params, gen_bytes, report)
