"""Per-pixel ray casting of analytic primitives (capsules, ellipsoids, boxes, planes) with a z-buffer.

The synthetic subject and its room are built from smooth analytic shapes, never from the
tracker's convex polytopes. :func:`cast` finds the nearest primitive per pixel (numba,
``parallel=True`` over image rows), :func:`cast_reference` is the plain numpy reference it is
tested against, :func:`surface` gives hit points, normals and texture coordinates, and
:func:`shadow` tests shadow rays towards a directional light.
"""

from __future__ import annotations

import numpy as np

from pfmocap.errors import check_array
from pfmocap.synth import _kernels as K
from pfmocap.synth._kernels import BOX, CAPSULE, ELLIPSOID, NCOL, PLANE

__all__ = ["NCOL", "box", "capsule", "cast", "cast_reference", "ellipsoid", "plane", "shadow", "surface"]


def capsule(a, b, radius: float, material: int) -> np.ndarray:
    """One capsule row: the points within ``radius`` of the segment ``a (3,)`` - ``b (3,)``."""
    row = np.zeros(NCOL)
    row[0], row[1] = CAPSULE, material
    row[2:5], row[5:8], row[8] = a, b, radius
    return row


def ellipsoid(center, R, radii, material: int) -> np.ndarray:
    """One ellipsoid row: centre ``(3,)``, axes = columns of ``R (3, 3)``, semi-axes ``radii (3,)``."""
    row = np.zeros(NCOL)
    row[0], row[1] = ELLIPSOID, material
    row[2:5] = center
    row[8] = float(np.max(radii))
    row[9:18] = (np.diag(1.0 / np.asarray(radii, float)) @ np.asarray(R, float).T).ravel()
    return row


def box(center, R, half, material: int) -> np.ndarray:
    """One oriented box row: centre ``(3,)``, axes = columns of ``R (3, 3)``, half sizes ``half (3,)``."""
    row = np.zeros(NCOL)
    row[0], row[1] = BOX, material
    row[2:5] = center
    row[8] = float(np.linalg.norm(half))
    row[9:18] = (np.diag(1.0 / np.asarray(half, float)) @ np.asarray(R, float).T).ravel()
    return row


def plane(point, normal, u, v, material: int) -> np.ndarray:
    """One one-sided plane row, visible from the side ``normal (3,)`` points to; ``u, v`` texture axes."""
    row = np.zeros(NCOL)
    row[0], row[1] = PLANE, material
    row[2:5] = point
    row[5:8] = np.asarray(normal, float) / np.linalg.norm(normal)
    row[9:12], row[12:15] = u, v
    return row


def _check(origin, dirs, prims):
    origin = check_array("origin", origin, (3,), "f").astype(np.float64)
    dirs = check_array("dirs", dirs, (None, None, 3), "f")
    prims = check_array("prims", prims, (None, NCOL), "f").astype(np.float64)
    return origin, np.ascontiguousarray(dirs, dtype=np.float64), np.ascontiguousarray(prims)


def cast(origin, dirs, prims):
    """Nearest primitive along every pixel ray.

    Parameters
    ----------
    origin : (3,) float, the camera centre (all rays start there).
    dirs : (H, W, 3) float, unit ray directions per pixel.
    prims : (N, NCOL) float, primitive rows.

    Returns
    -------
    depth : (H, W) float64, ray length to the hit (inf where nothing is hit).
    ident : (H, W) int32, row of the hit primitive (-1 where nothing is hit).
    """
    origin, dirs, prims = _check(origin, dirs, prims)
    H, W = dirs.shape[:2]
    depth = np.empty((H, W))
    ident = np.empty((H, W), np.int32)
    K.cast_kernel(origin, dirs, prims, depth, ident)
    return depth, ident


def _t_reference(o, d, p):
    """Ray lengths of ``d (N, 3)`` from ``o (3,)`` to primitive ``p`` (inf = miss), numpy."""
    typ = int(p[0])
    inf = np.full(len(d), np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        if typ == CAPSULE:
            a, b, r = p[2:5], p[5:8], p[8]
            ba, oa = b - a, o - a
            baba, baoa, oaoa = ba @ ba, ba @ oa, oa @ oa
            bard, rdoa = d @ ba, d @ oa
            A = baba - bard * bard
            B = baba * rdoa - baoa * bard
            C = baba * oaoa - baoa * baoa - r * r * baba
            h = B * B - A * C
            t = (-B - np.sqrt(h)) / A
            y = baoa + t * bard
            ok = (A > K._EPS) & (h >= 0) & (y > 0) & (y < baba) & (t > 0)
            caps = inf.copy()
            for c in (a, b):
                oc = o - c
                bb = d @ oc
                hh = bb * bb - (oc @ oc - r * r)
                tc = -bb - np.sqrt(hh)
                good = (hh >= 0) & (tc > 0)
                caps = np.where(good & (tc < caps), tc, caps)
            return np.where(ok, t, caps)
        M = p[9:18].reshape(3, 3)
        if typ in (ELLIPSOID, BOX):
            lo = M @ (o - p[2:5])
            ld = d @ M.T
            if typ == ELLIPSOID:
                A = np.sum(ld * ld, axis=1)
                B = ld @ lo
                C = lo @ lo - 1.0
                h = B * B - A * C
                t = (-B - np.sqrt(h)) / A
                return np.where((h >= 0) & (A >= K._EPS) & (t > 0), t, inf)
            small = np.abs(ld) < K._EPS
            t1 = (-1.0 - lo) / ld
            t2 = (1.0 - lo) / ld
            tn = np.where(small, -np.inf, np.minimum(t1, t2)).max(axis=1)
            tf = np.where(small, np.inf, np.maximum(t1, t2)).min(axis=1)
            outside = (small & ((lo < -1) | (lo > 1))).any(axis=1)
            return np.where(~outside & (tn <= tf) & (tn > 0), tn, inf)
        n = p[5:8]
        den = d @ n
        t = (n @ (p[2:5] - o)) / den
        return np.where((den < -K._EPS) & (t > 0), t, inf)


def cast_reference(origin, dirs, prims):
    """Plain numpy version of :func:`cast` (same arguments and results, no bounding spheres)."""
    origin, dirs, prims = _check(origin, dirs, prims)
    H, W = dirs.shape[:2]
    d = dirs.reshape(-1, 3)
    depth = np.full(len(d), np.inf)
    ident = np.full(len(d), -1, np.int32)
    for k, p in enumerate(prims):
        t = _t_reference(origin, d, p)
        closer = t < depth
        depth[closer], ident[closer] = t[closer], k
    return depth.reshape(H, W), ident.reshape(H, W)


def surface(origin, dirs, depth, ident, prims):
    """Hit points, outward unit normals and texture coordinates of a :func:`cast` result.

    Parameters
    ----------
    origin : (3,), dirs : (..., 3), depth : (...), ident : (...), prims : (N, NCOL).
        Any leading shape (a whole image (H, W) or a list of pixels (N,)).

    Returns
    -------
    points : (..., 3) world hit points (0 where nothing is hit).
    normals : (..., 3) unit normals facing the outside of the hit shape.
    local : (..., 3) texture coordinates attached to the shape: capsule (distance along the
        axis from end a, 0, 0) in metres; ellipsoid: the point on the unit sphere; box: metric
        coordinates in the box frame; plane: (u . x, v . x, 0) in metres.
    """
    origin = check_array("origin", origin, (3,), "f").astype(np.float64)
    dirs = check_array("dirs", dirs, (..., 3), "f")
    prims = check_array("prims", prims, (None, NCOL), "f")
    shape = dirs.shape[:-1]
    depth = check_array("depth", depth, shape, "f")
    ident = check_array("ident", ident, shape, "iu")
    points = np.zeros(shape + (3,))
    normals = np.zeros(shape + (3,))
    local = np.zeros(shape + (3,))
    hit = ident >= 0
    ids = ident[hit]
    P = origin + dirs[hit] * depth[hit][:, None]
    N = np.zeros_like(P)
    L = np.zeros_like(P)
    order = np.argsort(ids, kind="stable")
    bounds = np.searchsorted(ids[order], np.arange(len(prims) + 1))
    for k in range(len(prims)):
        sel = order[bounds[k]:bounds[k + 1]]
        if len(sel) == 0:
            continue
        x = P[sel]
        p = prims[k]
        typ = int(p[0])
        if typ == CAPSULE:
            a, b = p[2:5], p[5:8]
            ba = b - a
            s = np.clip((x - a) @ ba / max(ba @ ba, 1e-12), 0.0, 1.0)
            n = x - (a + s[:, None] * ba)
            L[sel, 0] = s * np.linalg.norm(ba)
        elif typ in (ELLIPSOID, BOX):
            M = p[9:18].reshape(3, 3)
            lo = (x - p[2:5]) @ M.T
            if typ == ELLIPSOID:
                n = lo @ M  # gradient of |M (x - c)|^2 / 2
                L[sel] = lo
            else:
                rows = np.arange(len(lo))
                ax = np.argmax(np.abs(lo), axis=1)
                e = np.zeros_like(lo)
                e[rows, ax] = np.sign(lo[rows, ax])
                n = e @ M
                L[sel] = lo / np.linalg.norm(M, axis=1)  # metric: diag(half) M (x - c)
        else:
            n = np.broadcast_to(p[5:8], x.shape)
            L[sel, 0] = x @ p[9:12]
            L[sel, 1] = x @ p[12:15]
        N[sel] = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    points[hit] = P
    normals[hit] = N
    local[hit] = L
    return points, normals, local


def shadow(points, receive, light, prims) -> np.ndarray:
    """1 where the ray from a point towards the light is blocked by one of ``prims``, else 0.

    Parameters
    ----------
    points : (H, W, 3) world points (e.g. from :func:`surface`), lifted off their surface by the caller.
    receive : (H, W) bool, pixels to test (the others are 0).
    light : (3,) unit direction towards the light.
    prims : (N, NCOL) the shadow casters.

    Returns
    -------
    (H, W) float32.
    """
    points = np.ascontiguousarray(check_array("points", points, (None, None, 3), "f"), np.float64)
    H, W = points.shape[:2]
    receive = np.ascontiguousarray(check_array("receive", receive, (H, W), "b"))
    light = check_array("light", light, (3,), "f").astype(np.float64)
    prims = np.ascontiguousarray(check_array("prims", prims, (None, NCOL), "f"), np.float64)
    out = np.zeros((H, W), np.float32)
    if len(prims):
        K.shadow_kernel(points, receive, light, prims, out)
    return out
