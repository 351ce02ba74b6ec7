"""The candidate-pool pipeline: grids, pools, re-selection, refinement and `smoothsynth select`.

All on a tiny randomly initialised model (fast; its mechanisms are random, which is all the
bookkeeping needs)."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch loads (engine/model/__init__.py)

import csv
import json
import math
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from tiny import TINY, tiny_model

import engine
from engine.model.generator import Generator, prepare_curve
from engine.synthesis import sampling
from engine.synthesis.pipeline import _decode_grid, get_generator, synthesize
from engine.synthesis.pool import CSV_COLUMNS
from tui.cli import main

ROOT = Path(__file__).resolve().parents[1]
CLOSED_CURVE = ROOT / "sample_curves" / "fourbar_crank_rocker.csv"
OPEN_CURVE = ROOT / "sample_curves" / "open_arc_mm.csv"


pytestmark = pytest.mark.usefixtures("torch_one_thread")



@pytest.fixture(scope="module")
def gen():
    return Generator(tiny_model())


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "tiny.pt"
    torch.save({"config": TINY.to_dict(), "state_dict": tiny_model().state_dict()}, path)
    return path


@pytest.fixture(scope="module")
def curve():
    return engine.load_curve(CLOSED_CURVE)


@pytest.fixture(scope="module")
def pool(gen, curve):
    return synthesize(curve, generator=gen, seed=0)


@pytest.fixture(scope="module")
def raw_pool(gen, curve):
    """The paper's pipeline exactly: each candidate where the generator put it."""
    return synthesize(curve, generator=gen, seed=0, align=False)


# --- grids ----------------------------------------------------------------------------------

def test_grids_are_the_papers():
    assert [len(sampling.grid(s)) for s in ("affine", "crank", "combined", "dense")] == [56, 56, 112, 224]
    aff = sampling.AFFINE_GRID
    assert {(p.params["rotation_deg"], p.params["tx"], p.params["ty"]) for p in aff} == {
        (float(r), tx, ty) for r in range(0, 360, 45)
        for tx, ty in [(0, 0), (0.3, 0), (-0.3, 0), (0, 0.3), (0, -0.3), (0.3, 0.3), (-0.3, -0.3)]}
    for p in aff:
        assert p.strategy == "affine" and p.crank is None
        assert p.affine == engine.Affine(math.radians(p.params["rotation_deg"]), (p.params["tx"], p.params["ty"]))
    crank = sampling.CRANK_GRID
    assert {(p.params["crank_r"], p.params["crank_theta_deg"]) for p in crank} == {
        (r, float(a)) for r in (0.125, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0) for a in range(0, 360, 45)}
    assert all(p.strategy == "crank" and p.affine is None for p in crank)
    assert all(p.crank == (p.params["crank_r"], math.radians(p.params["crank_theta_deg"])) for p in crank)
    assert sampling.grid("combined") == aff + crank
    dense = sampling.DENSE_GRID
    assert len(set(dense)) == 224 and all(p.affine is not None and p.crank is not None for p in dense)
    assert all(set(p.params) == set(sampling.PARAM_NAMES) for p in dense)
    with pytest.raises(ValueError, match="unknown strategy"):
        sampling.grid("random")


# --- pools ----------------------------------------------------------------------------------

def _check_bookkeeping(p, strategy):
    grid = sampling.grid(strategy)
    assert p.grid_size == len(grid) and p.strategy == strategy
    assert len(p.candidates) + sum(p.dropped.values()) == len(grid)
    ids = [c.id for c in p.candidates]
    assert ids == sorted(set(ids)) and all(0 <= i < len(grid) for i in ids)
    for c in p.candidates:
        assert c.strategy == grid[c.id].strategy and dict(c.params) == dict(grid[c.id].params)
        assert len(c.trajectory) >= 8 and not c.trajectory.flags.writeable
    assert sum(c.selected for c in p.candidates) == 1 and p.selected.selected
    assert p.target.shape == (200, 2)


def test_combined_pool(pool, curve):
    _check_bookkeeping(pool, "combined")
    assert np.array_equal(pool.target, engine.target_points(curve))
    assert pool.dtw_mode == "invariant" and pool.target_closed  # closed target: invariant DTW
    assert {c.strategy for c in pool.candidates} == {"affine", "crank"}
    assert set(pool.timings) >= {"decode", "simulate", "score", "total"}
    for c in pool.candidates:
        if c.mech_type != "RRRR":
            assert c.transmission_angle is None
        assert c.speed_metric is None or 0 < c.speed_metric <= 1


@pytest.mark.parametrize("strategy", ["affine", "crank", "dense"])
def test_other_strategies_open_curve(gen, strategy):
    p = synthesize(OPEN_CURVE, strategy=strategy, generator=gen, seed=1)
    _check_bookkeeping(p, strategy)
    assert p.dtw_mode == "invariant" and not p.target_closed  # open targets too: either direction


class _Corrupting(Generator):
    """Makes the first three rows invalid (crank pin on its ground pivot)."""

    def decode(self, *a, **kw):
        seq, t, j = super().decode(*a, **kw)
        j = j.copy()
        j[:3, 1] = j[:3, 0]
        return seq, t, j


def test_dropped_rows_are_counted(curve):
    p = synthesize(curve, strategy="affine", generator=_Corrupting(tiny_model()), seed=0)
    assert p.dropped["invalid joints"] >= 3
    assert not {0, 1, 2} & {c.id for c in p.candidates}
    assert len(p.candidates) + sum(p.dropped.values()) == 56


def test_trajectories_are_the_mechanisms_motion(pool):
    for c in pool.candidates[::7]:
        m = engine.simulate(c.mechanism, steps=pool.steps)
        assert np.array_equal(m.coupler, c.trajectory) and m.closed == c.closed
        inv = pool.dtw_mode == "invariant"
        assert engine.dtw(pool.target, c.trajectory, invariant=inv, closed=c.closed) == c.dtw
        s = engine.smoothness(c.trajectory, pool.alpha)
        assert np.isclose(s.cv_s, c.cv_s, rtol=1e-12) and np.isclose(s.j_hat, c.j_hat, rtol=1e-12)


def test_affine_rows_are_mapped_back(raw_pool, gen, curve):
    """An affine row's mechanism is the decoded joints taken back by the inverse transform
    (then out of the canonical frame), and its path is the transformed query's path mapped
    back, tau = R^T (tau~ - t)."""
    inp = prepare_curve(curve)
    grid = sampling.grid("combined")
    _, type_idx, joints = _decode_grid(gen, inp, grid, None, None, None, 0, True)  # the pipeline's call (defaults)
    checked, pool = 0, raw_pool
    for c in pool.candidates:
        gp = grid[c.id]
        n = int(engine.get_topology(c.mech_type).n_joints)
        assert engine.TYPES[type_idx[c.id]] == c.mech_type
        canon = joints[c.id, :n]
        if gp.affine is None:
            assert np.allclose(c.joints, inp.norm.invert(canon), rtol=0, atol=1e-9)
            continue
        assert np.array_equal(c.joints, inp.norm.invert(gp.affine.invert(canon)))
        if gp.params["rotation_deg"] and c.closed:
            assert not np.allclose(c.joints, inp.norm.invert(canon))
            moved = engine.simulate(c.mech_type, canon, steps=pool.steps)
            if moved.n_valid == len(c.trajectory):
                back = inp.norm.invert(gp.affine.invert(moved.coupler))
                assert np.allclose(back, c.trajectory, rtol=0, atol=1e-6 * inp.norm.rms)
                checked += 1
    assert checked >= 1


def test_scores_recomputable_from_json(pool):
    data = json.loads(json.dumps(pool.to_dict()))
    w_c, w_s = data["weights"]["w_c"], data["weights"]["w_s"]
    cands = data["candidates"]
    d = np.array([c["dtw"] for c in cands])
    l = np.array([c["l_smooth"] for c in cands])
    cv = np.array([c["cv_s"] for c in cands])
    jh = np.array([c["j_hat"] for c in cands])
    assert np.allclose(l, data["alpha"] * cv + (1 - data["alpha"]) * jh, rtol=1e-14, atol=0)
    s = w_c * (d - d.min()) / (d.max() - d.min()) + w_s * (l - l.min()) / (l.max() - l.min())
    assert np.allclose(s, [c["score"] for c in cands], rtol=0, atol=1e-12)
    assert data["selected_index"] == int(np.argmin(s)) and cands[data["selected_index"]]["selected"]
    dominated = [bool(np.any((d <= d[i]) & (l <= l[i]) & ((d < d[i]) | (l < l[i])))) for i in range(len(d))]
    assert [c["pareto"] for c in cands] == [not x for x in dominated]
    assert len(data["target"]) == 200


def test_reweight_equals_fresh_selection(pool, gen, curve):
    fresh = synthesize(curve, generator=gen, seed=0, weights=0.2, alpha=0.8)
    re = pool.reweight(weights=0.2, alpha=0.8)
    assert re.weights == fresh.weights and re.alpha == fresh.alpha == 0.8
    assert re.selected_index == fresh.selected_index
    for a, b in zip(re.candidates, fresh.candidates, strict=True):
        assert (a.id, a.score, a.l_smooth, a.pareto, a.selected) == (b.id, b.score, b.l_smooth, b.pareto, b.selected)
    assert pool.reweight(preset="smooth").weights == engine.Weights(0.0, 1.0)
    assert pool.reweight().selected_index == pool.selected_index  # nothing asked, nothing changes
    for bad in ({"preset": "fast"}, {"weights": 1.5}, {"alpha": -0.1}):
        with pytest.raises(ValueError):
            pool.reweight(**bad)


def test_reweight_is_fast(pool):
    best = math.inf
    for k in range(20):
        t = time.perf_counter()
        pool.reweight(weights=k / 19, alpha=0.3)
        best = min(best, time.perf_counter() - t)
    assert best <= 0.010


def test_alpha_recombines_cached_components(pool):
    for a in (0.0, 0.3, 1.0):
        q = pool.reweight(alpha=a)
        for c in q.candidates:
            assert c.l_smooth == a * c.cv_s + (1 - a) * c.j_hat
        c = q.candidates[len(q) // 2]
        assert np.isclose(engine.smoothness(c.trajectory, a).loss, c.l_smooth, rtol=1e-12)
    assert [c.l_smooth for c in pool.reweight(alpha=1.0).candidates] == [c.cv_s for c in pool.candidates]


def test_selection_is_on_the_pareto_front(pool):
    for w in np.linspace(0, 1, 11):
        q = pool.reweight(weights=float(w))
        assert q.selected.pareto and [c.selected for c in q.candidates].count(True) == 1
        assert q.selected_index == engine.select(q.dtw, [c.l_smooth for c in q.candidates], float(w))


def test_seeded_runs_are_reproducible(pool, gen, curve):
    again = synthesize(curve, generator=gen, seed=0)
    assert again.selected_index == pool.selected_index
    for a, b in zip(pool.candidates, again.candidates, strict=True):
        assert a.id == b.id and a.mechanism == b.mechanism
        assert np.array_equal(a.trajectory, b.trajectory)
        assert (a.dtw, a.cv_s, a.j_hat, a.score) == (b.dtw, b.cv_s, b.j_hat, b.score)
    other = synthesize(curve, strategy="crank", generator=gen, seed=1)
    same = {c.id: c.mechanism for c in pool.candidates}
    assert any(same.get(c.id + 56) != c.mechanism for c in other.candidates)


def test_fixed_type_and_plain_dtw(gen, curve):
    p = synthesize(curve, strategy="crank", generator=gen, mech_type="RRRR", dtw_mode="plain", seed=2)
    assert p.dtw_mode == "plain" and {c.mech_type for c in p.candidates} == {"RRRR"}
    assert all(c.transmission_angle is None or 0 <= c.transmission_angle <= 90 for c in p.candidates)
    assert any(c.transmission_angle is not None for c in p.candidates)


def test_refinement_screens_screen_starts_per_refined_candidate(gen, curve):
    from engine.synthesis.fidelity import SCREEN, refine_order, refine_top

    pool = synthesize(curve, strategy="affine", generator=gen, seed=0)
    order = refine_order(pool)
    got = [i for i, _ in refine_top(pool, 2)]
    assert len(got) == 2 and set(got) <= set(order[: 2 * SCREEN])
    assert {i for i, _ in refine_top(pool, 2, screen=1)} == set(order[:2])  # no screening: the top 2
    assert list(refine_top(pool, 0)) == []
    with pytest.raises(ValueError):
        list(refine_top(pool, 2, screen=0))


def test_refined_candidates_join_the_pool(gen, curve):
    base = synthesize(curve, strategy="affine", generator=gen, seed=0)
    p = synthesize(curve, strategy="affine", generator=gen, seed=0, refine=3)
    refined = [c for c in p.candidates if c.strategy == "refined"]
    assert 1 <= len(refined) <= 3 and len(p) == len(base) + len(refined)
    by_id = {c.id: c for c in base.candidates}
    assert len({c.parent for c in refined}) == len(refined)  # distinct parents
    for c in refined:
        parent = by_id[c.parent]
        assert c.id >= p.grid_size and c.mech_type == parent.mech_type
        assert c.generator == parent.generator and dict(c.params) == dict(parent.params)
        # refined for the pool's weights: it scores below its parent in the parent's pool
        s = engine.select(np.r_[base.dtw, c.dtw], np.r_[[x.l_smooth for x in base.candidates], c.l_smooth],
                          base.weights)
        assert s == len(base) or base.candidates[s].score <= parent.score
        again = engine.simulate(c.mechanism)  # the refined mechanism traces the reported path
        np.testing.assert_allclose(again.coupler, c.trajectory, atol=1e-9)
        assert engine.dtw(p.target, c.trajectory, invariant=p.dtw_mode == "invariant") == pytest.approx(c.dtw)
    # the selection ran again over the whole pool
    assert p.selected is p.candidates[engine.select(p.dtw, [c.l_smooth for c in p.candidates], p.weights)]
    assert p.selected.score <= min(c.score for c in p.candidates)
    rows = json.loads(json.dumps(p.to_dict()))["candidates"]
    assert [r["parent"] for r in rows if r["strategy"] == "refined"] == [c.parent for c in refined]
    with pytest.raises(ValueError):
        synthesize(curve, generator=gen, refine=-1)


def test_alignment_never_raises_dtw_and_keeps_smoothness(gen, curve):
    raw = synthesize(curve, strategy="combined", generator=gen, seed=0, align=False)
    aligned = synthesize(curve, strategy="combined", generator=gen, seed=0)
    assert raw.aligned is False and aligned.aligned is True
    assert [c.id for c in raw.candidates] == [c.id for c in aligned.candidates]
    for a, b in zip(raw.candidates, aligned.candidates):
        assert b.dtw_raw == a.dtw == a.dtw_raw and b.dtw <= b.dtw_raw
        assert b.cv_s == pytest.approx(a.cv_s, rel=1e-6, abs=1e-12)
        assert b.j_hat == pytest.approx(a.j_hat, rel=1e-6, abs=1e-12)
    assert np.median(aligned.dtw) < np.median(raw.dtw)
    c = aligned.candidates[int(np.argmin(aligned.dtw))]
    np.testing.assert_allclose(engine.simulate(c.mechanism).coupler, c.trajectory, atol=1e-9)


def test_bad_arguments(gen, curve, monkeypatch, tmp_path):
    for kw in ({"strategy": "grid"}, {"preset": "fast"}, {"weights": 1.5}, {"alpha": 2.0},
               {"mech_type": "RRRRR"}, {"dtw_mode": "cyclic"}, {"generator": "nearest"}):
        with pytest.raises(ValueError):
            synthesize(curve, **{"generator": gen, **kw})
    with pytest.raises(engine.CurveError):
        synthesize(tmp_path / "missing.csv", generator=gen)
    monkeypatch.setattr("engine.synthesis.generators.DEFAULT_PATH", tmp_path / "none.pt")
    with pytest.raises(FileNotFoundError):
        synthesize(curve)
    with pytest.raises(FileNotFoundError):
        get_generator(tmp_path / "none.pt")


# --- CLI ------------------------------------------------------------------------------------

def _run(argv) -> int:
    try:
        return main([str(a) for a in argv])
    except SystemExit as exc:
        return exc.code


def test_cli_writes_csv_and_json(model_file, tmp_path, capsys):
    out_csv, out_json = tmp_path / "pool.csv", tmp_path / "pool.json"
    rc = _run(["select", CLOSED_CURVE, "--generator", "model", "--model", model_file, "--strategy", "affine",
               "--preset",
               "smooth", "--csv", out_csv, "--json", out_json])
    assert rc == 0
    assert "Pareto set" in capsys.readouterr().out
    data = json.loads(out_json.read_text())
    assert data["weights"] == {"w_c": 0.0, "w_s": 1.0} and data["dtw_mode"] == "invariant"
    with out_csv.open(newline="") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
    assert reader.fieldnames == list(CSV_COLUMNS)
    assert [int(r["id"]) for r in rows] == [c["id"] for c in data["candidates"]]
    for r, c in zip(rows, data["candidates"]):
        n = len(c["joints"])
        assert r["type"] == c["type"] and r["dsl"] == c["dsl"]
        assert [float(r[f"x{k}"]) for k in range(n)] == [j[0] for j in c["joints"]]
        assert all(r[f"x{k}"] == r[f"y{k}"] == "" for k in range(n, 8))
        assert r["crank_r"] == r["crank_theta_deg"] == "" and float(r["rotation_deg"]) % 45 == 0
        assert float(r["score"]) == c["score"] and r["selected"] == str(int(c["selected"]))
        assert (r["transmission_angle"] == "") == (c["transmission_angle"] is None)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pool.csv", "pool.json"]  # no temp files


def test_cli_json_to_stdout_only(model_file, capsys):
    rc = _run(["select", OPEN_CURVE, "--generator", "model", "--model", model_file, "--strategy", "crank",
               "--json", "-",
               "--selected-only", "--weight", "0.7", "--seed", "3"])
    assert rc == 0
    out, err = capsys.readouterr()
    data = json.loads(out)  # stdout holds the JSON and nothing else
    assert "Pareto set" in err
    assert len(data["candidates"]) == 1 and data["selected_index"] == 0
    c = data["candidates"][0]
    assert c["selected"] and c["pareto"] and c["strategy"] in ("crank", "refined")
    assert c["params"]["crank_r"] > 0 and (c["parent"] is not None) == (c["strategy"] == "refined")
    assert data["weights"]["w_c"] == 0.7 and data["dtw_mode"] == "invariant"
    assert set(c) >= {"id", "strategy", "params", "type", "joints", "dsl", "closed", "trajectory",
                      "dtw", "l_smooth", "cv_s", "j_hat", "score", "pareto", "selected"}


@pytest.mark.parametrize("args", [
    ["{missing}"], ["{bad}"], ["{curve}", "--preset", "fast"], ["{curve}", "--type", "RRRRR"],
    ["{curve}", "--alpha", "1.5"], ["{curve}", "--weight", "-0.2"], ["{curve}", "--weight", "nan"],
    ["{curve}", "--model", "{nomodel}"], ["{curve}", "--model", "{bad}"],
    ["{curve}", "--strategy", "grid"], ["{curve}", "--preset", "curve", "--weight", "0.5"],
])
def test_cli_bad_input_exits_2(args, model_file, tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y\n1,2\nabc,3\n")
    names = {"missing": tmp_path / "missing.csv", "bad": bad, "curve": CLOSED_CURVE,
             "nomodel": tmp_path / "none.pt"}
    argv = ["select"] + [a.format(**names) for a in args]
    if "--model" not in args:
        argv += ["--model", str(model_file)]
    out = tmp_path / "out"
    rc = _run(argv + ["--csv", f"{out}.csv", "--json", f"{out}.json"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("smoothsynth: ") and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.csv"]  # nothing written
