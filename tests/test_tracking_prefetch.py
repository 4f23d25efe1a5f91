"""Reading the next frame ahead (``engine.prefetch``): the same masks and images, the same poses."""

from __future__ import annotations

import numpy as np
import pytest

from pfmocap.io.session import load_session
from pfmocap.observe.segment import Segmenter
from pfmocap.tracking import TrackConfig
from pfmocap.tracking.config import EngineConfig, InitConfig, OutputConfig
from pfmocap.tracking.frames import ObservationSource
from pfmocap.tracking.tracker import Tracker

SMALL = {"budget": 120, "init": InitConfig(passes=1), "output": OutputConfig(overlays=False)}


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    from pfmocap.synth import generate, preset

    root = tmp_path_factory.mktemp("prefetch") / "s"
    generate(root, preset("test", frames=4, fps=10.0, seed=5))
    return load_session(root)


def test_ground_truth_masks_read_ahead_are_the_masks(session):
    src = ObservationSource(session, "groundtruth")
    src.prefetch(2, images=True)
    assert src._ahead[0] == 2
    got = src.foreground(2)
    assert src._ahead is None  # taken
    np.testing.assert_array_equal(got, ObservationSource(session, "groundtruth").foreground(2))
    assert {n: f for n, (f, _) in session._ahead.items()} == {n: 2 for n in session.camera_names}
    for c in session.camera_names:
        np.testing.assert_array_equal(session.read_frame(c, 2), session._decode(c, 2))
    assert session._ahead == {}
    src.close()
    assert src._pool is None


def test_cached_masks_only_after_the_cache_is_checked(session):
    from pfmocap.observe.segment import mask_path

    seg = Segmenter(session)
    assert seg.cached_frame_masks(1) is None  # the cache is not checked yet: nothing read
    want = seg.frame_masks(1)  # checks the cache, computes and writes frame 1's masks (or reads them)
    np.testing.assert_array_equal(seg.cached_frame_masks(1), want)
    mask_path(session, session.camera_names[0], 1).unlink()
    assert seg.cached_frame_masks(1) is None  # one camera's mask missing: not read ahead (segmented later)


@pytest.mark.parametrize("masks, observation", [("groundtruth", "full"), ("segment", "static")])
def test_prefetch_changes_no_pose(session, tmp_path, monkeypatch, masks, observation):
    reads = []
    orig = ObservationSource._read_ahead

    def spy(self, frame, images):
        reads.append((frame, images))
        return orig(self, frame, images)

    monkeypatch.setattr(ObservationSource, "_read_ahead", spy)
    poses = {}
    for on in (False, True):
        cfg = TrackConfig(**SMALL, masks=masks, observation=observation, engine=EngineConfig(prefetch=on))
        res = Tracker(session, tmp_path / f"{on}", cfg).run(progress=False)
        poses[on] = res.poses
        assert (tmp_path / f"{on}" / "pose.csv").is_file()
    assert reads == [(f, observation == "full") for f in (1, 2, 3)]
    np.testing.assert_array_equal(poses[True], poses[False])
    assert (tmp_path / "True" / "pose.csv").read_bytes() == (tmp_path / "False" / "pose.csv").read_bytes()


def test_images_read_ahead_again_once_the_capture_is_there(tmp_path):
    """A video capture not yet at the frame is left alone; ``prefetch_images`` tries again after
    the current frame's images were read (a fresh run's first frame reads them when it learns)."""
    import shutil

    import cv2
    from conftest import TINY_CAMERAS, TINY_SIZE, make_tiny_session, tiny_frame

    root = tmp_path / "v"
    make_tiny_session(root, count=3)
    shutil.rmtree(root / "frames")
    (root / "videos").mkdir()
    for c, n in enumerate(TINY_CAMERAS):
        vw = cv2.VideoWriter(str(root / "videos" / f"{n}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, TINY_SIZE)
        for f in range(3):
            vw.write(tiny_frame(c, f))
        vw.release()
    s = load_session(root)
    want = load_session(root)
    src = ObservationSource(s, "segment")
    src.prefetch(1, images=True)
    src._ahead[1].result()
    assert s._ahead == {}  # no capture open yet: nothing read
    first = [s.read_frame(c, 0) for c in s.camera_names]
    src.prefetch_images(1).result()
    src.close()
    assert {n: f for n, (f, _) in s._ahead.items()} == {n: 1 for n in s.camera_names}
    for c, img in zip(s.camera_names, first):
        np.testing.assert_array_equal(img, want.read_frame(c, 0))
        np.testing.assert_array_equal(s.read_frame(c, 1), want.read_frame(c, 1))
    s.close()
    want.close()
