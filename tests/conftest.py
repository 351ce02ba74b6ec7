"""Shared fixtures."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before any test imports torch


DATA = Path(__file__).resolve().parent / "data"
REF = DATA / "simulator_reference.npz"


@pytest.fixture(scope="session")
def ref():
    """The independent simulator's reference motions (tests/data/README_reference.md)."""
    if not REF.exists():
        pytest.fail(f"reference data missing: {REF}")
    with np.load(REF) as data:
        return {k: data[k] for k in data.files}


@pytest.fixture(scope="module")
def torch_one_thread():
    """Tiny models run fastest (and steadiest on a shared machine) on one torch thread."""
    from engine.evaluation.samples import one_torch_thread

    with one_torch_thread():
        yield


@pytest.fixture(scope="session")
def retrieval_cache(tmp_path_factory):
    """A cache folder holding the retrieval tests' database (retrieval_brute.N entries)."""
    return tmp_path_factory.mktemp("retrieval-cache")


@pytest.fixture(scope="session")
def retrieval_gen(retrieval_cache):
    """The retrieval generator over a database of retrieval_brute.N entries, built here (its
    progress reported in order, from 0 to N)."""
    from retrieval_brute import N

    from engine.synthesis import retrieval as rt

    calls = []
    g = rt.load_retrieval(N, retrieval_cache, progress=lambda done, total: calls.append((done, total)))
    assert g.record["built"] and calls[0] == (0, N) and calls[-1] == (N, N)
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)
    return g


@pytest.fixture
def small_default(retrieval_gen, retrieval_cache, monkeypatch):
    """generator="retrieval" resolves to the tests' database (retrieval_gen's)."""
    from engine.synthesis import retrieval as rt

    monkeypatch.setattr(rt, "DEFAULT_N", len(retrieval_gen))
    monkeypatch.setattr(rt, "_LOADED", {})
    monkeypatch.setenv("SMOOTHSYNTH_CACHE", str(retrieval_cache))
