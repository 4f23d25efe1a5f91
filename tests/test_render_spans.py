"""Render stage: projection vs cv2, and exact agreement of both span paths (fold edges with a
PartTopology, convex hulls without) with the triangle reference."""

import cv2
import numpy as np
import pytest

from pfmocap.errors import ShapeError
from pfmocap.render import (
    CameraArrays,
    project_mesh,
    project_points,
    rasterize_hulls_2d,
    rasterize_spans,
    rasterize_triangles,
    reference_masks,
    render_masks,
)
from pfmocap.render.synthetic import assemble, convex_solid, random_poses, ring_rig, standin_body

SIZE = (160, 120)


@pytest.fixture(scope="module")
def body():
    return standin_body(n_ring=8)


@pytest.fixture(scope="module")
def cams():
    return ring_rig(4, size=SIZE, focal=190.0, rng=np.random.default_rng(3))


def test_project_points_matches_cv2(cams):
    rng = np.random.default_rng(0)
    X = rng.normal([0, 0, 1], [0.6, 0.6, 0.6], (2, 50, 3))
    uv, z = project_points(X, cams)
    for c in range(cams.n):
        rvec, _ = cv2.Rodrigues(cams.R[c])
        ref, _ = cv2.projectPoints(X.reshape(-1, 3), rvec, cams.t[c], cams.K[c], cams.dist[c])
        np.testing.assert_allclose(uv[:, c].reshape(-1, 2), ref.reshape(-1, 2), atol=1e-6)
        np.testing.assert_allclose(z[:, c], (X @ cams.R[c].T + cams.t[c])[..., 2], atol=1e-12)


def test_scaled_cameras_pixel_centre_convention(cams):
    rng = np.random.default_rng(1)
    X = rng.normal([0, 0, 1], 0.5, (1, 30, 3))
    uv, _ = project_points(X, cams)
    for s in (2, 4):
        uvs, _ = project_points(X, cams.scaled(s))
        np.testing.assert_allclose(uvs, (uv + 0.5) / s - 0.5, atol=1e-9)
        np.testing.assert_array_equal(cams.scaled(s).size, -(-cams.size // s))


def test_from_rig_duck_typed_and_camera_rig(cams):
    from types import SimpleNamespace

    duck = SimpleNamespace(cameras=[SimpleNamespace(K=cams.K[c], dist=cams.dist[c, :4], R=cams.R[c], t=cams.t[c],
                                                    size=tuple(cams.size[c]), name=cams.names[c])
                                    for c in range(cams.n)])
    ca = CameraArrays.from_rig(duck)
    assert ca.names == cams.names
    np.testing.assert_array_equal(ca.dist[:, 4], 0.0)
    np.testing.assert_array_equal(ca.K, cams.K)
    from pfmocap import cameras

    rig = cameras.CameraRig(tuple(cameras.Camera(cams.names[c], tuple(int(v) for v in cams.size[c]), cams.K[c],
                                                 cams.dist[c], cams.R[c], cams.t[c]) for c in range(cams.n)))
    X = np.random.default_rng(12).normal([0, 0, 1], 0.5, (1, 40, 3))
    uv, _ = project_points(X, rig)
    np.testing.assert_allclose(uv[0], rig.project(X[0]), atol=1e-6)
    for s in (2, 4):  # the same downsampling convention as Camera.scaled
        np.testing.assert_allclose(CameraArrays.from_rig(rig).scaled(s).K, CameraArrays.from_rig(rig.scaled(s)).K,
                                   atol=1e-12)
        np.testing.assert_array_equal(CameraArrays.from_rig(rig).scaled(s).size,
                                      CameraArrays.from_rig(rig.scaled(s)).size)


def test_spans_equal_triangle_reference_random_poses(body, cams):
    v, pr, tri = body
    wv = random_poses(np.random.default_rng(2), v, pr, 4, sigma_root=0.6)  # some parts leave the image
    ref = reference_masks(wv, pr, tri, cams)
    assert ref.any()
    np.testing.assert_array_equal(render_masks(wv, pr, cams), ref)
    np.testing.assert_array_equal(render_masks(wv, pr, cams, triangles=tri), ref)


def test_parts_partly_outside_and_behind_camera(cams):
    rng = np.random.default_rng(4)
    # camera 0 centre and forward axis: parts straddling the near plane and far off to the side
    C0 = -cams.R[0].T @ cams.t[0]
    fwd = cams.R[0][2]
    right = cams.R[0][0]
    centers = [C0 + 0.02 * fwd, C0 - 0.5 * fwd, C0 + 1.0 * fwd + 0.7 * right, C0 + 2.0 * fwd, C0 + 1.5 * fwd - 0.4 * right]
    solids = [convex_solid(c + rng.normal(0, 0.15, (20, 3))) for c in centers]
    v, pr, tri = assemble(solids)
    uv, drawable = project_mesh(cams, v[None], pr)
    assert not drawable[0, 0, 0] and not drawable[0, 0, 1] and drawable[0, 0, 3]
    ref = reference_masks(v[None], pr, tri, cams)
    assert ref[0, 0].any()
    for sr in (rasterize_spans(v[None], pr, cams), rasterize_spans(v[None], pr, cams, triangles=tri)):
        np.testing.assert_array_equal(sr.masks(), ref)
        assert sr.y0[0, 0, 0] > sr.y1[0, 0, 0] and sr.y0[0, 0, 1] > sr.y1[0, 0, 1]  # not drawn
        # per-part masks are each part's own reference raster
        parts = sr.part_masks(0, 0)
        for q in range(len(pr)):
            sub = tri[(tri[:, 0] >= pr[q, 0]) & (tri[:, 0] < pr[q, 1])]
            want = rasterize_triangles(uv[0, 0], sub, SIZE) if drawable[0, 0, q] else np.zeros(parts[q].shape, bool)
            np.testing.assert_array_equal(parts[q], want)


def test_near_plane_rule_same_on_both_paths(body, cams):
    v, pr, tri = body
    C0 = -cams.R[1].T @ cams.t[1]
    # move the body so that the camera sits inside it: many parts straddle z = near
    wv = (v - v.mean(axis=0) + C0)[None]
    ref = reference_masks(wv, pr, tri, cams, near=0.05)
    np.testing.assert_array_equal(render_masks(wv, pr, cams, near=0.05), ref)
    np.testing.assert_array_equal(render_masks(wv, pr, cams, near=0.05, triangles=tri), ref)


def test_hulls_2d_integer_vertices_ties(tmp_path):
    """Integer vertex coordinates put many pixel centres exactly on edges and vertices."""
    from scipy.spatial import Delaunay

    rng = np.random.default_rng(5)
    for trial in range(30):
        pts = rng.integers(-5, 45, (rng.integers(3, 15), 2)).astype(float)
        if np.linalg.matrix_rank(pts[1:] - pts[0]) < 2:
            continue
        tri = Delaunay(pts).simplices
        ref = rasterize_triangles(pts, tri, (40, 30))
        fast = rasterize_hulls_2d(pts, [[0, len(pts)]], (40, 30))
        np.testing.assert_array_equal(fast, ref, err_msg=f"trial {trial}")


def test_degenerate_parts():
    # a point on a pixel centre, a point off-centre, a vertical and a horizontal segment, a slanted one
    parts = [np.array([[3.0, 4.0]] * 3), np.array([[7.5, 2.0]] * 3),
             np.array([[10.0, 1.2], [10.0, 5.0], [10.0, 3.0]]), np.array([[12.0, 6.0], [17.5, 6.0], [14.0, 6.0]]),
             np.array([[1.0, 8.0], [5.0, 12.0], [3.0, 10.0]])]
    uv = np.concatenate(parts)
    pr = np.array([[3 * i, 3 * i + 3] for i in range(len(parts))])
    tri = pr[:, :1] + np.array([0, 1, 2])
    ref = rasterize_triangles(uv, tri, (20, 14))
    fast = rasterize_hulls_2d(uv, pr, (20, 14))
    np.testing.assert_array_equal(fast, ref)
    want = np.zeros((14, 20), bool)
    want[4, 3] = True
    want[2:6, 10] = True
    want[6, 12:18] = True
    want[[8, 9, 10, 11, 12], [1, 2, 3, 4, 5]] = True
    np.testing.assert_array_equal(ref, want)


def test_rasterize_triangles_matches_point_in_triangle():
    rng = np.random.default_rng(6)
    uv = rng.uniform(-3, 25, (3, 2))
    m = rasterize_triangles(uv, [[0, 1, 2]], (22, 20))
    ys, xs = np.mgrid[0:20, 0:22]
    a, b, c = uv
    def side(p, q):
        return (q[0] - p[0]) * (ys - p[1]) - (q[1] - p[1]) * (xs - p[0])
    s1, s2, s3 = side(a, b), side(b, c), side(c, a)
    inside = ((s1 >= 0) & (s2 >= 0) & (s3 >= 0)) | ((s1 <= 0) & (s2 <= 0) & (s3 <= 0))
    np.testing.assert_array_equal(m, inside)


def test_shape_errors(cams):
    with pytest.raises(ShapeError):
        project_points(np.zeros((3, 2)), cams)
    with pytest.raises(ShapeError):
        rasterize_spans(np.zeros((1, 4, 3)), [[0, 5]], cams)


def test_convex_hull_kernel_vs_scipy():
    from scipy.spatial import ConvexHull

    from pfmocap.render._kernels import convex_hull

    rng = np.random.default_rng(13)
    pts = np.empty((5 * 70 + 6, 2))
    hull = np.empty((2 * 70 + 6, 2))
    codes = np.empty(70)
    for trial in range(200):
        n = int(rng.integers(3, 70))
        if trial % 3 == 0:  # rings (like the body parts) with jitter
            a = rng.uniform(0, 2 * np.pi, n)
            p = np.stack([rng.uniform(5, 40) * np.cos(a), rng.uniform(5, 40) * np.sin(a)], 1) + rng.normal(0, 1, (n, 2))
        else:
            p = rng.normal(0, rng.uniform(1, 50), (n, 2))
        m = convex_hull(p[:, 0].copy(), p[:, 1].copy(), 0, n, pts, hull, codes)
        want = p[ConvexHull(p).vertices]
        got = hull[:m]
        assert m == len(want), trial
        # same vertex set, counter-clockwise (positive signed area)
        assert {tuple(v) for v in got} == {tuple(v) for v in want}
        x, y = got[:, 0], got[:, 1]
        assert np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)) > 0
