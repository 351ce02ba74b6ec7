"""Thread settings for small numerical problems on a shared machine, thread-chunked runs of
serial kernels, and where numba caches the compiled kernels (the bottom layer)."""

from __future__ import annotations

import contextlib
import hashlib
import os
import sys
from functools import lru_cache
from pathlib import Path

__all__ = ["cache_root", "chunk_bounds", "one_blas_thread", "run_chunks", "source_digest",
           "use_source_keyed_cache"]

ENGINE_ROOT = Path(__file__).resolve().parent


def cache_root() -> Path:
    """smoothsynth's per-user cache folder: ``$SMOOTHSYNTH_CACHE``, else ``~/.cache/smoothsynth``
    (the retrieval database, numba's compiled kernels)."""
    return Path(os.environ.get("SMOOTHSYNTH_CACHE") or Path.home() / ".cache" / "smoothsynth").expanduser()


def source_digest(root: Path = ENGINE_ROOT) -> str:
    """16 hex digits of sha256 over every .py file under `root` (relative path and bytes)."""
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(b"\0")
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def use_source_keyed_cache() -> str | None:
    """Point numba's kernel cache at a folder named by the engine sources' digest, unless
    NUMBA_CACHE_DIR is set: ``cache_root() / "numba" / source_digest()``. Returns the folder,
    or None (left to numba's default).

    numba's ``cache=True`` recompiles a kernel when its own file changes, but not when a kernel
    it calls or a constant it reads, in another file, changes: after an update the cache could
    serve stale machine code. Keyed by every engine source, any change compiles everything
    once (a first run's cost) and never runs stale code. Called by ``import engine`` (before
    any kernel module is imported); child processes inherit the variable.
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    folder = cache_root() / "numba" / source_digest()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:  # not writable: numba's own default (__pycache__ or its user folder)
        return None
    os.environ["NUMBA_CACHE_DIR"] = str(folder)
    numba = sys.modules.get("numba")
    if numba is not None:  # imported already: its config read the environment before
        numba.config.CACHE_DIR = str(folder)
    return str(folder)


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
