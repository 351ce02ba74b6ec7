"""The sketch set users bring: closed and open shapes in millimetres, anywhere in the plane."""

from __future__ import annotations

import numpy as np
import pytest

import engine
from engine.evaluation.sketches import SKETCHES, sketch


@pytest.mark.parametrize("name", list(SKETCHES))
def test_sketches_are_what_they_say(name):
    shape, closed, scale, _, offset = SKETCHES[name]
    p = sketch(name)
    assert p.shape == (240, 2) and np.isfinite(p).all()
    assert engine.is_closed(p) == closed  # the engine sees a closed sketch as closed
    centre = (p.min(axis=0) + p.max(axis=0)) / 2
    assert np.hypot(*(centre - offset)) < 1.5 * scale  # placed where it says, at its size
    assert 0.5 * scale < np.ptp(p, axis=0).max() < 4 * scale
    np.testing.assert_array_equal(p, sketch(name))  # deterministic
    engine.target_points(p)  # a curve the pipeline takes


def test_the_straight_line_is_straight_and_the_eight_crosses_itself():
    line = sketch("straight_line")
    d = line - line[0]
    assert np.abs(d[:, 0] * d[-1, 1] - d[:, 1] * d[-1, 0]).max() < 1e-9 * np.hypot(*d[-1]) ** 2
    eight = sketch("figure_eight")
    mid = eight[len(eight) // 2]
    assert np.hypot(*(mid - eight[0])) < 1e-6 * np.ptp(eight)  # the crossing point, passed twice
