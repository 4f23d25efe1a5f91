"""Detector landmarks -> 15 joints: the MediaPipe rule, robust triangulation of a frame, errors."""

from __future__ import annotations

import numpy as np
import pytest

from pfmocap.body.landmarks import (
    HEAD_TOP_RATIO,
    HUMANEVA_JOINTS,
    MEDIAPIPE_POSE,
    landmark_layout,
    seen_views,
    triangulate_joints,
)
from pfmocap.cameras import Camera, CameraRig
from pfmocap.errors import SessionError, ShapeError
from pfmocap.io.joints import JOINT_NAMES

J = {n: i for i, n in enumerate(JOINT_NAMES)}
JOINTS = np.array([
    [0.0, 0.0, 0.94], [0.0, 0.0, 1.40], [0.02, 0.0, 1.74],  # pelvis, thorax: hip / shoulder midpoints
    [0.0, 0.19, 1.40], [0.05, 0.22, 1.12], [0.15, 0.20, 0.90],
    [0.0, -0.19, 1.40], [-0.04, -0.23, 1.11], [0.02, -0.24, 0.86],
    [0.0, 0.09, 0.94], [0.06, 0.10, 0.52], [0.0, 0.11, 0.08],
    [0.0, -0.09, 0.94], [0.02, -0.10, 0.52], [-0.05, -0.11, 0.09],
])


def look_at(name, eye, target, size=(1080, 1920), f=1500.0) -> Camera:
    eye, target, up = (np.asarray(v, float) for v in (eye, target, (0, 0, 1)))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    K = np.array([[f, 0, size[0] / 2 - 0.5], [0, f, size[1] / 2 - 0.5], [0, 0, 1]])
    return Camera(name, size, K, (-0.2, 0.05, 0, 0, 0), R, -R @ eye)


@pytest.fixture
def rig() -> CameraRig:
    angles = np.deg2rad([20, 110, 200, 290])
    return CameraRig(tuple(look_at(f"cam0{i + 1}", (3.5 * np.cos(a), 3.5 * np.sin(a), 1.2), (0, 0, 0.95))
                           for i, a in enumerate(angles)))


def mediapipe_landmarks(joints: np.ndarray) -> np.ndarray:
    """33 MediaPipe-like landmarks whose rule gives exactly ``joints`` (face, hands, feet nearby)."""
    p = np.full((33, 3), np.nan)
    name = {n: i for i, n in enumerate(MEDIAPIPE_POSE.names)}
    for side, s in (("left", "l"), ("right", "r")):
        for lm, jn in (("shoulder", "shoulder"), ("elbow", "elbow"), ("wrist", "wrist"), ("hip", "hip"),
                       ("knee", "knee"), ("ankle", "ankle")):
            p[name[f"{side}_{lm}"]] = joints[J[f"{s}_{jn}"]]
    sh = 0.5 * (p[11] + p[12])
    ear = (joints[J["head"]] + HEAD_TOP_RATIO * sh) / (1.0 + HEAD_TOP_RATIO)
    lateral = np.array([0.0, 0.075, 0.0])
    p[name["left_ear"]], p[name["right_ear"]] = ear + lateral, ear - lateral
    face = ear + [0.09, 0.0, 0.02]
    for i, n in enumerate(MEDIAPIPE_POSE.names[:11]):
        if "ear" not in n:
            p[i] = face + [0.0, 0.03 * (1 if "left" in n else -1 if "right" in n else 0), 0.01 * (i % 3)]
    for side, s in (("left", "l"), ("right", "r")):
        w = joints[J[f"{s}_wrist"]]
        for k, lm in enumerate(("pinky", "index", "thumb")):
            p[name[f"{side}_{lm}"]] = w + [0.03 * k, 0.0, -0.07]
        a = joints[J[f"{s}_ankle"]]
        p[name[f"{side}_heel"]] = a + [-0.05, 0.0, -0.05]
        p[name[f"{side}_foot_index"]] = a + [0.17, 0.0, -0.07]
    assert np.all(np.isfinite(p))
    return p


def test_layouts_and_pairs():
    assert MEDIAPIPE_POSE.n == 33 and HUMANEVA_JOINTS.n == 15
    assert landmark_layout("mediapipe33") is MEDIAPIPE_POSE and landmark_layout("joints15") is HUMANEVA_JOINTS
    with pytest.raises(ValueError):
        landmark_layout("coco17")
    for la in (MEDIAPIPE_POSE, HUMANEVA_JOINTS):
        flat = [k for p in la.swap_pairs for k in p]
        assert len(flat) == len(set(flat))
        for i, j in la.swap_pairs:  # each pair is a left name and its mirror on the right
            a, b = la.names[i], la.names[j]
            mirror = a.replace("left", "right") if la is MEDIAPIPE_POSE else "r" + a[1:]
            assert "left" in a or a.startswith("l_")
            assert b == mirror
    assert len(MEDIAPIPE_POSE.swap_pairs) == 16 and len(HUMANEVA_JOINTS.swap_pairs) == 6


def test_mediapipe_rule():
    p = mediapipe_landmarks(JOINTS)
    np.testing.assert_allclose(MEDIAPIPE_POSE.to_joints(p), JOINTS, atol=1e-12)
    np.testing.assert_allclose(HUMANEVA_JOINTS.to_joints(JOINTS), JOINTS)
    # batched, and NaN propagates only to the joints that use the landmark
    q = np.stack([p, p])
    q[1, 7] = np.nan  # left ear
    out = MEDIAPIPE_POSE.to_joints(q)
    assert out.shape == (2, 15, 3)
    assert np.isnan(out[1, J["head"]]).all() and np.isfinite(np.delete(out[1], J["head"], axis=0)).all()
    with pytest.raises(ShapeError):
        MEDIAPIPE_POSE.to_joints(np.zeros((15, 3)))


def test_rule_on_pixels_matches_projected_joints(rig):
    p = mediapipe_landmarks(JOINTS)
    uv = rig.project(p)  # (C, 33, 2)
    two_d = MEDIAPIPE_POSE.to_joints(uv)  # the rule applied in each view
    direct = rig.project(JOINTS)
    d = np.linalg.norm(two_d - direct, axis=-1)
    same = [k for k in range(15) if k not in (J["pelvis"], J["thorax"], J["head"])]
    assert np.max(d[:, same]) < 1e-9
    assert np.max(d) < 6.0  # midpoints / extrapolation through perspective + lens: a few pixels


def test_triangulate_joints_with_flips_and_outliers(rig):
    rng = np.random.default_rng(5)
    p = mediapipe_landmarks(JOINTS)
    uv = rig.project(p) + rng.normal(scale=2.0, size=(4, 33, 2))
    conf = np.full((4, 33), 0.9)
    for i, j in MEDIAPIPE_POSE.swap_pairs:  # camera 3 sees the back and flips the person
        uv[2, [i, j]] = uv[2, [j, i]]
    uv[0, 15] += [180.0, -90.0]  # a wrong left wrist in camera 1
    uv[1, 27] = np.nan           # a missing ankle in camera 2
    conf[3, 25] = 0.1            # a low-confidence knee in camera 4 is not used
    uv[3, 25] += 300.0
    res = triangulate_joints(rig, uv, conf, threshold_px=15.0)
    err = np.linalg.norm(res.joints - JOINTS, axis=1)
    assert err.max() < 0.02, dict(zip(JOINT_NAMES, np.round(err, 3)))
    assert res.views.all() and res.landmarks.swapped[2].all() and not res.landmarks.swapped[[0, 1, 3]].any()
    assert not res.landmarks.inliers[0, 15] and not res.landmarks.inliers[3, 25]
    assert np.isnan(res.landmarks.residuals_px[1, 27])


def test_fewer_than_two_views_names_the_cameras(rig):
    p = mediapipe_landmarks(JOINTS)
    uv = rig.project(p)
    conf = np.zeros((4, 33))
    conf[1] = 0.95
    conf[3, :3] = 0.9  # camera 4 sees only the face: not the subject
    views = seen_views(conf, MEDIAPIPE_POSE, 0.5)
    np.testing.assert_array_equal(views, [False, True, False, False])
    with pytest.raises(SessionError, match=r"frame 12: .*1 camera\(s\) \['cam02'\].*cam01.*cam03.*cam04"):
        triangulate_joints(rig, uv, conf, frame=12)
    conf[2] = 0.8
    res = triangulate_joints(rig, uv, conf)
    np.testing.assert_allclose(res.joints, JOINTS, atol=1e-6)
    assert not res.landmarks.inliers[[0, 3]].any()
