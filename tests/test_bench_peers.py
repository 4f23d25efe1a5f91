"""bench peers: the 2D-keypoint + triangulation peer (gap filling, Butterworth filter, the
pipeline on known joints) and its summary."""

import numpy as np
import pytest

from pfmocap.bench.peers import (
    POSE2SIM_ORDER,
    fill_gaps,
    keypoint_peer,
    lowpass,
    pose2sim_butterworth,
    summarize,
)
from pfmocap.body.landmarks import HUMANEVA_JOINTS
from pfmocap.errors import ShapeError
from pfmocap.evaluate import humaneva_error


def test_fill_gaps_interpolates_short_gaps_only():
    F = 30
    t = np.arange(F, dtype=float)
    x = np.stack([t, 2 * t + 1, -t], axis=-1)[:, None, :].repeat(2, axis=1)  # (F, 2, 3) lines
    y = x.copy()
    y[5:8, 0] = np.nan  # a 3-frame gap: filled exactly (linear data)
    y[12:24, 1] = np.nan  # 12 frames: longer than max_gap, kept unknown
    y[:2, 0, 0] = np.nan  # the start: no frame before it, kept unknown
    out = fill_gaps(y, max_gap=10)
    np.testing.assert_allclose(out[5:8, 0], x[5:8, 0])
    assert np.isnan(out[12:24, 1]).all() and np.isnan(out[:2, 0, 0]).all()
    known = np.isfinite(y)
    np.testing.assert_array_equal(out[known], y[known])  # known values untouched
    assert np.isnan(y[5:8, 0]).all()  # the input is not modified
    with pytest.raises(ShapeError):
        fill_gaps(np.zeros((4, 3)), 2)


def test_lowpass_keeps_slow_motion_removes_fast_jitter_and_respects_gaps():
    fps, F = 60.0, 240
    t = np.arange(F) / fps
    slow = np.sin(2 * np.pi * 1.0 * t)  # 1 Hz: the motion
    fast = 0.2 * np.sin(2 * np.pi * 20.0 * t)  # 20 Hz: jitter
    x = np.zeros((F, 1, 3))
    x[:, 0, 0] = slow + fast
    x[:, 0, 1] = 0.7  # constant
    x[100:110, 0, 2] = np.nan
    out = lowpass(x, fps, 6.0)
    inner = slice(20, F - 20)  # away from the ends
    assert np.abs(out[inner, 0, 0] - slow[inner]).max() < 0.02 < np.abs(fast).max()
    np.testing.assert_allclose(out[:, 0, 1], 0.7, atol=1e-12)
    assert np.isnan(out[100:110, 0, 2]).all() and np.isfinite(out[:100, 0, 2]).all()
    np.testing.assert_array_equal(lowpass(x, 10.0, 6.0), x)  # cut-off above Nyquist: unchanged


def test_the_peer_filters_as_pose2sim_butter_order_2_forward_and_backward():
    """Pose2Sim's "order 4" = scipy's butter(2) + filtfilt (its butterworth_filter_1d), not
    pfmocap's own filter (butter(4) + filtfilt); runs split at NaN, short runs unfiltered."""
    from scipy.signal import butter, filtfilt

    from pfmocap.export.filtering import FILTER_ORDER

    rng = np.random.default_rng(4)
    fps, F = 60.0, 200
    x = np.cumsum(rng.normal(size=(F, 2, 3)), axis=0)
    x[50:53, 1, 2] = np.nan  # a gap: two runs of 50 and 147 frames
    x[190:, 0, 0] = np.nan
    x[185, 0, 0] = np.nan  # a run of 4 frames (185 < k < 190): too short, left as is
    assert POSE2SIM_ORDER == 4
    b, a = butter(2, 6.0 / (0.5 * fps), "low", analog=False)
    pad = 3 * max(len(a), len(b))
    expected = x.copy()
    for j in range(2):
        for d in range(3):
            v = x[:, j, d]
            ok = np.isfinite(v)
            idx = np.flatnonzero(ok)
            for run in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1):
                if len(run) > pad:
                    expected[run, j, d] = filtfilt(b, a, v[run])
    got = pose2sim_butterworth(x, fps, 6.0)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(got[186:190, 0, 0], x[186:190, 0, 0])
    assert np.isnan(got[50:53, 1, 2]).all()
    # pfmocap's own filter is another one (design order 4): it damps 6 Hz more
    assert FILTER_ORDER == 4 and not np.allclose(lowpass(x, fps, 6.0), got, equal_nan=True)


class _Projected:
    """Ground-truth joints projected into every camera; at frame ``one_view_at`` only camera 0
    sees the subject (too few views to triangulate)."""

    def __init__(self, session, one_view_at=None):
        self.session, self.one_view_at = session, one_view_at

    def __call__(self, frames):
        gt = self.session.groundtruth
        C = len(self.session.rig)
        uv = np.full((C, len(frames), 15, 2), np.nan)
        vis = np.zeros((C, len(frames), 15))
        for c, cam in enumerate(self.session.rig):
            for k, f in enumerate(frames):
                if int(f) == self.one_view_at and c != 0:
                    continue
                uv[c, k] = cam.project(gt.positions[int(f)])
                vis[c, k] = 0.9
        return uv, vis


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    from pfmocap.io.session import load_session
    from pfmocap.synth import generate, preset

    root = tmp_path_factory.mktemp("peers") / "s"
    generate(root, preset("test", scene="lab", motion="walk", frames=6, fps=30.0, seed=3, backgrounds=1))
    return load_session(root)


def test_keypoint_peer_recovers_projected_joints_and_fills_a_frame_seen_once(session):
    gt = session.groundtruth
    frames, joints, spf = keypoint_peer(session, detect=_Projected(session), layout=HUMANEVA_JOINTS,
                                        cutoff_hz=100.0)  # no filter: exact triangulation
    np.testing.assert_array_equal(frames, session.frame_indices)
    assert humaneva_error(joints, gt.positions[frames]).mean < 1.0 and spf >= 0
    _, gapped, _ = keypoint_peer(session, detect=_Projected(session, one_view_at=2), layout=HUMANEVA_JOINTS,
                                 cutoff_hz=100.0)
    assert np.isfinite(gapped).all()  # frame 2 (one view) interpolated from its neighbours
    expected = 0.5 * (joints[1] + joints[3])
    np.testing.assert_allclose(gapped[2], expected, atol=1e-9)
    _, unfilled, _ = keypoint_peer(session, detect=_Projected(session, one_view_at=2), layout=HUMANEVA_JOINTS,
                                   cutoff_hz=100.0, max_gap=0)
    assert np.isnan(unfilled[2]).all() and np.isfinite(np.delete(unfilled, 2, axis=0)).all()


def test_summary_compares_each_pfmocap_method_with_the_peer():
    def run(method, seed, mean, corr):
        return {"preset": "kitchen-reach", "method": method, "seed": seed, "frames": [0, 1],
                "per_frame_mm": [mean, mean], "mean_mm": mean, "median_mm": mean, "offset_corrected_mm": corr,
                "lost_fraction": 0.0, "coverage": 1.0, "seconds_per_frame": 0.5}

    table, summary = summarize([run("pfmocap", 0, 40.0, 20.0), run("pfmocap", 1, 50.0, 30.0),
                                run("keypoints", 0, 60.0, 22.0)])
    assert summary["kitchen-reach"]["pfmocap"]["offset_corrected_mm"] == (25.0, 5.0)
    assert "pfmocap - keypoints: offset-corrected +3.0 mm, mean -15.0 mm (the peer better" in table


def test_bench_peers_command_writes_the_table(tmp_path):
    """End to end on a tiny session: both kinds of method run in workers, the table compares them."""
    import json

    from conftest import run_cli

    out = tmp_path / "peers"
    r = run_cli("bench", "peers", "--out", out, "--frames", 4, "--scale", 4, "--budget", 60, "--jobs", 1,
                "--presets", "humaneva-walk", "--methods", "pfmocap", "--methods", "keypoints")
    assert r.exit_code == 0, r.output
    runs = json.loads((out / "results.json").read_text())["runs"]
    assert sorted(x["method"] for x in runs) == ["keypoints", "pfmocap"]
    pf = next(x for x in runs if x["method"] == "pfmocap")
    assert pf["coverage"] == 1.0 and np.isfinite(pf["mean_mm"]) and len(pf["per_frame_mm"]) == 4
    assert "| humaneva-walk | pfmocap |" in (out / "results.md").read_text()
    import cv2

    img = cv2.imread(str(out / "error_per_frame.png"))
    assert img is not None and img.shape[0] > 100 and img.std() > 0  # a picture, not an empty canvas
