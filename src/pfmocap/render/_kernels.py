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

_distort = njit(cache=True, error_model="numpy")(g.distort_to_pixel)
_edge_x = njit(cache=True, error_model="numpy")(g.edge_x)
_edge_slope = njit(cache=True, error_model="numpy")(g.edge_slope)
_canonical = njit(cache=True, error_model="numpy")(g.canonical)
_pixel_span = njit(cache=True, error_model="numpy")(g.pixel_span)
_row_range = njit(cache=True, error_model="numpy")(g.row_range)
#: unsigned index cast: numba emits negative-index wraparound code for every signed index;
#: indices known to be >= 0 are cast to uint64 in the hot loops (no change to any value)
_U = np.uint64


@njit(cache=True, error_model="numpy")
def split_xyz(wv, X, Y, Z):
    """Copy wv (V, 3) into the structure-of-arrays scratch X, Y, Z (V,) (vectorizable projection)."""
    for v in range(wv.shape[0]):
        X[v] = wv[v, 0]
        Y[v] = wv[v, 1]
        Z[v] = wv[v, 2]


@njit(cache=True, error_model="numpy")
def project_into(X, Y, Z, K, dist, R, t, ux, uy, z):
    """Project world points X, Y, Z (V,) with one camera into ux, uy, z (V,) (same ops as the reference)."""
    fx = K[0, 0]
    fy = K[1, 1]
    cx = K[0, 2]
    cy = K[1, 2]
    k1 = dist[0]
    k2 = dist[1]
    p1 = dist[2]
    p2 = dist[3]
    k3 = dist[4]
    r00 = R[0, 0]
    r01 = R[0, 1]
    r02 = R[0, 2]
    r10 = R[1, 0]
    r11 = R[1, 1]
    r12 = R[1, 2]
    r20 = R[2, 0]
    r21 = R[2, 1]
    r22 = R[2, 2]
    t0 = t[0]
    t1 = t[1]
    t2 = t[2]
    for v in range(X.shape[0]):
        xw = X[v]
        yw = Y[v]
        zw = Z[v]
        xc = r00 * xw + r01 * yw + r02 * zw + t0
        yc = r10 * xw + r11 * yw + r12 * zw + t1
        zc = r20 * xw + r21 * yw + r22 * zw + t2
        z[v] = zc
        # zc <= near: garbage (inf / nan) that is never drawn
        a, b = _distort(xc / zc, yc / zc, fx, fy, cx, cy, k1, k2, p1, p2, k3)
        ux[v] = a
        uy[v] = b


@njit(cache=True, error_model="numpy")
def _cross(ox, oy, ax, ay, bx, by):
    return (ax - ox) * (by - oy) - (ay - oy) * (bx - ox)


@njit(cache=True, error_model="numpy")
def _lex_less(ax, ay, bx, by):
    return ax < bx or (ax == bx and ay < by)


@njit(cache=True, error_model="numpy")
def _insert_sorted(pts, lo, k, x, y, desc):
    """Insert (x, y) into pts[lo:lo+k] kept sorted by (x, y) (descending if desc)."""
    j = lo + k
    if desc:
        while j > lo and _lex_less(pts[j - 1, 0], pts[j - 1, 1], x, y):
            pts[j, 0] = pts[j - 1, 0]
            pts[j, 1] = pts[j - 1, 1]
            j -= 1
    else:
        while j > lo and _lex_less(x, y, pts[j - 1, 0], pts[j - 1, 1]):
            pts[j, 0] = pts[j - 1, 0]
            pts[j, 1] = pts[j - 1, 1]
            j -= 1
    pts[j, 0] = x
    pts[j, 1] = y


@njit(cache=True, error_model="numpy")
def _ensure_sorted(pts, lo, hi, desc):
    """Insertion sort of pts[lo:hi] (O(n) when already sorted: a safety net for ties)."""
    for i in range(lo + 1, hi):
        x = pts[i, 0]
        y = pts[i, 1]
        bad = _lex_less(pts[i - 1, 0], pts[i - 1, 1], x, y) if desc else _lex_less(x, y, pts[i - 1, 0], pts[i - 1, 1])
        if bad:
            j = i
            while j > lo and (_lex_less(pts[j - 1, 0], pts[j - 1, 1], x, y) if desc
                              else _lex_less(x, y, pts[j - 1, 0], pts[j - 1, 1])):
                pts[j, 0] = pts[j - 1, 0]
                pts[j, 1] = pts[j - 1, 1]
                j -= 1
            pts[j, 0] = x
            pts[j, 1] = y


@njit(cache=True, error_model="numpy")
def convex_hull(ux, uy, s, e, pts, hull, codes):
    """Convex hull of the points (ux, uy)[s:e] (Andrew's monotone chain); writes m vertices to
    hull, returns m.

    Counter-clockwise (in the x-right, y-up sense) from the (x, y)-smallest point; collinear
    and duplicate points are dropped (m = 1 for a point, 2 for a segment). Akl-Toussaint
    pre-filter: only points strictly outside the quadrilateral of the extreme points
    (lexicographic min / max, min y, max y) are kept, bucketed by the quad edge they lie
    beyond and insertion-sorted per bucket (the buckets are ordered in x, a final O(n)
    pass guards ties). Scratch: pts (>= 5 (e - s) + 6, 2), hull (>= 2 (e - s) + 6, 2),
    codes (>= e - s,) float64.
    """
    n = e - s
    x0 = ux[s]
    y0 = uy[s]
    x1 = x0
    y1 = y0
    x2 = x0
    y2 = y0
    x3 = x0
    y3 = y0
    for i in range(s + 1, e):
        x = ux[i]
        y = uy[i]
        if x < x0 or (x == x0 and y < y0):
            x0 = x
            y0 = y
        if x > x2 or (x == x2 and y > y2):
            x2 = x
            y2 = y
        if y < y1:
            x1 = x
            y1 = y
        if y > y3:
            x3 = x
            y3 = y
    if x0 == x2 and y0 == y2:  # a single point
        hull[0, 0] = x0
        hull[0, 1] = y0
        return 1
    base = n + 6
    # classify (branch-free, vectorizable): bucket of the first quad edge a point lies
    # strictly beyond, 4 = inside
    for i in range(s, e):
        x = ux[i]
        y = uy[i]
        code = 4.0
        if _cross(x3, y3, x0, y0, x, y) < 0.0:
            code = 3.0
        if _cross(x2, y2, x3, y3, x, y) < 0.0:
            code = 2.0
        if _cross(x1, y1, x2, y2, x, y) < 0.0:
            code = 1.0
        if _cross(x0, y0, x1, y1, x, y) < 0.0:
            code = 0.0
        codes[i - s] = code
    k0 = 0
    k1 = 0
    k2 = 0
    k3 = 0
    for i in range(s, e):
        code = codes[i - s]
        if code == 4.0:
            continue
        x = ux[i]
        y = uy[i]
        if code == 0.0:
            _insert_sorted(pts, base, k0, x, y, False)
            k0 += 1
        elif code == 1.0:
            _insert_sorted(pts, base + n, k1, x, y, False)
            k1 += 1
        elif code == 2.0:
            _insert_sorted(pts, base + 2 * n, k2, x, y, True)
            k2 += 1
        else:
            _insert_sorted(pts, base + 3 * n, k3, x, y, True)
            k3 += 1
    # lower list [i0, b0.., i1, b1.., i2], upper list [i2, b2.., i3, b3.., i0]
    L = k0 + k1 + 3
    U = k2 + k3 + 3
    pts[0, 0] = x0
    pts[0, 1] = y0
    for j in range(k0):
        pts[1 + j, 0] = pts[base + j, 0]
        pts[1 + j, 1] = pts[base + j, 1]
    pts[k0 + 1, 0] = x1
    pts[k0 + 1, 1] = y1
    for j in range(k1):
        pts[k0 + 2 + j, 0] = pts[base + n + j, 0]
        pts[k0 + 2 + j, 1] = pts[base + n + j, 1]
    pts[L - 1, 0] = x2
    pts[L - 1, 1] = y2
    pts[L, 0] = x2
    pts[L, 1] = y2
    for j in range(k2):
        pts[L + 1 + j, 0] = pts[base + 2 * n + j, 0]
        pts[L + 1 + j, 1] = pts[base + 2 * n + j, 1]
    pts[L + k2 + 1, 0] = x3
    pts[L + k2 + 1, 1] = y3
    for j in range(k3):
        pts[L + k2 + 2 + j, 0] = pts[base + 3 * n + j, 0]
        pts[L + k2 + 2 + j, 1] = pts[base + 3 * n + j, 1]
    pts[L + U - 1, 0] = x0
    pts[L + U - 1, 1] = y0
    _ensure_sorted(pts, 0, L, False)
    _ensure_sorted(pts, L, L + U, True)
    m = 0
    for i in range(L):
        px = pts[i, 0]
        py = pts[i, 1]
        while m >= 2 and _cross(hull[m - 2, 0], hull[m - 2, 1], hull[m - 1, 0], hull[m - 1, 1], px, py) <= 0.0:
            m -= 1
        hull[m, 0] = px
        hull[m, 1] = py
        m += 1
    lo = m + 1
    for i in range(L + 1, L + U):
        px = pts[i, 0]
        py = pts[i, 1]
        while m >= lo and _cross(hull[m - 2, 0], hull[m - 2, 1], hull[m - 1, 0], hull[m - 1, 1], px, py) <= 0.0:
            m -= 1
        hull[m, 0] = px
        hull[m, 1] = py
        m += 1
    return m - 1


@njit(cache=True, error_model="numpy")
def hull_row_spans(hull, m, H, W, xl, xr, sa, sb):
    """Integer pixel span per row of the closed convex polygon hull[:m] (counter-clockwise).

    xl, xr (>= H,) float scratch; writes sa[r], sb[r] (a > b: empty row) for the rows
    r0..r1 it returns (r0 > r1: nothing visible). Edges going up in y form the right
    chain, edges going down the left one; every row of [r0, r1] meets both chains, so
    each row gets exactly the min / max of its edge intersections (what the reference
    computes over all edges) without initialisation or per-edge comparisons.
    """
    ymin = hull[0, 1]
    ymax = hull[0, 1]
    for i in range(1, m):
        ymin = min(ymin, hull[i, 1])
        ymax = max(ymax, hull[i, 1])
    r0, r1 = _row_range(ymin, ymax, H)
    if r0 > r1:
        return r0, r1
    if m == 1:
        xl[r0] = hull[0, 0]
        xr[r0] = hull[0, 0]
    for i in range(m if m > 1 else 0):
        j = i + 1 if i + 1 < m else 0
        yi = hull[i, 1]
        yj = hull[j, 1]
        if yi == yj:  # horizontal: only on an integer row, both endpoints
            e0, e1 = _row_range(yi, yi, H)
            xi = hull[i, 0]
            xj = hull[j, 0]
            for r in range(e0, e1 + 1):
                xl[r] = min(xi, xj)
                xr[r] = max(xi, xj)
            continue
        # canonical (y, x) order of a non-horizontal edge = increasing y
        if yj > yi:
            ax = hull[i, 0]
            ay = yi
            bx = hull[j, 0]
            by = yj
        else:
            ax = hull[j, 0]
            ay = yj
            bx = hull[i, 0]
            by = yi
        e0, e1 = _row_range(ay, by, H)
        if e0 > e1:
            continue
        k = _edge_slope(ax, ay, bx, by)
        if yj > yi:  # going up in y: the right chain
            for r in range(e0, e1 + 1):
                xr[r] = _edge_x(ax, ay, bx, by, k, float(r))
        else:
            for r in range(e0, e1 + 1):
                xl[r] = _edge_x(ax, ay, bx, by, k, float(r))
    for r in range(r0, r1 + 1):
        lo = xl[r]
        hi = xr[r]
        if hi < lo:
            lo, hi = hi, lo
        a, b = _pixel_span(lo, hi, W)
        sa[r] = a
        sb[r] = b
    return r0, r1


@njit(cache=True, parallel=True, error_model="numpy")
def span_raster_kernel(wv, part_ranges, K, dist, R, t, size, near, y0, y1, xa, xb):
    """Fill the SpanRaster arrays: y0, y1 (P, C, Q) int32, xa, xb (P, C, Q, Hmax) int32."""
    P = wv.shape[0]
    V = wv.shape[1]
    C = K.shape[0]
    Q = part_ranges.shape[0]
    Hm = xa.shape[3]
    maxn = 1
    for q in range(Q):
        maxn = max(maxn, part_ranges[q, 1] - part_ranges[q, 0])
    xyz = np.empty((P, 3, V))
    uvz = np.empty((P, 3, V))
    pts = np.empty((P, 5 * maxn + 6, 2))
    codes = np.empty((P, maxn))
    hull = np.empty((P, 2 * maxn + 6, 2))
    fl = np.empty((P, Hm))
    fr = np.empty((P, Hm))
    for p in prange(P):
        split_xyz(wv[p], xyz[p, 0], xyz[p, 1], xyz[p, 2])
        for c in range(C):
            W = size[c, 0]
            H = size[c, 1]
            project_into(xyz[p, 0], xyz[p, 1], xyz[p, 2], K[c], dist[c], R[c], t[c],
                         uvz[p, 0], uvz[p, 1], uvz[p, 2])
            for q in range(Q):
                s = part_ranges[q, 0]
                e = part_ranges[q, 1]
                y0[p, c, q] = 0
                y1[p, c, q] = -1
                ok = e > s
                for v in range(s, e):
                    if not (uvz[p, 2, v] > near):
                        ok = False
                        break
                if not ok:
                    continue
                m = convex_hull(uvz[p, 0], uvz[p, 1], s, e, pts[p], hull[p], codes[p])
                r0, r1 = hull_row_spans(hull[p], m, H, W, fl[p], fr[p], xa[p, c, q], xb[p, c, q])
                if r0 <= r1:
                    y0[p, c, q] = r0
                    y1[p, c, q] = r1


@njit(cache=True, error_model="numpy")
def hull_mask_2d_kernel(ux, uy, part_ranges, mask):
    """OR the convex hull of every part (ux, uy)[s:e] (2D pixels) into mask (H, W) bool."""
    H = mask.shape[0]
    W = mask.shape[1]
    maxn = 1
    for q in range(part_ranges.shape[0]):
        maxn = max(maxn, part_ranges[q, 1] - part_ranges[q, 0])
    pts = np.empty((5 * maxn + 6, 2))
    codes = np.empty(maxn)
    hull = np.empty((2 * maxn + 6, 2))
    fl = np.empty(H)
    fr = np.empty(H)
    sa = np.empty(H, np.int32)
    sb = np.empty(H, np.int32)
    for q in range(part_ranges.shape[0]):
        s = part_ranges[q, 0]
        e = part_ranges[q, 1]
        if e <= s:
            continue
        m = convex_hull(ux, uy, s, e, pts, hull, codes)
        r0, r1 = hull_row_spans(hull, m, H, W, fl, fr, sa, sb)
        for r in range(r0, r1 + 1):
            for x in range(sa[r], sb[r] + 1):
                mask[r, x] = True


# --- silhouette (fold) edges: the fast path without convex hulls ----------------------------
#
# A part's triangles form a closed, consistently wound surface. Its projected region is the
# union of the projected triangles, and the boundary of that union lies on "fold" edges:
# edges whose two adjacent triangles have opposite (or zero) 2D orientation. Per row, the
# reference's extreme edge intersections over all triangles are therefore attained on fold
# edges, computed with the same canonical formula, so the spans are identical.


@njit(cache=True, error_model="numpy")
def triangle_signs(ux, uy, tri, ts, te, sign):
    """sign[i] = +1 / -1 / 0 (near-degenerate) 2D orientation of triangles tri[ts:te] (T, 3).

    A triangle whose cross product is within 1e-9 of the product of its edge extents counts
    as degenerate (0), so all its edges are kept as candidates (keeping extra edges is safe).
    """
    for i in range(_U(ts), _U(te)):
        a = _U(tri[i, 0])
        b = _U(tri[i, 1])
        c = _U(tri[i, 2])
        ax = ux[a]
        ay = uy[a]
        d1x = ux[b] - ax
        d1y = uy[b] - ay
        d2x = ux[c] - ax
        d2y = uy[c] - ay
        cr = d1x * d2y - d1y * d2x
        tol = 1e-9 * (abs(d1x) + abs(d1y)) * (abs(d2x) + abs(d2y))
        sign[i] = (1.0 if cr > tol else 0.0) - (1.0 if cr < -tol else 0.0)


@njit(cache=True, error_model="numpy")
def fold_edge_extents(ux, uy, tri, ts, te, edges, et0, et1, eflip, edir, es, ee, ymin, ymax, H, sign, prod, ext):
    """Per-row x extent of one part from its fold edges: ext[0, r] = -xl, ext[1, r] = xr for the
    rows r0..r1 it returns (r0 > r1: nothing visible; -inf: no edge on that row).

    ux, uy (V,) projected vertices; tri (T, 3) triangles, the part's rows ts:te; edges
    (E, 6) int64 (a, b, t0, t1, flip, dir0), the part's rows es:ee, with the columns t0, t1
    (t1 = T where missing), flip, dir0 also as contiguous (E,) arrays et0, et1 (int64),
    eflip, edir (float64) (see ``PartTopology``); ymin, ymax the part's vertex y range.
    Scratch: sign (>= T + 1,) float with sign[T] = 0, prod (>= ee - es,) float64 C-contiguous (holds
    the candidate edge indices, viewed as int64); output ext
    (2, >= H) float. Per row, xl / xr are the extreme intersections of the fold edges (= the
    reference's min / max over every edge), with the canonical edge formula (endpoints
    exact). xl is kept negated (exact in IEEE) so both chains update with one branch-free max.
    """
    r0, r1 = _row_range(ymin, ymax, H)
    if r0 > r1:
        return r0, r1
    triangle_signs(ux, uy, tri, ts, te, sign)
    for r in range(_U(r0), _U(r1 + 1)):
        ext[0, r] = -np.inf
        ext[1, r] = -np.inf
    # orientation product per edge (a branch-free, vectorizable pass); sign[T] = 0 stands
    # for the missing second triangle. Indices are cast to unsigned (no negative-index
    # wraparound code in the hot loops: measured 1.8x on the orientation pass)
    # The candidates (product not > 0) are compacted branch-free into prod, viewed as int64
    # edge indices, so the loop below runs over them only.
    cand = prod.view(np.int64)
    n = _U(0)
    for i in range(_U(es), _U(ee)):
        cand[n] = i
        n += _U(sign[_U(et0[i])] * sign[_U(et1[i])] * eflip[i] <= 0.0)
    for j in range(n):
        i = _U(cand[j])
        # a candidate unless both triangles have the same orientation relative to the edge
        # (then they lie on opposite sides of it: an interior edge). Its chain: t0 runs the
        # edge a -> b if dir0 = +1; s0 * dir0 * (y_b - y_a) > 0 puts the triangles on the -x
        # side (a right edge: raises xr only), < 0 a left edge (lowers xl only); degenerate
        # triangles, edges without exactly two triangles and horizontal edges: both.
        ia = _U(edges[i, 0])
        ib = _U(edges[i, 1])
        d = sign[_U(et0[i])] * edir[i] * (uy[ib] - uy[ia])
        both = sign[_U(et1[i])] == 0.0 or d == 0.0
        c0 = 0 if (both or d < 0.0) else 1  # chains c0..c1: 0 = left (-x), 1 = right (x)
        c1 = 1 if (both or d > 0.0) else 0
        ax, ay, bx, by = _canonical(ux[ia], uy[ia], ux[ib], uy[ib])
        if ay == by:  # horizontal: only on an integer row, both endpoints (ax <= bx)
            e0, e1 = _row_range(ay, ay, H)
            for r in range(_U(e0), _U(e1 + 1)):
                ext[0, r] = max(ext[0, r], -ax)
                ext[1, r] = max(ext[1, r], bx)
            continue
        e0, e1 = _row_range(ay, by, H)
        if e0 > e1:
            continue
        k = _edge_slope(ax, ay, bx, by)
        # interior rows ay < r < by: the plain formula; the end rows through _edge_x (exact endpoints)
        x0 = _edge_x(ax, ay, bx, by, k, float(e0))
        x1 = _edge_x(ax, ay, bx, by, k, float(e1))
        u0 = _U(e0)
        u1 = _U(e1)
        if c0 == 0:  # the left chain: -x (exact negation)
            row = ext[0]
            for r in range(u0 + _U(1), u1):
                row[r] = max(row[r], -(ax + (float(r) - ay) * k))
            row[u0] = max(row[u0], -x0)
            row[u1] = max(row[u1], -x1)
        if c1 == 1:  # the right chain: x
            row = ext[1]
            for r in range(u0 + _U(1), u1):
                row[r] = max(row[r], ax + (float(r) - ay) * k)
            row[u0] = max(row[u0], x0)
            row[u1] = max(row[u1], x1)
    return r0, r1


@njit(cache=True, error_model="numpy")
def extents_to_spans(r0, r1, ext, W, sa, sb):
    """Pixel spans sa[r]..sb[r] (a > b: empty) of the row extents ext (2, H) (-xl, xr) over rows r0..r1."""
    for r in range(r0, r1 + 1):
        lo = -ext[0, r]
        hi = ext[1, r]
        a, b = _pixel_span(lo, hi, W)
        if not (lo <= hi):
            a = 1
            b = 0
        sa[r] = a
        sb[r] = b


@njit(cache=True, error_model="numpy")
def fold_edge_row_spans(ux, uy, tri, ts, te, edges, et0, et1, eflip, edir, es, ee, ymin, ymax, H, W,
                        sign, prod, ext, sa, sb):
    """Integer pixel span per row of one part from its fold edges (:func:`fold_edge_extents`
    then :func:`extents_to_spans`): writes sa[r], sb[r] (a > b: empty row) for the rows r0..r1
    it returns (r0 > r1: nothing visible). Scratch as :func:`fold_edge_extents`.
    """
    r0, r1 = fold_edge_extents(ux, uy, tri, ts, te, edges, et0, et1, eflip, edir, es, ee, ymin, ymax, H,
                               sign, prod, ext)
    extents_to_spans(r0, r1, ext, W, sa, sb)
    return r0, r1


@njit(cache=True, parallel=True, error_model="numpy")
def fold_span_raster_kernel(wv, part_ranges, tri, part_tris, edges, et0, et1, eflip, edir, part_edges,
                            K, dist, R, t, size, near, y0, y1, xa, xb):
    """Fill the SpanRaster arrays from fold edges: y0, y1 (P, C, Q) int32, xa, xb (P, C, Q, Hmax) int32.

    part_tris, part_edges (Q, 2) int64 [start, stop) rows of tri (T, 3) and edges (E, 6);
    et0, et1, eflip, edir (E,) its columns (see ``fold_edge_extents``).
    """
    P = wv.shape[0]
    V = wv.shape[1]
    C = K.shape[0]
    Q = part_ranges.shape[0]
    T = tri.shape[0]
    Hm = xa.shape[3]
    xyz = np.empty((P, 3, V))
    uvz = np.empty((P, 3, V))
    E = edges.shape[0]
    sign = np.zeros((P, T + 1))
    prod = np.empty((P, max(E, 1)))
    ext = np.empty((P, 2, Hm))
    for p in prange(P):
        split_xyz(wv[p], xyz[p, 0], xyz[p, 1], xyz[p, 2])
        for c in range(C):
            project_into(xyz[p, 0], xyz[p, 1], xyz[p, 2], K[c], dist[c], R[c], t[c],
                         uvz[p, 0], uvz[p, 1], uvz[p, 2])
            for q in range(Q):
                s = part_ranges[q, 0]
                e = part_ranges[q, 1]
                y0[p, c, q] = 0
                y1[p, c, q] = -1
                ok = e > s
                ymin = np.inf
                ymax = -np.inf
                for v in range(s, e):
                    if not (uvz[p, 2, v] > near):
                        ok = False
                        break
                    yv = uvz[p, 1, v]
                    ymin = min(ymin, yv)
                    ymax = max(ymax, yv)
                if not ok:
                    continue
                r0, r1 = fold_edge_row_spans(uvz[p, 0], uvz[p, 1], tri, part_tris[q, 0], part_tris[q, 1],
                                             edges, et0, et1, eflip, edir, part_edges[q, 0], part_edges[q, 1],
                                             ymin, ymax, size[c, 1], size[c, 0], sign[p], prod[p], ext[p],
                                             xa[p, c, q], xb[p, c, q])
                if r0 <= r1:
                    y0[p, c, q] = r0
                    y1[p, c, q] = r1
