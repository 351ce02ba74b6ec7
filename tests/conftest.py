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
