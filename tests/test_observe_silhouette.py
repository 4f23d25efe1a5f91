"""Silhouette likelihood: both fast numba paths (fold edges + bit rows, and the older convex
hull + sorted spans) == dense reference, exactly, on every input."""

import numpy as np
import pytest

from pfmocap.errors import ConfigError, ShapeError
from pfmocap.observe import (
    LikelihoodConfig,
    ObservationFrame,
    dense_errors,
    downsample_mask,
    silhouette_errors,
    silhouette_errors_naive,
    silhouette_errors_reference,
)
from pfmocap.observe.blocking import BlockingLayer
from pfmocap.render import reference_masks
from pfmocap.render.spans import PartTopology
from pfmocap.render.synthetic import random_poses, ring_rig, standin_body

SIZE = (161, 121)  # odd sizes: partial blocks when downsampling


@pytest.fixture(scope="module")
def setup():
    v, pr, tri = standin_body(n_ring=8)
    cams = ring_rig(3, size=SIZE, focal=190.0, rng=np.random.default_rng(7))
    rng = np.random.default_rng(8)
    wv = random_poses(rng, v, pr, 5, sigma_root=0.3)
    fg = reference_masks(random_poses(rng, v, pr, 1)[:1], pr, tri, cams)[0]
    fg[:, 5:20, 5:30] = True  # clutter not explained by the body
    return v, pr, tri, cams, wv, fg


def _occluders(cams):
    return [(cams.names[0], np.array([[60.0, 40.0], [120.0, 45.0], [110.0, 110.0], [55.0, 100.0]])),
            (2, np.array([[0.0, 0.0], [80.0, 0.0], [0.0, 70.0]]))]


@pytest.mark.parametrize("kind", ["fg", "empty", "full", "occluded"])
def test_fast_equals_reference(setup, kind):
    _v, pr, tri, cams, wv, fg = setup
    f = {"fg": fg, "empty": np.zeros_like(fg), "full": np.ones_like(fg), "occluded": fg}[kind]
    block = BlockingLayer.from_cameras(cams, _occluders(cams)).mask if kind == "occluded" else None
    obs = ObservationFrame.build(f, block)
    ref = silhouette_errors_reference(wv, pr, tri, cams, obs)
    topo = PartTopology.build(tri, pr)
    for fast in (silhouette_errors(wv, pr, cams, obs), silhouette_errors(wv, pr, cams, obs, topology=topo),
                 silhouette_errors(wv, pr, cams, obs, triangles=tri)):
        assert fast.shape == (len(wv), cams.n) and fast.dtype == np.int64
        np.testing.assert_array_equal(fast, ref)
    if kind == "empty":
        masks = reference_masks(wv, pr, tri, cams)
        np.testing.assert_array_equal(fast, masks.sum(axis=(2, 3)))  # error = rendered area
    if kind == "occluded":
        assert not np.array_equal(fast, silhouette_errors(wv, pr, cams, ObservationFrame.build(f)))


@pytest.mark.parametrize("scale", [2, 4])
def test_downsampled_scale(setup, scale):
    _v, pr, tri, cams, wv, fg = setup
    block = BlockingLayer.from_cameras(cams, _occluders(cams)).mask
    obs = ObservationFrame.build(fg, block, scale=scale)
    assert obs.fg.shape[1:] == (-(-SIZE[1] // scale), -(-SIZE[0] // scale))
    ref = silhouette_errors_reference(wv, pr, tri, cams, obs)
    np.testing.assert_array_equal(silhouette_errors(wv, pr, cams, obs), ref)
    np.testing.assert_array_equal(silhouette_errors(wv, pr, cams, obs, triangles=tri), ref)
    # the true pose scores better than perturbed ones at every scale
    obs_self = ObservationFrame.build(reference_masks(wv[:1], pr, tri, cams)[0], scale=scale)
    e = silhouette_errors(wv, pr, cams, obs_self).sum(axis=1)
    assert e[0] == e.min()


def test_downsample_mask_majority():
    rng = np.random.default_rng(9)
    m = rng.random((2, 7, 9)) < 0.5
    for s in (2, 4):
        d = downsample_mask(m, s)
        assert d.shape == (2, -(-7 // s), -(-9 // s))
        for c in range(2):
            for i in range(d.shape[1]):
                for j in range(d.shape[2]):
                    blk = m[c, i * s:(i + 1) * s, j * s:(j + 1) * s]
                    assert d[c, i, j] == (2 * blk.sum() >= s * s)
    np.testing.assert_array_equal(downsample_mask(m, 1), m)


def test_downsample_mask_kernel_equals_numpy_reference():
    """The numba kernel == the numpy reference on every shape: partial blocks, exact ties
    (half of a block set), leading axes, any dtype, empty images."""
    from pfmocap.observe.silhouette import downsample_mask_reference

    rng = np.random.default_rng(10)
    shapes = [(7, 9), (1, 1), (2, 5, 3), (3, 490, 656), (2, 2, 13, 16), (4, 8, 8), (2, 0, 5)]
    for shape in shapes:
        for density in (0.1, 0.5, 0.9):
            m = rng.random(shape) < density
            for s in (1, 2, 4):
                d = downsample_mask(m, s)
                r = downsample_mask_reference(m, s)
                assert d.dtype == bool and d.shape == r.shape
                np.testing.assert_array_equal(d, r)
    # ties: exactly half of every 2 x 2 and 4 x 4 block set -> every coarse pixel set; one less -> none
    half = np.zeros((1, 8, 8), bool)
    half[:, ::2, :] = True
    assert downsample_mask(half, 2).all() and downsample_mask(half, 4).all()
    less = half.copy()
    less[:, 0, 0] = less[:, 0, 4] = less[:, 4, 0] = less[:, 4, 4] = False
    np.testing.assert_array_equal(downsample_mask(less, 4), np.zeros((1, 2, 2), bool))
    np.testing.assert_array_equal(downsample_mask(less, 4), downsample_mask_reference(less, 4))
    # uint8 0 / 255 masks and a non-contiguous view: nonzero counts as set
    u = (rng.random((3, 21, 30)) < 0.5).astype(np.uint8) * 255
    np.testing.assert_array_equal(downsample_mask(u, 2), downsample_mask_reference(u > 0, 2))
    v = (rng.random((30, 21)) < 0.5).T
    np.testing.assert_array_equal(downsample_mask(v, 4), downsample_mask_reference(v, 4))
    with pytest.raises(ShapeError):
        downsample_mask(np.zeros(5, bool), 2)
    with pytest.raises(ShapeError):
        downsample_mask(np.zeros((4, 4), bool), 0)


def test_prefix_sums_vs_dense(setup):
    *_, fg = setup
    rng = np.random.default_rng(10)
    block = rng.random(fg.shape) < 0.8
    obs = ObservationFrame.build(fg, block)
    assert "sums" not in vars(obs) and "bits" not in vars(obs)  # built on first use only
    np.testing.assert_array_equal(obs.sum_b[:, :, 1:], np.cumsum(block, axis=2))
    np.testing.assert_array_equal(obs.sum_fb[:, :, 1:], np.cumsum(fg & block, axis=2))
    assert np.all(obs.sum_b[:, :, 0] == 0)
    np.testing.assert_array_equal(obs.count_fb, (fg & block).sum(axis=(1, 2)))
    # the identity |P&B| + |F&B| - 2|P&F&B| on random dense masks
    P = rng.random((3,) + fg.shape) < 0.3
    want = ((P ^ fg) & block).sum(axis=(2, 3))
    pb = (P & block).sum(axis=(2, 3))
    pfb = (P & fg & block).sum(axis=(2, 3))
    np.testing.assert_array_equal(pb + obs.count_fb - 2 * pfb, want)
    np.testing.assert_array_equal(dense_errors(P, obs), want)


def test_random_convex_parts_many_poses():
    from pfmocap.render.synthetic import assemble, convex_solid

    rng = np.random.default_rng(11)
    solids = [convex_solid(rng.normal([0, 0, 1], [0.3, 0.3, 0.4], 3) + rng.normal(0, 0.12, (rng.integers(4, 40), 3)))
              for _ in range(8)]
    v, pr, tri = assemble(solids)
    cams = ring_rig(2, size=(96, 80), focal=110.0, radius=2.0)
    wv = random_poses(rng, v, pr, 12, sigma_rot=1.0, sigma_pos=0.1, sigma_root=0.4)
    fg = reference_masks(wv[:1], pr, tri, cams)[0] ^ (rng.random((2, 80, 96)) < 0.05)
    obs = ObservationFrame.build(fg)
    ref = silhouette_errors_reference(wv, pr, tri, cams, obs)
    np.testing.assert_array_equal(silhouette_errors(wv, pr, cams, obs), ref)
    np.testing.assert_array_equal(silhouette_errors(wv, pr, cams, obs, triangles=tri), ref)


def test_naive_baseline_close_to_exact(setup):
    _v, pr, tri, cams, wv, fg = setup
    obs = ObservationFrame.build(fg)
    fast = silhouette_errors(wv[:2], pr, cams, obs)
    naive = silhouette_errors_naive(wv[:2], tri, cams, obs)
    from scipy.ndimage import binary_dilation, binary_erosion

    masks = reference_masks(wv[:2], pr, tri, cams)
    ring = np.array([[(binary_dilation(m) & ~binary_erosion(m)).sum() for m in mm] for mm in masks])
    assert np.all(np.abs(naive - fast) <= ring)  # cv2's fill rule differs on the boundary only
    assert np.any(naive != fast)


def test_errors_and_config(setup):
    _v, pr, _tri, cams, wv, fg = setup
    obs = ObservationFrame.build(fg[:2])
    with pytest.raises(ShapeError):
        silhouette_errors(wv, pr, cams, obs)
    with pytest.raises(ShapeError):
        ObservationFrame.build(fg, np.ones((1, 2, 3), bool))
    with pytest.raises(ShapeError):
        ObservationFrame.build(fg, scale=3)
    with pytest.raises(ConfigError):
        LikelihoodConfig(scale=3)
    assert ObservationFrame.build(fg, scale=LikelihoodConfig(scale=2).scale).fg.shape[1:] == (
        (fg.shape[1] + 1) // 2, (fg.shape[2] + 1) // 2)
    assert silhouette_errors(wv[:0], pr, cams, ObservationFrame.build(fg)).shape == (0, cams.n)


def test_bit_rows_and_popcount():
    from pfmocap.observe._kernels import popcount

    rng = np.random.default_rng(14)
    fg = rng.random((2, 9, 131)) < 0.5  # 131 columns: a partial last word
    block = rng.random(fg.shape) < 0.7
    obs = ObservationFrame.build(fg, block)
    bits = obs.bits
    assert bits.shape == (2, 9, 3, 2) and bits.dtype == np.uint64
    for k, m in ((0, block), (1, fg & block)):
        pad = np.zeros(m.shape[:2] + (3 * 64,), bool)
        pad[..., :131] = m
        want = np.packbits(pad.reshape(2, 9, 3, 64), axis=-1, bitorder="little").view(np.uint64)[..., 0]
        np.testing.assert_array_equal(bits[..., k], want)
    for x in (0, 1, 2**63, 2**64 - 1, *rng.integers(0, 2**63, 20, dtype=np.uint64)):
        assert popcount(np.uint64(x)) == int(x).bit_count()


def test_fold_path_integer_ties_and_degenerate_faces():
    """Vertices projecting exactly onto integer pixels (edge-on faces, collinear points, pixel
    centres on edges): fold-edge path == reference, where the hull path may drop collinear points."""
    from pfmocap.render import CameraArrays
    from pfmocap.render.synthetic import assemble, convex_solid

    rng = np.random.default_rng(15)
    cams = CameraArrays(np.eye(3)[None], np.zeros((1, 5)), np.eye(3)[None], np.zeros((1, 3)), [[40, 30]])
    solids = []
    for _ in range(6):
        uv = rng.integers(-4, 44, (8, 2)).astype(float)
        uv = np.concatenate([uv, uv[:5]])  # the same pixel at two depths: edge-on faces
        z = np.concatenate([rng.choice([1.0, 2.0, 4.0], 8), np.full(5, 8.0)])
        solids.append(convex_solid(np.column_stack([uv * z[:, None], z])))
    v, pr, tri = assemble(solids)
    wv = v[None]
    fg = rng.random((1, 30, 40)) < 0.3
    obs = ObservationFrame.build(fg)
    ref = silhouette_errors_reference(wv, pr, tri, cams, obs)
    np.testing.assert_array_equal(silhouette_errors(wv, pr, cams, obs, triangles=tri), ref)


def test_topology_mismatch_is_a_shape_error(setup):
    _v, pr, tri, cams, wv, fg = setup
    obs = ObservationFrame.build(fg)
    topo = PartTopology.build(tri[: len(tri) // 2], pr[: len(pr) // 2])
    with pytest.raises(ShapeError):
        silhouette_errors(wv, pr, cams, obs, topology=topo)
    with pytest.raises(ShapeError):
        silhouette_errors(wv, pr, cams, obs, topology="not a topology")


def test_breakdown_helper_equals_kernel(setup):
    from pfmocap.observe import _kernels

    _v, pr, tri, cams, wv, fg = setup
    obs = ObservationFrame.build(fg)
    topo = PartTopology.build(tri, pr)
    out = np.zeros((len(wv), cams.n, 2), np.int64)
    _kernels.breakdown_kernel(3, wv, pr, *topo.kernel_args(), cams.K, cams.dist, cams.R, cams.t, cams.size,
                              0.05, obs.bits, out)
    want = silhouette_errors(wv, pr, cams, obs, topology=topo)
    np.testing.assert_array_equal(out[..., 0] + obs.count_fb - 2 * out[..., 1], want)
    _kernels.breakdown_kernel(2, wv, pr, *topo.kernel_args(), cams.K, cams.dist, cams.R, cams.t, cams.size,
                              0.05, obs.bits, out)
    assert not out.any()
