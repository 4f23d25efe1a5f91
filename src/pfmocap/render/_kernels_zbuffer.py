"""numba kernel of the z-buffer triangle-index renderer (private; see ``pfmocap.render.zbuffer``).

The coverage rule, the row intersections and the depth interpolation are the functions of
``_geometry`` compiled without fastmath, so the kernel equals the numpy reference bit for bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from pfmocap.render import _geometry as g
from pfmocap.render._kernels import project_into

_edge_x = njit(cache=True, error_model="numpy")(g.edge_x)
_edge_slope = njit(cache=True, error_model="numpy")(g.edge_slope)
_canonical = njit(cache=True, error_model="numpy")(g.canonical)
_pixel_span = njit(cache=True, error_model="numpy")(g.pixel_span)
_row_range = njit(cache=True, error_model="numpy")(g.row_range)
_area2 = njit(cache=True, error_model="numpy")(g.triangle_area2)
_inverse_depth = njit(cache=True, error_model="numpy")(g.inverse_depth)


@njit(cache=True, error_model="numpy")
def _raster_triangle(t, ux, uy, iz, a, b, c, W, H, ids, zbuf, ex, ek):
    """Z-test every covered pixel of triangle t (vertices a, b, c) into ids / zbuf (H, W);
    ex (3, 4), ek (3,) scratch for the canonical edges and their slopes."""
    u0 = ux[a]
    v0 = uy[a]
    u1 = ux[b]
    v1 = uy[b]
    u2 = ux[c]
    v2 = uy[c]
    area2 = _area2(u0, v0, u1, v1, u2, v2)
    if not (area2 > 0.0 or area2 < 0.0):  # edge-on (or NaN): faces no camera, drawn by its neighbours
        return
    r0, r1 = _row_range(min(v0, min(v1, v2)), max(v0, max(v1, v2)), H)
    if r0 > r1:
        return
    pu = (u0, u1, u2)
    pv = (v0, v1, v2)
    for i in range(3):
        j = (i + 1) % 3
        ax, ay, bx, by = _canonical(pu[i], pv[i], pu[j], pv[j])
        ex[i, 0] = ax
        ex[i, 1] = ay
        ex[i, 2] = bx
        ex[i, 3] = by
        ek[i] = _edge_slope(ax, ay, bx, by) if ay != by else 0.0
    iz0 = iz[a]
    iz1 = iz[b]
    iz2 = iz[c]
    for r in range(r0, r1 + 1):
        y = float(r)
        xl = np.inf
        xr = -np.inf
        for i in range(3):
            ax = ex[i, 0]
            ay = ex[i, 1]
            bx = ex[i, 2]
            by = ex[i, 3]
            if ay <= y <= by:
                if y == ay:
                    xl = min(xl, ax)
                    xr = max(xr, ax)
                if y == by:
                    xl = min(xl, bx)
                    xr = max(xr, bx)
                if y != ay and y != by:
                    x = _edge_x(ax, ay, bx, by, ek[i], y)
                    xl = min(xl, x)
                    xr = max(xr, x)
        if not (xl <= xr):
            continue
        pa, pb = _pixel_span(xl, xr, W)
        for x in range(pa, pb + 1):
            d = _inverse_depth(u0, v0, iz0, u1, v1, iz1, u2, v2, iz2, area2, float(x), y)
            if d > zbuf[r, x]:
                zbuf[r, x] = d
                ids[r, x] = t


@njit(cache=True, parallel=True, error_model="numpy")
def zbuffer_kernel(wv, part_ranges, tri, tri_part, K, dist, R, t, size, near, ids, zbuf):
    """Triangle index and 1 / depth of the nearest triangle per pixel, for one pose in C cameras.

    wv (V, 3) float64 world vertices; part_ranges (Q, 2); tri (T, 3) int64; tri_part (T,) int64;
    K, dist, R, t, size: stacked cameras; ids (C, Hm, Wm) int32 (filled with -1 by the caller),
    zbuf (C, Hm, Wm) float64 (zeros). Triangles of parts with a vertex at depth <= near are
    skipped; ties keep the lower triangle index.
    """
    V = wv.shape[0]
    C = K.shape[0]
    Q = part_ranges.shape[0]
    T = tri.shape[0]
    X = np.empty(V)
    Y = np.empty(V)
    Z = np.empty(V)
    for v in range(V):
        X[v] = wv[v, 0]
        Y[v] = wv[v, 1]
        Z[v] = wv[v, 2]
    ux = np.empty((C, V))
    uy = np.empty((C, V))
    z = np.empty((C, V))
    iz = np.empty((C, V))
    ok = np.zeros((C, Q), np.bool_)
    ex = np.empty((C, 3, 4))
    ek = np.empty((C, 3))
    for c in prange(C):
        project_into(X, Y, Z, K[c], dist[c], R[c], t[c], ux[c], uy[c], z[c])
        for v in range(V):
            iz[c, v] = 1.0 / z[c, v]
        for q in range(Q):
            s = part_ranges[q, 0]
            e = part_ranges[q, 1]
            good = e > s
            for v in range(s, e):
                if not (z[c, v] > near):
                    good = False
                    break
            ok[c, q] = good
        W = size[c, 0]
        H = size[c, 1]
        for k in range(T):
            if ok[c, tri_part[k]]:
                _raster_triangle(k, ux[c], uy[c], iz[c], tri[k, 0], tri[k, 1], tri[k, 2], W, H, ids[c], zbuf[c],
                                 ex[c], ek[c])
