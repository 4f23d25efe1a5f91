"""numba ray-casting kernels of the synthetic renderer (private; see :mod:`pfmocap.synth.raycast`).

A scene is a table of primitives, one row of ``NCOL`` floats each:

====  =========  ==========================================================================
col   name       meaning
====  =========  ==========================================================================
0     type       0 capsule, 1 ellipsoid, 2 oriented box, 3 one-sided plane
1     material   integer material id (used by the shader, ignored here)
2:5   c          capsule end a / ellipsoid, box centre / a point on the plane
5:8   b          capsule end b / plane normal (unit, pointing at the visible side)
8     r          capsule radius / bounding-sphere radius (ellipsoid, box; 0 = plane)
9:18  M          row-major 3x3 world -> unit-shape map (ellipsoid, box: ``M (x - c)``);
                 plane: rows u, v (texture axes) and unused
====  =========  ==========================================================================
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

NCOL = 18
CAPSULE, ELLIPSOID, BOX, PLANE = 0, 1, 2, 3
_EPS = 1e-9


@njit(cache=True, inline="always")
def _capsule(ox, oy, oz, dx, dy, dz, p):
    ax, ay, az = p[2], p[3], p[4]
    bax, bay, baz = p[5] - ax, p[6] - ay, p[7] - az
    r = p[8]
    oax, oay, oaz = ox - ax, oy - ay, oz - az
    baba = bax * bax + bay * bay + baz * baz
    bard = bax * dx + bay * dy + baz * dz
    baoa = bax * oax + bay * oay + baz * oaz
    rdoa = dx * oax + dy * oay + dz * oaz
    oaoa = oax * oax + oay * oay + oaz * oaz
    a = baba - bard * bard
    b = baba * rdoa - baoa * bard
    c = baba * oaoa - baoa * baoa - r * r * baba
    h = b * b - a * c
    if a > _EPS and h >= 0.0:
        t = (-b - np.sqrt(h)) / a
        y = baoa + t * bard
        if y > 0.0 and y < baba and t > 0.0:
            return t
    # end caps (spheres); the cylinder hit failed or lies outside the segment
    best = np.inf
    for k in range(2):
        cx, cy, cz = (ax, ay, az) if k == 0 else (p[5], p[6], p[7])
        ocx, ocy, ocz = ox - cx, oy - cy, oz - cz
        bb = dx * ocx + dy * ocy + dz * ocz
        cc = ocx * ocx + ocy * ocy + ocz * ocz - r * r
        hh = bb * bb - cc
        if hh >= 0.0:
            t = -bb - np.sqrt(hh)
            if t > 0.0 and t < best:
                best = t
    return best


@njit(cache=True, inline="always")
def _local(ox, oy, oz, dx, dy, dz, p):
    # ray in the unit-shape frame of an ellipsoid or box
    rx, ry, rz = ox - p[2], oy - p[3], oz - p[4]
    lox = p[9] * rx + p[10] * ry + p[11] * rz
    loy = p[12] * rx + p[13] * ry + p[14] * rz
    loz = p[15] * rx + p[16] * ry + p[17] * rz
    ldx = p[9] * dx + p[10] * dy + p[11] * dz
    ldy = p[12] * dx + p[13] * dy + p[14] * dz
    ldz = p[15] * dx + p[16] * dy + p[17] * dz
    return lox, loy, loz, ldx, ldy, ldz


@njit(cache=True, inline="always")
def _ellipsoid(ox, oy, oz, dx, dy, dz, p):
    lox, loy, loz, ldx, ldy, ldz = _local(ox, oy, oz, dx, dy, dz, p)
    a = ldx * ldx + ldy * ldy + ldz * ldz
    b = lox * ldx + loy * ldy + loz * ldz
    c = lox * lox + loy * loy + loz * loz - 1.0
    h = b * b - a * c
    if h < 0.0 or a < _EPS:
        return np.inf
    t = (-b - np.sqrt(h)) / a
    return t if t > 0.0 else np.inf


@njit(cache=True, inline="always")
def _box(ox, oy, oz, dx, dy, dz, p):
    lo = _local(ox, oy, oz, dx, dy, dz, p)
    tnear = -np.inf
    tfar = np.inf
    for k in range(3):
        o = lo[k]
        d = lo[k + 3]
        if abs(d) < _EPS:
            if o < -1.0 or o > 1.0:
                return np.inf
        else:
            t1 = (-1.0 - o) / d
            t2 = (1.0 - o) / d
            if t1 > t2:
                t1, t2 = t2, t1
            tnear = max(tnear, t1)
            tfar = min(tfar, t2)
    if tnear > tfar or tnear <= 0.0:
        return np.inf
    return tnear


@njit(cache=True, inline="always")
def _plane(ox, oy, oz, dx, dy, dz, p):
    nx, ny, nz = p[5], p[6], p[7]
    den = nx * dx + ny * dy + nz * dz
    if den >= -_EPS:  # one-sided: seen only from the side the normal points to
        return np.inf
    t = (nx * (p[2] - ox) + ny * (p[3] - oy) + nz * (p[4] - oz)) / den
    return t if t > 0.0 else np.inf


@njit(cache=True, inline="always")
def _bound_miss(ox, oy, oz, dx, dy, dz, p, tbest):
    # True when the primitive's bounding sphere misses the ray or lies beyond tbest
    typ = int(p[0])
    if typ == PLANE:
        return False
    if typ == CAPSULE:
        cx, cy, cz = 0.5 * (p[2] + p[5]), 0.5 * (p[3] + p[6]), 0.5 * (p[4] + p[7])
        ex, ey, ez = p[5] - p[2], p[6] - p[3], p[7] - p[4]
        rb = 0.5 * np.sqrt(ex * ex + ey * ey + ez * ez) + p[8]
    else:
        cx, cy, cz = p[2], p[3], p[4]
        rb = p[8]
    ocx, ocy, ocz = ox - cx, oy - cy, oz - cz
    b = dx * ocx + dy * ocy + dz * ocz
    c = ocx * ocx + ocy * ocy + ocz * ocz - rb * rb
    h = b * b - c
    if h < 0.0:
        return True
    sh = np.sqrt(h)
    return (-b + sh) < 0.0 or (-b - sh) > tbest


@njit(cache=True, inline="always")
def _hit(ox, oy, oz, dx, dy, dz, p):
    typ = int(p[0])
    if typ == CAPSULE:
        return _capsule(ox, oy, oz, dx, dy, dz, p)
    if typ == ELLIPSOID:
        return _ellipsoid(ox, oy, oz, dx, dy, dz, p)
    if typ == BOX:
        return _box(ox, oy, oz, dx, dy, dz, p)
    return _plane(ox, oy, oz, dx, dy, dz, p)


@njit(cache=True, parallel=True)
def cast_kernel(origin, dirs, prims, depth, ident):
    """Nearest hit per pixel: fills ``depth (H, W)`` (inf = none) and ``ident (H, W)`` (-1 = none)."""
    H, W = depth.shape
    n = prims.shape[0]
    ox, oy, oz = origin[0], origin[1], origin[2]
    for i in prange(H):
        for j in range(W):
            dx, dy, dz = dirs[i, j, 0], dirs[i, j, 1], dirs[i, j, 2]
            best = np.inf
            bid = -1
            for k in range(n):
                p = prims[k]
                if _bound_miss(ox, oy, oz, dx, dy, dz, p, best):
                    continue
                t = _hit(ox, oy, oz, dx, dy, dz, p)
                if t < best:
                    best = t
                    bid = k
            depth[i, j] = best
            ident[i, j] = bid


@njit(cache=True, parallel=True)
def shadow_kernel(points, receive, light, prims, out):
    """``out (H, W)`` = 1 where the ray from ``points (H, W, 3)`` towards ``light`` hits a primitive.

    Only pixels with ``receive (H, W)`` True are tested (the others are set to 0).
    """
    H, W = out.shape
    n = prims.shape[0]
    dx, dy, dz = light[0], light[1], light[2]
    for i in prange(H):
        for j in range(W):
            out[i, j] = 0.0
            if not receive[i, j]:
                continue
            ox, oy, oz = points[i, j, 0], points[i, j, 1], points[i, j, 2]
            for k in range(n):
                p = prims[k]
                if _bound_miss(ox, oy, oz, dx, dy, dz, p, np.inf):
                    continue
                if _hit(ox, oy, oz, dx, dy, dz, p) < np.inf:
                    out[i, j] = 1.0
                    break
