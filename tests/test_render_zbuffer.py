"""Z-buffer triangle-index renderer: numba kernel vs the plain-Python reference, invariants."""

import numpy as np
import pytest

from pfmocap.errors import ShapeError
from pfmocap.render import reference_masks
from pfmocap.render.synthetic import assemble, convex_solid, random_poses, ring_rig, standin_body
from pfmocap.render.zbuffer import (
    facing_cameras,
    render_triangle_ids,
    render_triangle_ids_reference,
)

SIZE = (120, 96)


@pytest.fixture(scope="module")
def body():
    return standin_body(n_ring=6)


@pytest.fixture(scope="module")
def cams():
    return ring_rig(3, size=SIZE, focal=150.0, rng=np.random.default_rng(5))


def test_kernel_equals_reference_random_poses(body, cams):
    v, pr, tri = body
    poses = random_poses(np.random.default_rng(3), v, pr, 3, sigma_rot=0.3, sigma_root=0.2)
    for wv in poses:
        fast = render_triangle_ids(wv, pr, tri, cams)
        ref = render_triangle_ids_reference(wv, pr, tri, cams)
        assert fast.ids.shape == (3, SIZE[1], SIZE[0])
        assert np.array_equal(fast.ids, ref.ids)
        assert np.array_equal(fast.inv_depth, ref.inv_depth)
        assert (fast.ids >= 0).sum() > 500


def test_coverage_is_the_silhouette(body, cams):
    """Every pixel of the z-buffer lies in the reference silhouette, and it misses at most the
    pixels that only edge-on (zero-area) triangles cover."""
    v, pr, tri = body
    wv = random_poses(np.random.default_rng(8), v, pr, 1)[0]
    zb = render_triangle_ids(wv, pr, tri, cams)
    sil = reference_masks(wv[None], pr, tri, cams)[0]
    assert not np.any(zb.mask & ~sil)
    assert (sil & ~zb.mask).sum() <= 0.01 * sil.sum()


def test_near_solid_hides_far_solid():
    """Two boxes one behind the other: where both project, the near box's triangles win."""
    cams = ring_rig(1, radius=4.0, size=SIZE, focal=150.0, dist=(0, 0, 0, 0, 0), target=(0, 0, 1.5))
    c = -cams.R[0].T @ cams.t[0]
    d = np.array([0, 0, 1.5]) - c
    d /= np.linalg.norm(d)
    cube = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float) * 0.2
    near_c = c + 2.5 * d
    far_c = c + 4.0 * d
    v, pr, tri = assemble([convex_solid(near_c + cube), convex_solid(far_c + 2 * cube)])
    zb = render_triangle_ids(v, pr, tri, cams)
    ref = render_triangle_ids_reference(v, pr, tri, cams)
    assert np.array_equal(zb.ids, ref.ids)
    near_tris = np.arange(len(tri))[np.all(tri < pr[0, 1], axis=1)]
    centre = zb.ids[0, SIZE[1] // 2, SIZE[0] // 2]
    assert centre in near_tris
    # the near box alone covers the same pixels with the same triangles where it is drawn
    alone = render_triangle_ids(v[:pr[0, 1]], pr[:1], tri[near_tris], cams)
    m = alone.mask[0]
    assert m.sum() > 100
    assert np.array_equal(zb.ids[0][m], near_tris[alone.ids[0][m]])


def test_visible_triangles_of_a_convex_solid_face_the_camera(body, cams):
    v, pr, tri = body
    s, e = pr[1]
    sel = np.all((tri >= s) & (tri < e), axis=1)
    tris = tri[sel] - s
    zb = render_triangle_ids(v[s:e], np.array([[0, e - s]]), tris, cams)
    face = facing_cameras(v[s:e], tris, cams, 0.0)
    for c in range(cams.n):
        seen = np.unique(zb.ids[c][zb.ids[c] >= 0])
        assert len(seen) > 3
        assert np.all(face[c, seen])


def test_near_plane_and_bad_input(body, cams):
    v, pr, tri = body
    far = render_triangle_ids(v + np.array([0, 0, 100.0]), pr, tri, cams)
    assert not far.mask.any()
    with pytest.raises(ShapeError):
        render_triangle_ids(v, pr, tri + len(v), cams)
    with pytest.raises(ShapeError):
        render_triangle_ids(v[None], pr, tri, cams)
