"""The retrieval's matching for the invariant DTW: open curves run backwards
(`either_direction`), closed ones at other start points (`start_shifts`), against a numerical
brute force; and the pipeline passing both in invariant mode only."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from retrieval_brute import brute as _brute
from retrieval_brute import query as _q

import engine
from engine.model import tokens as tk
from engine.synthesis import pipeline
from engine.synthesis import retrieval as rt


@pytest.fixture(scope="module")
def gen(retrieval_gen):
    return retrieval_gen


def _merged(lists, n):
    """The n nearest of several brute-force lists, each index at its smallest distance."""
    best = {}
    for idx, d, _ in lists:
        for k, v in zip(idx.tolist(), d.tolist()):
            best[k] = min(v, best.get(k, np.inf))
    want = sorted(best, key=lambda k: (best[k], k))[:n]
    return want, [best[k] for k in want]


def test_either_direction_also_matches_an_open_curve_run_backwards(gen):
    """With either_direction an open query is compared forwards and backwards, each entry at
    the nearer: an open entry's reversed control points find it first at distance 0 (not
    without the flag), the shortlist equals the brute force over both directions, and
    closed queries are unchanged."""
    i = int(np.flatnonzero(~gen.closed)[5])
    back = _q(gen, i)[:, ::-1]
    idx, d = gen.neighbours(back, [False], 1, temperature=0, either_direction=True)
    assert idx[0] == i and d[0] == 0.0
    idx, d = gen.neighbours(back, [False], 1, temperature=0)
    assert not (idx[0] == i and d[0] < 1e-3)
    _, t, j = gen.decode(back, [False], 1, temperature=0, either_direction=True)
    assert t[0] == gen.type_idx[i] and np.array_equal(j[0], gen.joints[i].astype(np.float64), equal_nan=True)

    q = _q(gen, 40) * 1.02 + 0.03  # not an entry
    idx, d = gen.neighbours(q, [False], 12, temperature=0, either_direction=True)
    forward, backward = _brute(gen, q, False), _brute(gen, q[:, ::-1], False)
    fi, bi = forward[0], backward[0]
    want, wd = _merged([forward, backward], 12)
    assert idx.tolist() == want and np.allclose(d, wd, rtol=1e-9, atol=1e-9)
    assert np.any(np.isin(idx, bi[:12]) & ~np.isin(idx, fi[:12]))  # the backwards matches count
    qc = _q(gen, 11) + 0.05
    for flag in (False, True):
        assert np.array_equal(gen.neighbours(qc, [True], 12, temperature=0, either_direction=flag)[0],
                              gen.neighbours(qc, [True], 12, temperature=0)[0])


def test_start_shifts_match_a_closed_curve_started_elsewhere(gen):
    """With start_shifts S a closed query is compared at S start points: a closed entry's
    control points rolled by 16 (its curve started a quarter later) find it first at
    distance 0 with S = 4 or 64, not with S = 1; the shortlist equals the brute force over
    the S rolled queries; open queries are unchanged."""
    i = int(np.flatnonzero(gen.closed)[9])
    later = np.roll(_q(gen, i), -16, axis=1)
    for s in (4, 64):
        idx, d = gen.neighbours(later, [True], 1, temperature=0, start_shifts=s)
        assert idx[0] == i and d[0] == 0.0
    idx, d = gen.neighbours(later, [True], 1, temperature=0)
    assert not (idx[0] == i and d[0] < 1e-3)
    q = _q(gen, 30) * 0.97 - 0.02  # not an entry
    idx, d = gen.neighbours(q, [True], 12, temperature=0, start_shifts=4)
    want, wd = _merged([_brute(gen, np.roll(q, -16 * k, axis=1), True) for k in range(4)], 12)
    assert idx.tolist() == want and np.allclose(d, wd, rtol=1e-9, atol=1e-9)
    assert not np.array_equal(idx, gen.neighbours(q, [True], 12, temperature=0)[0])
    qo = _q(gen, int(np.flatnonzero(~gen.closed)[2])) + 0.01
    assert np.array_equal(gen.neighbours(qo, [False], 12, temperature=0, start_shifts=64)[0],
                          gen.neighbours(qo, [False], 12, temperature=0)[0])
    with pytest.raises(ValueError, match="divisors of 64"):
        gen.neighbours(q, [True], 1, start_shifts=3)


class _Recording:
    """The tests' retrieval generator, recording the keywords of each decode."""

    MATCHES_INVARIANT = True

    def __init__(self, base):
        self.base, self.calls = base, []

    def decode(self, ctrl, closed, n=1, **kw):
        self.calls.append((len(ctrl), np.asarray(n).tolist(), kw))
        return self.base.decode(ctrl, closed, n, **kw)


def test_the_pipeline_asks_for_invariant_matching_in_invariant_mode_only(gen):
    """In invariant mode the pipeline passes either_direction and START_SHIFTS for the crank
    grid's one query (the unmoved input), 1 for the affine grid's; in plain mode neither."""
    curve = engine.load_curve(Path(__file__).resolve().parents[1] / "sample_curves" / "fourbar_crank_rocker.csv")
    rec = _Recording(gen)
    engine.synthesize(curve, generator=rec, strategy="combined", align=False, seed=0)
    n_curves, counts, kw = rec.calls[-1]
    assert n_curves == 57 and counts == [1] * 56 + [56] and kw["either_direction"]
    assert np.asarray(kw["start_shifts"]).tolist() == [1] * 56 + [pipeline.START_SHIFTS]
    engine.synthesize(curve, generator=rec, strategy="combined", align=False, seed=0, dtw_mode="plain")
    assert "either_direction" not in rec.calls[-1][2] and "start_shifts" not in rec.calls[-1][2]


def test_an_open_target_run_backwards_finds_its_mechanism(small_default):
    """The default (invariant) DTW lets the retrieval match an open curve run backwards: an
    open entry's own coupler path, reversed, gets that entry's mechanism into the pool at
    the DTW floor (the path's own DTW against its 200 target points); with plain DTW (the
    curve's direction counts) the retrieval does not return it."""
    g = rt.get_retrieval()
    i = int(np.flatnonzero(~g.closed)[5])
    t = tk.TYPES[g.type_idx[i]]
    joints = g.joints[i, :tk.N_JOINTS[g.type_idx[i]]].astype(np.float64)
    path = engine.simulate(engine.Mechanism(t, joints)).coupler
    target = path[::-1] * 30.0 + np.array([120.0, -40.0])  # mm, anywhere
    kw = dict(generator="retrieval", strategy="affine", align=False, seed=0)
    inv = engine.synthesize(target, **kw)
    plain = engine.synthesize(target, dtw_mode="plain", **kw)
    assert inv.dtw_mode == "invariant" and plain.dtw_mode == "plain" and not inv.target_closed

    def own(pool):  # the entry, up to the canonical frames of its path and of the target's
        return [c for c in pool.candidates if c.mech_type == t and np.allclose(
            (c.joints - np.array([120.0, -40.0])) / 30.0, joints, atol=1e-3)]
    floor = engine.dtw(inv.target, target, invariant=True)  # the path itself against its 200 points
    assert own(inv) and min(c.dtw for c in own(inv)) == pytest.approx(floor, abs=0.02)
    assert not own(plain)


def test_start_shifts_are_not_used_on_the_open_entries_a_type_falls_back_to(gen, monkeypatch):
    """A closed query whose type has no closed entries is matched among that type's open
    entries (`_slice`); start points are a closed entry's notion, so start_shifts leaves that
    match as it is, even when the any-start search's first pass is cut short (its bound is
    only computed for closed entries)."""
    from engine.synthesis import nearest

    t = int(gen.type_idx[np.flatnonzero(gen.closed)[0]])
    keep = ~(gen.closed & (gen.type_idx == t))
    arrays = {"ctrl": gen.ctrl[keep].reshape(-1, 64, 2), "closed": gen.closed[keep],
              "type_idx": gen.type_idx[keep], "tokens": gen.tokens[keep], "joints": gen.joints[keep]}
    sub = rt.RetrievalGenerator(arrays)
    monkeypatch.setattr(nearest, "_FIRST", 4)
    q = _q(gen, int(np.flatnonzero(gen.closed)[0])) * 1.01
    idx, d = sub.neighbours(q, [True], 5, temperature=0, type_prefix=t, start_shifts=64)
    assert np.all(~sub.closed[idx]) and np.all(sub.type_idx[idx] == t)
    want = sub.neighbours(q, [True], 5, temperature=0, type_prefix=t)
    assert idx.tolist() == want[0].tolist() and np.allclose(d, want[1], rtol=0, atol=0)
