"""The MediaPipe person detector: landmarks + mask from one call, the joint mapping, the cache.

The accuracy tests run the detector on frames of the real Pose2Sim recording
(``../shared/data/pose2sim_demo``, skipped when absent) and compare with Pose2Sim's own
triangulated joints reprojected through the calibration.
"""

from __future__ import annotations

import urllib.request

import numpy as np
import pytest
from conftest import SHARED_DATA

from pfmocap.body.landmarks import HEAD_TOP_RATIO, MEDIAPIPE_POSE
from pfmocap.errors import ConfigError, PfmocapError, ShapeError
from pfmocap.io.joints import JOINT_NAMES
from pfmocap.observe import person
from pfmocap.observe.person import (
    LANDMARK_NAMES,
    PersonConfig,
    PersonDetector,
    PersonObservation,
    detect_session,
    landmarks_to_joints,
    person_cache_dir,
    person_camera_cache_dir,
    read_person_mask,
    read_person_observation,
)

DEMO = SHARED_DATA / "pose2sim_demo"
CAMS = ("cam01", "cam02", "cam03", "cam04")
N_FRAMES = 2
# joints whose landmark is the same anatomical point as Pose2Sim's keypoint
_SAME_POINT = [j for j, n in enumerate(JOINT_NAMES) if n not in ("head", "thorax")]


# ------------------------------------------------------------------ no data needed
def test_joint_mapping_is_the_trackers_rule():
    """One MediaPipe landmark -> joint rule: the detector's joints are the tracker's
    (body.landmarks.MEDIAPIPE_POSE), named landmarks, midpoints and the head-top extrapolation."""
    assert LANDMARK_NAMES == MEDIAPIPE_POSE.names
    rng = np.random.default_rng(0)
    lm = rng.normal(size=(4, 33, 3))
    vis = rng.uniform(size=(4, 33))
    j, conf = landmarks_to_joints(lm, vis)
    L = {n: i for i, n in enumerate(LANDMARK_NAMES)}
    pel = JOINT_NAMES.index("pelvis")
    np.testing.assert_allclose(j[:, pel], 0.5 * (lm[:, L["left_hip"]] + lm[:, L["right_hip"]]))
    np.testing.assert_allclose(conf[:, pel], np.minimum(vis[:, L["left_hip"]], vis[:, L["right_hip"]]))
    lw = JOINT_NAMES.index("l_wrist")  # the subject's left: MediaPipe's "left_*"
    np.testing.assert_array_equal(j[:, lw], lm[:, L["left_wrist"]])
    np.testing.assert_array_equal(j, MEDIAPIPE_POSE.to_joints(lm))
    ear = 0.5 * (lm[:, L["left_ear"]] + lm[:, L["right_ear"]])
    sh = 0.5 * (lm[:, L["left_shoulder"]] + lm[:, L["right_shoulder"]])
    np.testing.assert_allclose(j[:, JOINT_NAMES.index("head")], ear + HEAD_TOP_RATIO * (ear - sh))
    np.testing.assert_allclose(conf[:, JOINT_NAMES.index("head")],
                               vis[:, [L[n] for n in ("left_ear", "right_ear", "left_shoulder", "right_shoulder")]].min(axis=1))


def test_joint_mapping_nan_and_shapes():
    lm = np.zeros((33, 2))
    lm[person._L["right_knee"]] = np.nan
    j, conf = landmarks_to_joints(lm)
    rk = JOINT_NAMES.index("r_knee")
    assert np.isnan(j[rk]).all() and conf[rk] == 0.0
    assert np.isfinite(np.delete(j, rk, axis=0)).all() and (np.delete(conf, rk) == 1.0).all()
    with pytest.raises(ShapeError):
        landmarks_to_joints(np.zeros((32, 2)))
    with pytest.raises(ShapeError):
        landmarks_to_joints(np.zeros((33, 2)), np.zeros(30))


def test_config_refuses_models_that_would_download():
    with pytest.raises(ConfigError, match="model_complexity"):
        PersonConfig(model_complexity=2)
    with pytest.raises(ConfigError):
        PersonConfig(min_detection_confidence=1.5)


def test_missing_model_is_an_error_not_a_download(monkeypatch):
    monkeypatch.setattr(person, "_MODEL_FILES", ("modules/pose_landmark/nope.tflite",))
    with pytest.raises(PfmocapError, match="does not download"):
        PersonDetector()


def test_detector_never_touches_the_network(monkeypatch):
    def no_net(*a, **k):
        raise AssertionError("network access")

    monkeypatch.setattr(urllib.request, "urlopen", no_net)
    blank = np.full((240, 160, 3), 127, np.uint8)
    with PersonDetector() as det:
        obs = det.detect(blank)
        with pytest.raises(ShapeError):
            det.detect(np.zeros((10, 10), np.uint8))
    assert not obs.found and obs.mask is None
    assert np.isnan(obs.landmarks).all() and (obs.visibility == 0).all()
    with pytest.raises(PfmocapError, match="closed"):
        det.detect(blank)


def test_observation_checks_shapes():
    with pytest.raises(ShapeError):
        PersonObservation(np.zeros((15, 2)), np.zeros(33, np.float32))
    obs = PersonObservation(np.zeros((33, 2)), np.ones(33), np.zeros((4, 3), np.float64))
    assert obs.found and obs.mask.dtype == np.float32 and obs.visibility.dtype == np.float32


# ------------------------------------------------------------------ the real recording
def _demo():
    if not (DEMO / "balancing" / "videos").is_dir():
        pytest.skip(f"shared data {DEMO} is absent")
    return DEMO


def _read_video_frames(path, n):
    import cv2

    cap = cv2.VideoCapture(str(path))
    out = []
    for _ in range(n):
        ok, img = cap.read()
        assert ok, f"cannot read {path}"
        out.append(img)
    cap.release()
    return out


@pytest.fixture(scope="module")
def demo_detections():
    """Images, observations and reprojected Pose2Sim joints of the first frames of every camera."""
    d = _demo()
    from pfmocap.cameras.calibration import read_calibration
    from pfmocap.io.trc import POSE2SIM_JOINT_MAP, read_trc, trc_to_joints

    rig = read_calibration(d / "Calib.qca.txt")
    ref = trc_to_joints(read_trc(d / "reference" / "balancing_pose2sim_keypoints.trc"),
                        marker_map=POSE2SIM_JOINT_MAP)
    out = {}
    for ci, cam in enumerate(CAMS):
        imgs = _read_video_frames(d / "balancing" / "videos" / f"{cam}.mp4", N_FRAMES)
        with PersonDetector() as det:
            obs = [det.detect(img) for img in imgs]
        # principal point kept when a video is narrower than the calibration (1080 vs 1088)
        ref_uv = np.stack([rig[ci].project(ref.positions[f]) for f in range(N_FRAMES)])
        out[cam] = (imgs, obs, ref_uv)
    return out


def test_landmarks_project_near_pose2sim_joints(demo_detections):
    for cam, (imgs, obs, ref_uv) in demo_detections.items():
        for f, o in enumerate(obs):
            assert o.found, f"{cam} frame {f}: no person"
            assert o.mask.shape == imgs[f].shape[:2]
            j, _ = landmarks_to_joints(o.landmarks, o.visibility)
            err = np.linalg.norm(j - ref_uv[f], axis=1)[_SAME_POINT]
            # ~5.6 px per cm at 3 m: the two detectors' joint definitions differ by a few cm
            assert np.median(err) < 25.0, (cam, f, err.round())
            assert np.percentile(err, 90) < 70.0, (cam, f, err.round())
            # the subject's left is MediaPipe's left: swapping sides must be worse
            names = [JOINT_NAMES[k] for k in _SAME_POINT]
            swap = [names.index(n.replace("l_", "#").replace("r_", "l_").replace("#", "r_")) for n in names]
            err_sw = np.linalg.norm(j[_SAME_POINT][swap] - ref_uv[f][_SAME_POINT], axis=1)
            assert np.mean(err_sw) > np.mean(err), (cam, f)


def test_mask_is_the_subject_only(demo_detections):
    for cam, (imgs, obs, ref_uv) in demo_detections.items():
        for f, o in enumerate(obs):
            m = o.mask > 0.5
            H, W = m.shape
            # the body landmarks (shoulders .. ankles) that MediaPipe sees lie inside the mask
            lm = np.round(o.landmarks[11:29]).astype(int)
            vis = o.visibility[11:29] > 0.5
            ok = vis & (lm[:, 0] >= 0) & (lm[:, 0] < W) & (lm[:, 1] >= 0) & (lm[:, 1] < H)
            assert ok.sum() >= 8, (cam, f)
            inside = m[lm[ok, 1], lm[ok, 0]]
            assert inside.mean() >= 0.9, (cam, f, inside)
            # nothing far from the subject (another person stands in the background): the mask
            # lies in the box of the reprojected reference joints grown by 15 % of its height
            lo, hi = np.nanmin(ref_uv[f], axis=0), np.nanmax(ref_uv[f], axis=0)
            g = 0.15 * (hi[1] - lo[1])
            ys, xs = np.nonzero(m)
            near = (xs > lo[0] - g) & (xs < hi[0] + g) & (ys > lo[1] - g) & (ys < hi[1] + g)
            assert near.mean() > 0.995, (cam, f, 1 - near.mean())
            # and it is a body, not a box: a plausible part of the grown box
            box = (hi[0] - lo[0] + 2 * g) * (hi[1] - lo[1] + 2 * g)
            assert 0.08 < m.sum() / box < 0.7, (cam, f, m.sum() / box)


def _session_from_demo(tmp_path, n_frames, cams=("cam01", "cam03")):
    """A frames/ session of the first frames of two real cameras (sizes from the videos)."""
    import cv2

    from pfmocap.cameras.calibration import read_calibration, write_calibration_toml
    from pfmocap.cameras.camera import CameraRig
    from pfmocap.io.session import load_session, write_frame_png, write_session_toml

    d = _demo()
    rig = read_calibration(d / "Calib.qca.txt")
    root = tmp_path / "s"
    write_session_toml(root, fps=60.0, up="z", first=0, count=n_frames)
    out = []
    for cam in cams:
        imgs = _read_video_frames(d / "balancing" / "videos" / f"{cam}.mp4", n_frames)
        for f, img in enumerate(imgs):
            write_frame_png(root, cam, f, img)
        c = rig[f"cam_{cam[-2:]}"]
        out.append(c.replace(name=cam, size=(imgs[0].shape[1], imgs[0].shape[0])))
    write_calibration_toml(root / "calibration.toml", CameraRig(tuple(out)))
    assert cv2.imread(str(root / "frames" / cams[-1] / "000000.png")).shape == imgs[0].shape  # imgs: the last camera's
    return load_session(root)


def test_detect_session_caches_landmarks_and_masks(tmp_path, monkeypatch):
    s = _session_from_demo(tmp_path, 2)
    first = detect_session(s)
    assert first.landmarks.shape == (2, 2, 33, 2) and first.found.all()
    base = person_cache_dir(s)
    assert base == s.root / "cache" / "person"
    for cam in s.camera_names:
        d = person_camera_cache_dir(s, cam)
        assert d.parent == base and d.name.startswith(f"{cam}-")
        for f in range(2):
            assert (d / f"{f:06d}.npz").is_file() and (d / f"{f:06d}.png").is_file()

    # a second run reads the cache: the model is not called
    def boom(self, image):
        raise AssertionError("detector called although cached")

    monkeypatch.setattr(PersonDetector, "detect", boom)
    again = detect_session(s)
    np.testing.assert_array_equal(again.landmarks, first.landmarks)
    np.testing.assert_array_equal(again.visibility, first.visibility)
    m = read_person_mask(s, "cam01", 1)
    w, h = s.image_size("cam01")
    assert m.shape == (h, w) and m.dtype == np.float32 and 0.0 <= m.min() and m.max() <= 1.0
    obs = read_person_observation(s, "cam03", 0)
    np.testing.assert_array_equal(obs.landmarks, first.landmarks[1, 0])
    # the mask's joints: inside the mask
    j, _ = landmarks_to_joints(obs.landmarks)
    u, v = np.round(j[JOINT_NAMES.index("pelvis")]).astype(int)
    assert obs.mask[v, u] > 0.5
    monkeypatch.undo()

    # another configuration recomputes (the cache names its configuration)
    calls = []
    real = PersonDetector.detect

    def counting(self, image):
        calls.append(1)
        return real(self, image)

    monkeypatch.setattr(PersonDetector, "detect", counting)
    detect_session(s, PersonConfig(static_image_mode=True), cameras=["cam01"], frames=[0])
    assert len(calls) == 1
    assert not (base / "cam01" / "000001.npz").exists()  # the stale entry is gone


def test_person_observer_caches_and_restarts_on_gaps(tiny_session, monkeypatch):
    from pfmocap.io.session import load_session
    from pfmocap.observe.person import PersonObserver

    made = []

    class FakeDetector:
        """Finds a 'person' whose mask is the image's mean level; records the frames it saw."""

        def __init__(self, config):
            self.seen = []
            made.append(self)

        def detect(self, image):
            self.seen.append(int(image.mean()))
            m = np.full(image.shape[:2], image.mean() / 255.0, np.float32)
            return PersonObservation(np.zeros((33, 2)), np.ones(33), m)

        def close(self):
            pass

    monkeypatch.setattr(person, "PersonDetector", FakeDetector)
    s = load_session(tiny_session)
    with PersonObserver(s) as po:
        a = po.mask("c1", 0)
        po.mask("c1", 1)  # the next frame: the same detector (MediaPipe tracks)
        assert len(made) == 1 and len(made[0].seen) == 2
        po.mask("c2", 0)  # another camera: its own detector
        assert len(made) == 2
        po.observe("c1", 0, force=True)  # a jump back: a fresh detector
        assert len(made) == 3
        w, h = s.image_size("c1")
        assert a.shape == (h, w) and np.allclose(a, s.read_frame("c1", 0).mean() / 255.0, atol=1 / 255)
    # a new observer reads the cache: no detector
    with PersonObserver(s) as po:
        np.testing.assert_allclose(po.mask("c1", 1), s.read_frame("c1", 1).mean() / 255.0, atol=1 / 255)
        assert po.cached("c2", 2) is None
    assert len(made) == 3
    # the cache is keyed by the camera's frame files: a frame written anew is detected anew
    import os

    from pfmocap.io.session import write_frame_png

    write_frame_png(s.root, "c1", 1, np.full_like(s.read_frame("c1", 1), 9))
    os.utime(s.frame_path("c1", 1), ns=(1, 1))  # a different fingerprint even within one mtime tick
    with PersonObserver(s) as po:
        assert po.cached("c1", 0) is None  # the whole camera's entries went stale
        np.testing.assert_allclose(po.mask("c1", 1), 9 / 255.0, atol=1 / 255)
        assert po.cached("c2", 0) is not None  # the other camera's cache is kept
    assert len(made) == 4


def test_segment_person_masks_on_the_real_recording(tmp_path):
    """No plates: the automatic method is the person model; the subject's OpenPose keypoints
    (Pose2Sim's 2D detections) lie in the mask, the background person's do not."""
    import json

    import cv2

    from pfmocap.observe.segment import Segmenter

    s = _session_from_demo(tmp_path, 2, cams=("cam01", "cam02"))
    seg = Segmenter(s)
    for cam in s.camera_names:
        assert seg.method(cam) == "person"
        for f in range(2):
            m = seg.mask(cam, f)
            people = json.loads((DEMO / "balancing" / "pose2d" / f"{cam}_json" / f"{cam}.{f:04d}.json")
                                .read_text())["people"]
            assert len(people) == 2, "the background person is in OpenPose's detections of this view"
            kps = [np.array(p["pose_keypoints_2d"]).reshape(-1, 3) for p in people]
            kps = [k[k[:, 2] > 0.3] for k in kps]
            height = [np.ptp(k[:, 1]) for k in kps]
            sub, oth = kps[int(np.argmax(height))], kps[int(np.argmin(height))]
            # within 10 px of the mask (keypoints of feet and hands lie on its rim)
            near = cv2.dilate(m.astype(np.uint8), np.ones((21, 21), np.uint8)) > 0
            inside = [near[np.round(k[:, 1]).astype(int), np.round(k[:, 0]).astype(int)] for k in (sub, oth)]
            assert inside[0].mean() >= 0.9, (cam, f, inside[0].mean())
            assert inside[1].mean() == 0.0, (cam, f, inside[1].mean())
    seg.close()


def test_detector_start_up_lines_are_silenced(capfd, monkeypatch):
    """MediaPipe's native start-up lines (TFLite / absl on fd 2) do not reach the user; stderr
    works as before afterwards."""
    import sys

    monkeypatch.delenv("PFMOCAP_DEBUG", raising=False)
    blank = np.full((240, 160, 3), 127, np.uint8)
    with PersonDetector() as det:
        det.detect(blank)
        det.detect(blank)
    err = capfd.readouterr().err
    assert "Feedback manager" not in err and "XNNPACK" not in err, err
    print("still here", file=sys.stderr)
    assert "still here" in capfd.readouterr().err
