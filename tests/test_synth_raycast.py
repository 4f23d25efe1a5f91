"""Ray-casting kernels of the synthetic renderer against plain numpy references."""

from __future__ import annotations

import numpy as np
import pytest

from pfmocap.errors import ShapeError
from pfmocap.synth import raycast as rc


def _random_prims(rng, n=12):
    rows = []
    for k in range(n):
        c = rng.uniform(-1, 1, 3)
        R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        kind = k % 3
        if kind == 0:
            rows.append(rc.capsule(c, c + rng.normal(0, 0.4, 3), rng.uniform(0.05, 0.25), k))
        elif kind == 1:
            rows.append(rc.ellipsoid(c, R, rng.uniform(0.05, 0.4, 3), k))
        else:
            rows.append(rc.box(c, R, rng.uniform(0.05, 0.4, 3), k))
    rows.append(rc.plane((0, 0, -1.2), (0, 0, 1), (1, 0, 0), (0, 1, 0), n))
    return np.array(rows)


def _rays(rng, H=40, W=50):
    d = rng.normal(size=(H, W, 3)) * [0.4, 0.4, 0.4] + [0.0, -1.0, 0.0]
    return np.array([0.1, 4.0, 0.3]), d / np.linalg.norm(d, axis=2, keepdims=True)


def test_cast_matches_numpy_reference():
    rng = np.random.default_rng(0)
    prims = _random_prims(rng)
    o, d = _rays(rng)
    depth, ident = rc.cast(o, d, prims)
    rdepth, rident = rc.cast_reference(o, d, prims)
    assert np.array_equal(ident, rident)
    assert np.array_equal(np.isinf(depth), np.isinf(rdepth))
    fin = np.isfinite(depth)
    assert fin.sum() > 500 and len(np.unique(ident)) > 8
    np.testing.assert_allclose(depth[fin], rdepth[fin], rtol=1e-12, atol=1e-12)


def test_surface_points_lie_on_the_shapes():
    rng = np.random.default_rng(1)
    prims = _random_prims(rng)
    o, d = _rays(rng)
    depth, ident = rc.cast(o, d, prims)
    pts, nrm, _ = rc.surface(o, d, depth, ident, prims)
    hit = ident >= 0
    np.testing.assert_allclose(np.linalg.norm(nrm[hit], axis=1), 1.0, atol=1e-9)
    # normals face the camera (we see outer surfaces)
    assert np.all(np.sum(nrm[hit] * d[hit], axis=1) < 1e-9)
    for k, p in enumerate(prims):
        x = pts[ident == k]
        if not len(x):
            continue
        typ = int(p[0])
        if typ == rc.CAPSULE:
            a, b = p[2:5], p[5:8]
            s = np.clip((x - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
            dist = np.linalg.norm(x - (a + s[:, None] * (b - a)), axis=1)
            np.testing.assert_allclose(dist, p[8], atol=1e-9)
        elif typ in (rc.ELLIPSOID, rc.BOX):
            lo = (x - p[2:5]) @ p[9:18].reshape(3, 3).T
            val = np.linalg.norm(lo, axis=1) if typ == rc.ELLIPSOID else np.abs(lo).max(axis=1)
            np.testing.assert_allclose(val, 1.0, atol=1e-9)
        else:
            np.testing.assert_allclose(x[:, 2], -1.2, atol=1e-9)


def test_shadow_kernel_matches_reference():
    rng = np.random.default_rng(2)
    prims = _random_prims(rng)
    casters = prims[:6]
    H, W = 30, 30
    pts = np.zeros((H, W, 3))
    pts[..., 0], pts[..., 1] = np.meshgrid(np.linspace(-2, 2, W), np.linspace(-2, 2, H))
    pts[..., 2] = -1.2
    receive = rng.random((H, W)) < 0.8
    light = np.array([0.3, 0.2, 0.93]) / np.linalg.norm([0.3, 0.2, 0.93])
    out = rc.shadow(pts, receive, light, casters)
    ref = np.zeros((H, W), bool)
    for p in casters:
        o = pts.reshape(-1, 3)
        for n, x in enumerate(o):
            t = rc._t_reference(x, light[None, :], p)[0]
            ref.ravel()[n] |= np.isfinite(t)
    ref &= receive
    assert ref.sum() > 20
    assert np.array_equal(out.astype(bool), ref)


def test_capsule_hit_distance_exact():
    # a ray along -y through a z-axis capsule of radius 0.3 hits at y = 0.3
    prims = rc.capsule((0, 0, -1), (0, 0, 1), 0.3, 0)[None]
    o = np.array([0.0, 5.0, 0.5])
    d = np.array([[[0.0, -1.0, 0.0], [0.0, -1.0, 0.0]]])
    d[0, 1] = [0.0, -np.sqrt(0.5), -np.sqrt(0.5)]  # goes below the capsule's bottom cap: misses
    depth, ident = rc.cast(o, d, prims)
    assert depth[0, 0] == pytest.approx(4.7, abs=1e-12)
    assert ident[0, 0] == 0 and ident[0, 1] == -1


def test_checked_shapes():
    with pytest.raises(ShapeError):
        rc.cast(np.zeros(2), np.zeros((2, 2, 3)), np.zeros((1, rc.NCOL)))
    with pytest.raises(ShapeError):
        rc.cast(np.zeros(3), np.zeros((2, 2, 3)), np.zeros((1, 5)))
