"""A second, model-agnostic mechanism generator: nearest neighbours in a simulated database.

`RetrievalGenerator.decode` has the contract of `engine.model.generator.Generator.decode`
(canonical control points in; tokens, type indices and canonical joints out), so
`engine.synthesize(..., generator="retrieval")` runs the same grids, simulation, scoring and
selection on it: the selection framework does not depend on the learned model.

The database (`load_retrieval`): DEFAULT_N = 200,000 simulated mechanisms of the training
distribution (`engine.model.dataset.sample_chunk`), chunk i of CHUNK samples drawn from
``SeedSequence(SEED, spawn_key=(KEY, i))`` (training uses spawn keys (0, i), the validation
set (1, i)), so the database of a given N is a pure function of N; entries sorted by (closed,
type) (stable), each closed flag and each (closed, type) one contiguous slice. Built on first
use, cached as ``<cache dir>/retrieval-v<VERSION>-<N>.npz`` (the argument, else
``$SMOOTHSYNTH_CACHE``, else ``~/.cache/smoothsynth``; written to a temporary file and
renamed): ctrl (N, 64, 2) float16, closed bool, type_idx int8, tokens (N, 19) uint16, joints
(N, 8, 2) float32 (exact, canonical, NaN past the joint count) and a JSON record (version,
seed, key, n, chunk, CRC-32 of every array); a file that fails to load or validate is rebuilt.
The default database is a 72 MB file (build and load times: `bench/bench_pipeline.py`).

Query features: the 64 canonical control points flattened (128 values), only among entries
with the query's closed flag, compared up to a turn within +-SECTOR_DEG (22.5 degrees, half
the affine grid's 45-degree step, so its eight rotated queries tile every orientation):
`engine.synthesis.nearest.nearest_turned` (closed form, float32 distances of the rows a bound
leaves, re-ranked in float64; an entry's own control points are at distance 0). decode
returns the joints turned to match (tokens re-encoded from them). Like the model's, the
features are those of the canonical frame (centroid and rms radius normalized, not start
point or direction). With `either_direction` (passed when the DTW is invariant, so a path run
backwards scores as well) an open query is also compared run backwards (control points
reversed: exactly those of the reversed curve's clamped fit), each entry at the nearer;
closed queries keep their direction (measured: README). With `start_shifts` S (per curve) a
closed query is also compared at S evenly spaced start points (its periodic control points
rolled by multiples of 64 / S: exactly the fit of the curve started there), each entry at
the nearest: the entry's path then starts elsewhere on the curve, which the invariant DTW
does not count (`engine.synthesis.nearest.nearest_any_start`: exact, pruned by a bound; only
among closed entries: a type without them falls back to its open ones, matched as they are).

Rows (`decode`, `neighbours`) are curve-major, as for the model (curve c owns n[c]
consecutive rows), taken in order, each an entry no earlier row of its curve took (entries
repeat only when the slice runs out), from a window of the nearest not-yet-taken entries:

- a free row (no crank prefix): temperature 0 takes the nearest, so row r of a curve is its
  r-th nearest neighbour; temperature T > 0 samples among the top_k (None or 0: 8) nearest
  with weights exp(-d / (T d_min)) (d the feature distance, d_min the window's smallest, so
  the weights are scale-free: T = 1 gives an entry twice as far as the nearest e^-1 of its
  weight), from ``numpy.random.default_rng(seed)`` (seed None: not reproducible).
- type_prefix (an index, or (R,) per row, -1 free): the row's slice is that type's entries
  of the curve's closed flag (entries of the other closed flag if there are none; ValueError
  when the database holds no entry of the type).
- crank_prefix (bins (2,), or (R, 2) per row, -1 free per coordinate; `crank_bins`): the
  window is the CRANK_POOL = 64 nearest not-yet-taken entries, and the row takes the one
  whose crank vector (joint 1 - joint 0, canonical, exact, of the entry turned to match) is
  nearest the prefix's bin centres (over the given coordinates; ties: the nearer curve);
  T > 0 samples among the top_k of the window by crank distance e, weights
  exp(-e / (T e_min)). The returned tokens keep the entry's own crank bins: the prefix is soft
  here (a preference among close curves), as the paper describes prefix conditioning, where
  the model decodes it literally.

decode returns tokens (R, 19) int64, type_idx (R,) int64 and the exact joints (R, 8, 2)
float64 of the turned entries (tokens: their quantization), NaN past each type's joints.
No torch or rich here; `progress(done, total)` reports the build.
"""

from __future__ import annotations

import json
import os
import time
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np

from engine.atomic import atomic_open
from engine.model import tokens
from engine.runtime import cache_root
from engine.synthesis.nearest import coefficients, magnitudes, shortlists_by_slice
from engine.synthesis.turning import check_shifts, query_forms, turn_points

__all__ = ["CHUNK", "CRANK_POOL", "DEFAULT_N", "DEFAULT_TOP_K", "KEY", "SEED", "VERSION",
           "RetrievalGenerator", "build_database", "cache_path", "get_retrieval", "load_retrieval", "loaded"]

VERSION = 2  # raised whenever the entries change (simulator, sampler): stale caches rebuild
SEED = 20260404  # the database's seed (training runs default to seed 0, the valset 20260101)
KEY = 2  # spawn-key space of the database's chunks (training 0, validation 1)
DEFAULT_N = 200_000
CHUNK = 4096
DEFAULT_TOP_K = 8
CRANK_POOL = 64
_MIN_SCALE = 1e-12

# name -> (dtype, shape past N) of the stored arrays
_ARRAYS = {"ctrl": (np.float16, (64, 2)), "closed": (np.bool_, ()), "type_idx": (np.int8, ()),
           "tokens": (np.uint16, (tokens.SEQ_LEN,)), "joints": (np.float32, (tokens.MAX_JOINTS, 2))}

Progress = Callable[[int, int], None]


# ---- the database --------------------------------------------------------------------------

def build_database(n: int = DEFAULT_N, *, progress: Progress | None = None,
                   chunk: int = CHUNK) -> dict[str, np.ndarray]:
    """The database's arrays (module doc), deterministic in n; progress(done, n) per chunk.

    Simulated on the generic kernel (bit for bit the fused kernels' motions): a build runs
    once per machine, and compiling the 24 fused kernels takes longer than they save."""
    from engine.model.dataset import chunk_rng, sample_chunk

    n = _check_n(n)
    parts, done, i = [], 0, 0
    if progress is not None:
        progress(0, n)
    while done < n:
        m = min(int(chunk), n - done)
        c, _ = sample_chunk(chunk_rng(SEED, i, key=KEY), m, fused=False)  # one kernel to compile
        parts.append(c)
        done += m
        i += 1
        if progress is not None:
            progress(done, n)

    def cat(name):
        return np.concatenate([getattr(p, name) for p in parts]) if parts else None

    closed, type_idx = cat("closed"), cat("type_idx")
    order = np.argsort(np.where(closed, 0, tokens.N_TYPES) + type_idx, kind="stable")
    out = {"ctrl": cat("ctrl")[order], "closed": closed[order], "type_idx": type_idx[order],
           "tokens": cat("tokens")[order], "joints": cat("joints")[order]}
    return {k: np.ascontiguousarray(v, dtype=_ARRAYS[k][0]) for k, v in out.items()}


def _check_n(n) -> int:
    if int(n) != n or n < 1:
        raise ValueError(f"database size must be a positive integer, got {n!r}")
    return int(n)


def cache_path(n: int = DEFAULT_N, cache_dir: str | os.PathLike | None = None) -> Path:
    """Where the database of n entries is cached (module doc)."""
    folder = cache_root() if cache_dir is None else Path(cache_dir).expanduser()
    return folder / f"retrieval-v{VERSION}-{_check_n(n)}.npz"


def _crc(arrays: dict[str, np.ndarray]) -> dict[str, int]:
    return {k: zlib.crc32(np.ascontiguousarray(arrays[k]).data) for k in _ARRAYS}


def _record(n: int, arrays: dict[str, np.ndarray]) -> dict:
    return {"kind": "retrieval", "version": VERSION, "seed": SEED, "key": KEY, "n": n,
            "chunk": CHUNK, "crc32": _crc(arrays)}


def _save(path: Path, arrays: dict[str, np.ndarray], record: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path, "wb") as fh:
        np.savez(fh, record=np.array(json.dumps(record)), **arrays)


def _load(path: Path, n: int) -> tuple[dict[str, np.ndarray], dict]:
    """The cached arrays and record; ValueError (or an I/O or zip error) when invalid."""
    with np.load(path, allow_pickle=False) as f:
        record = json.loads(str(f["record"][()]))
        arrays = {k: f[k] for k in _ARRAYS}
    want = {"kind": "retrieval", "version": VERSION, "seed": SEED, "key": KEY, "n": n,
            "chunk": CHUNK}
    if {k: record.get(k) for k in want} != want:
        raise ValueError(f"record {record!r} is not {want!r}")
    for k, (dtype, shape) in _ARRAYS.items():
        if arrays[k].dtype != dtype or arrays[k].shape != (n, *shape):
            raise ValueError(f"{k}: {arrays[k].dtype} {arrays[k].shape}")
    if record.get("crc32") != _crc(arrays):
        raise ValueError("checksum mismatch")
    if np.any(arrays["type_idx"] < 0) or np.any(arrays["type_idx"] >= tokens.N_TYPES):
        raise ValueError("type index out of range")
    return arrays, record


def load_retrieval(n: int | None = None, cache_dir: str | os.PathLike | None = None,
                   progress: Progress | None = None) -> RetrievalGenerator:
    """The retrieval generator over the database of n (default DEFAULT_N) entries: loaded from
    the cache (`cache_path`), or built (progress(done, n) per chunk) and cached when the file
    is missing or invalid. `record["built"]` says which, `record["seconds"]` how long it took
    (and `record["cache_error"]` why the file could not be written, if so)."""
    n = _check_n(DEFAULT_N if n is None else n)
    path = cache_path(n, cache_dir)
    t0 = time.perf_counter()
    try:
        arrays, record = _load(path, n)
        built = False
    except Exception:  # noqa: BLE001 - missing, corrupt or stale: rebuilt
        arrays = None
    if arrays is None:
        arrays = build_database(n, progress=progress)
        record = _record(n, arrays)
        built = True
        try:
            _save(path, arrays, record)
        except OSError as exc:  # an unwritable cache costs the next process a rebuild only
            record = {**record, "cache_error": f"{type(exc).__name__}: {exc}"}
    record = {**record, "path": str(path), "built": built, "seconds": time.perf_counter() - t0}
    return RetrievalGenerator(arrays, record)


_LOADED: dict[tuple[int, str], RetrievalGenerator] = {}


def loaded() -> tuple[int, ...]:
    """The database sizes this process has loaded (`get_retrieval`)."""
    return tuple(n for n, _ in _LOADED)


def get_retrieval(n: int | None = None, cache_dir: str | os.PathLike | None = None,
                  progress: Progress | None = None) -> RetrievalGenerator:
    """`load_retrieval`, once per process and cache file (what `generator="retrieval"` uses);
    progress reports a build this call causes."""
    n = _check_n(DEFAULT_N if n is None else n)
    key = (n, str(cache_path(n, cache_dir).resolve()))
    gen = _LOADED.get(key)
    if gen is None:
        gen = _LOADED[key] = load_retrieval(n, cache_dir, progress)
    return gen


# ---- the generator -------------------------------------------------------------------------

class RetrievalGenerator:
    """Nearest-neighbour generator over a database of N entries (module doc); entry i is row i.

    ctrl: (N, 128) float32, query features (the canonical control points, flattened)
    closed: (N,) bool, the entry's curve is closed
    type_idx: (N,) int64, index of the mechanism type in engine.TYPES
    tokens: (N, 19) int64, the entry's DSL token sequence, PAD-padded
    joints: (N, 8, 2) float32, canonical joints, NaN past the type's joint count
    crank: (N, 2) float64, crank vectors joint 1 - joint 0, canonical units
    sqnorm: (N,) float32, squared norms of the ctrl rows
    record: dict, the database's provenance (version, seed, key, n, chunk, checksums)
    """

    name = "retrieval"

    def __init__(self, arrays: dict[str, np.ndarray], record: dict | None = None):
        self.ctrl = np.ascontiguousarray(arrays["ctrl"], np.float32).reshape(len(arrays["ctrl"]), -1)
        self.closed = np.asarray(arrays["closed"], bool)
        self.type_idx = np.asarray(arrays["type_idx"], np.int64)
        self.tokens = np.asarray(arrays["tokens"], np.int64)
        self.joints = np.asarray(arrays["joints"], np.float32)
        self.crank = (self.joints[:, 1] - self.joints[:, 0]).astype(np.float64)
        self.sqnorm = np.einsum("ij,ij->i", self.ctrl, self.ctrl)
        self.record = dict(record or {})
        key = np.where(self.closed, 0, tokens.N_TYPES) + self.type_idx
        if np.any(np.diff(key) < 0):
            raise ValueError("database entries must be sorted by (closed, type)")
        edges = np.searchsorted(key, np.arange(2 * tokens.N_TYPES + 1))
        self._slices = {}
        for c, base in ((True, 0), (False, tokens.N_TYPES)):
            self._slices[(c, -1)] = (int(edges[base]), int(edges[base + tokens.N_TYPES]))
            for t in range(tokens.N_TYPES):
                self._slices[(c, t)] = (int(edges[base + t]), int(edges[base + t + 1]))
        self.mags = magnitudes(self.ctrl[:self._slices[(True, -1)][1]])  # the closed entries' (first)
        self.coef = coefficients(self.ctrl)  # the search's bound (engine.synthesis.nearest)

    def __len__(self) -> int:
        return len(self.closed)

    def _slice(self, closed: bool, t: int) -> tuple[int, int]:
        lo, hi = self._slices[(closed, t)]
        if hi == lo and t >= 0:
            lo, hi = self._slices[(not closed, t)]
            if hi == lo:
                raise ValueError(f"the retrieval database holds no {tokens.TYPES[t]} entry")
        if hi == lo:
            raise ValueError(f"the retrieval database holds no {'closed' if closed else 'open'} entry")
        return lo, hi

    MATCHES_INVARIANT = True  # decode takes either_direction and start_shifts (module doc)

    def neighbours(self, ctrl: np.ndarray, closed, n=1, *, temperature: float = 0.0,
                   top_k: int | None = None, type_prefix=None, crank_prefix=None,
                   seed: int | None = None, either_direction: bool = False,
                   start_shifts=1) -> tuple[np.ndarray, np.ndarray]:
        """The database entries `decode` returns: (index (R,) int64, feature distance (R,)
        float64) per row; arguments as decode's (module doc), temperature 0 by default."""
        index, dist, _ = self._pick(ctrl, closed, n, temperature=temperature, top_k=top_k,
                                    type_prefix=type_prefix, crank_prefix=crank_prefix, seed=seed,
                                    either_direction=either_direction, start_shifts=start_shifts)
        return index, dist

    def _pick(self, ctrl, closed, n, *, temperature, top_k, type_prefix, crank_prefix, seed,
              either_direction=False, start_shifts=1):
        """`neighbours` and each row's turn (R,) radians (module doc)."""
        if temperature < 0:
            raise ValueError("temperature must be >= 0")
        if top_k is not None and top_k < 0:
            raise ValueError("top_k must be >= 0")
        top_k = int(top_k or DEFAULT_TOP_K)
        q, cl, counts, shifts = _curves(ctrl, closed, n, start_shifts)
        n_curves = len(q)
        n_rows = int(counts.sum())
        tp, cp = tokens.per_row_prefixes(n_rows, type_prefix, crank_prefix)
        want = np.where(cp >= 0, tokens.bin_centre(np.maximum(cp, 0)), np.nan)
        starts = np.concatenate([[0], np.cumsum(counts)])

        # one query per (curve, type prefix): its rows, slice and shortlist size
        groups, queries, keys, sizes, forms, starts_at = [], [], [], [], [], []
        for c in range(n_curves):
            rows = np.arange(starts[c], starts[c + 1])
            for t in dict.fromkeys(tp[rows].tolist()):
                g_rows = rows[tp[rows] == t]
                window = CRANK_POOL if np.any(cp[g_rows] >= 0) else top_k
                groups.append((c, g_rows))
                queries.append(q[c])
                keys.append(self._slice(bool(cl[c]), int(t)))
                sizes.append(len(g_rows) + window)
                forms.append(query_forms(q[c], bool(cl[c]), bool(either_direction), 1))
                starts_at.append(int(shifts[c]) if self.closed[keys[-1][0]] else 1)  # a closed slice only
        shortlists = shortlists_by_slice(self.ctrl, self.sqnorm, self.coef, self.mags,
                                         np.array(queries).reshape(len(queries), -1), keys, sizes, forms, starts_at)

        rng = np.random.default_rng(seed) if temperature > 0 else None
        index = np.zeros(n_rows, np.int64)
        dist = np.zeros(n_rows)
        turns = np.zeros(n_rows)
        row_group = {}
        for g, (_closed, g_rows) in enumerate(groups):
            for r in g_rows:
                row_group[int(r)] = g
        taken: dict[int, set] = {}
        for r in range(n_rows):  # row order: deterministic
            g = row_group[r]
            c = groups[g][0]
            idx, d, turn = shortlists[g]
            used = taken.setdefault(c, set())
            free = np.array([i not in used for i in idx.tolist()], bool)
            if not free.any():  # the slice ran out: entries repeat
                used.clear()
                free[:] = True
            avail = np.flatnonzero(free)
            crank_row = np.any(cp[r] >= 0)
            if crank_row:
                avail = avail[:CRANK_POOL]
                given = cp[r] >= 0
                crank = turn_points(self.crank[idx[avail]], turn[avail])  # as the turned entry has it
                e = np.sqrt(np.sum((crank[:, given] - want[r][given]) ** 2, axis=1))
                order = np.lexsort((avail, e))  # by crank distance, then curve distance
                avail, cost = avail[order], e[order]
            else:
                cost = d[avail]
            if rng is None:
                pick = avail[0]
            else:
                avail, cost = avail[:top_k], cost[:top_k]
                scale = temperature * max(float(cost[0]), _MIN_SCALE)
                logit = -(cost - cost[0]) / scale
                w = np.exp(logit)
                pick = avail[rng.choice(len(avail), p=w / w.sum())]
            used.add(int(idx[pick]))
            index[r] = idx[pick]
            dist[r] = d[pick]
            turns[r] = turn[pick]
        return index, dist, turns

    def decode(self, ctrl: np.ndarray, closed, n=1, *, temperature: float | None = None,
               top_k: int | None = None, type_prefix=None, crank_prefix=None,
               seed: int | None = None, either_direction: bool = False,
               start_shifts=1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`Generator.decode`'s contract by retrieval (module doc); temperature None: 1.0.
        either_direction: open curves are also matched run backwards; start_shifts (int, or
        (C,) per curve, each dividing 64): closed curves are also matched at that many start
        points (module doc).

        ctrl: (C, 64, 2) canonical control points; closed (C,); n per curve (int or (C,)).
        Returns tokens (R, 19) int64, type_idx (R,) int64 and the exact canonical joints
        (R, 8, 2) float64 of the entries turned to match (NaN past each type's joint count);
        the tokens quantize those joints (an untouched entry's are the stored ones).
        """
        temperature = 1.0 if temperature is None else temperature
        index, _, turns = self._pick(ctrl, closed, n, temperature=temperature, top_k=top_k,
                                     type_prefix=type_prefix, crank_prefix=crank_prefix, seed=seed,
                                     either_direction=either_direction, start_shifts=start_shifts)
        type_idx = self.type_idx[index].copy()
        joints = turn_points(self.joints[index].astype(np.float64), turns)
        toks = self.tokens[index].copy()
        moved = turns != 0.0
        if moved.any():
            toks[moved] = tokens.encode_batch(type_idx[moved], joints[moved])
        return toks, type_idx, joints


def _curves(ctrl, closed, n, start_shifts):
    """decode's per-curve inputs checked: (queries (C, 128) float64, closed (C,), rows (C,),
    start shifts (C,)); ValueError on a bad shape or count."""
    q = np.asarray(ctrl, dtype=np.float64)
    if q.ndim == 2:
        q = q[None]
    if q.ndim != 3 or q.shape[1:] != (64, 2):
        raise ValueError(f"ctrl must be (C, 64, 2), got {np.shape(ctrl)}")
    c = len(q)
    counts = np.broadcast_to(np.asarray(n, dtype=np.int64), (c,))
    if np.any(counts < 0):
        raise ValueError("n must be >= 0")
    return (q.reshape(c, -1), np.broadcast_to(np.asarray(closed, dtype=bool), (c,)), counts,
            check_shifts(start_shifts, c))
