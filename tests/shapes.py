"""Curves the metric tests share."""

from __future__ import annotations

import numpy as np


def closed_curve(rng, m, harmonics=4, noise=0.0, endpoint=False):
    """(m, 2) random smooth closed curve: `harmonics` Fourier harmonics (amplitude ~ h^-1.5)
    plus `noise` Gaussian noise; with `endpoint` the first point repeated at the end."""
    th = np.linspace(0.0, 2 * np.pi, m, endpoint=endpoint)
    c = np.zeros((m, 2))
    for h in range(1, harmonics + 1):
        a = rng.normal(size=4) / h**1.5
        c[:, 0] += a[0] * np.cos(h * th) + a[1] * np.sin(h * th)
        c[:, 1] += a[2] * np.cos(h * th) + a[3] * np.sin(h * th)
    return c + noise * rng.normal(size=c.shape)
