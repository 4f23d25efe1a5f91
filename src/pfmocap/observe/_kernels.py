"""numba kernels of the fast silhouette error (private; see ``pfmocap.observe.silhouette``).

Per pose (prange, in chunks with preallocated per-chunk scratch) and camera: project the
vertices, then per part the row spans. Fast path (``silhouette_edges_kernel``): spans from
the part's fold edges (``pfmocap.render._kernels.fold_edge_extents``), ORed into per-row
bit words, |P&B| and |P&F&B| by popcount against the bit-packed B and F & B rows (the
union costs nothing extra). Older path (``silhouette_kernel``): convex hull of the part's
projected vertices, spans merged per row in short sorted lists, counted with per-row
prefix sums.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange, types
from numba.extending import intrinsic

from pfmocap.render._kernels import (
    _U,
    _pixel_span,
    convex_hull,
    fold_edge_extents,
    hull_row_spans,
    project_into,
    split_xyz,
    triangle_signs,
)


@intrinsic
def _ctpop(typingctx, x):
    """Population count of a uint64 (LLVM ctpop: one popcnt instruction)."""
    sig = types.uint64(types.uint64)

    def codegen(context, builder, signature, args):
        return builder.ctpop(args[0])

    return sig, codegen


@njit(cache=True, error_model="numpy")
def popcount(x):
    """Number of set bits of the uint64 x."""
    return _ctpop(x)


@njit(cache=True, parallel=True, error_model="numpy")
def row_bitmasks(fg, block, bits):
    """Bit-packed rows: (C, H, W) bool -> bits (C, H, ceil(W / 64), 2) uint64 of block and fg & block.

    Bit j of word w is column 64 w + j; bits beyond W are 0.
    """
    C, H, W = fg.shape
    NW = bits.shape[2]
    for c in range(C):
        for r in prange(H):
            for w in range(NW):
                vb = np.uint64(0)
                vfb = np.uint64(0)
                for j in range(64):
                    x = 64 * w + j
                    if x < W and block[c, r, x]:
                        vb |= np.uint64(1) << np.uint64(j)
                        if fg[c, r, x]:
                            vfb |= np.uint64(1) << np.uint64(j)
                bits[c, r, w, 0] = vb
                bits[c, r, w, 1] = vfb


@njit(cache=True, error_model="numpy")
def _or_extents(r0, r1, ext, W, rowbits, wlo, whi):
    """OR the pixel spans of the row extents ext (2, H) (-xl, xr) over rows r0..r1 (the same rule as
    ``pfmocap.render._kernels.extents_to_spans``) into rowbits (H, NW) uint64, widening each
    row's touched word range wlo[r]..whi[r]."""
    full = ~np.uint64(0)
    for r in range(_U(r0), _U(r1 + 1)):
        lo = -ext[0, r]
        hi = ext[1, r]
        if not (lo <= hi):
            continue
        a, b = _pixel_span(lo, hi, W)
        if a > b:
            continue
        wa = _U(a >> 6)
        wb = _U(b >> 6)
        ma = full << np.uint64(a & 63)
        mb = full >> np.uint64(63 - (b & 63))
        same = wa == wb
        # branch-free: one word gets ma & mb twice, or the two end words get ma / mb
        rowbits[r, wa] |= ma & (mb if same else full)
        rowbits[r, wb] |= mb & (ma if same else full)
        for w in range(wa + _U(1), wb):
            rowbits[r, w] = full
        wlo[r] = min(wlo[r], a >> 6)
        whi[r] = max(whi[r], b >> 6)


@njit(cache=True, error_model="numpy")
def _count_bits(rmin, rmax, bits, rowbits, wlo, whi):
    """(|P&B|, |P&F&B|) of the bit rows rmin..rmax (bits (H, NW, 2) uint64); clears them."""
    pb = 0
    pfb = 0
    NW = rowbits.shape[1]
    for r in range(_U(rmin), _U(rmax + 1)):
        for w in range(_U(wlo[r]), _U(whi[r] + 1)):
            m = rowbits[r, w]
            pb += popcount(m & bits[r, w, 0])
            pfb += popcount(m & bits[r, w, 1])
            rowbits[r, w] = 0
        wlo[r] = NW
        whi[r] = -1
    return pb, pfb


@njit(cache=True, error_model="numpy", inline="always")
def part_row_extents(ux, uy, z, s, e, near, tri, t0, t1, edges, et0, et1, eflip, edir, e0, e1, H, sign, prod, ext):
    """Rows (r0, r1) of part vertices ``s:e``'s fold-edge spans (extents into ``ext``); (H, -1),
    i.e. nothing, when a vertex is not in front of the near plane."""
    ymin = np.inf
    ymax = -np.inf
    for v in range(_U(s), _U(e)):
        if not (z[v] > near):
            return H, -1
        yv = uy[v]
        ymin = min(ymin, yv)
        ymax = max(ymax, yv)
    return fold_edge_extents(ux, uy, tri, t0, t1, edges, et0, et1, eflip, edir, e0, e1, ymin, ymax, H, sign, prod, ext)


@njit(cache=True, error_model="numpy")
def _one_render_edges(xyz, part_ranges, tri, part_tris, edges, et0, et1, eflip, edir, part_edges,
                      K, dist, R, t, W, H, near, bits, uvz, sign, prod, ext, rowbits, wlo, whi):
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
        r0, r1 = part_row_extents(ux, uy, z, s, e, near, tri, part_tris[q, 0], part_tris[q, 1], edges, et0, et1,
                                  eflip, edir, part_edges[q, 0], part_edges[q, 1], H, sign, prod, ext)
        if r0 <= r1:
            _or_extents(r0, r1, ext, W, rowbits, wlo, whi)
            rmin = min(rmin, r0)
            rmax = max(rmax, r1)
    return _count_bits(rmin, rmax, bits, rowbits, wlo, whi)


@njit(cache=True, parallel=True, error_model="numpy")
def silhouette_edges_kernel(wv, part_ranges, tri, part_tris, edges, et0, et1, eflip, edir, part_edges,
                            K, dist, R, t, size, near, bits, count_fb, n_chunks, out):
    """out (P, C) int64 = |P&B| + |F&B| - 2 |P&F&B| per pose and camera (fold-edge spans).

    As :func:`silhouette_kernel`, with the part topology: tri (T, 3), part_tris (Q, 2),
    edges (E, 6), its columns et0, et1, eflip, edir (E,), part_edges (Q, 2)
    (``pfmocap.render.spans.PartTopology``), and the
    bit-packed rows bits (C, Hm, NW, 2) uint64 of B and F & B (:func:`row_bitmasks`): the
    parts' spans are ORed into per-row bit words and counted with popcount.
    """
    P = wv.shape[0]
    V = wv.shape[1]
    C = K.shape[0]
    T = tri.shape[0]
    Hm = bits.shape[1]
    xyz = np.empty((n_chunks, 3, V))
    uvz = np.empty((n_chunks, 3, V))
    NW = bits.shape[2]
    E = edges.shape[0]
    sign = np.zeros((n_chunks, T + 1))
    prod = np.empty((n_chunks, max(E, 1)))
    ext = np.empty((n_chunks, 2, Hm))
    rowbits = np.zeros((n_chunks, Hm, NW), np.uint64)
    wlo = np.full((n_chunks, Hm), NW, np.int64)
    whi = np.full((n_chunks, Hm), -1, np.int64)
    for k in prange(n_chunks):
        lo = (k * P) // n_chunks
        hi = ((k + 1) * P) // n_chunks
        for p in range(lo, hi):
            split_xyz(wv[p], xyz[k, 0], xyz[k, 1], xyz[k, 2])
            for c in range(C):
                pb, pfb = _one_render_edges(xyz[k], part_ranges, tri, part_tris, edges, et0, et1, eflip, edir,
                                            part_edges, K[c], dist[c], R[c], t[c], size[c, 0], size[c, 1], near,
                                            bits[c], uvz[k], sign[k], prod[k], ext[k], rowbits[k], wlo[k], whi[k])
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
def downsample_mask_kernel(m, s, out):
    """Majority downsampling: m (N, H, W) bool -> out (N, ceil(H / s), ceil(W / s)) bool.

    out[n, i, j] = 2 * (set pixels of the block m[n, s i : s i + s, s j : s j + s]) >= s * s,
    the blocks cut at the image border (missing pixels count as unset). Integer counts:
    exactly :func:`pfmocap.observe.silhouette.downsample_mask_reference`. Parallel over coarse rows.
    """
    N, H, W = m.shape
    Hc = out.shape[1]
    Wc = out.shape[2]
    need = s * s
    for k in prange(N * Hc):
        n = k // Hc
        i = k - n * Hc
        y0 = s * i
        y1 = min(y0 + s, H)
        for j in range(Wc):
            x0 = s * j
            x1 = min(x0 + s, W)
            cnt = 0
            for y in range(y0, y1):
                for x in range(x0, x1):
                    cnt += 1 if m[n, y, x] else 0
            out[n, i, j] = 2 * cnt >= need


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


@njit(cache=True, error_model="numpy")
def breakdown_kernel(stage, wv, part_ranges, tri, part_tris, edges, et0, et1, eflip, edir, part_edges,
                     K, dist, R, t, size, near, bits, out):
    """Benchmark helper (serial): the fold-edge render cut after ``stage`` for a timing breakdown.

    stage 0: projection (+ near / y range per part); 1: + triangle orientations; 2: + fold-edge
    row extents; 3: + bit rows OR and popcount = the full render. out (P, C, 2) int64 gets
    (|P&B|, |P&F&B|) at stage 3 (zeros before), so stage 3 can be checked against the kernel.
    """
    P = wv.shape[0]
    V = wv.shape[1]
    C = K.shape[0]
    Q = part_ranges.shape[0]
    T = tri.shape[0]
    E = edges.shape[0]
    Hm = bits.shape[1]
    NW = bits.shape[2]
    xyz = np.empty((3, V))
    uvz = np.empty((3, V))
    sign = np.zeros(T + 1)
    prod = np.empty(max(E, 1))
    ext = np.empty((2, Hm))
    rowbits = np.zeros((Hm, NW), np.uint64)
    wlo = np.full(Hm, NW, np.int64)
    whi = np.full(Hm, -1, np.int64)
    for p in range(P):
        split_xyz(wv[p], xyz[0], xyz[1], xyz[2])
        for c in range(C):
            W = size[c, 0]
            H = size[c, 1]
            project_into(xyz[0], xyz[1], xyz[2], K[c], dist[c], R[c], t[c], uvz[0], uvz[1], uvz[2])
            rmin = H
            rmax = -1
            for q in range(Q):
                s = part_ranges[q, 0]
                e = part_ranges[q, 1]
                ok = e > s
                ymin = np.inf
                ymax = -np.inf
                for v in range(s, e):
                    if not (uvz[2, v] > near):
                        ok = False
                        break
                    ymin = min(ymin, uvz[1, v])
                    ymax = max(ymax, uvz[1, v])
                if not ok or stage == 0:
                    continue
                if stage == 1:
                    triangle_signs(uvz[0], uvz[1], tri, part_tris[q, 0], part_tris[q, 1], sign)
                    continue
                r0, r1 = fold_edge_extents(uvz[0], uvz[1], tri, part_tris[q, 0], part_tris[q, 1], edges,
                                           et0, et1, eflip, edir, part_edges[q, 0], part_edges[q, 1],
                                           ymin, ymax, H, sign, prod, ext)
                if stage >= 3 and r0 <= r1:
                    _or_extents(r0, r1, ext, W, rowbits, wlo, whi)
                    rmin = min(rmin, r0)
                    rmax = max(rmax, r1)
            out[p, c, 0] = 0
            out[p, c, 1] = 0
            if stage >= 3:
                pb, pfb = _count_bits(rmin, rmax, bits[c], rowbits, wlo, whi)
                out[p, c, 0] = pb
                out[p, c, 1] = pfb


# --- incremental rendering: static parts once per group, moving parts per pose ---------------
#
# In a partitioned layer only the parts below the sampled partition move. Poses that share the
# values of every other DOF (one "group") share the world vertices of the static parts, hence
# their spans and bit rows. Per (group, camera) the static parts are rendered once into bit
# rows and counted; per pose only the moving parts are rendered, and only the bits they add
# (moving & ~static) are counted. The union and the counts are those of the full render.


@njit(cache=True, error_model="numpy")
def _render_parts_into(xyz, parts, part_ranges, tri, part_tris, edges, et0, et1, eflip, edir, part_edges,
                       K, dist, R, t, W, H, near, uvz, sign, prod, ext, rowbits, wlo, whi):
    """OR the spans of the parts ``parts (M,)`` of one pose (xyz (3, V) world SoA) in one camera into
    rowbits (H, NW) uint64 (touched words wlo..whi per row); only those parts' vertices are
    projected. Returns the touched row range (rmin, rmax) (rmin > rmax: nothing drawn)."""
    rmin = H
    rmax = -1
    ux = uvz[0]
    uy = uvz[1]
    z = uvz[2]
    for i in range(parts.shape[0]):
        q = parts[i]
        s = part_ranges[q, 0]
        e = part_ranges[q, 1]
        if e <= s:
            continue
        project_into(xyz[0, s:e], xyz[1, s:e], xyz[2, s:e], K, dist, R, t, ux[s:e], uy[s:e], z[s:e])
        r0, r1 = part_row_extents(ux, uy, z, s, e, near, tri, part_tris[q, 0], part_tris[q, 1], edges, et0, et1,
                                  eflip, edir, part_edges[q, 0], part_edges[q, 1], H, sign, prod, ext)
        if r0 <= r1:
            _or_extents(r0, r1, ext, W, rowbits, wlo, whi)
            rmin = min(rmin, r0)
            rmax = max(rmax, r1)
    return rmin, rmax


@njit(cache=True, error_model="numpy")
def _count_bits_keep(rmin, rmax, bits, rowbits, wlo, whi):
    """(|S&B|, |S&F&B|) of the bit rows rmin..rmax (as :func:`_count_bits`, without clearing)."""
    pb = 0
    pfb = 0
    for r in range(_U(rmin), _U(rmax + 1)):
        for w in range(_U(wlo[r]), _U(whi[r] + 1)):
            m = rowbits[r, w]
            pb += popcount(m & bits[r, w, 0])
            pfb += popcount(m & bits[r, w, 1])
    return pb, pfb


@njit(cache=True, error_model="numpy")
def _count_added_bits(rmin, rmax, bits, rowbits, wlo, whi, base):
    """(|M&~S&B|, |M&~S&F&B|) of the moving bit rows rowbits over the static rows base (H, NW):
    the pixels the moving parts add; clears rowbits rmin..rmax."""
    pb = 0
    pfb = 0
    NW = rowbits.shape[1]
    for r in range(_U(rmin), _U(rmax + 1)):
        for w in range(_U(wlo[r]), _U(whi[r] + 1)):
            m = rowbits[r, w] & ~base[r, w]
            pb += popcount(m & bits[r, w, 0])
            pfb += popcount(m & bits[r, w, 1])
            rowbits[r, w] = 0
        wlo[r] = NW
        whi[r] = -1
    return pb, pfb


@njit(cache=True, error_model="numpy")
def _clear_bits(rmin, rmax, rowbits, wlo, whi):
    NW = rowbits.shape[1]
    for r in range(_U(rmin), _U(rmax + 1)):
        for w in range(_U(wlo[r]), _U(whi[r] + 1)):
            rowbits[r, w] = 0
        wlo[r] = NW
        whi[r] = -1


@njit(cache=True, error_model="numpy")
def _split_parts(wv, parts, part_ranges, xyz):
    """Copy the vertex rows of ``parts`` of wv (V, 3) into the SoA scratch xyz (3, V)."""
    for i in range(parts.shape[0]):
        q = parts[i]
        for v in range(_U(part_ranges[q, 0]), _U(part_ranges[q, 1])):
            xyz[0, v] = wv[v, 0]
            xyz[1, v] = wv[v, 1]
            xyz[2, v] = wv[v, 2]


@njit(cache=True)
def _edge_scratch(n_chunks, V, T, E, Hm):
    """Per-chunk scratch of the fold-edge renderer for meshes of V vertices, T triangles, E fold
    edges and Hm image rows: xyz, uvz (n_chunks, 3, V), triangle signs (n_chunks, T + 1),
    edge products (n_chunks, max(E, 1)), row extents (n_chunks, 2, Hm)."""
    return (np.empty((n_chunks, 3, V)), np.empty((n_chunks, 3, V)), np.zeros((n_chunks, T + 1)),
            np.empty((n_chunks, max(E, 1))), np.empty((n_chunks, 2, Hm)))


@njit(cache=True)
def _static_scratch(n_chunks, C, Hm, NW):
    """Per-chunk scratch of the incremental kernels: the static parts' bit rows (n_chunks, C, Hm,
    NW) uint64 with their touched words per row (lo, hi: (n_chunks, C, Hm), empty = NW / -1), row
    range and counts (n_chunks, C, 2); the moving parts' bit rows (n_chunks, Hm, NW) and words."""
    return (np.zeros((n_chunks, C, Hm, NW), np.uint64), np.full((n_chunks, C, Hm), NW, np.int64),
            np.full((n_chunks, C, Hm), -1, np.int64), np.empty((n_chunks, C, 2), np.int64),
            np.empty((n_chunks, C, 2), np.int64), np.zeros((n_chunks, Hm, NW), np.uint64),
            np.full((n_chunks, Hm), NW, np.int64), np.full((n_chunks, Hm), -1, np.int64))


@njit(cache=True, parallel=True, error_model="numpy")
def silhouette_incremental_kernel(wv, part_ranges, tri, part_tris, edges, et0, et1, eflip, edir, part_edges,
                                  K, dist, R, t, size, near, bits, count_fb, static_parts, moving_parts,
                                  order, work, n_chunks, out):
    """out (P, C) int64 errors as :func:`silhouette_edges_kernel`, rendering the static parts once
    per work item.

    static_parts (S,), moving_parts (M,) int64 part indices (together every part once);
    order (P,) int64 pose indices sorted by group; work (N, 3) int64 [start, stop) rows of
    ``order`` of one group each and the pose standing for the group's static parts (every pose
    of a group must have the same static-part vertices; only that pose's are read). Work items are
    split over n_chunks parallel chunks, each with its own scratch: static bit rows per
    camera (C, Hm, NW) and the moving parts' bit rows (Hm, NW).
    """
    V = wv.shape[1]
    C = K.shape[0]
    T = tri.shape[0]
    Hm = bits.shape[1]
    NW = bits.shape[2]
    E = edges.shape[0]
    N = work.shape[0]
    xyz, uvz, sign, prod, ext = _edge_scratch(n_chunks, V, T, E, Hm)
    sbits, swlo, swhi, srange, scount, mbits, mwlo, mwhi = _static_scratch(n_chunks, C, Hm, NW)
    for k in prange(n_chunks):
        lo = (k * N) // n_chunks
        hi = ((k + 1) * N) // n_chunks
        for j in range(lo, hi):
            a = work[j, 0]
            b = work[j, 1]
            if b <= a:
                continue
            rep = work[j, 2]
            _split_parts(wv[rep], static_parts, part_ranges, xyz[k])
            for c in range(C):
                r0, r1 = _render_parts_into(xyz[k], static_parts, part_ranges, tri, part_tris, edges, et0, et1,
                                            eflip, edir, part_edges, K[c], dist[c], R[c], t[c], size[c, 0],
                                            size[c, 1], near, uvz[k], sign[k], prod[k], ext[k], sbits[k, c],
                                            swlo[k, c], swhi[k, c])
                srange[k, c, 0] = r0
                srange[k, c, 1] = r1
                pb, pfb = _count_bits_keep(r0, r1, bits[c], sbits[k, c], swlo[k, c], swhi[k, c])
                scount[k, c, 0] = pb
                scount[k, c, 1] = pfb
            for i in range(a, b):
                p = order[i]
                _split_parts(wv[p], moving_parts, part_ranges, xyz[k])
                for c in range(C):
                    r0, r1 = _render_parts_into(xyz[k], moving_parts, part_ranges, tri, part_tris, edges, et0,
                                                et1, eflip, edir, part_edges, K[c], dist[c], R[c], t[c],
                                                size[c, 0], size[c, 1], near, uvz[k], sign[k], prod[k], ext[k],
                                                mbits[k], mwlo[k], mwhi[k])
                    pb, pfb = _count_added_bits(r0, r1, bits[c], mbits[k], mwlo[k], mwhi[k], sbits[k, c])
                    out[p, c] = (scount[k, c, 0] + pb) + count_fb[c] - 2 * (scount[k, c, 1] + pfb)
            for c in range(C):
                _clear_bits(srange[k, c, 0], srange[k, c, 1], sbits[k, c], swlo[k, c], swhi[k, c])


# --- base parts cached across calls: the parts a run of layers keeps in place ----------------
#
# While the hierarchical sampler searches one limb group, the torso and the other limb groups
# keep their DOFs through every layer of the group's pipelines, so their bit rows depend only on
# those DOFs' values (the "base key"). They are rendered once per distinct key into a slot of a
# pool kept by the caller across calls; a work item then renders the group's own static parts
# and counts the pixels they add to its slot's rows, read in place (no copy and clear of the
# slot per work item), and the poses' moving parts over both, as in the incremental kernel. The
# union and the counts are those of the full render.


@njit(cache=True, error_model="numpy")
def _store_slot(r0, r1, rowbits, wlo, whi, slot_bits, slot_w):
    """Move rows r0..r1 of rowbits (H, NW) (touched words wlo..whi) into slot_bits (H, NW) and
    their word ranges into slot_w (H, 2); clears rowbits."""
    NW = rowbits.shape[1]
    for r in range(_U(r0), _U(r1 + 1)):
        a = wlo[r]
        b = whi[r]
        slot_w[r, 0] = a
        slot_w[r, 1] = b
        for w in range(_U(a), _U(b + 1)):
            slot_bits[r, w] = rowbits[r, w]
            rowbits[r, w] = 0
        wlo[r] = NW
        whi[r] = -1


@njit(cache=True, inline="always")
def _slot_words(r, a0, a1, slot_w, empty_lo):
    """(lo, hi): the valid bit words of row r of a pool slot (its rows a0..a1, their words
    slot_w (H, 2)); outside those rows the empty range (empty_lo, -1)."""
    if a0 <= r <= a1:
        return np.int64(slot_w[r, 0]), np.int64(slot_w[r, 1])
    return np.int64(empty_lo), np.int64(-1)


@njit(cache=True, error_model="numpy")
def _added_over_slot_bits(rmin, rmax, bits, rowbits, wlo, whi, a0, a1, slot_bits, slot_w):
    """(|G&~A&B|, |G&~A&F&B|): what the bit rows rowbits (H, NW) of G (touched words wlo..whi)
    add to a pool slot's rows A (see :func:`_store_slot`), read in place: only the slot's rows
    a0..a1 and their words slot_w are valid (the rest is stale). Nothing is cleared."""
    pb = 0
    pfb = 0
    for r in range(_U(rmin), _U(rmax + 1)):
        lo, hi = _slot_words(r, a0, a1, slot_w, whi[r] + 1)
        for w in range(_U(wlo[r]), _U(whi[r] + 1)):
            m = rowbits[r, w]
            if lo <= w <= hi:
                m &= ~slot_bits[r, w]
            pb += popcount(m & bits[r, w, 0])
            pfb += popcount(m & bits[r, w, 1])
    return pb, pfb


@njit(cache=True, error_model="numpy")
def _added_over_both_bits(rmin, rmax, bits, rowbits, wlo, whi, base, a0, a1, slot_bits, slot_w):
    """(|M&~S&B|, |M&~S&F&B|) as :func:`_count_added_bits`, the static rows S = A | G the union of
    a pool slot's rows (read in place as in :func:`_added_over_slot_bits`) and the group's rows
    base (H, NW); clears the moving rows rowbits rmin..rmax."""
    pb = 0
    pfb = 0
    NW = rowbits.shape[1]
    for r in range(_U(rmin), _U(rmax + 1)):
        lo, hi = _slot_words(r, a0, a1, slot_w, whi[r] + 1)
        for w in range(_U(wlo[r]), _U(whi[r] + 1)):
            sm = base[r, w]
            if lo <= w <= hi:
                sm |= slot_bits[r, w]
            m = rowbits[r, w] & ~sm
            pb += popcount(m & bits[r, w, 0])
            pfb += popcount(m & bits[r, w, 1])
            rowbits[r, w] = 0
        wlo[r] = NW
        whi[r] = -1
    return pb, pfb


@njit(cache=True, parallel=True, error_model="numpy")
def silhouette_based_kernel(wv, part_ranges, tri, part_tris, edges, et0, et1, eflip, edir, part_edges,
                            K, dist, R, t, size, near, bits, count_fb, base_parts, static_parts, moving_parts,
                            order, work, work_slot, fill_rep, fill_slot, pool_bits, pool_w, pool_range,
                            pool_count, n_chunks, out):
    """out (P, C) int64 errors as :func:`silhouette_incremental_kernel`, the base parts taken from a
    pool of slots rendered once per distinct base.

    base_parts (A,), static_parts (S,), moving_parts (M,) int64 part indices (together every
    part once); order, work as :func:`silhouette_incremental_kernel`; work_slot (N,) int64 the
    pool slot holding each work item's base parts. First the slots fill_slot (F,) are rendered
    from the base parts of the poses fill_rep (F,) (parallel), then the work items. Pool (kept
    by the caller): pool_bits (S_, C, Hm, NW) uint64 bit rows, pool_w (S_, C, Hm, 2) int64 their
    touched words per row, pool_range (S_, C, 2) int64 rows, pool_count (S_, C, 2) int64
    (|A&B|, |A&F&B|); only rows pool_range and words pool_w of a slot are ever read.
    """
    V = wv.shape[1]
    C = K.shape[0]
    T = tri.shape[0]
    Hm = bits.shape[1]
    NW = bits.shape[2]
    E = edges.shape[0]
    N = work.shape[0]
    F = fill_rep.shape[0]
    xyz, uvz, sign, prod, ext = _edge_scratch(n_chunks, V, T, E, Hm)
    sbits, swlo, swhi, srange, scount, mbits, mwlo, mwhi = _static_scratch(n_chunks, C, Hm, NW)
    for k in prange(n_chunks):
        for f in range((k * F) // n_chunks, ((k + 1) * F) // n_chunks):
            s = fill_slot[f]
            _split_parts(wv[fill_rep[f]], base_parts, part_ranges, xyz[k])
            for c in range(C):
                r0, r1 = _render_parts_into(xyz[k], base_parts, part_ranges, tri, part_tris, edges, et0, et1,
                                            eflip, edir, part_edges, K[c], dist[c], R[c], t[c], size[c, 0],
                                            size[c, 1], near, uvz[k], sign[k], prod[k], ext[k], mbits[k],
                                            mwlo[k], mwhi[k])
                pb, pfb = _count_bits_keep(r0, r1, bits[c], mbits[k], mwlo[k], mwhi[k])
                pool_range[s, c, 0] = r0
                pool_range[s, c, 1] = r1
                pool_count[s, c, 0] = pb
                pool_count[s, c, 1] = pfb
                _store_slot(r0, r1, mbits[k], mwlo[k], mwhi[k], pool_bits[s, c], pool_w[s, c])
    for k in prange(n_chunks):
        for j in range((k * N) // n_chunks, ((k + 1) * N) // n_chunks):
            a = work[j, 0]
            b = work[j, 1]
            if b <= a:
                continue
            s = work_slot[j]
            _split_parts(wv[work[j, 2]], static_parts, part_ranges, xyz[k])
            for c in range(C):
                # the group's own static parts G into the scratch, counted over the slot A in place
                r0, r1 = _render_parts_into(xyz[k], static_parts, part_ranges, tri, part_tris, edges, et0, et1,
                                            eflip, edir, part_edges, K[c], dist[c], R[c], t[c], size[c, 0],
                                            size[c, 1], near, uvz[k], sign[k], prod[k], ext[k], sbits[k, c],
                                            swlo[k, c], swhi[k, c])
                pb, pfb = _added_over_slot_bits(r0, r1, bits[c], sbits[k, c], swlo[k, c], swhi[k, c],
                                                pool_range[s, c, 0], pool_range[s, c, 1], pool_bits[s, c],
                                                pool_w[s, c])
                srange[k, c, 0] = r0
                srange[k, c, 1] = r1
                scount[k, c, 0] = pool_count[s, c, 0] + pb
                scount[k, c, 1] = pool_count[s, c, 1] + pfb
            for i in range(a, b):
                p = order[i]
                _split_parts(wv[p], moving_parts, part_ranges, xyz[k])
                for c in range(C):
                    r0, r1 = _render_parts_into(xyz[k], moving_parts, part_ranges, tri, part_tris, edges, et0,
                                                et1, eflip, edir, part_edges, K[c], dist[c], R[c], t[c],
                                                size[c, 0], size[c, 1], near, uvz[k], sign[k], prod[k], ext[k],
                                                mbits[k], mwlo[k], mwhi[k])
                    pb, pfb = _added_over_both_bits(r0, r1, bits[c], mbits[k], mwlo[k], mwhi[k], sbits[k, c],
                                                    pool_range[s, c, 0], pool_range[s, c, 1], pool_bits[s, c],
                                                    pool_w[s, c])
                    out[p, c] = (scount[k, c, 0] + pb) + count_fb[c] - 2 * (scount[k, c, 1] + pfb)
            for c in range(C):
                _clear_bits(srange[k, c, 0], srange[k, c, 1], sbits[k, c], swlo[k, c], swhi[k, c])
