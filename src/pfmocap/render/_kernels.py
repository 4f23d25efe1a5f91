"""numba kernels of the fast span rasterizer (private; see ``pfmocap.render.spans``).

Per (pose, camera): project the vertices, per convex part the convex hull of its projected
vertices (Andrew's monotone chain) and one pixel span per image row. The geometry is the
same code as the numpy reference (``_geometry``), compiled without fastmath, so both paths
agree bit for bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from pfmocap.render import _geometry as g

_distort = njit(cache=True)(g.distort_to_pixel)
_edge_x = njit(cache=True)(g.edge_x)
_canonical = njit(cache=True)(g.canonical)
_pixel_span = njit(cache=True)(g.pixel_span)
_row_range = njit(cache=True)(g.row_range)


@njit(cache=True)
def project_into(wv, K, dist, R, t, uv, z):
    """Project wv (V, 3) with one camera into uv (V, 2) and z (V,) (same ops as the reference)."""
    for v in range(wv.shape[0]):
        X = wv[v, 0]
        Y = wv[v, 1]
        Z = wv[v, 2]
        xc = R[0, 0] * X + R[0, 1] * Y + R[0, 2] * Z + t[0]
        yc = R[1, 0] * X + R[1, 1] * Y + R[1, 2] * Z + t[1]
        zc = R[2, 0] * X + R[2, 1] * Y + R[2, 2] * Z + t[2]
        z[v] = zc
        if zc != 0.0:
            u, w = _distort(xc / zc, yc / zc, K[0, 0], K[1, 1], K[0, 2], K[1, 2],
                            dist[0], dist[1], dist[2], dist[3], dist[4])
        else:
            u = np.inf
            w = np.inf
        uv[v, 0] = u
        uv[v, 1] = w


@njit(cache=True)
def _cross(ox, oy, ax, ay, bx, by):
    return (ax - ox) * (by - oy) - (ay - oy) * (bx - ox)


@njit(cache=True)
def convex_hull(uv, s, e, pts, hull):
    """Convex hull of uv[s:e] (monotone chain); writes m vertices to hull (m, 2), returns m.

    pts (>= e - s, 2) and hull (>= 2 (e - s) + 1, 2) are caller scratch. Collinear and
    duplicate points are dropped (m = 1 for a point, 2 for a segment).
    """
    n = e - s
    # Akl-Toussaint: drop points strictly inside the quadrilateral of the x/y extremes
    i0 = s
    i1 = s
    i2 = s
    i3 = s
    for i in range(s, e):
        if uv[i, 0] < uv[i0, 0]:
            i0 = i
        if uv[i, 1] < uv[i1, 1]:
            i1 = i
        if uv[i, 0] > uv[i2, 0]:
            i2 = i
        if uv[i, 1] > uv[i3, 1]:
            i3 = i
    qx0 = uv[i0, 0]
    qy0 = uv[i0, 1]
    qx1 = uv[i1, 0]
    qy1 = uv[i1, 1]
    qx2 = uv[i2, 0]
    qy2 = uv[i2, 1]
    qx3 = uv[i3, 0]
    qy3 = uv[i3, 1]
    k = 0
    for i in range(s, e):
        x = uv[i, 0]
        y = uv[i, 1]
        # quad i0 (min x) -> i3 (max y) -> i2 (max x) -> i1 (min y) is counter-clockwise in y-down
        # image coordinates seen as a right-handed plane; inside = all crosses strictly one sign
        c0 = _cross(qx0, qy0, qx1, qy1, x, y)
        c1 = _cross(qx1, qy1, qx2, qy2, x, y)
        c2 = _cross(qx2, qy2, qx3, qy3, x, y)
        c3 = _cross(qx3, qy3, qx0, qy0, x, y)
        inside = (c0 > 0.0 and c1 > 0.0 and c2 > 0.0 and c3 > 0.0) or (
            c0 < 0.0 and c1 < 0.0 and c2 < 0.0 and c3 < 0.0)
        if not inside:
            # insertion sort by (x, y)
            j = k
            while j > 0 and (pts[j - 1, 0] > x or (pts[j - 1, 0] == x and pts[j - 1, 1] > y)):
                pts[j, 0] = pts[j - 1, 0]
                pts[j, 1] = pts[j - 1, 1]
                j -= 1
            pts[j, 0] = x
            pts[j, 1] = y
            k += 1
    n = k
    if n == 1:
        hull[0, 0] = pts[0, 0]
        hull[0, 1] = pts[0, 1]
        return 1
    m = 0
    for i in range(n):
        while m >= 2 and _cross(hull[m - 2, 0], hull[m - 2, 1], hull[m - 1, 0], hull[m - 1, 1],
                                pts[i, 0], pts[i, 1]) <= 0.0:
            m -= 1
        hull[m, 0] = pts[i, 0]
        hull[m, 1] = pts[i, 1]
        m += 1
    lo = m + 1
    for i in range(n - 2, -1, -1):
        while m >= lo and _cross(hull[m - 2, 0], hull[m - 2, 1], hull[m - 1, 0], hull[m - 1, 1],
                                 pts[i, 0], pts[i, 1]) <= 0.0:
            m -= 1
        hull[m, 0] = pts[i, 0]
        hull[m, 1] = pts[i, 1]
        m += 1
    return m - 1


@njit(cache=True)
def hull_row_spans(hull, m, H, W, xl, xr, sa, sb):
    """Integer pixel span per row of the closed convex polygon hull[:m].

    xl, xr (>= H,) float scratch; writes sa[r], sb[r] (a > b: empty row) for the rows
    r0..r1 it returns (r0 > r1: nothing visible).
    """
    ymin = hull[0, 1]
    ymax = hull[0, 1]
    for i in range(1, m):
        if hull[i, 1] < ymin:
            ymin = hull[i, 1]
        if hull[i, 1] > ymax:
            ymax = hull[i, 1]
    r0, r1 = _row_range(ymin, ymax, H)
    if r0 > r1:
        return r0, r1
    for r in range(r0, r1 + 1):
        xl[r] = np.inf
        xr[r] = -np.inf
    for i in range(m):
        j = i + 1 if i + 1 < m else 0
        ax, ay, bx, by = _canonical(hull[i, 0], hull[i, 1], hull[j, 0], hull[j, 1])
        e0, e1 = _row_range(ay, by, H)
        if e0 < r0:
            e0 = r0
        if e1 > r1:
            e1 = r1
        for r in range(e0, e1 + 1):
            y = float(r)
            if y == ay:
                if ax < xl[r]:
                    xl[r] = ax
                if ax > xr[r]:
                    xr[r] = ax
            if y == by:
                if bx < xl[r]:
                    xl[r] = bx
                if bx > xr[r]:
                    xr[r] = bx
            if y != ay and y != by:
                x = _edge_x(ax, ay, bx, by, y)
                if x < xl[r]:
                    xl[r] = x
                if x > xr[r]:
                    xr[r] = x
    for r in range(r0, r1 + 1):
        if xl[r] <= xr[r]:
            a, b = _pixel_span(xl[r], xr[r], W)
        else:
            a = 1
            b = 0
        sa[r] = a
        sb[r] = b
    return r0, r1


@njit(cache=True, parallel=True)
def span_raster_kernel(wv, part_ranges, K, dist, R, t, size, near, y0, y1, xa, xb):
    """Fill the SpanRaster arrays: y0, y1 (P, C, Q) int32, xa, xb (P, C, Q, Hmax) int32."""
    P = wv.shape[0]
    V = wv.shape[1]
    C = K.shape[0]
    Q = part_ranges.shape[0]
    Hm = xa.shape[3]
    maxn = 1
    for q in range(Q):
        if part_ranges[q, 1] - part_ranges[q, 0] > maxn:
            maxn = part_ranges[q, 1] - part_ranges[q, 0]
    uv = np.empty((P, V, 2))
    z = np.empty((P, V))
    pts = np.empty((P, maxn, 2))
    hull = np.empty((P, 2 * maxn + 1, 2))
    fl = np.empty((P, Hm))
    fr = np.empty((P, Hm))
    for p in prange(P):
        for c in range(C):
            W = size[c, 0]
            H = size[c, 1]
            project_into(wv[p], K[c], dist[c], R[c], t[c], uv[p], z[p])
            for q in range(Q):
                s = part_ranges[q, 0]
                e = part_ranges[q, 1]
                y0[p, c, q] = 0
                y1[p, c, q] = -1
                ok = e > s
                for v in range(s, e):
                    if not (z[p, v] > near):
                        ok = False
                        break
                if not ok:
                    continue
                m = convex_hull(uv[p], s, e, pts[p], hull[p])
                r0, r1 = hull_row_spans(hull[p], m, H, W, fl[p], fr[p], xa[p, c, q], xb[p, c, q])
                if r0 <= r1:
                    y0[p, c, q] = r0
                    y1[p, c, q] = r1


@njit(cache=True)
def hull_mask_2d_kernel(uv, part_ranges, mask):
    """OR the convex hull of every part uv[s:e] (2D pixels) into mask (H, W) bool."""
    H = mask.shape[0]
    W = mask.shape[1]
    maxn = 1
    for q in range(part_ranges.shape[0]):
        if part_ranges[q, 1] - part_ranges[q, 0] > maxn:
            maxn = part_ranges[q, 1] - part_ranges[q, 0]
    pts = np.empty((maxn, 2))
    hull = np.empty((2 * maxn + 1, 2))
    fl = np.empty(H)
    fr = np.empty(H)
    sa = np.empty(H, np.int32)
    sb = np.empty(H, np.int32)
    for q in range(part_ranges.shape[0]):
        s = part_ranges[q, 0]
        e = part_ranges[q, 1]
        if e <= s:
            continue
        m = convex_hull(uv, s, e, pts, hull)
        r0, r1 = hull_row_spans(hull, m, H, W, fl, fr, sa, sb)
        for r in range(r0, r1 + 1):
            for x in range(sa[r], sb[r] + 1):
                mask[r, x] = True
