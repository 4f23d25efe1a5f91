"""The synthetic subject's skeleton, proportions and built-in motions."""

from __future__ import annotations

import numpy as np
import pytest

from pfmocap.errors import ConfigError
from pfmocap.synth import motions as M
from pfmocap.synth import subject as S


@pytest.fixture(scope="module")
def subject():
    return S.draw_subject(np.random.default_rng(5))


def _rest(subject, F=1):
    L = np.broadcast_to(np.eye(3), (F, len(S.JOINTS), 3, 3)).copy()
    return L


def test_drawn_heights_and_rest_pose_top_of_head():
    hs = []
    for seed in range(30):
        sub = S.draw_subject(np.random.default_rng(seed))
        hs.append(sub.height)
        X = S.forward_kinematics(sub, _rest(sub), np.array([[0.0, 0.0, sub.offsets[0, 2]]]))
        # standing in the rest pose, the head top is at the body height and the soles touch z = 0
        assert X[0, S.JI["head_top"], 2] == pytest.approx(sub.height, abs=1e-9)
        assert S.lowest_point(sub, X)[0] == pytest.approx(0.0, abs=1e-9)
    assert 1.55 <= min(hs) and max(hs) <= 1.95 and np.ptp(hs) > 0.15


def test_eval_joints_definitions(subject):
    rng = np.random.default_rng(0)
    X = rng.normal(size=(3, len(S.JOINTS), 3))
    e = S.eval_joints(X)
    assert e.shape == (3, 15, 3)
    np.testing.assert_allclose(e[:, 0], 0.5 * (X[:, S.JI["l_hip"]] + X[:, S.JI["r_hip"]]))
    np.testing.assert_array_equal(e[:, 1], X[:, S.JI["neck"]])
    np.testing.assert_array_equal(e[:, 2], X[:, S.JI["head_top"]])
    np.testing.assert_array_equal(e[:, 14], X[:, S.JI["r_ankle"]])


def test_angle_sign_conventions(subject):
    """Hip / shoulder flexion swing the limb forward (+x), knee flexion bends the shank back."""
    a = M._Angles(1)
    a.l_hip_flex[:] = 0.5
    a.l_knee[:] = 1.0
    a.r_sh_flex[:] = 0.5
    a.spine_flex[:] = 0.3
    X = S.forward_kinematics(subject, a.local(), np.zeros((1, 3)))[0]
    assert X[S.JI["l_knee"], 0] > 0.1
    assert X[S.JI["l_ankle"], 0] < X[S.JI["l_knee"], 0]
    assert X[S.JI["r_elbow"], 0] > 0.1
    assert X[S.JI["neck"], 0] > 0.05
    assert abs(X[S.JI["r_knee"], 0]) < 1e-12


@pytest.mark.parametrize("name", M.MOTIONS)
def test_motions_feet_on_floor_smooth(subject, name):
    fps = 30.0
    stage = M.Stage(surface_z=0.9 if name == "reach" else 0.0)
    m = M.make_motion(name, subject, fps, 150, stage, np.random.default_rng(1))
    X = m.joints
    assert X.shape == (150, len(S.JOINTS), 3) and np.all(np.isfinite(X))
    low = S.lowest_point(subject, X)
    np.testing.assert_allclose(low, 0.0, atol=1e-9)          # one foot touches, none below the floor
    speed = np.linalg.norm(np.diff(X, axis=0), axis=2) * fps
    assert speed.max() < 8.0                                   # no jumps (m/s, swing feet included)
    # bone lengths are those of the subject in every frame
    for j, p in enumerate(S.PARENTS):
        if p >= 0:
            np.testing.assert_allclose(np.linalg.norm(X[:, j] - X[:, p], axis=1),
                                       np.linalg.norm(subject.offsets[j]), rtol=1e-9)
    assert np.ptp(X[:, S.JI["r_wrist"]], axis=0).max() > 0.15  # it moves
    if name in ("reach", "pickup"):
        assert m.obj_pos.shape == (len(X), 3)
        # the object rests on the surface when not carried and is carried by the hand otherwise
        resting = np.isclose(m.obj_pos[:, 2], stage.surface_z)
        assert resting.any() and (~resting).any()
        hand = M._hand_point(X)
        off = m.obj_pos - hand
        runs = np.split(np.arange(len(X)), np.flatnonzero(np.diff(resting.astype(int))) + 1)
        carried = [r for r in runs if not resting[r[0]]]
        assert carried
        for r in carried:  # rigidly held during each carry, close to the hand
            np.testing.assert_allclose(off[r], np.broadcast_to(off[r[0]], off[r].shape), atol=1e-9)
            assert np.linalg.norm(off[r[0]]) < 0.15
        # it is put down where it was let go (no jump sideways)
        for r in carried:
            if r[-1] + 1 < len(X):
                np.testing.assert_allclose(m.obj_pos[r[-1] + 1, :2], m.obj_pos[r[-1], :2], atol=0.05)


def test_walk_stance_foot_does_not_slide(subject):
    fps = 60.0
    m = M.make_motion("walk", subject, fps, 240, M.Stage(radius=0.9), np.random.default_rng(2))
    X = m.joints
    soles = X[:, [S.JI["l_heel"], S.JI["l_toe"], S.JI["r_heel"], S.JI["r_toe"]]]
    pel = X[:, S.JI["pelvis"], :2]
    # the body travels ...
    assert np.linalg.norm(pel[-1] - pel[0]) > 0.5 or np.ptp(pel, axis=0).max() > 0.8
    # ... while the lowest sole point (held over two frames) stays put
    slide = []
    for f in range(1, len(X)):
        k = np.argmin(np.maximum(soles[f, :, 2], soles[f - 1, :, 2]))
        slide.append(np.linalg.norm(soles[f, k, :2] - soles[f - 1, k, :2]))
    assert max(slide) < 1e-9
    # and it walks a loop of about the stage radius around the stage centre
    r = np.linalg.norm(pel - np.asarray(M.Stage().centre), axis=1)
    assert 0.5 < np.median(r) < 1.4


def test_unknown_motion(subject):
    with pytest.raises(ConfigError, match="unknown motion"):
        M.make_motion("dance", subject, 30, 10, M.Stage(), np.random.default_rng(0))
