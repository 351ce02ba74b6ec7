"""The retrieval generator: its database (deterministic, cached, rebuilt when corrupt), its
neighbour rules (self match, r-th nearest, prefixes, seeded sampling), `Generator.decode`'s
contract, and the pipeline / CLI with generator="retrieval". Small databases (2,000 and 500
entries) built into temporary cache folders."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from retrieval_brute import N
from retrieval_brute import brute as _brute
from retrieval_brute import query as _q

import engine
from engine.model import tokens as tk
from engine.model.generator import crank_bins
from engine.synthesis import retrieval as rt
from tui.cli import main

ROOT = Path(__file__).resolve().parents[1]
CLOSED_CURVE = ROOT / "sample_curves" / "fourbar_crank_rocker.csv"


@pytest.fixture(scope="module")
def cache_dir(retrieval_cache):
    return retrieval_cache


@pytest.fixture(scope="module")
def gen(retrieval_gen):
    return retrieval_gen


# ---- the database ----------------------------------------------------------------------------

def test_build_is_deterministic_and_cached(gen, cache_dir):
    path = rt.cache_path(N, cache_dir)
    assert path.is_file() and path.name == f"retrieval-v{rt.VERSION}-{N}.npz"
    assert not list(Path(cache_dir).glob(".*.tmp"))  # written atomically, no leftovers
    again = rt.build_database(N)
    for key, a in again.items():
        assert a.dtype == rt._ARRAYS[key][0]
    assert np.array_equal(again["ctrl"].astype(np.float32).reshape(N, -1), gen.ctrl)
    assert np.array_equal(again["closed"], gen.closed)
    assert np.array_equal(again["type_idx"], gen.type_idx)
    assert np.array_equal(again["tokens"], gen.tokens)
    assert np.array_equal(again["joints"], gen.joints, equal_nan=True)
    assert len(gen) == N and 0 < gen.closed.sum() < N
    assert set(np.unique(gen.type_idx)) == set(range(tk.N_TYPES))


def test_second_load_reuses_the_cache(gen, cache_dir, monkeypatch):
    def no_build(*a, **k):
        raise AssertionError("rebuilt a valid cache")

    monkeypatch.setattr(rt, "build_database", no_build)
    g = rt.load_retrieval(N, cache_dir)
    assert not g.record["built"] and g.record["seconds"] < 2.0
    assert np.array_equal(g.ctrl, gen.ctrl) and np.array_equal(g.tokens, gen.tokens)


def test_env_var_names_the_cache_dir(cache_dir, monkeypatch):
    monkeypatch.setenv("SMOOTHSYNTH_CACHE", str(cache_dir))
    assert rt.cache_path(N) == Path(cache_dir) / f"retrieval-v{rt.VERSION}-{N}.npz"
    monkeypatch.delenv("SMOOTHSYNTH_CACHE")
    assert rt.cache_path(N).parent == Path.home() / ".cache" / "smoothsynth"


@pytest.mark.parametrize("damage", ["truncate", "flip", "garbage", "stale"])
def test_corrupt_cache_is_rebuilt(tmp_path, monkeypatch, damage):
    n = 500
    real = rt.build_database
    builds = []

    def counting(*a, **k):
        builds.append(1)
        return real(*a, **k)

    monkeypatch.setattr(rt, "build_database", counting)
    good = rt.load_retrieval(n, tmp_path)
    path = rt.cache_path(n, tmp_path)
    raw = path.read_bytes()
    if damage == "truncate":
        path.write_bytes(raw[: len(raw) // 2])
    elif damage == "flip":  # one byte inside the control points' data
        b = bytearray(raw)
        b[len(raw) // 3] ^= 0xFF
        path.write_bytes(bytes(b))
    elif damage == "garbage":
        path.write_bytes(b"not an npz file")
    else:  # a valid file of another version
        arrays = {k: np.load(path)[k] for k in rt._ARRAYS}
        rt._save(path, arrays, {**rt._record(n, arrays), "version": rt.VERSION + 1})
    g = rt.load_retrieval(n, tmp_path)
    assert g.record["built"] and len(builds) == 2
    assert np.array_equal(g.ctrl, good.ctrl) and np.array_equal(g.tokens, good.tokens)
    assert not rt.load_retrieval(n, tmp_path).record["built"]  # the rebuilt file is valid


# ---- neighbours ------------------------------------------------------------------------------

def test_own_control_points_return_the_entry_first(gen):
    picks = [0, 7, int(np.flatnonzero(~gen.closed)[3]), N - 1, 1234]
    for i in picks:
        idx, d = gen.neighbours(_q(gen, i), [gen.closed[i]], 1, temperature=0)
        assert idx[0] == i and d[0] == 0.0
    # batched: several curves, one row each; decode returns the entry's own tokens and joints
    sel = np.array(picks)
    tok, t, j = gen.decode(gen.ctrl[sel].reshape(-1, 64, 2), gen.closed[sel], 1, temperature=0)
    assert np.array_equal(tok, gen.tokens[sel]) and np.array_equal(t, gen.type_idx[sel])
    assert np.array_equal(j, gen.joints[sel].astype(np.float64), equal_nan=True)


def test_a_turned_entry_is_found_and_decoded_turned(gen):
    """An entry turned by up to SECTOR_DEG comes back first at distance ~0, with its joints
    turned the same way; turned further, it is not at distance ~0."""
    i = 321
    p = gen.ctrl[i].astype(np.float64).reshape(64, 2)
    n_j = tk.N_JOINTS[gen.type_idx[i]]
    for deg in (-22.0, -7.5, 3.0, 15.0):
        a = math.radians(deg)
        rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        q = (p @ rot.T)[None]
        idx, d = gen.neighbours(q, [gen.closed[i]], 1, temperature=0)
        assert idx[0] == i and d[0] < 1e-9
        _, t, j = gen.decode(q, [gen.closed[i]], 1, temperature=0)
        want = gen.joints[i, :n_j].astype(np.float64) @ rot.T
        assert t[0] == gen.type_idx[i] and np.allclose(j[0, :n_j], want, atol=1e-9)
        assert np.isnan(j[0, n_j:]).all()
    a = math.radians(60.0)
    q = (p @ np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]).T)[None]
    _, d = gen.neighbours(q, [gen.closed[i]], 1, temperature=0)
    assert d[0] > 1e-3


def test_rows_are_the_nearest_in_order_and_same_closed_flag(gen):
    q = _q(gen, 11) + 0.05  # not an entry
    for closed in (True, False):
        idx, d = gen.neighbours(q, [closed], 12, temperature=0)
        want, wd, _ = _brute(gen, q, closed)
        assert np.array_equal(idx, want[:12]) and np.allclose(d, wd[:12], rtol=1e-9, atol=1e-9)
        assert np.all(gen.closed[idx] == closed)


def test_decode_contract(gen):
    ctrl = np.stack([gen.ctrl[i].reshape(64, 2) + 0.02 for i in (1, 2, 3)])
    tok, t, j = gen.decode(ctrl, gen.closed[[1, 2, 3]], np.array([2, 0, 3]), seed=0)
    assert tok.shape == (5, tk.SEQ_LEN) and tok.dtype == np.int64
    assert t.shape == (5,) and t.dtype == np.int64 and j.shape == (5, 8, 2) and j.dtype == np.float64
    ok, t2, jb = tk.decode_batch(tok)
    assert ok.all() and np.array_equal(t, t2)
    assert np.array_equal(np.isnan(j), np.isnan(jb))
    fin = ~np.isnan(j)
    assert np.all(np.abs(j[fin] - jb[fin]) <= tk.WIDTH + 1e-6)  # tokens quantize the exact joints
    for r in range(5):
        engine.simulate(engine.Mechanism(tk.TYPES[t[r]], j[r, :tk.N_JOINTS[t[r]]]))


def test_sampling_is_seeded_distinct_and_within_top_k(gen):
    q = _q(gen, 5) + 0.03
    closed = [bool(gen.closed[5])]
    a = gen.neighbours(q, closed, 6, temperature=1.0, seed=3)[0]
    b = gen.neighbours(q, closed, 6, temperature=1.0, seed=3)[0]
    assert np.array_equal(a, b) and len(set(a.tolist())) == 6
    want = _brute(gen, q, closed[0])[0]
    assert set(a.tolist()) <= set(want[:6 + rt.DEFAULT_TOP_K].tolist())
    draws = {tuple(gen.neighbours(q, closed, 6, temperature=2.0, top_k=3, seed=s)[0]) for s in range(8)}
    assert len(draws) > 1  # the seed matters at T > 0
    for d in draws:
        assert set(d) <= set(want[:6 + 3].tolist())
    with pytest.raises(ValueError):
        gen.neighbours(q, closed, 1, temperature=-1.0)


def test_type_prefix_restricts_the_type(gen):
    q = _q(gen, 40) + 0.05
    closed = bool(gen.closed[40])
    t = tk.type_index("RRRR")
    idx, _ = gen.neighbours(q, [closed], 5, temperature=0, type_prefix=t)
    assert np.all(gen.type_idx[idx] == t) and np.all(gen.closed[idx] == closed)
    assert np.array_equal(idx, _brute(gen, q, closed, t)[0][:5])
    tok, ti, _ = gen.decode(q, [closed], 5, type_prefix=t, seed=0)
    assert np.all(ti == t) and np.all(tok[:, 1] == tk.TYPE_OFFSET + t)
    # per-row prefixes, -1 free
    per_row = np.array([t, -1, tk.type_index("Watt1T1A1")])
    idx, _ = gen.neighbours(q, [closed], 3, temperature=0, type_prefix=per_row)
    assert gen.type_idx[idx[0]] == t and gen.type_idx[idx[2]] == per_row[2]
    assert idx[1] == _brute(gen, q, closed)[0][0]


def test_crank_prefix_picks_the_nearest_crank_among_the_shortlist(gen):
    q = _q(gen, 77) + 0.05
    closed = bool(gen.closed[77])
    near, _, ang = _brute(gen, q, closed)
    near, ang = near[:rt.CRANK_POOL], ang[:rt.CRANK_POOL]
    c, s = np.cos(ang), np.sin(ang)  # the cranks as the turned entries have them
    crank = np.column_stack([c * gen.crank[near, 0] - s * gen.crank[near, 1],
                             s * gen.crank[near, 0] + c * gen.crank[near, 1]])
    for r, theta in ((0.25, 0.0), (1.0, math.pi / 2), (2.0, 5.0)):
        bins = crank_bins(r, theta)
        idx, _ = gen.neighbours(q, [closed], 1, temperature=0, crank_prefix=bins)
        e = np.hypot(*(crank - tk.bin_centre(bins)).T)
        assert idx[0] in near and idx[0] == near[np.argmin(e)]
        tok, _, j = gen.decode(q, [closed], 1, temperature=0, crank_prefix=bins)
        k = int(np.flatnonzero(near == idx[0])[0])  # soft: the turned entry's crank bins
        assert np.allclose(j[0, 1] - j[0, 0], crank[k], atol=1e-6)
        assert np.array_equal(tok[0, 2:4], tk.to_bin(j[0, 1] - j[0, 0]) + tk.COORD_OFFSET)
    # one coordinate given, the other free
    bins = np.array([tk.to_bin(0.5), -1])
    idx, _ = gen.neighbours(q, [closed], 1, temperature=0, crank_prefix=bins)
    assert idx[0] == near[np.argmin(np.abs(crank[:, 0] - tk.bin_centre(bins[0])))]
    # many prefixes for one curve (the crank grid): distinct rows, each better than a random pick
    grid = np.array([crank_bins(r, a) for r in (0.25, 0.5, 1.0, 2.0) for a in np.radians(range(0, 360, 45))])
    idx, _ = gen.neighbours(q, [closed], len(grid), temperature=1.0, crank_prefix=grid, seed=0)
    assert len(set(idx.tolist())) == len(grid)
    _, _, j = gen.decode(q, [closed], len(grid), temperature=1.0, crank_prefix=grid, seed=0)
    e = np.hypot(*(j[:, 1] - j[:, 0] - tk.bin_centre(grid)).T)
    e_any = np.hypot(*(crank[None] - tk.bin_centre(grid)[:, None]).transpose(2, 0, 1)).mean(1)
    assert np.mean(e) < np.mean(e_any)


# ---- pipeline and CLI --------------------------------------------------------------------------

def test_pipeline_runs_with_retrieval(small_default):
    pool = engine.synthesize(CLOSED_CURVE, generator="retrieval", strategy="combined", seed=0)
    assert pool.grid_size == 112 and sum(pool.dropped.values()) == 0 and len(pool) == 112
    assert pool.selected is not None
    for c in pool.candidates:
        m = engine.simulate(c.mechanism)
        assert m.n_valid >= 8 and np.isfinite(c.dtw)
    assert {c.strategy for c in pool.candidates} == {"affine", "crank"}
    again = engine.synthesize(CLOSED_CURVE, generator="retrieval", strategy="combined", seed=0)
    assert [c.dtw for c in again.candidates] == [c.dtw for c in pool.candidates]
    assert rt.get_retrieval() is rt.get_retrieval()  # loaded once per process
    typed = engine.synthesize(CLOSED_CURVE, generator="retrieval", strategy="crank", mech_type="RRRR")
    assert {c.mech_type for c in typed.candidates} == {"RRRR"}


def test_cli_select_with_retrieval(small_default, tmp_path, capsys):
    out = tmp_path / "pool.json"
    assert main(["select", str(CLOSED_CURVE), "--generator", "retrieval", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    generated = [c for c in data["candidates"] if c["strategy"] != "refined"]
    assert len(generated) == 112 and len(data["candidates"]) - len(generated) <= 3  # the top 3 refined
    capsys.readouterr()
    assert main(["select", str(CLOSED_CURVE), "--generator", "retrieval", "--model", "x.pt"]) == 2
    assert "--model" in capsys.readouterr().err


def test_cli_shows_a_progress_bar_when_building(tmp_path):
    code = ("import engine.synthesis.retrieval as rt; rt.DEFAULT_N = 300; from tui.cli import main;"
            f"raise SystemExit(main(['select', {str(CLOSED_CURVE)!r}, '--generator', 'retrieval',"
            "'--strategy', 'affine', '--json', '-']))")
    env = {**os.environ, "SMOOTHSYNTH_CACHE": str(tmp_path)}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         timeout=120, check=False)
    assert res.returncode == 0, res.stderr
    assert "building the retrieval database" in res.stderr
    cands = json.loads(res.stdout)["candidates"]  # stdout holds the JSON only
    assert len([c for c in cands if c["strategy"] != "refined"]) == 56
    assert rt.cache_path(300, tmp_path).is_file()


def test_cli_select_writes_drawings_that_read_back(small_default, tmp_path, capsys):
    import ezdxf

    svg, dxf, pool_json = tmp_path / "pick.svg", tmp_path / "pick.dxf", tmp_path / "pool.json"
    assert main(["select", str(CLOSED_CURVE), "--generator", "retrieval", "--svg", str(svg),
                 "--dxf", str(dxf), "--json", str(pool_json), "--units", "mm"]) == 0
    data = json.loads(pool_json.read_text())
    pick = data["candidates"][data["selected_index"]]
    doc = ezdxf.readfile(dxf)
    msp = doc.modelspace()
    links = msp.query('*[layer=="LINKS"]')
    path = msp.query('LWPOLYLINE[layer=="COUPLER_PATH"]')
    assert len(links) >= 3 and len(path) == 1
    np.testing.assert_allclose(np.array([p[:2] for p in path[0].get_points()]), pick["trajectory"], atol=1e-9)
    assert doc.header["$INSUNITS"] == 4  # millimetres
    assert svg.read_text().lstrip().startswith(("<?xml", "<svg"))
    # the pool's JSON is a mechanism file `smoothsynth simulate` reads back, exactly
    out = tmp_path / "paths.csv"
    assert main(["simulate", str(pool_json), "--out", str(out)]) == 0
    rows = [r for r in out.read_text().splitlines()[1:] if r.split(",")[0] == str(data["selected_index"])]
    xy = np.array([[float(v) for v in r.split(",")[5:7]] for r in rows])
    np.testing.assert_allclose(xy, pick["trajectory"], atol=1e-9)
    capsys.readouterr()
    assert main(["select", str(CLOSED_CURVE), "--generator", "retrieval", "--svg", "-"]) == 2
    assert "standard output" in capsys.readouterr().err
