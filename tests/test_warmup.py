"""engine.synthesis.warmup and the thread-chunked kernel runs (engine.runtime.run_chunks)."""

from __future__ import annotations

from pathlib import Path

import numba
import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from numba.core.registry import CPUDispatcher

from engine.metrics.dtw import dtw, dtw_align, dtw_align_batch, dtw_batch
from engine.runtime import chunk_bounds, run_chunks
from engine.synthesis import warmup
from engine.synthesis.pipeline import synthesize
from engine.synthesis.warmup import DTW_READY, PHASES, WarmUp, warm_up

SAMPLE = Path(__file__).resolve().parents[1] / "sample_curves" / "fourbar_crank_rocker.csv"


@given(st.integers(0, 500), st.integers(1, 64))
def test_chunk_bounds_cover_the_range_in_order(n, parts):
    chunks = chunk_bounds(n, parts)
    assert len(chunks) <= parts
    assert [i for lo, hi in chunks for i in range(lo, hi)] == list(range(n))
    sizes = [hi - lo for lo, hi in chunks]
    assert all(s > 0 for s in sizes) and (not sizes or max(sizes) - min(sizes) <= 1)


def test_run_chunks_calls_every_row_once():
    hits = np.zeros(103, np.int64)

    def work(lo, hi):
        hits[lo:hi] += 1

    run_chunks(work, 103, min_chunk=1)
    assert (hits == 1).all()


def _curves(seed: int, count: int):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        m = int(rng.integers(20, 60))
        a = np.linspace(0, 2 * np.pi, m, endpoint=False) + rng.uniform(0, 6)
        r = 1 + 0.3 * rng.standard_normal(m)
        out.append(np.stack([r * np.cos(a), r * np.sin(a)], axis=1) + rng.normal(0, 0.1, 2))
    return out


def test_threaded_batches_equal_one_thread_and_one_by_one():
    target, cands = _curves(0, 1)[0], _curves(1, 37)
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = [dtw_batch(target, cands, invariant=inv, closed=True) for inv in (False, True)]
        one_align = dtw_align_batch(target, cands, closed=True)
    finally:
        numba.set_num_threads(threads)
    for inv, ref in zip((False, True), one):
        np.testing.assert_array_equal(dtw_batch(target, cands, invariant=inv, closed=True), ref)
        np.testing.assert_array_equal(ref, [dtw(target, c, invariant=inv, closed=True) for c in cands])
    got = dtw_align_batch(target, cands, closed=True)
    for a, b in zip(got, one_align):
        np.testing.assert_array_equal(a, b)
    single = [dtw_align(target, c, closed=True) for c in cands]
    np.testing.assert_array_equal(got[1], [s.shift for s in single])


def _overloads() -> dict[str, set]:
    import gc

    return {f"{d.py_func.__module__}.{d.py_func.__qualname__}": set(d.overloads)
            for d in gc.get_objects() if isinstance(d, CPUDispatcher)
            and d.py_func.__module__.startswith("engine.")}


def test_warm_up_compiles_every_signature_a_pool_uses():
    """After warm_up, a pool on the sample curve (closed: invariant DTW) and one on an open
    curve compile no engine kernel signature that warm_up did not."""
    from tiny import StandInGenerator

    said = []
    seconds = warm_up(said.append)
    assert said == list(PHASES.values()) == list(seconds)
    before = _overloads()
    synthesize(SAMPLE, generator=StandInGenerator(), refine=2)
    synthesize(np.stack([np.linspace(0, 3, 50), np.sin(np.linspace(0, 3, 50))], axis=1),
               generator=StandInGenerator(), strategy="affine")
    after = _overloads()
    new = {name: sigs - before.get(name, set()) for name, sigs in after.items()}
    assert not {name: sigs for name, sigs in new.items() if sigs}


def test_warm_up_stages_report_their_phases_in_order():
    """WarmUp.pool: the simulator and DTW; WarmUp.fidelity: the alignment and the refinement;
    progress hears each phase once, in order, and nothing of the other stage."""
    said = []
    stages = WarmUp(said.append, processes=1)
    assert stages.helper is None
    first = stages.pool()
    assert said == list(first) == [PHASES["simulating"], PHASES["scoring"]]
    second = stages.fidelity()
    assert said[2:] == list(second) == [PHASES["aligning"], PHASES["refining"]]
    assert all(v >= 0.0 for v in {**first, **second}.values())
    stages.close()  # nothing to stop: harmless


def test_warm_up_helper_reports_dtw_then_close_stops_it(monkeypatch):
    """On a cold cache the second process prints DTW_READY once DTW is compiled (what
    WarmUp.pool waits for) and goes on; close() stops it."""
    monkeypatch.setattr(warmup, "_cold", lambda dispatcher: True)
    stages = WarmUp(processes=2)
    helper = stages.helper
    assert helper is not None
    assert helper.stdout.readline().strip() == DTW_READY
    stages.close()
    assert stages.helper is None and helper.poll() is not None


def test_numba_cache_is_keyed_by_the_engine_sources(tmp_path):
    """`import engine` with NUMBA_CACHE_DIR unset points numba at
    $SMOOTHSYNTH_CACHE/numba/<digest of the engine's sources>, and the kernels cache there;
    a NUMBA_CACHE_DIR the user set is left alone."""
    import os
    import subprocess
    import sys

    from engine.runtime import source_digest

    code = ("import os, engine\nfrom engine.metrics.dtw_kernels import dtw_sq\n"
            "print(os.environ['NUMBA_CACHE_DIR']); print(dtw_sq._cache._cache_path)")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    for user_dir in (None, str(tmp_path / "mine")):
        run_env = {**env, "SMOOTHSYNTH_CACHE": str(tmp_path)}
        if user_dir is not None:
            run_env["NUMBA_CACHE_DIR"] = user_dir
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=run_env,
                             cwd=Path(__file__).resolve().parents[1], check=True).stdout.split()
        want = user_dir or str(tmp_path / "numba" / source_digest())
        assert out[0] == want and out[1].startswith(want)


def test_source_digest_changes_with_any_source(tmp_path):
    (tmp_path / "a.py").write_text("X = 1\n")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "b.py").write_text("Y = 2\n")
    from engine.runtime import source_digest

    first = source_digest(tmp_path)
    assert source_digest(tmp_path) == first and len(first) == 16
    (tmp_path / "sub" / "b.py").write_text("Y = 3\n")
    assert source_digest(tmp_path) != first
