"""Path fidelity from alignment and refinement, and what they cost, on real pools.

Run: NUMBA_NUM_THREADS=1 .venv/bin/python bench/bench_fidelity.py [N_VAL]   (about 1-2 min)

Pools: engine.synthesize(curve, strategy='combined', generator='model', dtw_mode='plain',
preset='curve') on the bundled sample curve (seed 0) and the first N_VAL (default 20)
validation curves (engine.evaluation.samples.target_of, seed i as in the study). For each pool the curve
pick (lowest DTW) is reported raw, after engine.synthesis.alignment.align_batch (without and with the
mirror images) and after engine.synthesis.fidelity.refine_pool(pool, 3) of the default (aligned)
pool (curve preset),
with medians over the curves. Timings, one core, default arguments: align_batch of the pool
(median of REPEATS) beside the peer engine.dtw_batch of the same pool (one DTW per candidate,
what scoring costs), and refine_pool(pool, 3) beside the peer the pipeline had before
(bench/peer_nelder_mead.py: Nelder-Mead on the selected candidate, 200 evaluations), with that
peer's DTW.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from peer_nelder_mead import nelder_mead_refine  # noqa: E402  (the peer)

import engine  # noqa: E402
from engine.evaluation.samples import load_valset, target_of  # noqa: E402
from engine.synthesis.alignment import align_batch  # noqa: E402
from engine.synthesis.fidelity import refine_pool  # noqa: E402

REPEATS = 5
SAMPLE = Path(__file__).resolve().parents[1] / "sample_curves" / "fourbar_crank_rocker.csv"


def median_time(call, repeats=REPEATS):
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = call()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), out


def measure(name, curve, seed):
    pool = engine.synthesize(curve, strategy="combined", generator="model", dtw_mode="plain",
                             preset="curve", seed=seed, align=False)
    c = pool.candidates
    args = ([x.mech_type for x in c], [x.joints for x in c], [x.trajectory for x in c],
            [x.closed for x in c], pool.target)
    t_peer, _ = median_time(lambda: engine.dtw_batch(pool.target, list(args[2])))
    t_align, al = median_time(lambda: align_batch(*args, invariant=False))
    t_mirror, alm = median_time(lambda: align_batch(*args, invariant=False, mirror=True), 3)
    d = np.array([a.dtw for a in al])
    aligned_pool = engine.synthesize(curve, strategy="combined", generator="model", dtw_mode="plain",
                                     preset="curve", seed=seed)  # the default: aligned
    t0 = time.perf_counter()
    refined_pool = refine_pool(aligned_pool, 3)
    t_refine = time.perf_counter() - t0
    refined = [x for x in refined_pool.candidates if x.strategy == "refined"]
    t0 = time.perf_counter()
    peer = nelder_mead_refine(pool)
    t_peer_refine = time.perf_counter() - t0
    row = {"name": name, "n": len(c), "raw": float(pool.dtw.min()), "aligned": float(d.min()),
           "mirror": float(min(a.dtw for a in alm)), "n_mirrored": sum(a.mirrored for a in alm),
           "refined": float(min([d.min()] + [r.dtw for r in refined])),
           "t_align": t_align, "t_mirror": t_mirror, "t_dtw_batch": t_peer, "t_refine": t_refine,
           "evals": len(refined), "nm_dtw": peer["after"]["dtw"],
           "t_nm": t_peer_refine}
    if name == "sample":  # closed target: the invariant mode's cost too
        row["t_align_inv"], _ = median_time(lambda: align_batch(*args, invariant=True), 3)
    return row


def main(n_val: int = 20):
    print(f"numba threads {os.environ['NUMBA_NUM_THREADS']}, load average "
          f"{' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    vs = load_valset()
    curves = [("sample", engine.load_curve(SAMPLE), 0)]
    curves += [(f"val{i}", target_of(vs, i), i) for i in range(n_val)]
    measure("warm-up", curves[0][1], 0)  # compile / load the numba caches
    rows = []
    head = (f"{'curve':8} {'N':>4} {'raw':>6} {'align':>6} {'mirror':>6} {'#mir':>4} {'refine':>6}"
            f" | {'align_s':>7} {'+mir_s':>7} {'dtwb_s':>7} | {'top3_s':>6} {'kept':>5}"
            f" | {'NM dtw':>6} {'NM_s':>5}")
    print(head)
    for name, curve, seed in curves:
        r = measure(name, curve, seed)
        rows.append(r)
        print(f"{r['name']:8} {r['n']:4d} {r['raw']:6.3f} {r['aligned']:6.3f} {r['mirror']:6.3f}"
              f" {r['n_mirrored']:4d} {r['refined']:6.3f} | {r['t_align']:7.3f} {r['t_mirror']:7.3f}"
              f" {r['t_dtw_batch']:7.3f} | {r['t_refine']:6.2f} {r['evals']:5d}"
              f" | {r['nm_dtw']:6.3f} {r['t_nm']:5.2f}", flush=True)
    val = [r for r in rows if r["name"] != "sample"]
    med = {k: float(np.median([r[k] for r in val])) for k in
           ("raw", "aligned", "mirror", "refined", "t_align", "t_mirror", "t_dtw_batch",
            "t_refine", "nm_dtw", "t_nm")}
    print(f"validation median over {len(val)} curves: curve pick DTW raw {med['raw']:.3f}, "
          f"aligned {med['aligned']:.3f}, aligned+mirror {med['mirror']:.3f}, "
          f"aligned+refined top-3 {med['refined']:.3f} (peer: pipeline Nelder-Mead of the raw pick "
          f"{med['nm_dtw']:.3f})")
    print(f"  time: align_batch {med['t_align']:.3f} s, with mirror {med['t_mirror']:.3f} s "
          f"(peer dtw_batch {med['t_dtw_batch']:.3f} s); refine_top(k=3) {med['t_refine']:.2f} s "
          f"(peer Nelder-Mead of one {med['t_nm']:.2f} s)")
    s = rows[0]
    print(f"sample curve: raw {s['raw']:.3f} -> aligned {s['aligned']:.3f} (mirror {s['mirror']:.3f})"
          f" -> refined {s['refined']:.3f}; its own mechanism's DTW "
          f"{engine.dtw(s_target(), s_own()):.3f}; invariant align_batch {s['t_align_inv']:.3f} s")


def s_target():
    return engine.target_points(engine.load_curve(SAMPLE), 200)


def s_own():
    joints = np.array([[0, 0], [0.3, 0], [1, 0], [0.8, 0.9], [0.5, 1.2]], float)
    return engine.simulate("RRRR", joints).coupler


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 20)
