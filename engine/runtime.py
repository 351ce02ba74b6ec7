"""Thread settings for small numerical problems on a shared machine, and thread-chunked runs of
serial kernels (the bottom layer)."""

from __future__ import annotations

import contextlib
from functools import lru_cache

__all__ = ["chunk_bounds", "one_blas_thread", "run_chunks"]


@lru_cache(maxsize=1)
def _blas_controller():
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # optional: without it BLAS runs with its own thread count
        return None
    return ThreadpoolController()


def one_blas_thread():
    """A context in which BLAS runs on one thread (threadpoolctl, when installed).

    The curve fits (640 x 64 least squares) and the refinement's SVDs of (~1000, 2n) Jacobians
    are small problems: on a busy 2-core machine OpenBLAS's threads wait for each other far
    longer than such a problem takes on one thread.
    """
    ctl = _blas_controller()
    return contextlib.nullcontext() if ctl is None else ctl.limit(limits=1, user_api="blas")


def chunk_bounds(n: int, parts: int) -> list[tuple[int, int]]:
    """range(n) as at most `parts` contiguous (lo, hi) chunks of near-equal size (none empty)."""
    parts = max(1, min(int(parts), int(n)))
    edges = [n * k // parts for k in range(parts + 1)]
    return [(edges[k], edges[k + 1]) for k in range(parts) if edges[k + 1] > edges[k]]


def run_chunks(work, n: int, *, min_chunk: int = 4) -> None:
    """Call work(lo, hi) over contiguous chunks covering range(n), on up to
    numba.get_num_threads() threads (at least min_chunk items a chunk).

    For serial nogil numba kernels that write row ranges of preallocated outputs: the results
    are those of one work(0, n) call bit for bit, with the parallelism of a prange loop and
    without its compilation (parfor kernels compile several times slower than serial ones).
    """
    if n <= 0:
        return
    import numba

    chunks = chunk_bounds(n, min(numba.get_num_threads(), max(1, n // max(1, min_chunk))))
    if len(chunks) == 1:
        work(0, n)
        return
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(len(chunks) - 1) as pool:
        futures = [pool.submit(work, lo, hi) for lo, hi in chunks[1:]]
        work(*chunks[0])
        for f in futures:
            f.result()
