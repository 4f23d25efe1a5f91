"""Several people in view: multi-view association of per-camera candidates and the subject's choice."""

import numpy as np
import pytest

from pfmocap.body.landmarks import HUMANEVA_JOINTS
from pfmocap.body.people import associate_people, central_person
from pfmocap.cameras._lens import look_at
from pfmocap.cameras.camera import Camera, CameraRig

#: a standing person's 15 joints (HumanEva order), pelvis at the origin's height 0.9 m
STANDING = np.array([
    [0, 0, 0.90], [0, 0, 1.40], [0, 0, 1.75],
    [0.18, 0, 1.38], [0.22, 0.02, 1.10], [0.24, 0.05, 0.85],
    [-0.18, 0, 1.38], [-0.22, 0.02, 1.10], [-0.24, 0.05, 0.85],
    [0.10, 0, 0.88], [0.11, 0.02, 0.48], [0.11, 0, 0.08],
    [-0.10, 0, 0.88], [-0.11, 0.02, 0.48], [-0.11, 0, 0.08]])


def rig(target=(0.3, -0.2, 1.0)):
    K = np.array([[700.0, 0, 327.5], [0, 700.0, 244.5], [0, 0, 1]])
    cams = []
    for i in range(4):
        a = 2 * np.pi * i / 4 + 0.3
        R, t = look_at((4.0 * np.cos(a), 4.0 * np.sin(a), 1.8), target)
        cams.append(Camera(f"C{i + 1}", (656, 490), K, np.zeros(5), R, t))
    return CameraRig(tuple(cams))


def test_view_centre_is_where_the_cameras_look():
    target = np.array([0.3, -0.2, 1.0])
    np.testing.assert_allclose(rig(target).view_centre(), target, atol=1e-9)
    one = rig(target).subset(["C1"])  # one axis: no point, the camera centre is returned
    np.testing.assert_allclose(one.view_centre(), one.centers[0])


def candidates(r, people_per_camera, rng, noise_px=0.5):
    """(C, K, 15, 2), (C, K, 15) of the given people (world joints) per camera, in that order."""
    K = max(len(p) for p in people_per_camera)
    uv = np.full((len(r), K, 15, 2), np.nan)
    vis = np.zeros((len(r), K, 15))
    for c, people in enumerate(people_per_camera):
        for k, X in enumerate(people):
            uv[c, k] = r[c].project(X) + rng.normal(0, noise_px, (15, 2))
            vis[c, k] = 0.9
    return uv, vis


def test_two_people_are_told_apart_and_the_central_one_is_the_subject():
    r = rig()
    rng = np.random.default_rng(0)
    subject = STANDING + [0.3, -0.2, 0.0]
    turn = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    bystander = STANDING @ turn.T + [-1.5, 1.4, 0.0]
    # the bystander is the first (most salient) candidate where both are seen; C4 misses the
    # subject, C3 the bystander (hidden)
    uv, vis = candidates(r, [[bystander, subject], [subject, bystander], [subject], [bystander]], rng)
    people = associate_people(r, uv, vis, HUMANEVA_JOINTS)
    assert len(people) == 2
    picks = sorted(tuple(p.picks.tolist()) for p in people)
    assert picks == sorted([(1, 0, 0, -1), (0, 1, -1, 0)]), picks
    i = central_person(r, people)
    np.testing.assert_array_equal(people[i].picks, [1, 0, 0, -1])
    np.testing.assert_allclose(people[i].joints, subject, atol=0.01)
    other = people[1 - i]
    np.testing.assert_allclose(other.joints, bystander, atol=0.01)
    assert all(p.residual < 0.01 for p in people)


def test_one_person_and_a_ghost():
    """A detection in one camera that no other view confirms is no person; one person is one."""
    r = rig()
    rng = np.random.default_rng(1)
    subject = STANDING + [0.3, -0.2, 0.0]
    ghost = STANDING + [2.0, 2.0, 0.0]
    uv, vis = candidates(r, [[subject], [subject, ghost], [subject], [subject]], rng)
    people = associate_people(r, uv, vis, HUMANEVA_JOINTS)
    assert len(people) == 1 and people[0].n_views == 4
    np.testing.assert_allclose(people[0].joints, subject, atol=0.01)
    none = associate_people(r, np.full((4, 1, 15, 2), np.nan), np.zeros((4, 1, 15)), HUMANEVA_JOINTS)
    assert none == []
    with pytest.raises(ValueError, match="no people"):
        central_person(r, none)
