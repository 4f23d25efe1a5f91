"""The track / demo commands end to end (small budgets), and their error handling."""

import json
import tomllib

import numpy as np
from click.testing import CliRunner

from pfmocap.cli import main


def test_print_config_is_valid_toml_of_the_defaults():
    from pfmocap._config import from_dict
    from pfmocap.tracking import TrackConfig

    res = CliRunner().invoke(main, ["track", "--print-config"])
    assert res.exit_code == 0, res.output
    assert from_dict(TrackConfig, tomllib.loads(res.output)) == TrackConfig()


def test_print_plan_says_what_the_budget_buys(tmp_path):
    from pfmocap.synth import generate, preset

    generate(tmp_path / "s", preset("test", frames=2))
    res = CliRunner().invoke(main, ["track", str(tmp_path / "s"), "-o", str(tmp_path / "o"), "--print-plan",
                                    "--strategy", "ps"])
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert lines[0] == "budget 8000 evaluations per frame, reduced DOF (* = --strategy):"
    # the documented numbers (README, docs/configuration.md): 38 DOF at 8,000 evaluations
    assert lines[1:] == ["  hierarchical: 571 particles x 14 layers = 7994 of 8000 evaluations per frame",
                         "* ps: 307 particles x 26 layers = 8000 of 8000 evaluations per frame",
                         "  apf: 800 particles x 10 layers = 8000 of 8000 evaluations per frame",
                         "  sir: 800 particles x 10 layers = 8000 of 8000 evaluations per frame"]
    assert not (tmp_path / "o").exists()
    res = CliRunner().invoke(main, ["track", str(tmp_path / "s"), "-o", str(tmp_path / "o"), "--print-plan",
                                    "--budget", "20"])
    assert res.exit_code == 0 and "* hierarchical: budget 20 is too small" in res.output


def test_track_reports_a_bad_session_without_traceback(tmp_path):
    (tmp_path / "s").mkdir()
    res = CliRunner().invoke(main, ["track", str(tmp_path / "s"), "-o", str(tmp_path / "o")])
    assert res.exit_code != 0
    assert "session.toml" in res.output and "Traceback" not in res.output


def test_track_rejects_bad_frame_range(tmp_path):
    res = CliRunner().invoke(main, ["track", str(tmp_path), "-o", str(tmp_path / "o"), "--frames", "3-5"])
    assert res.exit_code != 0 and "A:B" in res.output


def test_demo_runs_the_whole_job(tmp_path):
    out = tmp_path / "demo"
    res = CliRunner().invoke(main, ["demo", "--out", str(out), "--frames", "3", "--budget", "180"])
    assert res.exit_code == 0, res.output
    ev = json.loads((out / "track" / "eval.json").read_text())
    assert ev["matched_frames"] == 3 and np.isfinite(ev["mean_mm"]) and ev["mean_mm"] > 0
    for name in ("joints.csv", "pose.csv", "motion.bvh", "run.toml", "error_per_frame.png",
                 "overlay_000002.png"):
        assert (out / "track" / name).is_file(), name
    assert "HumanEva error" in res.output and str(out / "track") in res.output


def test_track_device_cuda_without_a_gpu_is_one_line_before_any_work(tmp_path):
    import pytest

    from pfmocap.tracking.gpu import cuda_available

    if cuda_available():
        pytest.skip("a CUDA GPU (or the simulator) is usable here: --device cuda would run")
    res = CliRunner().invoke(main, ["track", str(tmp_path), "-o", str(tmp_path / "o"), "--device", "cuda"])
    assert res.exit_code != 0
    assert "engine.device = 'cuda'" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "o").exists()
