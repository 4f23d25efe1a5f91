"""Robust multi-view triangulation: synthetic keypoints with wrong views, left/right swaps, gaps."""

from __future__ import annotations

import numpy as np
import pytest

from pfmocap.cameras import Camera, CameraRig
from pfmocap.cameras.triangulation import triangulate_robust
from pfmocap.errors import ShapeError

STRONG = np.array([-0.25, 0.08, 0.001, -0.001, -0.01])


def look_at(name, eye, target, size=(1080, 1920), f=1500.0, dist=(0, 0, 0, 0, 0)) -> Camera:
    eye, target, up = (np.asarray(v, float) for v in (eye, target, (0, 0, 1)))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    K = np.array([[f, 0, size[0] / 2 - 0.5], [0, f, size[1] / 2 - 0.5], [0, 0, 1]])
    return Camera(name, size, K, dist, R, -R @ eye)


@pytest.fixture
def rig() -> CameraRig:
    """Four portrait cameras around a person, two with strong distortion."""
    angles = np.deg2rad([20, 110, 200, 290])
    return CameraRig(tuple(look_at(f"cam{i + 1}", (3.5 * np.cos(a), 3.5 * np.sin(a), 1.2), (0, 0, 0.95),
                                   dist=STRONG * (i % 2)) for i, a in enumerate(angles)))


# 15 body joints of a standing person (HumanEva order) and their left/right pairs
JOINTS = np.array([
    [0.0, 0.0, 0.95], [0.0, 0.0, 1.42], [0.02, 0.0, 1.74],
    [0.0, 0.19, 1.40], [0.05, 0.22, 1.12], [0.15, 0.20, 0.90],
    [0.0, -0.19, 1.40], [-0.04, -0.23, 1.11], [0.02, -0.24, 0.86],
    [0.0, 0.09, 0.94], [0.06, 0.10, 0.52], [0.0, 0.11, 0.08],
    [0.0, -0.09, 0.94], [0.02, -0.10, 0.52], [-0.05, -0.11, 0.09],
])
LR = ((3, 6), (4, 7), (5, 8), (9, 12), (10, 13), (11, 14))


def observe(rig, X, noise_px, rng):
    return rig.project(X) + rng.normal(scale=noise_px, size=(len(rig), X.shape[0], 2))


def test_weighted_triangulate_weights(rig):
    rng = np.random.default_rng(0)
    X = JOINTS
    uv = observe(rig, X, 2.0, rng)
    plain = rig.triangulate(uv, refine=3)
    np.testing.assert_allclose(rig.triangulate(uv, refine=3, weights=np.full((4, 15), 7.0)), plain, atol=1e-9)
    w = np.ones((4, 15))
    w[2] = 0.0  # weight 0 == not a view
    valid = np.ones((4, 15), bool)
    valid[2] = False
    np.testing.assert_allclose(rig.triangulate(uv, refine=3, weights=w),
                               rig.triangulate(uv, valid, refine=3), atol=1e-9)
    # a view 40 px off: down-weighting it pulls the point back to the truth
    bad = uv.copy()
    bad[1] += 40.0
    w = np.ones((4, 15))
    w[1] = 0.05
    e_plain = np.linalg.norm(rig.triangulate(bad, refine=3) - X, axis=1)
    e_w = np.linalg.norm(rig.triangulate(bad, refine=3, weights=w) - X, axis=1)
    assert np.all(e_w < e_plain) and e_w.max() < 0.025 < e_plain.min()
    with pytest.raises(ShapeError):
        rig.triangulate(uv, weights=-np.ones((4, 15)))


def test_no_outliers_agrees_with_dlt(rig):
    uv = rig.project(JOINTS)
    res = triangulate_robust(rig, uv)
    np.testing.assert_allclose(res.points, JOINTS, atol=1e-7)
    assert res.inliers.all() and res.points.shape == (15, 3) and res.residuals_px.shape == (4, 15)
    assert np.nanmax(res.residuals_px) < 1e-4 and res.swapped.shape == (4, 0)


@pytest.mark.parametrize("seed", range(3))
def test_wrong_views_are_rejected(rig, seed):
    rng = np.random.default_rng(seed)
    uv = observe(rig, JOINTS, 1.5, rng)
    wrong = np.zeros((4, 15), bool)
    wrong[rng.integers(0, 4, 15), np.arange(15)] = True  # one wrong view per joint
    shift = rng.uniform(60, 300, size=(4, 15, 1)) * rng.choice([-1, 1], size=(4, 15, 2))
    uv = np.where(wrong[..., None], uv + shift, uv)
    res = triangulate_robust(rig, uv, threshold_px=12.0)
    err = np.linalg.norm(res.points - JOINTS, axis=1)
    assert err.max() < 0.012, err
    np.testing.assert_array_equal(res.inliers, ~wrong)
    assert np.all(res.residuals_px[wrong] > 12.0) and np.all(res.residuals_px[~wrong] < 12.0)
    dlt = np.linalg.norm(rig.triangulate(uv, refine=3) - JOINTS, axis=1)
    assert dlt.min() > 0.02  # the plain DLT is dragged away by each wrong view


def test_missing_views_and_two_wrong_of_four(rig):
    rng = np.random.default_rng(7)
    uv = observe(rig, JOINTS, 1.0, rng)
    uv[:2, 0] = np.nan          # pelvis: two views left
    uv[1:, 1] = np.nan          # thorax: one view -> NaN
    uv[3, 2] = np.nan           # head: three views, one of them wrong
    uv[0, 2] += 150.0
    uv[0, 5] += 200.0           # l_wrist: one wrong view of four
    res = triangulate_robust(rig, uv, threshold_px=10.0)
    assert np.linalg.norm(res.points[0] - JOINTS[0]) < 0.02
    assert np.all(np.isnan(res.points[1])) and not res.inliers[:, 1].any()
    assert np.isnan(res.residuals_px[:, 1]).all()
    assert np.linalg.norm(res.points[2] - JOINTS[2]) < 0.02
    np.testing.assert_array_equal(res.inliers[:, 2], [False, True, True, False])
    assert np.linalg.norm(res.points[5] - JOINTS[5]) < 0.02 and not res.inliers[0, 5]
    assert np.isnan(res.residuals_px[:2, 0]).all() and res.n_inliers[0] == 2


def test_left_right_swap_in_one_view(rig):
    rng = np.random.default_rng(3)
    uv = observe(rig, JOINTS, 1.5, rng)
    flipped = uv.copy()
    for i, j in LR:  # camera 2 sees the person from behind and flips the whole body
        flipped[2, [i, j]] = uv[2, [j, i]]
    plain = triangulate_robust(rig, flipped, threshold_px=12.0)
    fixed = triangulate_robust(rig, flipped, threshold_px=12.0, swap_pairs=LR)
    limb = np.array(sorted({k for p in LR for k in p}))
    # rejection alone already keeps the points right, but loses the flipped view
    assert np.linalg.norm(plain.points - JOINTS, axis=1).max() < 0.015
    assert not plain.inliers[2, limb].any() and plain.swapped.size == 0
    # the exchange recovers it: every pair swapped in camera 2 only, all four views inliers
    expected = np.zeros((4, len(LR)), bool)
    expected[2] = True
    np.testing.assert_array_equal(fixed.swapped, expected)
    assert fixed.inliers.all()
    assert np.linalg.norm(fixed.points - JOINTS, axis=1).max() < 0.01
    np.testing.assert_allclose(fixed.uv[2, limb], uv[2, limb])
    assert fixed.inlier_residual_px().max() < 6.0


def test_weights_break_a_two_against_two_tie(rig):
    rng = np.random.default_rng(11)
    X = JOINTS[[5]]
    uv = observe(rig, X, 0.5, rng)
    other = rig.project(X + [0.0, 0.4, 0.0])  # two views agree on a wrong point
    uv[2:] = other[2:]
    w = np.array([[0.9], [0.8], [0.3], [0.2]])
    res = triangulate_robust(rig, uv, weights=w, threshold_px=10.0)
    assert np.linalg.norm(res.points[0] - X[0]) < 0.01
    np.testing.assert_array_equal(res.inliers[:, 0], [True, True, False, False])


def test_argument_checks(rig):
    uv = rig.project(JOINTS)
    with pytest.raises(ValueError):
        triangulate_robust(rig, uv, threshold_px=0.0)
    with pytest.raises(ValueError):
        triangulate_robust(rig, uv, min_views=1)
    with pytest.raises(ShapeError):
        triangulate_robust(rig, uv[:3])
    with pytest.raises(ShapeError):
        triangulate_robust(rig, uv, swap_pairs=[(0, 15)])
    with pytest.raises(ShapeError):
        triangulate_robust(rig, uv, weights=np.ones((4, 14)))
    # the rig method is the same function
    a = rig.triangulate_robust(uv, threshold_px=5.0)
    np.testing.assert_array_equal(a.points, triangulate_robust(rig, uv, threshold_px=5.0).points)
