"""export.filtering: the zero-phase low-pass of a tracked output (pfmocap filter, eval --filter)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import FAST_TRACK_TOML, expect, run_cli

from pfmocap.errors import OutputError
from pfmocap.evaluate import evaluate_files
from pfmocap.export.filtering import filter_joints, lowpass, write_filtered
from pfmocap.io.joints import JointTable, read_joints_csv, write_joints_csv
from pfmocap.io.trc import joints_to_trc, read_trc, trc_to_joints, write_trc

FPS = 60.0


def _motion(n=120, seed=0):
    """Slow joint trajectories (0.5-1.5 Hz) and the same with 8 mm frame-to-frame jitter."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FPS
    freq = rng.uniform(0.5, 1.5, size=(1, 15, 3))
    phase = rng.uniform(0, 2 * np.pi, size=(1, 15, 3))
    slow = 0.2 * np.sin(2 * np.pi * freq * t[:, None, None] + phase) + np.linspace(0, 1.5, 15)[None, :, None]
    return slow, slow + rng.normal(scale=0.008, size=slow.shape)


@pytest.fixture
def out(tmp_path):
    slow, noisy = _motion()
    frames = np.arange(len(slow))
    o = tmp_path / "OUT"
    o.mkdir()
    write_joints_csv(o / "joints.csv", frames, noisy)
    A = np.array([[0.0, 1, 0], [-1, 0, 0], [0, 0, 1]])  # a model frame other than the world's
    write_trc(o / "joints.trc", joints_to_trc(JointTable(frames, noisy @ A.T), FPS))
    write_joints_csv(tmp_path / "gt.csv", frames, slow)
    return o, slow, noisy, A


def test_write_filtered_keeps_the_raw_files_and_removes_the_jitter(out):
    o, slow, noisy, A = out
    raw_csv, raw_trc = (o / "joints.csv").read_bytes(), (o / "joints.trc").read_bytes()
    paths = write_filtered(o, 6.0)
    assert [p.name for p in paths] == ["joints_filtered.csv", "joints_filtered.trc", "joints_filtered.c3d"]
    assert (o / "joints.csv").read_bytes() == raw_csv and (o / "joints.trc").read_bytes() == raw_trc
    f = read_joints_csv(o / "joints_filtered.csv").positions
    err_raw = np.linalg.norm(noisy - slow, axis=-1).mean()
    err_f = np.linalg.norm(f - slow, axis=-1).mean()
    assert err_f < 0.45 * err_raw
    # the TRC (model-frame axes) is filtered alike: the same joints rotated
    trc = read_trc(o / "joints_filtered.trc")
    assert trc.rate == FPS
    np.testing.assert_allclose(trc_to_joints(trc).positions, f @ A.T, atol=2e-5)


def test_filter_joints_is_lowpass_of_every_coordinate_and_refuses_gaps(out):
    _, _, noisy, _ = out
    t = JointTable(np.arange(len(noisy)), noisy)
    np.testing.assert_array_equal(filter_joints(t, FPS, 6.0).positions, lowpass(noisy, FPS, 6.0))
    with pytest.raises(OutputError, match="not consecutive"):
        filter_joints(JointTable(np.r_[0:10, 12:20], noisy[:18]), FPS, 6.0)


def test_eval_filter_scores_the_low_passed_prediction(out, tmp_path):
    o, slow, noisy, _ = out
    raw = evaluate_files(o, tmp_path / "gt.csv")
    filt = evaluate_files(o, tmp_path / "gt.csv", filter_hz=6.0)
    assert filt.mean < 0.5 * raw.mean and "low-passed at 6 Hz" in filt.note
    assert filt.mean == pytest.approx(np.linalg.norm(lowpass(noisy, FPS, 6.0) - slow, axis=-1).mean() * 1000,
                                      rel=1e-3)
    res = run_cli("eval", o, tmp_path / "gt.csv", "--filter", "6")
    expect(res, 0, "low-passed at 6 Hz")
    with pytest.raises(Exception, match="frame rate"):
        evaluate_files(o / "joints.csv", tmp_path / "gt.csv", filter_hz=6.0)


def test_filter_command(out):
    o, _, _, _ = out
    expect(run_cli("filter", o, "--cutoff", "8"), 0, "low-passed at 8 Hz (60 fps)", "joints_filtered.csv")
    assert (o / "joints_filtered.trc").is_file()
    expect(run_cli("filter", o, "--cutoff", "0"), 2, "--cutoff")
    (o / "joints.trc").unlink()
    expect(run_cli("filter", o), 1, "no joints.trc")


# ---- [output] filter_hz: written at the end of pfmocap track ------------------------------------

def test_filter_track_output_follows_the_config(out):
    from pfmocap.export.filtering import filter_track_output
    from pfmocap.tracking.config import OutputConfig, TrackConfig

    o, _, noisy, _ = out
    assert filter_track_output(o, TrackConfig(output=OutputConfig(filter_hz=0.0))) == []
    assert not (o / "joints_filtered.csv").exists()
    paths = filter_track_output(o, TrackConfig(output=OutputConfig(filter_hz=5.0)))
    assert [p.name for p in paths] == ["joints_filtered.csv", "joints_filtered.trc", "joints_filtered.c3d"]
    np.testing.assert_allclose(read_joints_csv(o / "joints_filtered.csv").positions, lowpass(noisy, FPS, 5.0),
                               atol=1e-6)  # joints.csv holds mm-rounded text
    np.testing.assert_allclose(read_joints_csv(o / "joints.csv").positions, noisy, atol=1e-6)  # raw kept
    assert TrackConfig().output.filter_hz == 6.0  # the default: the filtered files are written




def test_track_writes_the_filtered_joints_and_records_the_cut_off(tmp_path):
    from pfmocap._config import load_toml
    from pfmocap.synth import generate, preset

    s = tmp_path / "s"
    generate(s, preset("test", frames=3, seed=1))
    cfg = tmp_path / "fast.toml"
    cfg.write_text(FAST_TRACK_TOML)
    o = tmp_path / "o"
    expect(run_cli("track", s, "-o", o, "--config", cfg, "--no-progress"), 0,
           "low-passed at 6 Hz ([output] filter_hz; raw joints kept): joints_filtered.csv, joints_filtered.trc, joints_filtered.c3d")
    assert load_toml(o / "run.toml")["config"]["output"]["filter_hz"] == 6.0
    raw = read_joints_csv(o / "joints.csv")
    filt = read_joints_csv(o / "joints_filtered.csv")
    np.testing.assert_array_equal(filt.frames, raw.frames)
    fps = read_trc(o / "joints.trc").rate
    np.testing.assert_allclose(filt.positions, filter_joints(raw, fps, 6.0).positions, atol=1e-6)
    trc = trc_to_joints(read_trc(o / "joints_filtered.trc"))
    np.testing.assert_allclose(trc.positions, filter_joints(trc_to_joints(read_trc(o / "joints.trc")), fps,
                                                            6.0).positions, atol=1e-3)
    # off: no filtered files, 0 recorded
    cfg.write_text(FAST_TRACK_TOML + "filter_hz = 0\n")
    o2 = tmp_path / "o2"
    out2 = expect(run_cli("track", s, "-o", o2, "--config", cfg, "--no-progress"), 0, "tracked 3 frames")
    assert "low-passed" not in out2 and not (o2 / "joints_filtered.csv").exists()
    assert load_toml(o2 / "run.toml")["config"]["output"]["filter_hz"] == 0.0
    np.testing.assert_array_equal(read_joints_csv(o2 / "joints.csv").positions, raw.positions)  # raw unchanged
    cfg.write_text(FAST_TRACK_TOML + "filter_hz = -1\n")
    expect(run_cli("track", s, "-o", tmp_path / "o3", "--config", cfg, "--no-progress"), 1, "output.filter_hz must be >= 0")
