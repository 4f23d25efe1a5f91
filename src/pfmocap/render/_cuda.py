"""CUDA kernels of the span rasterizer (private; numba-cuda; see ``pfmocap.tracking.gpu``).

The same arithmetic as the CPU kernels (``pfmocap.render._kernels``), one CUDA thread per
(pose, vertex) for the projection and per (pose, camera, part) for the fold-edge row extents.
The scalar geometry is ``pfmocap.render._geometry`` compiled as CUDA device functions
(fastmath off). Tested on numba's CUDA simulator (``NUMBA_ENABLE_CUDASIM=1``) for EXACT
agreement with the CPU path; on a GPU, equality also needs the compiler not to contract
multiply-adds into FMAs (see docs/architecture.md, GPU backend).
"""

from __future__ import annotations

import math

import numpy as np
from numba import cuda

from pfmocap.render import _geometry as g

_distort = cuda.jit(device=True)(g.distort_to_pixel)
_edge_x = cuda.jit(device=True)(g.edge_x)
_edge_slope = cuda.jit(device=True)(g.edge_slope)
_canonical = cuda.jit(device=True)(g.canonical)
_pixel_span = cuda.jit(device=True)(g.pixel_span)
_row_range = cuda.jit(device=True)(g.row_range)


@cuda.jit
def project_kernel(wv, K, dist, R, t, uvz):
    """uvz (P, C, 3, V) = projected x, y and depth of world vertices wv (P, V, 3), one thread per (p, v)."""
    i = cuda.grid(1)
    P = wv.shape[0]
    V = wv.shape[1]
    if i >= P * V:
        return
    p = i // V
    v = i - p * V
    xw = wv[p, v, 0]
    yw = wv[p, v, 1]
    zw = wv[p, v, 2]
    for c in range(K.shape[0]):
        xc = R[c, 0, 0] * xw + R[c, 0, 1] * yw + R[c, 0, 2] * zw + t[c, 0]
        yc = R[c, 1, 0] * xw + R[c, 1, 1] * yw + R[c, 1, 2] * zw + t[c, 1]
        zc = R[c, 2, 0] * xw + R[c, 2, 1] * yw + R[c, 2, 2] * zw + t[c, 2]
        uvz[p, c, 2, v] = zc
        if zc != 0.0:
            a, b = _distort(xc / zc, yc / zc, K[c, 0, 0], K[c, 1, 1], K[c, 0, 2], K[c, 1, 2],
                            dist[c, 0], dist[c, 1], dist[c, 2], dist[c, 3], dist[c, 4])
        else:  # never drawn (depth <= near); the CPU path holds inf / nan here
            a = math.inf
            b = math.inf
        uvz[p, c, 0, v] = a
        uvz[p, c, 1, v] = b


@cuda.jit(device=True)
def _triangle_signs(ux, uy, tri, ts, te, sign):
    for i in range(ts, te):
        a = tri[i, 0]
        ax = ux[a]
        ay = uy[a]
        d1x = ux[tri[i, 1]] - ax
        d1y = uy[tri[i, 1]] - ay
        d2x = ux[tri[i, 2]] - ax
        d2y = uy[tri[i, 2]] - ay
        cr = d1x * d2y - d1y * d2x
        tol = 1e-9 * (abs(d1x) + abs(d1y)) * (abs(d2x) + abs(d2y))
        sign[i] = (1.0 if cr > tol else 0.0) - (1.0 if cr < -tol else 0.0)


@cuda.jit
def extents_kernel(uvz, part_ranges, tri, part_tris, edges, et0, et1, eflip, edir, part_edges, size, near,
                   sign, ext, yr):
    """Per (pose, camera, part) thread: the part's row extents ext (P, C, Q, 2, Hm) (-xl, xr) and its
    row range yr (P, C, Q, 2) (r0 > r1: not drawn), as ``pfmocap.render._kernels.fold_edge_extents``.

    sign (P, C, T + 1) float64 scratch with sign[..., T] = 0 (parts use disjoint triangle rows).
    """
    i = cuda.grid(1)
    P = uvz.shape[0]
    C = uvz.shape[1]
    Q = part_ranges.shape[0]
    if i >= P * C * Q:
        return
    p = i // (C * Q)
    c = (i // Q) % C
    q = i % Q
    yr[p, c, q, 0] = 0
    yr[p, c, q, 1] = -1
    s = part_ranges[q, 0]
    e = part_ranges[q, 1]
    if e <= s:
        return
    ux = uvz[p, c, 0]
    uy = uvz[p, c, 1]
    z = uvz[p, c, 2]
    ymin = math.inf
    ymax = -math.inf
    for v in range(s, e):
        if not (z[v] > near):
            return
        ymin = min(ymin, uy[v])
        ymax = max(ymax, uy[v])
    H = size[c, 1]
    r0, r1 = _row_range(ymin, ymax, H)
    if r0 > r1:
        return
    sg = sign[p, c]
    _triangle_signs(ux, uy, tri, part_tris[q, 0], part_tris[q, 1], sg)
    ex = ext[p, c, q]
    for r in range(r0, r1 + 1):
        ex[0, r] = -math.inf
        ex[1, r] = -math.inf
    for j in range(part_edges[q, 0], part_edges[q, 1]):
        if sg[et0[j]] * sg[et1[j]] * eflip[j] > 0.0:
            continue
        ia = edges[j, 0]
        ib = edges[j, 1]
        d = sg[et0[j]] * edir[j] * (uy[ib] - uy[ia])
        both = sg[et1[j]] == 0.0 or d == 0.0
        c0 = 0 if (both or d < 0.0) else 1
        c1 = 1 if (both or d > 0.0) else 0
        ax, ay, bx, by = _canonical(ux[ia], uy[ia], ux[ib], uy[ib])
        if ay == by:
            e0, e1 = _row_range(ay, ay, H)
            for r in range(e0, e1 + 1):
                ex[0, r] = max(ex[0, r], -ax)
                ex[1, r] = max(ex[1, r], bx)
            continue
        e0, e1 = _row_range(ay, by, H)
        if e0 > e1:
            continue
        k = _edge_slope(ax, ay, bx, by)
        x0 = _edge_x(ax, ay, bx, by, k, float(e0))
        x1 = _edge_x(ax, ay, bx, by, k, float(e1))
        for ch in range(c0, c1 + 1):
            gg = 2.0 * ch - 1.0
            for r in range(e0 + 1, e1):
                x = gg * (ax + (float(r) - ay) * k)
                ex[ch, r] = max(ex[ch, r], x)
            ex[ch, e0] = max(ex[ch, e0], gg * x0)
            ex[ch, e1] = max(ex[ch, e1], gg * x1)
    yr[p, c, q, 0] = r0
    yr[p, c, q, 1] = r1


def empty_sign(P: int, C: int, T: int):
    """Device scratch (P, C, T + 1) float64 of zeros (sign[..., T] must stay 0)."""
    return cuda.to_device(np.zeros((P, C, T + 1)))
