"""Camera / CameraRig: projection vs OpenCV, (un)distortion, rays, triangulation, scaling, validation."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from pfmocap.cameras import Camera, CameraRig, rodrigues_to_matrix
from pfmocap.errors import CalibrationError, ShapeError

STRONG = np.array([-0.35, 0.12, 0.002, -0.0015, -0.02])


def look_at(name, eye, target, size=(640, 480), f=600.0, dist=(0, 0, 0, 0, 0), up=(0, 0, 1)) -> Camera:
    """A camera at ``eye`` looking at ``target`` (z up world)."""
    eye, target, up = (np.asarray(v, float) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    K = np.array([[f, 0, size[0] / 2 - 0.5], [0, f * 1.01, size[1] / 2 - 0.5], [0, 0, 1]])
    return Camera(name, size, K, dist, R, -R @ eye)


def random_camera(rng, name="cam", dist=None) -> Camera:
    rvec = rng.normal(size=3)
    K = np.array([[rng.uniform(300, 1500), 0, rng.uniform(200, 500)],
                  [0, rng.uniform(300, 1500), rng.uniform(150, 400)], [0, 0, 1]])
    d = rng.normal(scale=[0.1, 0.05, 0.002, 0.002, 0.01]) if dist is None else dist
    return Camera.from_rvec(name, (700, 550), K, d, rvec, rng.normal(size=3))


def points_in_front(rng, cam: Camera, n: int, spread: float = 0.35) -> np.ndarray:
    """World points with normalized image coordinates within +-spread (inside a typical image)."""
    xy = rng.uniform(-spread, spread, size=(n, 2))
    z = rng.uniform(1.0, 6.0, size=n)
    Xc = np.column_stack([xy * z[:, None], z])
    return (Xc - cam.t) @ cam.R  # R^T (Xc - t)


@pytest.fixture
def rig() -> CameraRig:
    cams = [
        look_at(f"c{i}", (4 * np.cos(a), 4 * np.sin(a), 1.5 + 0.3 * i), (0, 0, 1), dist=STRONG * (i % 2))
        for i, a in enumerate(np.linspace(0, 2 * np.pi, 5)[:-1])
    ]
    return CameraRig(tuple(cams))


# ------------------------------------------------------------------ projection
@pytest.mark.parametrize("seed", range(4))
def test_project_matches_cv2(seed):
    rng = np.random.default_rng(seed)
    cam = random_camera(rng, dist=STRONG if seed % 2 else None)
    X = points_in_front(rng, cam, 300, spread=0.6)
    ref, _ = cv2.projectPoints(X, cam.rvec, cam.t, cam.K, cam.dist)
    np.testing.assert_allclose(cam.project(X), ref[:, 0], atol=1e-6, rtol=0)
    # batched leading axes keep their shape
    uv, z = cam.project_with_depth(X.reshape(3, 100, 3))
    assert uv.shape == (3, 100, 2) and z.shape == (3, 100)
    np.testing.assert_allclose(uv.reshape(-1, 2), ref[:, 0], atol=1e-6, rtol=0)
    np.testing.assert_allclose(z.ravel(), cam.to_camera(X)[:, 2], rtol=1e-14)
    assert np.all(z > 0)


def test_P_center_rvec_consistent():
    rng = np.random.default_rng(5)
    cam = random_camera(rng, dist=np.zeros(5))
    X = points_in_front(rng, cam, 50)
    h = np.column_stack([X, np.ones(len(X))]) @ cam.P.T
    np.testing.assert_allclose(h[:, :2] / h[:, 2:], cam.project(X), atol=1e-8)
    np.testing.assert_allclose(cam.R @ cam.center + cam.t, 0, atol=1e-12)
    R_cv, _ = cv2.Rodrigues(cam.rvec)
    np.testing.assert_allclose(R_cv, cam.R, atol=1e-12)
    np.testing.assert_allclose(rodrigues_to_matrix(cam.rvec), cam.R, atol=1e-12)


def test_project_shape_error():
    cam = random_camera(np.random.default_rng(0))
    with pytest.raises(ShapeError):
        cam.project(np.zeros((4, 2)))


# ------------------------------------------------------------------ (un)distortion
@pytest.mark.parametrize("dist", [STRONG, np.array([0.08, -0.03, 0.001, 0.0005, 0.0])])
def test_undistort_distort_round_trip(dist):
    rng = np.random.default_rng(1)
    cam = random_camera(rng, dist=dist)
    X = points_in_front(rng, cam, 400, spread=0.5)
    uv = cam.project(X)
    ideal = cam.undistort_points(uv)
    # the ideal pinhole pixel of X is K (x/z, y/z)
    h = np.column_stack([X, np.ones(len(X))]) @ cam.P.T
    np.testing.assert_allclose(ideal, h[:, :2] / h[:, 2:], atol=1e-6)
    np.testing.assert_allclose(cam.distort_points(ideal), uv, atol=1e-6)
    # agrees with OpenCV's iterative solver where that one converges (mild distortion)
    ref = cv2.undistortPointsIter(uv.reshape(-1, 1, 2), cam.K, cam.dist, None, cam.K,
                                  (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)) \
        if hasattr(cv2, "undistortPointsIter") else cv2.undistortPoints(uv.reshape(-1, 1, 2), cam.K, cam.dist, P=cam.K)
    if dist[0] > 0:
        np.testing.assert_allclose(ideal, ref[:, 0], atol=1e-3)


def test_undistort_beyond_fold_is_nan():
    # r_d = r (1 - r^2) peaks at 0.385 (r = 1/sqrt(3)): a distorted radius 0.5 has no preimage
    cam = Camera("fold", (640, 480), np.array([[100.0, 0, 320], [0, 100, 240], [0, 0, 1]]),
                 [-1.0, 0, 0, 0, 0], np.eye(3), np.zeros(3))
    out = cam.undistort_points(np.array([[320 + 50.0, 240.0], [320 + 30.0, 240.0]]))
    assert np.isnan(out[0]).all() and np.isfinite(out[1]).all()
    np.testing.assert_allclose(cam.distort_points(out[1:]), [[350.0, 240.0]], atol=1e-9)


def test_undistort_image_matches_remap_and_caches():
    cam = look_at("c", (3, 0, 1), (0, 0, 1), size=(64, 48), f=60.0, dist=STRONG)
    img = (np.arange(48 * 64).reshape(48, 64) % 251).astype(np.uint8)
    out = cam.undistort_image(img)
    mx, my = cv2.initUndistortRectifyMap(cam.K, cam.dist, None, cam.K, cam.size, cv2.CV_32FC1)
    np.testing.assert_array_equal(out, cv2.remap(img, mx, my, cv2.INTER_LINEAR))
    assert cam.undistort_maps()[0] is cam.undistort_maps()[0]
    with pytest.raises(ShapeError, match="'c'"):
        cam.undistort_image(np.zeros((64, 48), np.uint8))


# ------------------------------------------------------------------ rays
def test_rays_pass_through_points():
    rng = np.random.default_rng(2)
    cam = random_camera(rng, dist=STRONG)
    X = points_in_front(rng, cam, 100)
    o, d = cam.rays(cam.project(X))
    np.testing.assert_allclose(o, cam.center, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    v = X - o
    s = np.einsum("nk,nk->n", v, d)
    assert np.all(s > 0)  # in front
    np.testing.assert_allclose(o + s[:, None] * d, X, atol=1e-8)


# ------------------------------------------------------------------ scaling
@pytest.mark.parametrize("factor", [2, 4, 1.5])
def test_scaled_consistent(factor):
    rng = np.random.default_rng(3)
    cam = random_camera(rng, dist=STRONG)
    X = points_in_front(rng, cam, 100)
    small = cam.scaled(factor)
    np.testing.assert_allclose(small.project(X), (cam.project(X) + 0.5) / factor - 0.5, atol=1e-9)
    assert small.size == (math.ceil(700 / factor), math.ceil(550 / factor))
    back = small.scaled(1 / factor)
    np.testing.assert_allclose(back.K, cam.K, atol=1e-9)


def test_scaled_matches_cv2_area_resize_centre():
    # a bright pixel block downsampled by 2 with INTER_AREA has its centroid where scaled() says
    cam = look_at("c", (3, 0, 1), (0, 0, 1), size=(64, 48), f=60.0)
    img = np.zeros((48, 64), np.float32)
    img[10:14, 20:24] = 1.0  # centre (21.5, 11.5)
    small = cv2.resize(img, (32, 24), interpolation=cv2.INTER_AREA)
    vs, us = np.nonzero(small)
    cu = (us * small[vs, us]).sum() / small[vs, us].sum()
    cv = (vs * small[vs, us]).sum() / small[vs, us].sum()
    assert (cu, cv) == pytest.approx(((21.5 + 0.5) / 2 - 0.5, (11.5 + 0.5) / 2 - 0.5))
    assert cam.scaled(2).size == (32, 24)
    assert cam.replace(size=(65, 49)).scaled(2).size == (33, 25)


# ------------------------------------------------------------------ rig
def test_rig_indexing(rig):
    assert len(rig) == 4 and rig.names == ("c0", "c1", "c2", "c3")
    assert rig["c2"] is rig[2] and [c.name for c in rig] == list(rig.names)
    with pytest.raises(KeyError, match="c0"):
        rig["nope"]
    with pytest.raises(CalibrationError, match="duplicate"):
        CameraRig((rig[0], rig[0]))


def test_rig_project_shapes(rig):
    X = np.random.default_rng(0).uniform(-0.5, 0.5, size=(2, 7, 3)) + [0, 0, 1]
    uv = rig.project(X)
    assert uv.shape == (4, 2, 7, 2)
    np.testing.assert_array_equal(uv[1], rig[1].project(X))
    uv2, z = rig.project_with_depth(X)
    np.testing.assert_array_equal(uv2, uv)
    assert z.shape == (4, 2, 7) and np.all(z > 0)


def test_triangulate_noiseless(rig):
    rng = np.random.default_rng(4)
    X = rng.uniform(-0.8, 0.8, size=(200, 3)) + [0, 0, 1]
    uv = rig.project(X)
    np.testing.assert_allclose(rig.triangulate(uv), X, atol=1e-6)
    # any two views suffice
    valid = np.zeros((4, 200), bool)
    valid[1] = valid[2] = True
    np.testing.assert_allclose(rig.triangulate(uv, valid), X, atol=1e-6)
    err = rig.reprojection_error(rig.triangulate(uv), uv)
    assert err.shape == (4, 200) and np.nanmax(err) < 1e-5


def test_triangulate_needs_two_views(rig):
    X = np.array([[0.1, 0.2, 1.0], [0.0, -0.3, 1.2], [0.3, 0.3, 0.8]])
    uv = rig.project(X)
    valid = np.ones((4, 3), bool)
    valid[1:, 0] = False  # point 0: one view
    uv[:, 1] = np.nan  # point 1: no finite view
    uv[2:, 2] = np.nan  # point 2: two views (0, 1)
    out = rig.triangulate(uv, valid)
    assert np.all(np.isnan(out[0])) and np.all(np.isnan(out[1]))
    np.testing.assert_allclose(out[2], X[2], atol=1e-6)
    err = rig.reprojection_error(out, uv, valid)
    assert np.isnan(err[1:, 0]).all() and np.isnan(err[:, 1]).all()


def test_triangulate_refine_reduces_reprojection(rig):
    rng = np.random.default_rng(6)
    X = rng.uniform(-0.5, 0.5, size=(50, 3)) + [0, 0, 1]
    uv = rig.project(X) + rng.normal(scale=2.0, size=(4, 50, 2))
    lin = rig.triangulate(uv)
    ref = rig.triangulate(uv, refine=3)
    e_lin = np.nansum(rig.reprojection_error(lin, uv) ** 2, axis=0)
    e_ref = np.nansum(rig.reprojection_error(ref, uv) ** 2, axis=0)
    assert np.all(e_ref <= e_lin + 1e-9)
    assert e_ref.sum() < e_lin.sum()


def test_triangulate_shape_errors(rig):
    with pytest.raises(ShapeError):
        rig.triangulate(np.zeros((3, 5, 2)))
    with pytest.raises(ShapeError):
        rig.triangulate(np.zeros((4, 5, 2)), valid=np.ones((4, 6), bool))


def test_rig_scaled(rig):
    X = np.array([[0.1, 0.2, 1.0]])
    np.testing.assert_allclose(rig.scaled(2).project(X), (rig.project(X) + 0.5) / 2 - 0.5, atol=1e-9)


# ------------------------------------------------------------------ validation
def _good():
    return {"name": "camA", "size": (640, 480), "K": np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]),
                "dist": np.zeros(5), "R": np.eye(3), "t": np.zeros(3)}


@pytest.mark.parametrize("change, match", [
    ({"t": np.array([0.0, np.nan, 1.0])}, "non-finite"),
    ({"K": np.eye(2)}, "shape"),
    ({"dist": np.zeros(3)}, "shape"),
    ({"R": np.diag([1.0, 1.0, 1.1])}, "orthonormal"),
    ({"R": np.diag([1.0, 1.0, -1.0])}, "det"),
    ({"K": np.array([[-500.0, 0, 320], [0, 500, 240], [0, 0, 1]])}, "focal"),
    ({"size": (640.5, 480)}, "size"),
    ({"size": (640,)}, "size"),
])
def test_camera_validation(change, match):
    kw = _good() | change
    with pytest.raises(CalibrationError, match=match) as info:
        Camera(**kw)
    assert "camA" in str(info.value)


def test_camera_frozen_and_equal():
    a = Camera(**_good())
    b = Camera(**(_good() | {"dist": [0, 0, 0, 0]}))  # 4 terms padded with k3 = 0
    assert a == b and hash(a) == hash(b) and b.dist.shape == (5,)
    with pytest.raises(ValueError):
        a.K[0, 0] = 1.0
    with pytest.raises(AttributeError):
        a.name = "x"
    assert a != a.replace(t=np.array([0.0, 0.0, 1e-9]))


def test_camera_pickles_without_cache():
    import pickle

    cam = look_at("c", (3, 0, 1), (0, 0, 1), size=(32, 24), f=30.0, dist=STRONG)
    cam.undistort_maps()
    back = pickle.loads(pickle.dumps(CameraRig((cam,))))[0]
    assert back == cam and back._cache == {} and not back.K.flags.writeable
