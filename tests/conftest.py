"""Shared fixtures."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before any test imports torch


@pytest.fixture(scope="module")
def torch_one_thread():
    """Tiny models run fastest (and steadiest on a shared machine) on one torch thread."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
