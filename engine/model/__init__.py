"""Learned synthesis: the sequence model, its data and its training.

torch's OpenMP threads spin while waiting by default, which on a 2-core machine shared with
numba or another job slows every torch call by 10x or more; passive waiting is set here,
before any module of this package imports torch.
"""

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
