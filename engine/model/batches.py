"""The training data as batches: a pure function of (seed, step), so a resumed run sees the very
batches an uninterrupted one would.

A chunk source `source(seed, start)` yields chunks (fields ctrl, closed, type_idx, joints;
default: `engine.model.dataset.stream`); `batches` cuts them into batches of `batch_size`, moves
each by `engine.model.frame.augment` with a generator keyed by (seed, step) and re-tokenizes it.
`Prefetcher` runs the batch iterator in a background thread.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

__all__ = ["AUG_KEY", "VAL_AUG_KEY", "Batch", "Prefetcher", "augment_encode", "batches",
           "default_source", "default_valset", "val_batch"]

AUG_KEY = 7  # augmentation generator of step k: default_rng([seed, AUG_KEY, k])
VAL_AUG_KEY = 8  # the (fixed) augmentation of the validation set


@dataclass
class Batch:
    """One training batch and where the stream stands after it."""

    ctrl: np.ndarray  # (B, 64, 2) float32
    closed: np.ndarray  # (B,) bool
    tokens: np.ndarray  # (B, 19) int64
    pos: tuple[int, int]  # stream position after this batch: (chunk index, offset)
    step: int  # this batch is used by optimizer step `step` (0-based)


def default_source(chunk: int) -> Callable[[int, int], Iterator]:
    """The training stream as a chunk source: source(seed, start chunk) -> chunks."""
    def source(seed: int, start: int):
        from engine.model import dataset
        return dataset.stream(seed, chunk, start=start)
    return source


def augment_encode(ctrl, closed, type_idx, joints, rng, max_shift):
    """(ctrl float32, closed bool, tokens) of samples moved by `augment` (None: unmoved)."""
    from engine.model.frame import augment
    from engine.model.tokens import encode_batch
    if max_shift is not None:
        ctrl, joints = augment(ctrl, joints, rng, max_shift=max_shift)
    tokens = encode_batch(type_idx, joints)
    return np.ascontiguousarray(ctrl, dtype=np.float32), np.asarray(closed, bool), tokens


def batches(source, seed: int, batch_size: int, pos: tuple[int, int], step: int,
             max_shift: float | None, reuse: int = 1) -> Iterator[Batch]:
    """Endless batches from stream position pos, the first one for optimizer step `step`.

    Each chunk is read `reuse` times (pass 0 in stream order, later passes permuted by a
    generator keyed by (seed, chunk index, pass)); pos offsets count within those passes."""
    chunk_idx, off = int(pos[0]), int(pos[1])
    it = iter(source(seed, chunk_idx))

    def load(c):
        n = len(c)
        order = [np.arange(n)] + [
            np.random.default_rng([int(seed), AUG_KEY, 1 + int(chunk_idx), p]).permutation(n)
            for p in range(1, reuse)]
        return c, np.concatenate(order)

    cur, order = load(next(it))
    while True:
        parts = []
        need = batch_size
        while need:
            avail = len(order) - off
            if avail <= 0:
                chunk_idx += 1
                off = 0
                cur, order = load(next(it))
                continue
            take = min(need, avail)
            parts.append((cur, order[off:off + take]))
            off += take
            need -= take

        def cat(name, parts=parts):
            return np.concatenate([getattr(c, name)[idx] for c, idx in parts])

        rng = np.random.default_rng([int(seed), AUG_KEY, int(step)])
        ctrl, closed, tokens = augment_encode(cat("ctrl"), cat("closed"), cat("type_idx"),
                                               cat("joints"), rng, max_shift)
        after = (chunk_idx + 1, 0) if off >= len(order) else (chunk_idx, off)
        yield Batch(ctrl, closed, tokens, after, step)
        step += 1


class Prefetcher:
    """Runs a batch iterator in a daemon thread, `depth` batches ahead."""

    _END = object()

    def __init__(self, it: Iterator, depth: int = 3, numba_threads: int | None = None):
        self._q: queue.Queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._it = it
        self._numba_threads = numba_threads
        self._t = threading.Thread(target=self._run, daemon=True, name="smoothsynth-data")
        self._t.start()

    def _run(self):
        try:
            if self._numba_threads:
                import numba
                numba.set_num_threads(min(self._numba_threads, numba.config.NUMBA_NUM_THREADS))
            for item in self._it:
                while not self._stop.is_set():
                    try:
                        self._q.put(item, timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if self._stop.is_set():
                    return
        except BaseException as exc:  # noqa: BLE001 - handed to the consumer
            self._q.put(exc)

    def __iter__(self):
        return self

    def __next__(self):
        item = self._q.get()
        if isinstance(item, BaseException):
            raise item
        return item

    def close(self):
        self._stop.set()
        while True:  # unblock a pending put
            try:
                self._q.get_nowait()
            except queue.Empty:
                break
        self._t.join(timeout=5)


def default_valset(seed: int, n: int):
    """`n` held-out samples from the dataset's validation seed space."""
    from engine.model import dataset
    return dataset.sample_chunk(dataset.chunk_rng(seed, 0, dataset.VALSET_KEY), n)[0]


def val_batch(val, seed: int, max_shift: float | None):
    """The validation set, augmented once by a fixed generator: (ctrl, closed, tokens)."""
    rng = np.random.default_rng([int(seed), VAL_AUG_KEY])
    return augment_encode(val.ctrl, val.closed, val.type_idx, val.joints, rng, max_shift)
