"""The strategy benchmark's configurations and table (engine variants, stages, naive units);
the benchmark itself is run by hand (``pfmocap bench strategies``), never timed in tests."""

import numpy as np

from pfmocap.bench.strategies import STAGES, default_runs, run_config, summarize


def test_engine_variants_reach_the_config():
    runs = {r.name: r for r in default_runs()}
    assert run_config(runs["hierarchical"], 0, 800, 10).engine.incremental
    assert not run_config(runs["hierarchical full render"], 0, 800, 10).engine.incremental
    assert run_config(runs["hierarchical torso 1/2"], 1, 800, 10).engine.torso_scale == 2
    assert run_config(runs["hierarchical torso 1/4"], 1, 800, 10).engine.torso_scale == 4
    assert run_config(runs["hierarchical 1/4 budget"], 0, 800, 10).budget == 2000


def test_summary_quotes_naive_renders_and_stages():
    runs = [r for r in default_runs() if r.name in ("hierarchical", "hierarchical torso 1/2")]
    rng = np.random.default_rng(0)
    results = []
    for run in runs:
        for seed in range(2):
            stages = dict(zip(STAGES, rng.uniform(0.01, 0.3, len(STAGES)).tolist()))
            results.append({"name": run.name, "seed": seed, "mean_mm": rng.uniform(30, 60), "median_mm": 40.0,
                            "offset_corrected_mm": 20.0, "lost_fraction": 0.0, "budget": 8000, "dof": "reduced",
                            "seconds_per_frame": sum(stages.values()), "stage_s_per_frame": stages})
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
    _, no_naive = summarize(results, runs)
    assert np.isnan(no_naive["hierarchical"]["naive_renders_per_frame"])
    # a run's own naive timing (its worker, the same load) wins over the main process's
    own = [dict(r, naive_s_per_render=0.001 * (1 + r["seed"])) for r in results]
    _, s_own = summarize(own, runs, naive_s=0.002)
    for run in runs:
        rs = [r for r in own if r["name"] == run.name]
        want = np.median([r["seconds_per_frame"] / r["naive_s_per_render"] for r in rs])
        assert np.isclose(s_own[run.name]["naive_renders_per_frame"], want)
