"""Training data for the sequence model: random mechanisms of all 24 types, simulated, screened,
canonicalized, fitted and tokenized, streamed in chunks.

Distribution (one candidate):
- Type: drawn by TYPE_WEIGHTS (per chunk, a multinomial quota of valid samples per type):
  2% for each of the six Newton-solved types, 4.9% for each of the others (see there).
- Joints, in one frame (scale and orientation are irrelevant, curves are canonicalized):
  ground pivot 0 at the origin; the joints turning with the crank (the crank pin 1 and, for
  the A2 / Stephenson-I types, the third joint of the ternary crank link) at a uniform angle
  and a radius uniform in the type's SAMPLER crank range; every other joint uniform in
  [-1, 1]^2, except a tracer coupler point (on one link only), uniform in the type's larger
  box (bigger curves, fewer token-range rejections). SAMPLER's ranges are chosen per type
  for the cost per kept sample.
- Pose: the sampled joints are the initial pose; the simulator runs 360 crank steps of 1
  degree (engine.kinematics.simulation.simulate_batch, check=False) from it both ways until it locks.
  The coupler curve is the coupler joint's path ordered by crank angle: a full revolution
  from the initial pose (closed), or limit to limit with the initial pose inside at index
  `start` (open).

Rejections, in order (`Stats.rejected`, counted per candidate):
- ``coincident``: two joints closer than 1e-3 x size (size: the largest joint distance from
  joint 0); ``link_ratio``: longest / shortest link length (joint pairs on one link, ground
  pivots included) over 25. Both before simulating.
- ``coarse_motion`` / ``coarse_range``: a pre-screen simulated at 36 steps (10 degrees, about
  a tenth of the cost) drops candidates that move less than 50 degrees, or whose canonical
  joints exceed 3.95 (closed) / 4.2 (open) in the frame of the coarse curve. The margins
  keep nearly every candidate the full rules accept; what they drop are mostly candidates
  whose coarse and fine motions differ (a branch jump or a failed solve at 10 degree steps),
  a small bias of the distribution against motions the coarse simulation gets wrong. The
  survivors are sorted by their coarse motion so that the simulator's 32-lane blocks, which
  run as long as their longest lane, hold similar motions.
- ``motion``: fewer than 60 valid poses; ``nonfinite``: a NaN or infinite curve point;
  ``small``: curve rms radius under 2% of size; ``range``: a canonical joint coordinate (or
  the canonical crank vector) outside [-3.9, 3.9], the token range with a margin;
  ``ambiguous``: `engine.curves.geometry.is_closed` of the curve disagrees with the simulator's full
  revolution flag (an open motion whose ends nearly meet, or a branch jump), so a curve's
  closedness at inference agrees with its training label.
- ``balance``: valid samples dropped so that, per type, the closed fraction of a chunk lies
  in [CLOSED_MIN, 1 - CLOSED_MIN] (rejection balancing; sampling keeps going until both
  kinds fill their share).

Seeds: chunk i of `stream(seed)` draws from SeedSequence(seed, spawn_key=(0, i)); the
validation set (`engine.model.make_valset`) from spawn keys (1, i), a disjoint space for every
seed. Results do not depend on the number of numba threads.

Every type simulates on its fused kernel (`engine.kinematics.generated`, `fused=True`
whatever the batch size; `sample_chunk(fused=False)`: the generic kernel, the same samples).
Numba threads parallelize each simulator call but not the numpy work between the calls;
`stream(workers=N)` makes whole chunks in N processes instead (the same chunks). Under numba's
OpenMP layer its threads busy-wait between the simulator calls and slow the serial numpy work
between them: run with NUMBA_THREADING_LAYER=workqueue. Rates:
`python bench/bench_dataset.py`.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from engine.curves.geometry import K_CTRL
from engine.kinematics.topologies import TYPES, get_plan
from engine.model.screening import STEPS, simulate_candidates
from engine.model.tokens import MAX_JOINTS, N_TYPES, encode_batch

CLOSED_MIN = 0.3  # closed fraction window per type and chunk: [0.3, 0.7]
MAX_BATCH = 1024  # candidates per simulator call (bounds memory: 1024 x 5.8 KB of coupler path)

PRIOR_WEIGHT = 200  # candidates' worth of trust in ACCEPTANCE
# first spawn_key element of the training / validation / tuning-split seeds (disjoint streams)
TRAIN_KEY, VALSET_KEY, TUNE_KEY = 0, 1, 2

REASONS = ("coincident", "link_ratio", "coarse_motion", "coarse_range", "motion", "nonfinite",
           "small", "range", "ambiguous", "balance")


# Expected valid (closed, open) samples per candidate of each type under SAMPLER: the prior
# that sizes the sampling rounds (a wrong value costs time, never correctness).
ACCEPTANCE: dict[str, tuple[float, float]] = {
    "RRRR": (0.25, 0.40), "RRPR": (0.14, 0.36), "RRRP": (0.08, 0.20),
    "Steph1T1": (0.12, 0.26), "Steph1T2": (0.08, 0.41), "Steph1T3": (0.08, 0.38),
    "Steph2T1A1": (0.14, 0.46), "Steph2T1A2": (0.09, 0.37), "Steph2T2A1": (0.18, 0.38),
    "Steph2T2A2": (0.08, 0.41), "Steph3T1A1": (0.06, 0.13), "Steph3T1A2": (0.07, 0.19),
    "Steph3T2A1": (0.09, 0.29), "Steph3T2A2": (0.08, 0.38), "Watt1T1A1": (0.14, 0.31),
    "Watt1T1A2": (0.12, 0.29), "Watt1T2A1": (0.14, 0.31), "Watt1T2A2": (0.11, 0.35),
    "Watt1T3A1": (0.13, 0.32), "Watt1T3A2": (0.10, 0.28), "Watt2T1A1": (0.13, 0.29),
    "Watt2T1A2": (0.09, 0.36), "Watt2T2A1": (0.08, 0.19), "Watt2T2A2": (0.07, 0.16),
}

# Type weights (of valid samples): the six types the simulator solves by Newton iteration
# (no dyad order: Steph2*, Steph3T1A2, Steph3T2A2) cost many times a dyad type per sample,
# so they get the 2% floor each and the other 18 share the rest equally (4.9% each); uniform
# weights would spend most of the sampling time on those six.
NEWTON_TYPES = tuple(t for t in TYPES if len(get_plan(t).block_joints))
NEWTON_WEIGHT = 0.02
TYPE_WEIGHTS = np.array([NEWTON_WEIGHT if t in NEWTON_TYPES else
                         (1.0 - NEWTON_WEIGHT * len(NEWTON_TYPES)) / (N_TYPES - len(NEWTON_TYPES))
                         for t in TYPES])
TYPE_WEIGHTS.setflags(write=False)


@dataclass(frozen=True)
class Chunk:
    """B training samples, canonical units (the frame of each sample's coupler curve).

    ctrl: (B, 64, 2) float32, B-spline control points of the canonical curve
    closed: (B,) bool, the crank turns a full revolution
    tokens: (B, 19) int64, the DSL token sequence, PAD-padded (`engine.model.tokens`)
    type_idx: (B,) int64, index of the mechanism type in engine.TYPES
    joints: (B, 8, 2) float32, canonical joints, NaN past the type's joint count
    n_valid: (B,) int64, number of valid curve points
    start: (B,) int64, index of the initial pose (the joints' pose) in the curve
    curve: (B, 360, 2) float32 coupler curve, NaN-padded past n_valid, or None when not asked for
    """

    ctrl: np.ndarray
    closed: np.ndarray
    tokens: np.ndarray
    type_idx: np.ndarray
    joints: np.ndarray
    n_valid: np.ndarray
    start: np.ndarray
    curve: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.closed.shape[0])


@dataclass(frozen=True)
class Stats:
    """Counts of one or more `sample_chunk` calls.

    candidates: int, candidates sampled
    rejected: dict str -> int, rejections by reason (keys: REASONS)
    valid: int, valid samples before balancing
    kept: int, samples kept
    closed: int, closed samples kept
    per_type: (24,) int64, samples kept per type (engine.TYPES order)
    candidates_per_type: (24,) int64, candidates sampled per type
    """

    candidates: int = 0
    rejected: dict = field(default_factory=lambda: dict.fromkeys(REASONS, 0))
    valid: int = 0
    kept: int = 0
    closed: int = 0
    per_type: np.ndarray = field(default_factory=lambda: np.zeros(N_TYPES, np.int64))
    candidates_per_type: np.ndarray = field(default_factory=lambda: np.zeros(N_TYPES, np.int64))

    def __add__(self, other: Stats) -> Stats:
        return Stats(self.candidates + other.candidates,
                     {k: self.rejected[k] + other.rejected[k] for k in REASONS},
                     self.valid + other.valid, self.kept + other.kept, self.closed + other.closed,
                     self.per_type + other.per_type,
                     self.candidates_per_type + other.candidates_per_type)

    @property
    def acceptance(self) -> float:
        """Valid samples per candidate."""
        return self.valid / max(self.candidates, 1)

    @property
    def closed_fraction(self) -> float:
        return self.closed / max(self.kept, 1)


def _least(quota: int) -> int:
    """The fewest samples of each kind (closed, open) among quota: floor(CLOSED_MIN quota)."""
    return math.floor(CLOSED_MIN * quota + 1e-9)


def _split(quota: int, n_closed: int, n_open: int) -> int | None:
    """Closed samples to keep of quota (each kind at least _least(quota), otherwise the
    natural proportion), or None while n_closed, n_open cannot give that."""
    lo = _least(quota)
    if n_closed < lo or n_open < lo or n_closed + n_open < quota:
        return None
    natural = round(quota * n_closed / (n_closed + n_open)) if quota else 0
    return int(min(max(natural, lo, quota - n_open), quota - lo, n_closed))


def _generate_type(rng, t: int, quota: int, stats: dict, want_curve: bool, fused: bool = True):
    """quota valid samples of type t with the closed window; arrays as simulate_candidates'.

    Rounds of candidates sized from the expected acceptance of each kind (ACCEPTANCE as a
    prior worth PRIOR_WEIGHT candidates, updated by this call's counts), so that little
    beyond the quota is simulated; what is left over counts as ``balance``."""
    pools = {True: [], False: []}
    have = {True: 0, False: 0}
    cands = 0
    prior = dict(zip((True, False), ACCEPTANCE[TYPES[t]]))
    lo = _least(quota)
    while (k := _split(quota, have[True], have[False])) is None:
        acc = {kind: (have[kind] + PRIOR_WEIGHT * prior[kind]) / (cands + PRIOR_WEIGHT)
               for kind in (True, False)}
        need = max((lo - have[True]) / acc[True], (lo - have[False]) / acc[False],
                   (quota - have[True] - have[False]) / (acc[True] + acc[False]))
        m = int(min(MAX_BATCH, math.ceil(need * (1.0 if cands == 0 else 1.1)) + 4))
        got = simulate_candidates(rng, t, m, stats["rejected"], want_curve, fused=fused)
        cands += m
        for kind in (True, False):
            sel = got["closed"] == kind
            pools[kind].append({key: v[sel] for key, v in got.items()})
            have[kind] += int(sel.sum())
    stats["candidates"] += cands
    stats["candidates_per_type"][t] += cands
    stats["valid"] += have[True] + have[False]
    stats["rejected"]["balance"] += have[True] + have[False] - quota
    take = {True: k, False: quota - k}
    parts = []
    for kind in (True, False):
        joined = {key: np.concatenate([p[key] for p in pools[kind]]) for key in pools[kind][0]}
        parts.append({key: v[:take[kind]] for key, v in joined.items()})
    return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}


def generate_quota(rng: np.random.Generator, quotas: np.ndarray, want_curve: bool, fused: bool = True):
    """Samples of every type by quota (24,), shuffled. -> (arrays dict float64, Stats).
    fused: simulate on the fused kernels (False: the generic one; the same samples)."""
    stats = {"candidates": 0, "valid": 0, "rejected": dict.fromkeys(REASONS, 0),
             "candidates_per_type": np.zeros(N_TYPES, np.int64)}
    empty = {"joints": np.zeros((0, MAX_JOINTS, 2)), "ctrl": np.zeros((0, K_CTRL, 2)),
             "closed": np.zeros(0, bool), "n_valid": np.zeros(0, np.int64),
             "start": np.zeros(0, np.int64)}
    if want_curve:
        empty["curve"] = np.zeros((0, STEPS, 2))
    parts, types = [empty], [np.zeros(0, np.int64)]
    for t in range(N_TYPES):
        if quotas[t]:
            parts.append(_generate_type(rng, t, int(quotas[t]), stats, want_curve, fused))
            types.append(np.full(int(quotas[t]), t, np.int64))
    keys = parts[0].keys()
    data = {key: np.concatenate([p[key] for p in parts]) for key in keys}
    data["type_idx"] = np.concatenate(types)
    perm = rng.permutation(len(data["type_idx"]))
    data = {key: v[perm] for key, v in data.items()}
    data["tokens"] = encode_batch(data["type_idx"], data["joints"])
    kept = len(perm)
    st = Stats(stats["candidates"], stats["rejected"], stats["valid"], kept,
               int(data["closed"].sum()), np.bincount(data["type_idx"], minlength=N_TYPES),
               stats["candidates_per_type"])
    return data, st


def _chunk(data: dict, want_curve: bool) -> Chunk:
    return Chunk(ctrl=data["ctrl"].astype(np.float32), closed=data["closed"],
                 tokens=data["tokens"], type_idx=data["type_idx"],
                 joints=data["joints"].astype(np.float32), n_valid=data["n_valid"],
                 start=data["start"],
                 curve=data["curve"].astype(np.float32) if want_curve else None)


def sample_chunk(rng: np.random.Generator, n: int, *, curves: bool = False,
                 fused: bool = True) -> tuple[Chunk, Stats]:
    """n valid training samples (types by a multinomial draw of TYPE_WEIGHTS), shuffled, and
    the counts of what was sampled and rejected. curves=True also returns the curves.
    fused=False simulates on the generic kernel: the same samples, slower, but one
    compilation for all 24 types instead of 24 (a first run on a fresh numba cache)."""
    quotas = rng.multinomial(int(n), TYPE_WEIGHTS)
    data, st = generate_quota(rng, quotas, curves, fused)
    return _chunk(data, curves), st


def chunk_rng(seed: int, index: int, key: int = TRAIN_KEY) -> np.random.Generator:
    """The generator of training chunk `index` of `seed` (key VALSET_KEY: the validation set's)."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(key, int(index))))


def _chunk_job(seed: int, index: int, chunk: int, curves: bool) -> Chunk:
    """Chunk `index` of `seed` (a worker process's task in `stream`)."""
    return sample_chunk(chunk_rng(seed, index), chunk, curves=curves)[0]


def _one_numba_thread() -> None:
    import numba

    numba.set_num_threads(1)


def stream(seed: int, chunk: int = 4096, *, start: int = 0, curves: bool = False,
           workers: int = 0) -> Iterator[Chunk]:
    """Endless reproducible training chunks of `chunk` samples: chunk i (from `start`, so a
    worker can resume or take every k-th) is sample_chunk(chunk_rng(seed, i), chunk). Only
    one chunk is in memory at a time (with workers, at most 2 x workers more, in flight).

    workers > 1: that many single-threaded processes make the chunks, in order; the chunks
    are the same as in-process ones (each depends only on seed and its index). The numba
    kernels parallelize each simulator call, but the numpy work between the calls is serial,
    so whole chunks in processes use the cores better (bench/bench_dataset.py)."""
    i = int(start)
    if workers <= 1:
        while True:
            yield _chunk_job(seed, i, chunk, curves)
            i += 1
    import multiprocessing
    from collections import deque
    from concurrent.futures import ProcessPoolExecutor

    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_one_numba_thread) as pool:
        pending = deque(pool.submit(_chunk_job, seed, i + k, chunk, curves)
                        for k in range(2 * workers))
        i += 2 * workers
        try:
            while True:
                done = pending.popleft().result()
                pending.append(pool.submit(_chunk_job, seed, i, chunk, curves))
                i += 1
                yield done
        finally:
            for fut in pending:
                fut.cancel()
