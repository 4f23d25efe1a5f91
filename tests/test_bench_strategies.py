"""The strategy benchmark's configurations and tables (one budget and the plan it buys, engine
variants, stages, naive units, the systematic part of the error, per body part); the benchmark
itself is run by hand (``pfmocap bench strategies``), never timed in tests (the end-to-end test
runs 2 tiny frames)."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from pfmocap.bench.strategies import (
    PARTS,
    STAGES,
    BenchRun,
    default_runs,
    joint_errors,
    part_table,
    run_config,
    summarize,
)
from pfmocap.cli import main
from pfmocap.io.joints import JOINT_NAMES
from pfmocap.tracking.config import SizeConfig


def test_engine_variants_reach_the_config():
    runs = {r.name: r for r in default_runs()}
    assert run_config(runs["hierarchical"], 0, 8000).engine.incremental
    assert not run_config(runs["hierarchical full render"], 0, 8000).engine.incremental
    assert run_config(runs["hierarchical torso 1/2"], 1, 8000).engine.torso_scale == 2
    assert run_config(runs["hierarchical torso 1/4"], 1, 8000).engine.torso_scale == 4
    assert run_config(runs["hierarchical 1/4 budget"], 0, 8000).budget == 2000
    joints_only = run_config(runs["hierarchical joints size"], 0, 8000)
    assert joints_only.size.frames == 0 and run_config(runs["hierarchical"], 0, 8000).size == SizeConfig()
    assert joints_only.size.modes == SizeConfig().modes  # only the window is set, the rest is the default


def test_run_config_sets_the_budget_only():
    full = run_config(BenchRun("h", "hierarchical", "reduced"), 2, 8000)
    apf = run_config(BenchRun("a", "apf", "full", overrides=(("variant", "covariance"),)), 0, 6000)
    assert (full.budget, apf.budget) == (8000, 6000)
    assert full.seed == 2 and apf.dof == "full" and apf.apf.variant == "covariance"


def _result(name, seed, mean, per_joint=None, offset=None, stages=None):
    stages = stages or dict.fromkeys(STAGES, 0.1)
    return {"name": name, "seed": seed, "mean_mm": mean, "median_mm": 40.0, "offset_corrected_mm": 20.0,
            "lost_fraction": 0.0, "budget": 8000, "particles": 571, "layers": 14, "dof": "reduced",
            "seconds_per_frame": sum(stages.values()), "stage_s_per_frame": stages,
            "per_joint_mm": per_joint, "per_joint_offset_mm": offset}


def test_summary_quotes_naive_renders_and_stages():
    runs = [r for r in default_runs() if r.name in ("hierarchical", "hierarchical torso 1/2")]
    rng = np.random.default_rng(0)
    results = []
    for run in runs:
        for seed in range(2):
            stages = dict(zip(STAGES, rng.uniform(0.01, 0.3, len(STAGES)).tolist()))
            results.append(_result(run.name, seed, rng.uniform(30, 60), stages=stages))
    table, summary = summarize(results, runs, naive_s=0.002)
    for run in runs:
        rs = [r for r in results if r["name"] == run.name]
        s = summary[run.name]
        spf = float(np.median([r["seconds_per_frame"] for r in rs]))
        assert np.isclose(s["naive_renders_per_frame"], spf / 0.002)
        for k in STAGES:
            assert np.isclose(s["stage_s_per_frame"][k], np.median([r["stage_s_per_frame"][k] for r in rs]))
        assert f"| {spf / 0.002:.0f} |" in table
    assert "naive renders/frame" in table.splitlines()[0]
    assert "| 571 x 14 |" in table and "particles x layers" in table.splitlines()[0]
    _, no_naive = summarize(results, runs)
    assert np.isnan(no_naive["hierarchical"]["naive_renders_per_frame"])
    # a run's own naive timing (its worker, the same load) wins over the main process's
    own = [dict(r, naive_s_per_render=0.001 * (1 + r["seed"])) for r in results]
    _, s_own = summarize(own, runs, naive_s=0.002)
    for run in runs:
        rs = [r for r in own if r["name"] == run.name]
        want = np.median([r["seconds_per_frame"] / r["naive_s_per_render"] for r in rs])
        assert np.isclose(s_own[run.name]["naive_renders_per_frame"], want)


def test_joint_errors_split_a_constant_offset_from_the_noise():
    rng = np.random.default_rng(0)
    gt = rng.normal(size=(40, 15, 3))
    noise = rng.normal(scale=0.01, size=gt.shape)
    off = np.zeros((15, 3))
    off[1] = (0.0, 0.0, 0.05)  # the thorax 5 cm too high in every frame (1.6 cm noise: ~33 mm more)
    e = joint_errors(gt + off + noise, gt)
    plain = joint_errors(gt + noise, gt)
    # removing each joint's mean offset removes a constant one exactly
    np.testing.assert_allclose(e["corrected"], plain["corrected"], atol=1e-9)
    assert e["systematic"][1] > 30.0 and max(np.delete(e["systematic"], 1)) < 3.0
    np.testing.assert_allclose(np.array(e["mean"]) - e["corrected"], e["systematic"])
    gt[3, 4] = np.nan  # an unknown joint in one frame is skipped, not NaN everywhere
    assert np.isfinite(joint_errors(gt + noise, gt)["mean"]).all()


def test_summary_reports_the_systematic_part():
    def run(seed, sysm):
        return {"name": "hierarchical", "seed": seed, "mean_mm": 30.0 + sysm, "median_mm": 29.0,
                "offset_corrected_mm": 30.0, "lost_fraction": 0.0, "seconds_per_frame": 1.0, "budget": 8000,
                "particles": 571, "layers": 14, "dof": "reduced", "systematic_mm": sysm,
                "joints_mm": {"systematic": [sysm] * 15, "mean": [0.0] * 15, "corrected": [0.0] * 15}}

    table, summary = summarize([run(0, 8.0), run(1, 12.0)], [BenchRun("hierarchical", "hierarchical", "reduced")])
    assert summary["hierarchical"]["systematic_mm"] == pytest.approx((10.0, 2.0))
    assert summary["hierarchical"]["joint_systematic_mm"] == pytest.approx([10.0] * 15)
    assert "| 10.0 ± 2.0 |" in table and "Systematic part per joint" in table and "l_knee" in table


def test_part_table_averages_joints_of_a_part_and_seeds():
    rng = np.random.default_rng(0)
    runs = [BenchRun("hierarchical", "hierarchical", "reduced"), BenchRun("ps", "ps", "reduced")]
    results = [_result("hierarchical", seed, 40.0 + seed, dict(zip(JOINT_NAMES, rng.uniform(10, 90, 15))),
                       dict(zip(JOINT_NAMES, rng.uniform(0, 10, 15)))) for seed in (1, 0)]
    table = part_table(results, runs).splitlines()
    assert len(table) == 3  # header, rule, one configuration (ps has no result)
    cells = [c.strip() for c in table[2].split("|")[1:-1]]
    arm = np.mean([[r["per_joint_mm"][j] for j in PARTS["right arm"]] for r in results])
    arm_off = np.mean([[r["per_joint_offset_mm"][j] for j in PARTS["right arm"]] for r in results])
    assert cells[0] == "hierarchical" and cells[3] == f"{arm:.1f} ({arm_off:.1f})"
    assert cells[-1] == "40.0 / 41.0"  # seed order


def test_bench_strategies_end_to_end(tmp_path):
    from pfmocap.synth import generate, preset

    generate(tmp_path / "s", preset("test", frames=2))
    res = CliRunner().invoke(main, ["bench", "strategies", "--session", str(tmp_path / "s"), "--out",
                                    str(tmp_path / "b"), "--seeds", "1", "--budget", "300", "--only", "ps",
                                    "--jobs", "1"])
    assert res.exit_code == 0, res.output
    md = (tmp_path / "b" / "results.md").read_text()
    # 13 partitions x 2 layers at 38 DOF: 11 particles per layer, the last takes the remainder
    assert "| ps | reduced | 300 | 11 x 26 |" in md and "Per body part" in md
    run = json.loads((tmp_path / "b" / "results.json").read_text())["runs"][0]
    assert set(run["per_joint_mm"]) == set(JOINT_NAMES) and run["particles"] * run["layers"] <= 300
