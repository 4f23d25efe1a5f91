"""Long runs in flat memory: the memory benchmark's pieces (forward-and-back session lengthening,
growth over the frame loop) and the tracker holding one frame's observation at a time."""

from __future__ import annotations

import gc
import weakref

import click
import numpy as np
import pytest

from pfmocap.bench.memory import (
    extend_pingpong,
    growth,
    pingpong_index,
    read_samples,
    write_samples,
)


def test_pingpong_plays_forward_then_back():
    assert pingpong_index(11, 4).tolist() == [0, 1, 2, 3, 2, 1, 0, 1, 2, 3, 2]
    assert pingpong_index(3, 1).tolist() == [0, 0, 0]
    idx = pingpong_index(2500, 120)
    assert idx.min() == 0 and idx.max() == 119 and np.abs(np.diff(idx)).max() == 1  # continuous motion


def test_growth_is_measured_over_the_frame_loop(tmp_path):
    """Start-up below frame 100 and the output writing after the last frame are not growth."""
    frames = np.r_[0, 0, np.arange(50, 2500, 50), 2499, 2500, 2500]
    rss = np.r_[10.0, 300.0, 400.0 + 0.004 * np.arange(50, 2500, 50), 409.996, 460.0, 420.0]
    samples = np.c_[np.arange(len(frames), dtype=float), frames, rss]
    g = growth(samples, 100)
    assert g["frames_from"] == 100 and g["frames_last"] == 2499  # the last frame's row ends the loop
    assert g["growth_mb"] == pytest.approx(0.004 * 2399)
    assert g["slope_mb_per_1000"] == pytest.approx(4.0)
    assert g["loop_peak_mb"] == pytest.approx(409.996) and g["peak_mb"] == 460.0 and g["end_mb"] == 420.0
    short = samples[:3]  # a run that never got past frame 50 once the end began
    with pytest.raises(click.ClickException, match="never reached frame 100"):
        growth(short, 100)
    back = read_samples(write_samples(tmp_path / "memory.csv", samples))
    np.testing.assert_allclose(back, samples, atol=0.005)


def test_extend_pingpong_makes_a_longer_session_that_reads_like_any_other(tmp_path):
    from pfmocap.io.session import load_session
    from pfmocap.synth import generate, preset

    root = tmp_path / "s"
    generate(root, preset("test", frames=4, backgrounds=1))
    short = load_session(root)
    originals = {f: short.read_frame(short.camera_names[0], f) for f in range(4)}
    gt4 = short.groundtruth.positions.copy()
    extend_pingpong(root, 9)
    s = load_session(root)
    assert list(s.frame_indices) == list(range(9))
    src = pingpong_index(9, 4)
    for k in range(9):
        np.testing.assert_array_equal(s.read_frame(s.camera_names[0], k), originals[src[k]])
        np.testing.assert_array_equal(s.read_gt_mask(s.camera_names[-1], k),
                                      short.read_gt_mask(short.camera_names[-1], src[k]))
    np.testing.assert_allclose(s.groundtruth.positions, gt4[src])


def test_the_tracker_holds_one_frames_masks_at_a_time(tmp_path, monkeypatch):
    """Frames are read from disk as they are tracked and dropped after: no mask array outlives
    the next frame, so memory cannot grow with the frame count through the observations."""
    from pfmocap._config import from_dict
    from pfmocap.io.session import load_session
    from pfmocap.synth import generate, preset
    from pfmocap.tracking import TrackConfig, track
    from pfmocap.tracking.frames import ObservationSource

    root = tmp_path / "s"
    generate(root, preset("test", frames=8, backgrounds=1))
    alive: list = []
    most = []
    read = ObservationSource.foreground

    def counted(self, frame):
        gc.collect()
        most.append(sum(r() is not None for r in alive))
        out = read(self, frame)
        alive.append(weakref.ref(out))
        return out

    monkeypatch.setattr(ObservationSource, "foreground", counted)
    cfg = from_dict(TrackConfig, {"budget": 80, "masks": "groundtruth", "init": {"passes": 1},
                                 "output": {"overlays": False}})
    res = track(load_session(root), tmp_path / "out", cfg, progress=False)
    assert len(res.frames) == 8 and len(alive) >= 8
    assert max(most) <= 2, most  # the previous frame's masks at most (its score is still referenced)
