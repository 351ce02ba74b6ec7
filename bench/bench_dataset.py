"""Training-data throughput: valid mechanisms per second of engine.model.dataset, end to end
(sample, screen, simulate, reject, canonicalize, fit, tokenize), on 1 and 2 numba threads,
and in 2 single-threaded processes (`dataset.stream(workers=2)`, whole chunks per process).

Prints, per thread count, the best of --repeat chunks (wall clock, and per CPU second, which
is steadier on a shared machine); then 1 process and 2 processes on the same run of chunks
(wall clock; the 2-process pool's start-up and the chunks it makes meanwhile are not
timed); then the acceptance, rejection reasons, closed fraction,
per-type counts and the CPU time per kept sample of each type (one thread).

numba's OpenMP layer busy-waits between parallel regions, which here costs the serial numpy
work between simulator calls about a third of its speed; this script uses the workqueue
layer unless NUMBA_THREADING_LAYER says otherwise (a trainer should do the same).

Run: python bench/bench_dataset.py [--chunk 4096] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("NUMBA_THREADING_LAYER", "workqueue")

import numba
import numpy as np

from engine.kinematics.topologies import TYPES
from engine.model import dataset


def _run(threads: int, chunk: int, repeat: int, seed: int):
    numba.set_num_threads(threads)
    best_wall, best_cpu, total = np.inf, np.inf, dataset.Stats()
    for i in range(repeat):
        rng = dataset.chunk_rng(seed, i)
        c0, t0 = time.process_time(), time.perf_counter()
        _, stats = dataset.sample_chunk(rng, chunk)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        best_wall, best_cpu = min(best_wall, wall), min(best_cpu, cpu)
        total = total + stats
    return chunk / best_wall, chunk / best_cpu, total


def _per_type(quota: int, seed: int) -> list[tuple[str, float, int, int]]:
    """(type, CPU us per kept sample, candidates, valid) for `quota` samples of each type."""
    numba.set_num_threads(1)
    rng = dataset.chunk_rng(seed, 10_000)
    rows = []
    for t, name in enumerate(TYPES):
        quotas = np.zeros(len(TYPES), np.int64)
        quotas[t] = quota
        c0 = time.process_time()
        _, st = dataset.generate_quota(rng, quotas, False)
        rows.append((name, (time.process_time() - c0) / quota * 1e6, st.candidates, st.valid))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description="engine.model.dataset throughput")
    parser.add_argument("--chunk", type=int, default=4096)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--per-type", type=int, default=200, help="samples per type (0: skip)")
    args = parser.parse_args()

    dataset.sample_chunk(np.random.default_rng(0), 64)  # compile / load the numba cache
    print(f"numba threading layer: {numba.threading_layer()}, chunk {args.chunk}, "
          f"best of {args.repeat}")
    total = dataset.Stats()
    for threads in (1, 2):
        wall, cpu, stats = _run(threads, args.chunk, args.repeat, args.seed)
        total = total + stats
        print(f"{threads} thread(s): {wall:9,.0f} valid/s wall   {cpu * threads:9,.0f} valid/s "
              f"per {threads} CPU-s (x threads)")
    # whole chunks in 2 processes, against 1 process on the same chunks: the pool's start-up
    # and the chunks it makes ahead meanwhile (2 per worker, and the first) are not timed
    n_chunks, workers, start = max(12, 4 * args.repeat), 2, 100
    ahead = 2 * workers + 1
    numba.set_num_threads(1)
    src = dataset.stream(args.seed, args.chunk, start=start + ahead)
    t0 = time.perf_counter()
    for _ in range(n_chunks):
        next(src)
    print(f"1 process:   {n_chunks * args.chunk / (time.perf_counter() - t0):9,.0f} valid/s wall "
          f"(1 thread, the same {n_chunks} chunks as below)")
    src = dataset.stream(args.seed, args.chunk, start=start, workers=workers)
    t0 = time.perf_counter()
    for _ in range(ahead):
        next(src)
    startup = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(n_chunks):
        next(src)
    wall = time.perf_counter() - t0
    src.close()
    print(f"{workers} processes: {n_chunks * args.chunk / wall:9,.0f} valid/s wall "
          f"(dataset.stream(workers={workers}): {n_chunks} chunks after the first {ahead}, "
          f"which took {startup:.1f} s with the start-up)")
    print(f"\ncandidates {total.candidates:,}, valid {total.valid:,} "
          f"(acceptance {total.acceptance:.3f}), kept {total.kept:,}, "
          f"closed fraction {total.closed_fraction:.3f}")
    print("rejections (fraction of candidates):")
    for reason in dataset.REASONS:
        n = total.rejected[reason]
        print(f"  {reason:14s} {n:9,d}  {n / max(total.candidates, 1):.3f}")
    print("\nper type: kept, share, candidates per kept")
    for t, name in enumerate(TYPES):
        kept, cand = total.per_type[t], total.candidates_per_type[t]
        print(f"  {name:11s} {kept:7d}  {kept / max(total.kept, 1):.3f}  {cand / max(kept, 1):5.2f}")
    if args.per_type:
        print(f"\nCPU time per kept sample by type, 1 thread, {args.per_type} samples each:")
        rows = _per_type(args.per_type, args.seed)
        for name, us, cand, valid in rows:
            newton = "  (Newton block)" if name in dataset.NEWTON_TYPES else ""
            print(f"  {name:11s} {us:8.0f} us   acceptance {valid / max(cand, 1):.2f}{newton}")
        w = dataset.TYPE_WEIGHTS
        mix = sum(wi * r[1] for wi, r in zip(w, rows))
        newton_share = sum(wi * r[1] for wi, r in zip(w, rows) if r[0] in dataset.NEWTON_TYPES)
        print(f"  weighted mean {mix:.0f} us per sample (Newton types {newton_share / mix:.0%} "
              f"of it): {2e6 / mix:,.0f} valid/s on 2 fully used cores")


if __name__ == "__main__":
    main()
