"""The generator wrapper: user frame in and out, prefixes, and the quality figures' plumbing.

A tiny random model stands in for the shipped one (the frame handling is what is tested)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import engine
from engine.curves.geometry import Affine
from engine.evaluation.quality import evaluate
from engine.model import tokens as tk
from engine.model.generator import Generator, crank_bins, load_generator, prepare_curve, to_user
from engine.model.make_valset import load as load_valset
from engine.model.network import MechTransformer, ModelConfig


@pytest.fixture(scope="module")
def gen():
    torch.manual_seed(0)
    model = MechTransformer(ModelConfig(d_model=32, n_heads=2, n_enc=1, n_dec=1, d_ff=64)).eval()
    return Generator(model, {"note": "random weights"})


def _ellipse(center=(1200.0, 850.0), scale=40.0, angle=0.7, n=150):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    p = np.c_[np.cos(t), 0.5 * np.sin(t)] * scale
    c, s = np.cos(angle), np.sin(angle)
    return p @ np.array([[c, s], [-s, c]]) + center


def test_prepare_curve_canonical_frame():
    inp = prepare_curve(_ellipse())
    assert inp.closed and inp.ctrl.shape == (64, 2)
    even = engine.resample_arclength(inp.norm.apply(_ellipse()), 2000, closed=True)
    assert np.abs(even.mean(axis=0)).max() < 1e-3 and abs(np.sqrt(even.var(0).sum()) - 1) < 1e-3


def test_outputs_in_user_frame(gen):
    curve = _ellipse()
    out = gen.generate(curve, 6, temperature=1.0, seed=1)
    assert len(out) == 6
    inp = prepare_curve(curve)
    for g in out:
        assert g.mech_type in engine.TYPES and g.joints.shape == (engine.get_topology(g.mech_type).n_joints, 2)
        # decoded joints are bin centres in the canonical frame, mapped by the curve's frame
        _, canon = tk.decode_tokens(g.tokens)
        np.testing.assert_allclose(inp.norm.apply(g.joints), canon, atol=1e-9)
        if g.valid:
            engine.simulate(g.mech_type, g.joints)  # ready for the simulator


def test_type_and_crank_prefix(gen):
    out = gen.generate(_ellipse(), 4, temperature=1.0, seed=2, mech_type="RRRR", crank=(0.5, np.pi / 4))
    want = crank_bins(0.5, np.pi / 4)
    for g in out:
        assert g.mech_type == "RRRR"
        assert list(g.tokens[2:4] - tk.COORD_OFFSET) == list(want)
        crank = prepare_curve(_ellipse()).norm.apply(g.joints)
        np.testing.assert_allclose(crank[1] - crank[0], tk.bin_centre(want), atol=1e-9)


def test_affine_rows_are_mapped_back(gen):
    curve = _ellipse(center=(0.0, 0.0), scale=1.0)
    aff = Affine(np.pi / 2, np.array([0.3, 0.0]))
    (g,) = gen.generate(curve, 1, temperature=0.0, affine=aff)
    inp = prepare_curve(curve)
    _, canon = tk.decode_tokens(g.tokens)
    np.testing.assert_allclose(inp.norm.apply(g.joints), aff.invert(canon), atol=1e-9)
    padded = np.vstack([canon, np.full((8 - len(canon), 2), np.nan)])
    manual = to_user(inp, g.tokens, tk.type_index(g.mech_type), padded, aff)
    np.testing.assert_allclose(manual.joints, g.joints)


def test_greedy_deterministic(gen):
    a = gen.generate(_ellipse(), 3, temperature=0.0)
    b = gen.generate(_ellipse(), 3, temperature=0.0)
    assert all(np.array_equal(x.tokens, y.tokens) for x, y in zip(a, b))


def test_engine_load_generator_returns_the_shipped_model():
    g = engine.load_generator()
    assert isinstance(g, Generator) and g.record["step"] > 0
    ms = g.generate(_ellipse(), 4, temperature=0.0, seed=0)
    assert len(ms) == 4 and all(m.mech_type in engine.TYPES for m in ms)


def test_missing_weights_file_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no trained generator"):
        load_generator(tmp_path / "none.pt")


def test_quality_figures_on_two_curves(gen):
    r = evaluate(gen, load_valset(), n_curves=2, samples=4)
    assert r["n_curves"] == 2 and 0 <= r["valid_rate"] <= 1 and 0 <= r["crank_hit_rate"] <= 1
    assert r["best56_median_dtw"] <= r["greedy_median_dtw"] or not np.isfinite(r["greedy_median_dtw"])


def test_default_sampling_is_the_tuning_records_choice():
    """SAMPLING is what engine.evaluation.tune chose on the tuning split (and the record says so)."""
    import json

    from engine.evaluation.tune import OUT
    from engine.model import generator as g

    rec = json.loads(OUT.read_text())
    assert rec["split"] == "tune" and rec["n_curves"] >= 100
    assert g.SAMPLING == rec["best"]
    best = min(rec["results"], key=lambda r: r["median"]["curve"])
    assert (best["temperature"], best["top_k"] or None) == (rec["best"]["temperature"],
                                                            rec["best"]["top_k"])


def test_sampling_args_defaults_and_no_cut():
    from engine.model.generator import SAMPLING, sampling_args

    assert sampling_args(None, None) == (SAMPLING["temperature"], SAMPLING["top_k"])
    assert sampling_args(0.7, 0) == (0.7, None)
    assert sampling_args(0.0, 5) == (0.0, 5)


def test_tune_scores_settings_on_the_tuning_split(gen):
    from engine.evaluation.tune import tune

    rec = tune(gen, 2, settings=((1.0, 0), (0.5, 4)))
    assert [(r["temperature"], r["top_k"]) for r in rec["results"]] == [(1.0, 0), (0.5, 4)]
    assert rec["best"] in ({"temperature": 1.0, "top_k": None}, {"temperature": 0.5, "top_k": 4})
    for r in rec["results"]:
        assert set(r["median"]) == {"best56", "curve", "curve_l", "balanced_dtw", "balanced_l"}
        assert r["median"]["best56"] >= 0


def test_refinement_settings_are_the_tuning_records_choice():
    """SCREEN, MAX_ROUNDS, MAX_NFEV and FREE_ENDS are what engine.evaluation.tune_refine chose
    on the tuning split: the lowest median curve-pick + balanced-pick DTW within the budget."""
    import json

    from engine.evaluation.tune_refine import BUDGET_S, KEYS, OUT
    from engine.synthesis import fidelity, refinement

    rec = json.loads(OUT.read_text())
    assert rec["split"] == "tune" and rec["n_curves"] >= 48 and rec["k"] == fidelity.DEFAULT_REFINE
    assert rec["best"] == {"screen": fidelity.SCREEN, "max_rounds": refinement.MAX_ROUNDS,
                           "max_nfev": refinement.MAX_NFEV, "free_ends": refinement.FREE_ENDS,
                           "backtrack": refinement.BACKTRACK}
    ok = [r for r in rec["results"] if r["median"]["seconds"] <= BUDGET_S]
    best = min(ok, key=lambda r: r["median"]["curve"] + r["median"]["balanced"])
    assert {key: best[key] for key in KEYS} == rec["best"]


def test_tune_refine_scores_settings_on_the_tuning_split(gen):
    from engine.evaluation.tune_refine import tune

    settings = ((1, 1, 4, False), (2, 1, 4, True))
    rec = tune(1, settings=settings, generator=gen)
    assert [tuple(r[k] for k in ("screen", "max_rounds", "max_nfev", "free_ends")) for r in rec["results"]] \
        == list(settings)
    for r in rec["results"]:
        m = r["median"]
        assert m["curve"] >= 0 and m["seconds"] > 0
        assert m["balanced_gap"] == pytest.approx(m["balanced"] - m["curve"])


def test_tune_refine_merge_joins_runs_and_chooses_again():
    from engine.evaluation.tune_refine import _record, merge

    def res(rounds, curve, balanced, seconds):
        return {"screen": 6, "max_rounds": rounds, "max_nfev": 12, "free_ends": True,
                "median": {"curve": curve, "balanced": balanced, "seconds": seconds}}

    # 8 beats 16 on curve + balanced (0.65 < 0.68), not on curve alone; 32 is over the budget
    a = _record(144, "hybrid", [res(8, 0.25, 0.40, 0.5), res(16, 0.23, 0.45, 0.9)])
    b = _record(144, "hybrid", [res(24, 0.22, 0.40, 1.1), res(32, 0.21, 0.38, 2.9)])
    assert a["best"]["max_rounds"] == 8 and b["best"]["max_rounds"] == 24
    joined = merge([a, b])
    assert [r["max_rounds"] for r in joined["results"]] == [8, 16, 24, 32]
    assert joined["best"] == {"screen": 6, "max_rounds": 24, "max_nfev": 12, "free_ends": True, "backtrack": 0}
    with pytest.raises(ValueError, match="n_curves"):
        merge([a, _record(48, "hybrid", [res(8, 0.2, 0.4, 0.5)])])
