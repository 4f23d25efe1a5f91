"""numba kernels of the fast silhouette error (private; see ``pfmocap.observe.silhouette``).

Per pose (prange, in chunks with preallocated per-chunk scratch) and camera: project the
vertices, row spans per part (``pfmocap.render._kernels``: from the part's fold edges, or
from the convex hull of its projected vertices on the older path), union the parts' spans
per row (a short sorted list merge, no double count) and count |P&B|, |P&F&B| from the
per-row prefix sums over the covered rows only.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from pfmocap.render._kernels import convex_hull, fold_edge_row_spans, hull_row_spans, project_into, split_xyz


@njit(cache=True, error_model="numpy")
def _insert_spans(r0, r1, sa, sb, row_n, row_a, row_b):
    """Insert the spans (sa[r], sb[r]) of rows r0..r1 (a > b: none) into the sorted row lists."""
    for r in range(r0, r1 + 1):
        a = sa[r]
        b = sb[r]
        if a > b:
            continue
        k = row_n[r]
        while k > 0 and row_a[r, k - 1] > a:
            row_a[r, k] = row_a[r, k - 1]
            row_b[r, k] = row_b[r, k - 1]
            k -= 1
        row_a[r, k] = a
        row_b[r, k] = b
        row_n[r] += 1


@njit(cache=True, error_model="numpy")
def _count_rows(rmin, rmax, sums, row_n, row_a, row_b):
    """(|P&B|, |P&F&B|) of the union of the row lists over rows rmin..rmax; empties the lists."""
    pb = 0
    pfb = 0
    for r in range(rmin, rmax + 1):
        n = row_n[r]
        if n == 0:
            continue
        ca = row_a[r, 0]
        cb = row_b[r, 0]
        for k in range(1, n):
            a = row_a[r, k]
            b = row_b[r, k]
            if a <= cb + 1:
                cb = max(cb, b)
            else:
                pb += sums[r, cb + 1, 0] - sums[r, ca, 0]
                pfb += sums[r, cb + 1, 1] - sums[r, ca, 1]
                ca = a
                cb = b
        pb += sums[r, cb + 1, 0] - sums[r, ca, 0]
        pfb += sums[r, cb + 1, 1] - sums[r, ca, 1]
        row_n[r] = 0
    return pb, pfb


@njit(cache=True, error_model="numpy")
def _one_render_edges(xyz, part_ranges, tri, part_tris, edges, part_edges, K, dist, R, t, W, H, near, sums,
                      uvz, sign, fl, fr, sa, sb, row_n, row_a, row_b):
    """|P&B| and |P&F&B| of one pose (xyz (3, V) world SoA) in one camera, spans from fold edges."""
    Q = part_ranges.shape[0]
    ux = uvz[0]
    uy = uvz[1]
    z = uvz[2]
    project_into(xyz[0], xyz[1], xyz[2], K, dist, R, t, ux, uy, z)
    rmin = H
    rmax = -1
    for q in range(Q):
        s = part_ranges[q, 0]
        e = part_ranges[q, 1]
        if e <= s:
            continue
        ok = True
        ymin = np.inf
        ymax = -np.inf
        for v in range(s, e):
            if not (z[v] > near):
                ok = False
                break
            yv = uy[v]
            ymin = min(ymin, yv)
            ymax = max(ymax, yv)
        if not ok:
            continue
        r0, r1 = fold_edge_row_spans(ux, uy, tri, part_tris[q, 0], part_tris[q, 1], edges,
                                     part_edges[q, 0], part_edges[q, 1], ymin, ymax, H, W,
                                     sign, fl, fr, sa, sb)
        if r0 <= r1:
            _insert_spans(r0, r1, sa, sb, row_n, row_a, row_b)
            rmin = min(rmin, r0)
            rmax = max(rmax, r1)
    return _count_rows(rmin, rmax, sums, row_n, row_a, row_b)


@njit(cache=True, parallel=True, error_model="numpy")
def silhouette_edges_kernel(wv, part_ranges, tri, part_tris, edges, part_edges, K, dist, R, t, size, near,
                            sums, count_fb, n_chunks, out):
    """out (P, C) int64 = |P&B| + |F&B| - 2 |P&F&B| per pose and camera (fold-edge spans).

    As :func:`silhouette_kernel`, plus the part topology: tri (T, 3), part_tris (Q, 2),
    edges (E, 5), part_edges (Q, 2) int64 (``pfmocap.render.spans.PartTopology``).
    """
    P = wv.shape[0]
    V = wv.shape[1]
    C = K.shape[0]
    Q = part_ranges.shape[0]
    T = tri.shape[0]
    Hm = sums.shape[1]
    xyz = np.empty((n_chunks, 3, V))
    uvz = np.empty((n_chunks, 3, V))
    sign = np.empty((n_chunks, max(T, 1)))
    fl = np.empty((n_chunks, Hm))
    fr = np.empty((n_chunks, Hm))
    sa = np.empty((n_chunks, Hm), np.int64)
    sb = np.empty((n_chunks, Hm), np.int64)
    row_n = np.zeros((n_chunks, Hm), np.int64)
    row_a = np.empty((n_chunks, Hm, max(Q, 1)), np.int64)
    row_b = np.empty((n_chunks, Hm, max(Q, 1)), np.int64)
    for k in prange(n_chunks):
        lo = (k * P) // n_chunks
        hi = ((k + 1) * P) // n_chunks
        for p in range(lo, hi):
            split_xyz(wv[p], xyz[k, 0], xyz[k, 1], xyz[k, 2])
            for c in range(C):
                pb, pfb = _one_render_edges(xyz[k], part_ranges, tri, part_tris, edges, part_edges,
                                            K[c], dist[c], R[c], t[c], size[c, 0], size[c, 1], near, sums[c],
                                            uvz[k], sign[k], fl[k], fr[k], sa[k], sb[k],
                                            row_n[k], row_a[k], row_b[k])
                out[p, c] = pb + count_fb[c] - 2 * pfb


@njit(cache=True, error_model="numpy")
def _one_render(xyz, part_ranges, K, dist, R, t, W, H, near, sums,
                uvz, pts, hull, codes, fl, fr, sa, sb, row_n, row_a, row_b):
    """|P&B| and |P&F&B| of one pose (xyz (3, V) world SoA) in one camera (scratch is caller's)."""
    Q = part_ranges.shape[0]
    z = uvz[2]
    project_into(xyz[0], xyz[1], xyz[2], K, dist, R, t, uvz[0], uvz[1], z)
    rmin = H
    rmax = -1
    for q in range(Q):
        s = part_ranges[q, 0]
        e = part_ranges[q, 1]
        if e <= s:
            continue
        ok = True
        for v in range(s, e):
            if not (z[v] > near):
                ok = False
                break
        if not ok:
            continue
        m = convex_hull(uvz[0], uvz[1], s, e, pts, hull, codes)
        r0, r1 = hull_row_spans(hull, m, H, W, fl, fr, sa, sb)
        for r in range(r0, r1 + 1):
            a = sa[r]
            b = sb[r]
            if a > b:
                continue
            # insert (a, b) into row r's list, kept sorted by a
            k = row_n[r]
            while k > 0 and row_a[r, k - 1] > a:
                row_a[r, k] = row_a[r, k - 1]
                row_b[r, k] = row_b[r, k - 1]
                k -= 1
            row_a[r, k] = a
            row_b[r, k] = b
            row_n[r] += 1
        if r0 <= r1:
            rmin = min(rmin, r0)
            rmax = max(rmax, r1)
    pb = 0
    pfb = 0
    for r in range(rmin, rmax + 1):
        n = row_n[r]
        if n == 0:
            continue
        ca = row_a[r, 0]
        cb = row_b[r, 0]
        for k in range(1, n):
            a = row_a[r, k]
            b = row_b[r, k]
            if a <= cb + 1:
                cb = max(cb, b)
            else:
                pb += sums[r, cb + 1, 0] - sums[r, ca, 0]
                pfb += sums[r, cb + 1, 1] - sums[r, ca, 1]
                ca = a
                cb = b
        pb += sums[r, cb + 1, 0] - sums[r, ca, 0]
        pfb += sums[r, cb + 1, 1] - sums[r, ca, 1]
        row_n[r] = 0
    return pb, pfb


@njit(cache=True, parallel=True, error_model="numpy")
def silhouette_kernel(wv, part_ranges, K, dist, R, t, size, near, sums, count_fb,
                      n_chunks, out):
    """out (P, C) int64 = |P&B| + |F&B| - 2 |P&F&B| per pose and camera.

    wv (P, V, 3) float64; part_ranges (Q, 2) int64; K (C, 3, 3); dist (C, 5); R (C, 3, 3);
    t (C, 3); size (C, 2) int64 (w, h); sums (C, Hm, Wm + 1, 2) int32 row prefix sums of B
    and F & B (interleaved: one cache line serves both lookups);
    count_fb (C,) int64; n_chunks: pose chunks run in parallel, each with its own scratch.
    """
    P = wv.shape[0]
    V = wv.shape[1]
    C = K.shape[0]
    Q = part_ranges.shape[0]
    Hm = sums.shape[1]
    maxn = 1
    for q in range(Q):
        maxn = max(maxn, part_ranges[q, 1] - part_ranges[q, 0])
    # scratch, allocated once per call, indexed by chunk (no allocation in the parallel loop)
    xyz = np.empty((n_chunks, 3, V))
    uvz = np.empty((n_chunks, 3, V))
    pts = np.empty((n_chunks, 5 * maxn + 6, 2))
    codes = np.empty((n_chunks, maxn))
    hull = np.empty((n_chunks, 2 * maxn + 6, 2))
    fl = np.empty((n_chunks, Hm))
    fr = np.empty((n_chunks, Hm))
    sa = np.empty((n_chunks, Hm), np.int64)
    sb = np.empty((n_chunks, Hm), np.int64)
    row_n = np.zeros((n_chunks, Hm), np.int64)
    row_a = np.empty((n_chunks, Hm, max(Q, 1)), np.int64)
    row_b = np.empty((n_chunks, Hm, max(Q, 1)), np.int64)
    for k in prange(n_chunks):
        lo = (k * P) // n_chunks
        hi = ((k + 1) * P) // n_chunks
        for p in range(lo, hi):
            split_xyz(wv[p], xyz[k, 0], xyz[k, 1], xyz[k, 2])
            for c in range(C):
                pb, pfb = _one_render(xyz[k], part_ranges, K[c], dist[c], R[c], t[c],
                                      size[c, 0], size[c, 1], near, sums[c],
                                      uvz[k], pts[k], hull[k], codes[k], fl[k], fr[k], sa[k], sb[k],
                                      row_n[k], row_a[k], row_b[k])
                out[p, c] = pb + count_fb[c] - 2 * pfb


@njit(cache=True, parallel=True, error_model="numpy")
def row_prefix_sums(fg, block, sums):
    """Per-row prefix sums of block and fg & block: (C, H, W) bool -> sums (C, H, W + 1, 2) int32."""
    C, H, W = fg.shape
    for c in range(C):
        for r in prange(H):
            ab = 0
            afb = 0
            sums[c, r, 0, 0] = 0
            sums[c, r, 0, 1] = 0
            for x in range(W):
                if block[c, r, x]:
                    ab += 1
                    if fg[c, r, x]:
                        afb += 1
                sums[c, r, x + 1, 0] = ab
                sums[c, r, x + 1, 1] = afb
