"""Thread settings for small numerical problems on a shared machine (the bottom layer)."""

from __future__ import annotations

import contextlib
from functools import lru_cache

__all__ = ["one_blas_thread"]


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
