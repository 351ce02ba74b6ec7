"""The aggregate study (`smoothsynth evaluate`, engine.evaluation.study): layout, conditions, resume,
workers and Dask. On a tiny randomly initialised model and 3 validation samples."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch loads

import csv
import json
import shutil

import numpy as np
import pytest
import torch
from tiny import TINY, tiny_model

import engine
from engine.evaluation.report import PAPER_TABLE1, SAMPLE_COLUMNS, TABLE_COLUMNS, headlines, stage_strategies
from engine.evaluation.samples import (
    RESULTS,
    ROW_CONDITIONS,
    STUDY_STRATEGIES,
    load_results,
    load_valset,
    target_of,
)
from engine.evaluation.stages import STAGES
from engine.evaluation.study import StudyMismatch, run_study
from engine.model.generator import Generator
from engine.options import GENERATORS
from engine.synthesis.pipeline import synthesize
from engine.synthesis.selection import minmax
from tui.cli import main

N = 3

pytestmark = pytest.mark.usefixtures("torch_one_thread")



@pytest.fixture(scope="module")
def gen():
    return Generator(tiny_model())


@pytest.fixture(scope="module")
def valset():
    return load_valset()


@pytest.fixture(scope="module")
def study(gen, valset, tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    calls = []
    res = run_study(out, samples=N, generator=gen, workers=1, valset=valset,
                    progress=lambda *a: calls.append(a))
    return out, res, calls


def _csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _outputs(out):
    return {name: (out / name).read_text() for name in ("samples.csv", "table.csv", "table.md")}


def test_files_and_layout(study):
    out, _, calls = study
    with open(out / "samples.csv", newline="") as fh:
        assert next(csv.reader(fh)) == list(SAMPLE_COLUMNS)
    rows = _csv(out / "samples.csv")
    assert [(int(r["sample"]), r["stage"], r["strategy"], r["condition"]) for r in rows] == [
        (i, st, s, c) for i in range(N) for st in STAGES for s in stage_strategies(st, STUDY_STRATEGIES)
        for c in ROW_CONDITIONS]
    assert {r["generator"] for r in rows} == {"model"}
    with open(out / "table.csv", newline="") as fh:
        assert next(csv.reader(fh)) == list(TABLE_COLUMNS)
    table = _csv(out / "table.csv")
    assert [(r["stage"], r["strategy"], r["condition"]) for r in table] == [
        (st, s, c) for st in STAGES for s in stage_strategies(st, STUDY_STRATEGIES) for c in ROW_CONDITIONS]
    for r in table:  # medians and IQRs of samples.csv's values
        for col in ("dtw", "l_smooth"):
            v = [float(x[col]) for x in rows if x["strategy"] == r["strategy"]
                 and x["condition"] == r["condition"] and x["stage"] == r["stage"]]
            q25, med, q75 = np.percentile(v, [25, 50, 75])
            assert (float(r[f"{col}_q25"]), float(r[f"{col}_median"]), float(r[f"{col}_q75"])) == (q25, med, q75)
        paper = PAPER_TABLE1.get((r["strategy"], r["condition"]))
        assert r["paper_dtw_median"] == ("" if paper is None else repr(paper[0]))
    md = (out / "table.md").read_text()
    assert "| Strategy | Condition | Median DTW | IQR | Median L_smooth | IQR |" in md
    assert md.count("| Random (expected) |") == 3 + 3 + 1 and "Headline comparisons" in md
    assert "Floor: each validation curve's own mechanism" in md
    run = json.loads((out / "run.json").read_text())
    assert run["candidates_evaluated"] == N * 112 and run["samples_computed"] == N
    assert run["candidates_per_s"] > 0 and run["wall_s"] > 0 and run["versions"]["torch"]
    assert run["settings"]["dtw_mode"] == "plain" and run["settings"]["samples"] == N
    assert {h["name"] for h in run["headlines"]} >= {
        "smooth_vs_random_l_smooth_reduction", "balanced_over_curve_l_smooth",
        "balanced_minus_curve_dtw", "combined_curve_dtw", "combined_minus_affine_curve_dtw"}
    assert [c[:2] for c in calls] == [(k, N) for k in range(N + 1)] and calls[-1][3] == 0
    assert all(not f.name.startswith(".") for f in out.iterdir())  # no temporary files left


def test_conditions_recomputed_from_the_pool(study, gen, valset):
    out, _, _ = study
    rows = {(int(r["sample"]), r["strategy"], r["condition"]): r for r in _csv(out / "samples.csv")
            if r["stage"] == "raw"}
    for i in range(N):
        pool = synthesize(target_of(valset, i), strategy="combined", generator=gen, seed=i,
                          dtw_mode="plain", alpha=0.5, align=False)
        assert pool.dtw_mode == "plain"
        for k, s in enumerate(STUDY_STRATEGIES):
            sub = [c for c in pool.candidates if s == "combined" or c.strategy == s]
            d = np.array([c.dtw for c in sub])
            l = np.array([c.l_smooth for c in sub])
            got = {c: (float(rows[i, s, c]["dtw"]), float(rows[i, s, c]["l_smooth"])) for c in ROW_CONDITIONS}
            assert {int(rows[i, s, c]["candidates"]) for c in ROW_CONDITIONS} == {len(sub)}
            assert got["curve"] == (d.min(), l[np.lexsort((l, d))[0]])
            j = np.argmin(0.5 * minmax(d) + 0.5 * minmax(l))
            assert got["balanced"] == (d[j], l[j])
            j = np.lexsort((d, l))[0]
            assert got["smooth"] == (d[j], l.min())
            assert got["random_mean"] == pytest.approx((d.mean(), l.mean()), rel=1e-12)
            r = np.random.default_rng([0, i, k]).integers(len(sub))
            assert got["random"] == (d[r], l[r])
        counts = [int(rows[i, s, "curve"]["candidates"]) for s in STUDY_STRATEGIES]
        assert counts[0] + counts[1] == counts[2] == len(pool)


def test_aligned_and_refined_stages(study, gen, valset):
    """aligned: the pool the product builds (alignment on), selected as the paper does;
    refined: each pick at least as good as the aligned one by its own score; the floor."""
    out, _, _ = study
    rows = {(int(r["sample"]), r["stage"], r["strategy"], r["condition"]): r for r in _csv(out / "samples.csv")}
    run = json.loads((out / "run.json").read_text())
    for i in range(N):
        curve = target_of(valset, i)
        pool = synthesize(curve, strategy="combined", generator=gen, seed=i, dtw_mode="plain", alpha=0.5)
        for preset in ("curve", "balanced", "smooth"):
            pick = pool.reweight(preset=preset).selected
            got = rows[i, "aligned", "combined", preset]
            assert (float(got["dtw"]), float(got["l_smooth"])) == pytest.approx((pick.dtw, pick.l_smooth), rel=1e-9)
            ref = rows[i, "refined", "combined", preset]
            if preset == "curve":
                assert float(ref["dtw"]) <= float(got["dtw"]) + 1e-12
            if preset == "smooth":
                assert float(ref["l_smooth"]) <= float(got["l_smooth"]) + 1e-12
        raw = rows[i, "raw", "combined", "curve"]
        assert float(rows[i, "aligned", "combined", "curve"]["dtw"]) <= float(raw["dtw"]) + 1e-12
        assert rows[i, "aligned", "combined", "random"]["l_smooth"] == rows[i, "raw", "combined", "random"]["l_smooth"]
    floors = [engine.dtw(engine.target_points(target_of(valset, i)), target_of(valset, i)) for i in range(N)]
    assert run["floor_dtw"]["median"] == pytest.approx(float(np.median(floors)), rel=1e-12)


def test_random_draw_is_seeded_and_within_the_pool(study, gen, valset, tmp_path):
    out, _, _ = study
    other = run_study(tmp_path, samples=N, generator=gen, workers=1, valset=valset, seed=5)
    _, recs = load_results(out / RESULTS)
    for path, records in ((out, recs), (tmp_path, load_results(tmp_path / RESULTS)[1])):
        rows = _csv(path / "samples.csv")
        for r in rows:
            if r["condition"] != "random":
                continue
            rec = records[int(r["sample"])]
            dtw = rec["dtw"] if r["stage"] == "raw" else rec["dtw_aligned"]  # never refined
            pairs = {(d, l) for d, l, st in zip(dtw, rec["l_smooth"], rec["strategy"])
                     if r["strategy"] == "combined" or st == r["strategy"]}
            assert (float(r["dtw"]), float(r["l_smooth"])) in pairs
    assert other.run["settings"]["seed"] == 5


def test_resume_skips_done_samples(study, gen, valset, tmp_path):
    out, _, _ = study
    first = run_study(tmp_path, samples=2, generator=gen, workers=1, valset=valset)
    assert first.computed == [0, 1]
    calls = []
    again = run_study(tmp_path, samples=N, generator=gen, workers=1, valset=valset,
                      progress=lambda *a: calls.append(a))
    assert again.computed == [2] and again.run["samples_resumed"] == 2
    assert calls[0][:2] == (2, N)
    assert _outputs(tmp_path) == _outputs(out)
    lines = (tmp_path / RESULTS).read_text().splitlines()
    assert len(lines) == 1 + N  # header + one line per sample
    # a torn last line (a run killed mid-write) is cut off and the sample recomputed
    with open(tmp_path / RESULTS, "a") as fh:
        fh.write(lines[-1][:40])
    _, recs = load_results(tmp_path / RESULTS)
    assert sorted(recs) == [0, 1, 2] and (tmp_path / RESULTS).read_text().endswith("\n")
    assert run_study(tmp_path, samples=N, generator=gen, workers=1, valset=valset).computed == []
    with pytest.raises(StudyMismatch, match="alpha"):
        run_study(tmp_path, samples=N, generator=gen, workers=1, valset=valset, alpha=0.4)
    with pytest.raises(StudyMismatch, match="generator_digest"):
        run_study(tmp_path, samples=N, generator=Generator(tiny_model(1)), workers=1, valset=valset)


def test_workers_give_identical_results(study, gen, valset, tmp_path):
    out, _, _ = study
    res = run_study(tmp_path, samples=N, generator=gen, workers=2, valset=valset)
    assert res.run["settings"]["backend"] == "process pool" and sorted(res.computed) == [0, 1, 2]
    assert _outputs(tmp_path) == _outputs(out)


def test_dask_local_cluster_equals_local_run(study, gen, valset, tmp_path):
    distributed = pytest.importorskip("distributed")
    out, _, _ = study
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster:
        res = run_study(tmp_path, samples=N, generator=gen, valset=valset,
                        scheduler=cluster.scheduler_address)
    assert res.run["settings"]["backend"] == "dask"
    assert _outputs(tmp_path) == _outputs(out)


def test_subset_of_strategies_and_bad_arguments(study, gen, valset, tmp_path):
    out, _, _ = study
    shutil.copy(out / RESULTS, tmp_path / RESULTS)  # resumes: nothing computed
    res = run_study(tmp_path, samples=N, generator=gen, workers=1, valset=valset,
                    strategies=["combined"])
    assert res.computed == [] and {r["strategy"] for r in res.table} == {"combined"}
    assert "combined_minus_affine_curve_dtw" not in {h["name"] for h in res.headlines}
    for kw in ({"strategies": ["dense"]}, {"samples": 0}, {"samples": 501}, {"alpha": 2.0},
               {"dtw_mode": "cyclic"}, {"seed": -1}, {"workers": 0}, {"stages": ["polished"]},
               {"stages": []}):
        with pytest.raises(ValueError):
            run_study(tmp_path / "bad", **{"generator": gen, "valset": valset, **kw})


@pytest.mark.parametrize("steps", [3, 360.5, True])
def test_bad_steps_fail_before_any_work(gen, valset, tmp_path, steps):
    """A bad `steps` is a ValueError up front, not one error record per sample."""
    with pytest.raises(ValueError, match="steps must be an integer"):
        run_study(tmp_path / "bad", samples=2, generator=gen, workers=1, valset=valset,
                  steps=steps)
    assert not (tmp_path / "bad").exists()


def test_headlines_against_the_paper():
    rows = []
    for (s, c), (d, _, l, _) in PAPER_TABLE1.items():
        rows.append({"stage": "raw", "strategy": s, "condition": c, "dtw_median": d, "l_smooth_median": l})
    for s in STUDY_STRATEGIES:
        rows.append({"stage": "raw", "strategy": s, "condition": "random_mean", "dtw_median": 1.0,
                     "l_smooth_median": 1.0})
    h = {(x["name"], x["strategy"]): x for x in headlines(rows)}
    red = h["smooth_vs_random_l_smooth_reduction", "combined"]
    assert red["ours"] == red["paper"] == pytest.approx(1 - 0.026 / 0.294) and red["target"] == 0.91
    assert red["meets"] and red["shortfall"] == 0
    ratio = h["balanced_over_curve_l_smooth", "combined"]
    assert ratio["ours"] == pytest.approx(0.088 / 0.283) and ratio["meets"]
    gap = h["balanced_minus_curve_dtw", "combined"]
    assert gap["ours"] == pytest.approx(0.238) and gap["target"] == 0.24 and gap["meets"]
    assert h["combined_minus_affine_curve_dtw", "combined"]["ours"] == pytest.approx(-0.055)
    worse = [dict(r) for r in rows]
    for r in worse:
        if (r["strategy"], r["condition"]) == ("combined", "curve"):
            r["dtw_median"] = 1.5
    c = {(x["name"], x["strategy"]): x for x in headlines(worse)}["combined_curve_dtw", "combined"]
    assert not c["meets"] and c["shortfall"] == pytest.approx(1.5 - 0.96) and c["paper"] == 0.961


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "tiny.pt"
    torch.save({"config": TINY.to_dict(), "state_dict": tiny_model().state_dict()}, path)
    return path


def test_cli_evaluate_and_figures(study, model_file, tmp_path, capsys):
    out, _, _ = study
    args = ["evaluate", "--generator", "model", "--model", str(model_file), "--workers", "1",
            "--out", str(tmp_path)]
    assert main([*args, "--samples", str(N)]) == 0
    text = capsys.readouterr().out
    assert "combined: curve, median DTW" in text and "candidates/s" in text
    assert _outputs(tmp_path) == _outputs(out)  # the file's weights are the fixture's
    assert main([*args, "--figures", "1", "--strategies", "affine,crank"]) == 0
    text = capsys.readouterr().out
    fig = (tmp_path / "figure_1.txt").read_text()
    assert "Objective space: sample 1, affine pool" in fig and "Pareto front" in fig
    assert "Speed profiles of the picks: sample 1, crank pool" in fig and "\x1b" not in fig
    assert fig.strip() in text
    rows = {(r["strategy"], r["condition"]): r for r in _csv(out / "samples.csv")
            if r["sample"] == "1" and r["stage"] == "raw"}
    assert f"DTW {float(rows['affine', 'curve']['dtw']):.3f}" in fig
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        assert "PNG figures skipped" in text
    else:
        assert (tmp_path / "figure_1_objective.png").stat().st_size > 0
    for bad in (["--strategies", "affine,dense"], ["--alpha", "1.5"], ["--figures", "900"]):
        assert main([*args, *bad]) == 2
        assert capsys.readouterr().err.startswith("smoothsynth: ")
    if "retrieval" not in GENERATORS:
        assert main([*args, "--generator", "retrieval"]) == 2
        assert "not available" in capsys.readouterr().err


def test_product_default_generator_is_the_tuning_splits_choice():
    """The default generator is what engine.evaluation.choose_generator chose on the tuning
    split (its record is committed); never a validation-set choice."""
    from engine.evaluation.choose_generator import OUT
    from engine.options import DEFAULT_GENERATOR, GENERATORS

    record = json.loads(OUT.read_text())
    assert record["split"] == "tune" and record["n"] >= 100
    medians = {g: r["median_curve_dtw"] for g, r in record["generators"].items()}
    assert set(medians) == set(GENERATORS)
    assert record["choice"] == min(medians, key=medians.get) == DEFAULT_GENERATOR
    for r in record["generators"].values():
        assert r["median_curve_dtw"] == pytest.approx(float(np.median(r["curve_dtw"])))


def test_choose_generator_merge_joins_runs_and_chooses_again():
    from engine.evaluation.choose_generator import merge

    def run(**medians):
        return {"split": "tune", "n": 100, "refine": 3, "strategy": "combined", "dtw_mode": "plain",
                "generators": {g: {"median_curve_dtw": m, "curve_dtw": [m], "seconds": 1.0}
                               for g, m in medians.items()}}

    joined = merge([run(hybrid=0.23), run(retrieval=0.22, model=0.28)])
    assert list(joined["generators"]) == ["model", "retrieval", "hybrid"]
    assert joined["choice"] == "retrieval"
    other = run(model=0.2)
    other["n"] = 48
    with pytest.raises(ValueError, match="differ in n"):
        merge([run(hybrid=0.23), other])
