"""numba kernels of the appearance model (private; see ``pfmocap.observe.appearance``).

- ``part_lut_kernel``: the 32,768-entry part lookup table from the clusters.
- ``match_bits_kernel``: per part the bit-packed rows of pixels whose colour matches the part
  and that count (foreground and not blocked).
- ``appearance_edges_kernel``: the silhouette error e_S and the appearance correlation c_A of
  P poses in one pass over the fold-edge row spans (``pfmocap.observe._kernels`` does e_S
  alone the same way): per part the span words are ORed into the silhouette row bits and,
  ANDed with the part's match bits, into a second row of "consistent" bits; c_A is the
  popcount of that union, so a pixel covered by two parts counts once.
- ``appearance_incremental_kernel``: the same [e_S, c_A] of poses that differ only in a few
  parts within each group: the static parts' silhouette and consistent bits are rendered once
  per group and camera, per pose only the moving parts, and only the bits they add are counted
  (as ``pfmocap.observe._kernels.silhouette_incremental_kernel`` does for e_S).
- ``appearance_based_kernel``: the same with the base parts' silhouette and consistent bits
  kept in a caller's pool of slots across calls, rendered once per distinct base (as
  ``pfmocap.observe._kernels.silhouette_based_kernel`` does for e_S).
- ``colour_stats_kernel``, ``add_colours_kernel``: the colour learning over all triangles at
  once (``AppearanceModel.rebuild`` / ``add``), equal bit for bit to the per-triangle numpy
  loops (``colour.cluster_stats`` in exact integer arithmetic; ``model.add_reference``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from pfmocap.observe._kernels import (
    _edge_scratch,
    _slot_words,
    _split_parts,
    part_row_extents,
    popcount,
)
from pfmocap.render._kernels import _pixel_span, project_into, split_xyz


@njit(cache=True, parallel=True, error_model="numpy")
def part_lut_kernel(clusters, parts, masks, out):
    """out[v] (uint64) |= 1 << parts[k] for every cluster k (K, 3) uint32 that voxel v matches."""
    K = clusters.shape[0]
    N = masks.shape[0]
    for v in prange(N):
        mh = masks[v, 0]
        ml = masks[v, 1]
        ms = masks[v, 2]
        acc = np.uint64(0)
        for k in range(K):
            if (clusters[k, 0] & mh) != 0 and (clusters[k, 1] & ml) != 0 and (clusters[k, 2] & ms) != 0:
                acc |= np.uint64(1) << np.uint64(parts[k])
        out[v] = acc


@njit(cache=True, parallel=True, error_model="numpy")
def match_bits_kernel(partbits, valid, out):
    """out (C, Q, H, NW) uint64: bit j of word w of row r = pixel x = 64 w + j < W is valid and
    its colour matches part q (bit q of partbits (C, H, W) uint64); valid (C, H, W) bool."""
    C, H, W = partbits.shape
    Q = out.shape[1]
    NW = out.shape[3]
    for c in range(C):
        for r in prange(H):
            for q in range(Q):
                for w in range(NW):
                    out[c, q, r, w] = 0
            for x in range(W):
                if not valid[c, r, x]:
                    continue
                b = partbits[c, r, x]
                if b == 0:
                    continue
                w = x >> 6
                bit = np.uint64(1) << np.uint64(x & 63)
                for q in range(Q):
                    if (b >> np.uint64(q)) & np.uint64(1):
                        out[c, q, r, w] |= bit


@njit(cache=True, error_model="numpy")
def _or_extents_match(r0, r1, ext, W, mbits, rowbits, abits, wlo, whi):
    """OR the part's row spans (extents ext (2, H)) into rowbits (H, NW) and, ANDed with the
    part's match rows mbits (H, NW), into abits; widen the touched word ranges."""
    full = ~np.uint64(0)
    for r in range(r0, r1 + 1):
        lo = -ext[0, r]
        hi = ext[1, r]
        if not (lo <= hi):
            continue
        a, b = _pixel_span(lo, hi, W)
        if a > b:
            continue
        wa = a >> 6
        wb = b >> 6
        ma = full << np.uint64(a & 63)
        mb = full >> np.uint64(63 - (b & 63))
        if wa == wb:
            m = ma & mb
            rowbits[r, wa] |= m
            abits[r, wa] |= m & mbits[r, wa]
        else:
            rowbits[r, wa] |= ma
            abits[r, wa] |= ma & mbits[r, wa]
            rowbits[r, wb] |= mb
            abits[r, wb] |= mb & mbits[r, wb]
            for w in range(wa + 1, wb):
                rowbits[r, w] = full
                abits[r, w] |= mbits[r, w]
        wlo[r] = min(wlo[r], wa)
        whi[r] = max(whi[r], wb)


@njit(cache=True, error_model="numpy")
def _count_clear(rmin, rmax, bits, rowbits, abits, wlo, whi):
    """(|P&B|, |P&F&B|, c_A) of the rows rmin..rmax; clears the scratch rows."""
    pb = 0
    pfb = 0
    pa = 0
    NW = rowbits.shape[1]
    for r in range(rmin, rmax + 1):
        for w in range(wlo[r], whi[r] + 1):
            m = rowbits[r, w]
            pb += popcount(m & bits[r, w, 0])
            pfb += popcount(m & bits[r, w, 1])
            pa += popcount(abits[r, w])
            rowbits[r, w] = 0
            abits[r, w] = 0
        wlo[r] = NW
        whi[r] = -1
    return pb, pfb, pa


@njit(cache=True, error_model="numpy")
def _one_render(xyz, part_ranges, tri, part_tris, edges, et0, et1, eflip, edir, part_edges,
                K, dist, R, t, W, H, near, bits, mbits, uvz, sign, prod, ext, rowbits, abits, wlo, whi):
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
            _or_extents_match(r0, r1, ext, W, mbits[q], rowbits, abits, wlo, whi)
            rmin = min(rmin, r0)
            rmax = max(rmax, r1)
    return _count_clear(rmin, rmax, bits, rowbits, abits, wlo, whi)


@njit(cache=True, parallel=True, error_model="numpy")
def appearance_edges_kernel(wv, part_ranges, tri, part_tris, edges, et0, et1, eflip, edir, part_edges,
                            K, dist, R, t, size, near, bits, count_fb, mbits, n_chunks, out):
    """out (P, C, 2) int64: [e_S, c_A] per pose and camera.

    As ``pfmocap.observe._kernels.silhouette_edges_kernel`` (same arguments up to count_fb),
    plus mbits (C, Q, Hm, NW) uint64, the parts' match rows (:func:`match_bits_kernel`).
    e_S = |P&B| + |F&B| - 2 |P&F&B|; c_A = |OR_q (P_q AND M_q)| (M_q within F & B already).
    """
    P = wv.shape[0]
    V = wv.shape[1]
    C = K.shape[0]
    T = tri.shape[0]
    Hm = bits.shape[1]
    NW = bits.shape[2]
    E = edges.shape[0]
    xyz, uvz, sign, prod, ext = _edge_scratch(n_chunks, V, T, E, Hm)
    rowbits = np.zeros((n_chunks, Hm, NW), np.uint64)
    abits = np.zeros((n_chunks, Hm, NW), np.uint64)
    wlo = np.full((n_chunks, Hm), NW, np.int64)
    whi = np.full((n_chunks, Hm), -1, np.int64)
    for k in prange(n_chunks):
        lo = (k * P) // n_chunks
        hi = ((k + 1) * P) // n_chunks
        for p in range(lo, hi):
            split_xyz(wv[p], xyz[k, 0], xyz[k, 1], xyz[k, 2])
            for c in range(C):
                pb, pfb, pa = _one_render(xyz[k], part_ranges, tri, part_tris, edges, et0, et1, eflip, edir,
                                          part_edges, K[c], dist[c], R[c], t[c], size[c, 0], size[c, 1], near,
                                          bits[c], mbits[c], uvz[k], sign[k], prod[k], ext[k], rowbits[k],
                                          abits[k], wlo[k], whi[k])
                out[p, c, 0] = pb + count_fb[c] - 2 * pfb
                out[p, c, 1] = pa


# ---------------------------------------------------------------- incremental (static parts once)


@njit(cache=True, error_model="numpy")
def _render_parts_match(xyz, parts, part_ranges, tri, part_tris, edges, et0, et1, eflip, edir, part_edges,
                        K, dist, R, t, W, H, near, mbits, uvz, sign, prod, ext, rowbits, abits, wlo, whi):
    """OR the spans of the parts ``parts (M,)`` of one pose (xyz (3, V) world SoA) in one camera into
    rowbits (H, NW) and, ANDed with each part's match rows mbits (Q, H, NW), into abits; only those
    parts' vertices are projected. Returns the touched row range (rmin, rmax) (rmin > rmax: none)."""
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
            _or_extents_match(r0, r1, ext, W, mbits[q], rowbits, abits, wlo, whi)
            rmin = min(rmin, r0)
            rmax = max(rmax, r1)
    return rmin, rmax


@njit(cache=True, error_model="numpy")
def _count_keep(rmin, rmax, bits, rowbits, abits, wlo, whi):
    """(|S&B|, |S&F&B|, |A_S|) of the static rows rmin..rmax, without clearing them."""
    pb = 0
    pfb = 0
    pa = 0
    for r in range(rmin, rmax + 1):
        for w in range(wlo[r], whi[r] + 1):
            m = rowbits[r, w]
            pb += popcount(m & bits[r, w, 0])
            pfb += popcount(m & bits[r, w, 1])
            pa += popcount(abits[r, w])
    return pb, pfb, pa


@njit(cache=True, error_model="numpy")
def _count_added(rmin, rmax, bits, rowbits, abits, wlo, whi, srow, sab):
    """(|M&~S&B|, |M&~S&F&B|, |A_M&~A_S|): what the moving rows (rowbits, abits) add to the static
    rows (srow, sab) (H, NW); clears the moving rows rmin..rmax."""
    pb = 0
    pfb = 0
    pa = 0
    NW = rowbits.shape[1]
    for r in range(rmin, rmax + 1):
        for w in range(wlo[r], whi[r] + 1):
            m = rowbits[r, w] & ~srow[r, w]
            pb += popcount(m & bits[r, w, 0])
            pfb += popcount(m & bits[r, w, 1])
            pa += popcount(abits[r, w] & ~sab[r, w])
            rowbits[r, w] = 0
            abits[r, w] = 0
        wlo[r] = NW
        whi[r] = -1
    return pb, pfb, pa


@njit(cache=True, error_model="numpy")
def _clear_both(rmin, rmax, rowbits, abits, wlo, whi):
    NW = rowbits.shape[1]
    for r in range(rmin, rmax + 1):
        for w in range(wlo[r], whi[r] + 1):
            rowbits[r, w] = 0
            abits[r, w] = 0
        wlo[r] = NW
        whi[r] = -1


@njit(cache=True, parallel=True, error_model="numpy")
def appearance_incremental_kernel(wv, part_ranges, tri, part_tris, edges, et0, et1, eflip, edir, part_edges,
                                  K, dist, R, t, size, near, bits, count_fb, mbits, static_parts, moving_parts,
                                  order, work, n_chunks, out):
    """out (P, C, 2) int64 [e_S, c_A] as :func:`appearance_edges_kernel`, rendering the static parts
    once per work item.

    static_parts (S,), moving_parts (M,) int64 part indices (together every part once); order,
    work as ``pfmocap.observe._kernels.silhouette_incremental_kernel`` (every pose of a group has
    the static-part vertices of the work item's representative; only the representative's are
    read). The union of spans is S | M and that of consistent bits A_S | A_M, so per pose
    e_S = (|S&B| + |M&~S&B|) + |F&B| - 2 (|S&F&B| + |M&~S&F&B|) and c_A = |A_S| + |A_M & ~A_S|.
    """
    V = wv.shape[1]
    C = K.shape[0]
    T = tri.shape[0]
    Hm = bits.shape[1]
    NW = bits.shape[2]
    E = edges.shape[0]
    N = work.shape[0]
    xyz, uvz, sign, prod, ext = _edge_scratch(n_chunks, V, T, E, Hm)
    srow = np.zeros((n_chunks, C, Hm, NW), np.uint64)
    sab = np.zeros((n_chunks, C, Hm, NW), np.uint64)
    swlo = np.full((n_chunks, C, Hm), NW, np.int64)
    swhi = np.full((n_chunks, C, Hm), -1, np.int64)
    srange = np.empty((n_chunks, C, 2), np.int64)
    scount = np.empty((n_chunks, C, 3), np.int64)
    mrow = np.zeros((n_chunks, Hm, NW), np.uint64)
    mab = np.zeros((n_chunks, Hm, NW), np.uint64)
    mwlo = np.full((n_chunks, Hm), NW, np.int64)
    mwhi = np.full((n_chunks, Hm), -1, np.int64)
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
                r0, r1 = _render_parts_match(xyz[k], static_parts, part_ranges, tri, part_tris, edges, et0, et1,
                                             eflip, edir, part_edges, K[c], dist[c], R[c], t[c], size[c, 0],
                                             size[c, 1], near, mbits[c], uvz[k], sign[k], prod[k], ext[k],
                                             srow[k, c], sab[k, c], swlo[k, c], swhi[k, c])
                srange[k, c, 0] = r0
                srange[k, c, 1] = r1
                pb, pfb, pa = _count_keep(r0, r1, bits[c], srow[k, c], sab[k, c], swlo[k, c], swhi[k, c])
                scount[k, c, 0] = pb
                scount[k, c, 1] = pfb
                scount[k, c, 2] = pa
            for i in range(a, b):
                p = order[i]
                _split_parts(wv[p], moving_parts, part_ranges, xyz[k])
                for c in range(C):
                    r0, r1 = _render_parts_match(xyz[k], moving_parts, part_ranges, tri, part_tris, edges, et0,
                                                 et1, eflip, edir, part_edges, K[c], dist[c], R[c], t[c],
                                                 size[c, 0], size[c, 1], near, mbits[c], uvz[k], sign[k], prod[k],
                                                 ext[k], mrow[k], mab[k], mwlo[k], mwhi[k])
                    pb, pfb, pa = _count_added(r0, r1, bits[c], mrow[k], mab[k], mwlo[k], mwhi[k], srow[k, c],
                                               sab[k, c])
                    out[p, c, 0] = (scount[k, c, 0] + pb) + count_fb[c] - 2 * (scount[k, c, 1] + pfb)
                    out[p, c, 1] = scount[k, c, 2] + pa
            for c in range(C):
                _clear_both(srange[k, c, 0], srange[k, c, 1], srow[k, c], sab[k, c], swlo[k, c], swhi[k, c])


# ---------------------------------------------------------------- base parts cached across calls


@njit(cache=True, error_model="numpy")
def _store_slot_match(r0, r1, rowbits, abits, wlo, whi, slot_bits, slot_abits, slot_w):
    """Move rows r0..r1 of rowbits and abits (H, NW) (touched words wlo..whi) into slot_bits and
    slot_abits (H, NW) and their word ranges into slot_w (H, 2); clears the scratch rows."""
    NW = rowbits.shape[1]
    for r in range(r0, r1 + 1):
        a = wlo[r]
        b = whi[r]
        slot_w[r, 0] = a
        slot_w[r, 1] = b
        for w in range(a, b + 1):
            slot_bits[r, w] = rowbits[r, w]
            slot_abits[r, w] = abits[r, w]
            rowbits[r, w] = 0
            abits[r, w] = 0
        wlo[r] = NW
        whi[r] = -1


@njit(cache=True, error_model="numpy")
def _added_over_slot(rmin, rmax, bits, rowbits, abits, wlo, whi, a0, a1, slot_bits, slot_abits, slot_w):
    """(|G&~A&B|, |G&~A&F&B|, |A_G&~A_A|): what the rows (rowbits, abits) (H, NW) of G (touched
    words wlo..whi) add to a pool slot's rows A (see :func:`_store_slot_match`), read in place:
    only the slot's rows a0..a1 and their words slot_w are valid (the rest is stale). Nothing
    is cleared."""
    pb = 0
    pfb = 0
    pa = 0
    for r in range(rmin, rmax + 1):
        lo, hi = _slot_words(r, a0, a1, slot_w, whi[r] + 1)
        for w in range(wlo[r], whi[r] + 1):
            m = rowbits[r, w]
            am = abits[r, w]
            if lo <= w <= hi:
                m &= ~slot_bits[r, w]
                am &= ~slot_abits[r, w]
            pb += popcount(m & bits[r, w, 0])
            pfb += popcount(m & bits[r, w, 1])
            pa += popcount(am)
    return pb, pfb, pa


@njit(cache=True, error_model="numpy")
def _added_over_both(rmin, rmax, bits, rowbits, abits, wlo, whi, srow, sab, a0, a1, slot_bits, slot_abits, slot_w):
    """(|M&~S&B|, |M&~S&F&B|, |A_M&~A_S|) as :func:`_count_added`, the static rows S = A | G and
    A_S = A_A | A_G the union of a pool slot's rows (read in place as in :func:`_added_over_slot`)
    and the group's rows (srow, sab) (H, NW); clears the moving rows rmin..rmax."""
    pb = 0
    pfb = 0
    pa = 0
    NW = rowbits.shape[1]
    for r in range(rmin, rmax + 1):
        lo, hi = _slot_words(r, a0, a1, slot_w, whi[r] + 1)
        for w in range(wlo[r], whi[r] + 1):
            sm = srow[r, w]
            sa = sab[r, w]
            if lo <= w <= hi:
                sm |= slot_bits[r, w]
                sa |= slot_abits[r, w]
            m = rowbits[r, w] & ~sm
            pb += popcount(m & bits[r, w, 0])
            pfb += popcount(m & bits[r, w, 1])
            pa += popcount(abits[r, w] & ~sa)
            rowbits[r, w] = 0
            abits[r, w] = 0
        wlo[r] = NW
        whi[r] = -1
    return pb, pfb, pa


@njit(cache=True, parallel=True, error_model="numpy")
def appearance_based_kernel(wv, part_ranges, tri, part_tris, edges, et0, et1, eflip, edir, part_edges,
                            K, dist, R, t, size, near, bits, count_fb, mbits, base_parts, static_parts,
                            moving_parts, order, work, work_slot, fill_rep, fill_slot, pool_bits, pool_abits,
                            pool_w, pool_range, pool_count, n_chunks, out):
    """out (P, C, 2) int64 [e_S, c_A] as :func:`appearance_incremental_kernel`, the base parts taken
    from a pool of slots rendered once per distinct base.

    base_parts (A,), static_parts (S,), moving_parts (M,) int64 part indices (together every
    part once); order, work, work_slot (N,), fill_rep (F,), fill_slot (F,) as
    ``pfmocap.observe._kernels.silhouette_based_kernel``. Pool (kept by the caller,
    ``BaseCache(planes=2)``): pool_bits, pool_abits (S_, C, Hm, NW) uint64 the base parts'
    silhouette and consistent-colour bit rows, pool_w (S_, C, Hm, 2) int64 their touched words
    per row (the same for both), pool_range (S_, C, 2) int64 rows, pool_count (S_, C, 3) int64
    (|A&B|, |A&F&B|, |A_A|). Per work item the group's own static parts G are rendered into
    the scratch and counted over the slot's rows A, read in place (no copy: copying and clearing
    two planes of a slot per work item was ~20 % of this kernel), then the moving parts per pose
    as in :func:`appearance_incremental_kernel`, over S = A | G: the unions and counts of the
    full render.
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
    srow = np.zeros((n_chunks, C, Hm, NW), np.uint64)
    sab = np.zeros((n_chunks, C, Hm, NW), np.uint64)
    swlo = np.full((n_chunks, C, Hm), NW, np.int64)
    swhi = np.full((n_chunks, C, Hm), -1, np.int64)
    srange = np.empty((n_chunks, C, 2), np.int64)
    scount = np.empty((n_chunks, C, 3), np.int64)
    mrow = np.zeros((n_chunks, Hm, NW), np.uint64)
    mab = np.zeros((n_chunks, Hm, NW), np.uint64)
    mwlo = np.full((n_chunks, Hm), NW, np.int64)
    mwhi = np.full((n_chunks, Hm), -1, np.int64)
    for k in prange(n_chunks):
        for f in range((k * F) // n_chunks, ((k + 1) * F) // n_chunks):
            s = fill_slot[f]
            _split_parts(wv[fill_rep[f]], base_parts, part_ranges, xyz[k])
            for c in range(C):
                r0, r1 = _render_parts_match(xyz[k], base_parts, part_ranges, tri, part_tris, edges, et0, et1,
                                             eflip, edir, part_edges, K[c], dist[c], R[c], t[c], size[c, 0],
                                             size[c, 1], near, mbits[c], uvz[k], sign[k], prod[k], ext[k],
                                             mrow[k], mab[k], mwlo[k], mwhi[k])
                pb, pfb, pa = _count_keep(r0, r1, bits[c], mrow[k], mab[k], mwlo[k], mwhi[k])
                pool_range[s, c, 0] = r0
                pool_range[s, c, 1] = r1
                pool_count[s, c, 0] = pb
                pool_count[s, c, 1] = pfb
                pool_count[s, c, 2] = pa
                _store_slot_match(r0, r1, mrow[k], mab[k], mwlo[k], mwhi[k], pool_bits[s, c], pool_abits[s, c],
                                  pool_w[s, c])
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
                r0, r1 = _render_parts_match(xyz[k], static_parts, part_ranges, tri, part_tris, edges, et0, et1,
                                             eflip, edir, part_edges, K[c], dist[c], R[c], t[c], size[c, 0],
                                             size[c, 1], near, mbits[c], uvz[k], sign[k], prod[k], ext[k],
                                             srow[k, c], sab[k, c], swlo[k, c], swhi[k, c])
                pb, pfb, pa = _added_over_slot(r0, r1, bits[c], srow[k, c], sab[k, c], swlo[k, c], swhi[k, c],
                                               pool_range[s, c, 0], pool_range[s, c, 1], pool_bits[s, c],
                                               pool_abits[s, c], pool_w[s, c])
                srange[k, c, 0] = r0
                srange[k, c, 1] = r1
                scount[k, c, 0] = pool_count[s, c, 0] + pb
                scount[k, c, 1] = pool_count[s, c, 1] + pfb
                scount[k, c, 2] = pool_count[s, c, 2] + pa
            for i in range(a, b):
                p = order[i]
                _split_parts(wv[p], moving_parts, part_ranges, xyz[k])
                for c in range(C):
                    r0, r1 = _render_parts_match(xyz[k], moving_parts, part_ranges, tri, part_tris, edges, et0,
                                                 et1, eflip, edir, part_edges, K[c], dist[c], R[c], t[c],
                                                 size[c, 0], size[c, 1], near, mbits[c], uvz[k], sign[k], prod[k],
                                                 ext[k], mrow[k], mab[k], mwlo[k], mwhi[k])
                    pb, pfb, pa = _added_over_both(r0, r1, bits[c], mrow[k], mab[k], mwlo[k], mwhi[k], srow[k, c],
                                                   sab[k, c], pool_range[s, c, 0], pool_range[s, c, 1],
                                                   pool_bits[s, c], pool_abits[s, c], pool_w[s, c])
                    out[p, c, 0] = (scount[k, c, 0] + pb) + count_fb[c] - 2 * (scount[k, c, 1] + pfb)
                    out[p, c, 1] = scount[k, c, 2] + pa
            for c in range(C):
                _clear_both(srange[k, c, 0], srange[k, c, 1], srow[k, c], sab[k, c], swlo[k, c], swhi[k, c])


# ---------------------------------------------------------------- colour statistics (learning)
#
# The colour statistics of a triangle (or a part) are functions of integer sums and of the hue
# histogram (``colour.cluster_stats``): they are accumulated here in any order and finished in
# the same arithmetic as the numpy reference, so batched results equal it bit for bit.


@njit(cache=True, error_model="numpy")
def _accumulate(rows, n, lum_low, lum_high, sat_low, acc, hist):
    """Add the colours rows[:n] (n, 3) uint8 HLS to the integer sums acc (7,) int64 [N, sum L,
    sum L^2, N_lum, sum S, sum S^2, N_chrom] (S over non-extreme luminance) and to the hue
    histogram of the chromatic colours hist (256,) int64."""
    for i in range(n):
        h = np.int64(rows[i, 0])
        lum = np.int64(rows[i, 1])
        sat = np.int64(rows[i, 2])
        acc[0] += 1
        acc[1] += lum
        acc[2] += lum * lum
        lv = lum >> 3
        if lv >= lum_low and lv <= lum_high:
            acc[3] += 1
            acc[4] += sat
            acc[5] += sat * sat
            if (sat >> 3) >= sat_low:
                acc[6] += 1
                hist[h] += 1


@njit(cache=True, parallel=True, error_model="numpy")
def label_stats_kernel(samples, labels, lum_low, lum_high, sat_low, hue_sin, hue_cos, mean, var, chrom):
    """Per label k the statistics of the colours samples[labels == k] (N, 3) uint8 HLS (each of the
    K = mean.shape[0] labels used): mean (K, 3), var (K, 3), chrom (K,) as :func:`colour_stats_kernel`
    (the colours' order does not matter: integer sums and a histogram)."""
    K = mean.shape[0]
    acc = np.zeros((K, 7), np.int64)
    hist = np.zeros((K, 256), np.int64)
    for i in range(samples.shape[0]):
        k = labels[i]
        _accumulate(samples[i:i + 1], 1, lum_low, lum_high, sat_low, acc[k], hist[k])
    for k in prange(K):
        chrom[k] = _finish(acc[k], hist[k], hue_sin, hue_cos, mean[k], var[k])


@njit(cache=True, error_model="numpy")
def _mean_var(n, s1, s2):
    return float(s1) / float(n), float(n * s2 - s1 * s1) / float(n * n)


@njit(cache=True, error_model="numpy")
def _finish(acc, hist, hue_sin, hue_cos, mean, var):
    """mean (3,), var (3,) (NaN where undefined) and the chromatic fraction of the sums
    (:func:`_accumulate`), as ``colour.cluster_stats``; acc[0] > 0."""
    mean[0] = np.nan
    var[0] = np.nan
    mean[2] = np.nan
    var[2] = np.nan
    mean[1], var[1] = _mean_var(acc[0], acc[1], acc[2])
    if acc[3] > 0:
        mean[2], var[2] = _mean_var(acc[3], acc[4], acc[5])
    nc = acc[6]
    if nc > 0:
        ss = hist[0] * hue_sin[0]
        sc = hist[0] * hue_cos[0]
        for h in range(1, 256):
            ss += hist[h] * hue_sin[h]
            sc += hist[h] * hue_cos[h]
        mh = (math.atan2(ss, sc) * 256.0 / (2 * np.pi)) % 256.0
        s1 = np.int64(0)
        s2 = np.int64(0)
        for h in range(256):
            c = hist[h]
            if c == 0:
                continue
            u = h - mh + 128.0
            e = np.int64(h + (256 if u < 0 else (-256 if u >= 256.0 else 0)))
            s1 += c * e
            s2 += c * e * e
        mean[0] = mh
        var[0] = _mean_var(nc, s1, s2)[1]
    return float(nc) / float(acc[0])


@njit(cache=True, parallel=True, error_model="numpy")
def colour_stats_kernel(samples, n, lum_low, lum_high, sat_low, hue_sin, hue_cos, mean, var, chrom):
    """Per set t the statistics of the colours samples[t, :n[t]] (T, M, 3) uint8 HLS (n[t] > 0):
    mean (T, 3), var (T, 3) float64 (NaN where undefined) and the chromatic fraction chrom (T,),
    as ``colour.cluster_stats`` (mean, the covariance's diagonal, fraction)."""
    T = samples.shape[0]
    for t in prange(T):
        acc = np.zeros(7, np.int64)
        hist = np.zeros(256, np.int64)
        _accumulate(samples[t], n[t], lum_low, lum_high, sat_low, acc, hist)
        chrom[t] = _finish(acc, hist, hue_sin, hue_cos, mean[t], var[t])


@njit(cache=True, error_model="numpy")
def add_colours_kernel(gtri, rows, gstart, col, samples, count, tri_part, part_tris, part_start, only_close,
                       min_samples, k_sigma, min_half, lum_low, lum_high, sat_low, hue_sin, hue_cos):
    """Add colours to the triangles' ring buffers, one group of colours per triangle in order
    (``AppearanceModel.add``): group g adds col[rows[gstart[g]:gstart[g + 1]]] (N, 3) uint8 to
    triangle gtri[g] of samples (T, M, 3) / count (T,). With only_close, a colour is kept only when
    close to the mean of the triangle's kept colours (its part's, tri_part (T,) and the part's
    triangles part_tris[part_start[q]:part_start[q + 1]], when the triangle has fewer than
    min_samples; no filter when the part has fewer too), as of the moment the group is added.
    Returns the number of colours added."""
    M = samples.shape[1]
    added = 0
    acc = np.zeros(7, np.int64)
    hist = np.zeros(256, np.int64)
    mean = np.empty(3)
    var = np.empty(3)
    for g in range(gtri.shape[0]):
        t = gtri[g]
        filt = False
        if only_close:
            acc[:] = 0
            hist[:] = 0
            kt = min(count[t], M)
            if kt >= min_samples:
                _accumulate(samples[t], kt, lum_low, lum_high, sat_low, acc, hist)
            else:
                q = tri_part[t]
                for j in range(part_start[q], part_start[q + 1]):
                    t2 = part_tris[j]
                    _accumulate(samples[t2], min(count[t2], M), lum_low, lum_high, sat_low, acc, hist)
            if acc[0] >= min_samples:
                filt = True
                _finish(acc, hist, hue_sin, hue_cos, mean, var)
                h0 = max(k_sigma * math.sqrt(max(var[0], 0.0)), min_half)
                h1 = max(k_sigma * math.sqrt(max(var[1], 0.0)), min_half)
                h2 = max(k_sigma * math.sqrt(max(var[2], 0.0)), min_half)
        for i in range(gstart[g], gstart[g + 1]):
            r = rows[i]
            if filt:
                x0 = float(col[r, 0])
                ok = abs(float(col[r, 1]) - mean[1]) <= h1
                if np.isfinite(mean[2]):
                    ok = ok and abs(float(col[r, 2]) - mean[2]) <= h2
                if np.isfinite(mean[0]) and (col[r, 2] >> 3) >= sat_low:
                    ok = ok and abs((x0 - mean[0] + 128.0) % 256.0 - 128.0) <= h0
                if not ok:
                    continue
            p = count[t] % M
            samples[t, p, 0] = col[r, 0]
            samples[t, p, 1] = col[r, 1]
            samples[t, p, 2] = col[r, 2]
            count[t] += 1
            added += 1
    return added


@njit(cache=True, error_model="numpy")
def _hls_d2(x, i, cx, chrom_i, chrom_c):
    """Squared HLS distance of colour x[i] (float64 (N, 3)) to centre cx (3,), as
    ``colour._hls_distance2``: hue round its circle where both have a hue, luminance, saturation."""
    dh = abs((x[i, 0] - cx[0] + 128.0) % 256.0 - 128.0)
    if not (chrom_i and chrom_c):
        dh = 0.0
    dl = x[i, 1] - cx[1]
    ds = x[i, 2] - cx[2]
    return dh * dh + dl * dl + ds * ds


@njit(cache=True, error_model="numpy")
def colour_groups_kernel(samples, chrom, max_groups, far2, iterations, hue_sin, hue_cos, labels):
    """k-means labels (N,) int64 of HLS colours samples (N, 3) uint8 (chrom (N,) bool: the colour has
    a hue), as ``colour.colour_groups_reference``: farthest-point start (a new centre only for a
    colour more than far2 (squared) from every centre, at most max_groups), then at most
    ``iterations`` rounds of assignment and centre update (luminance / saturation means, the
    circular mean hue of the colours with a hue), stopped when no centre moved (``np.allclose``).
    Returns the number of centres K (labels in 0..K-1)."""
    n = samples.shape[0]
    x = np.empty((n, 3))
    for i in range(n):
        for a in range(3):
            x[i, a] = float(samples[i, a])
    cen = np.empty((max_groups, 3))
    cch = np.zeros(max_groups, np.bool_)
    d = np.empty(n)
    cen[0] = x[0]
    cch[0] = chrom[0]
    for i in range(n):
        d[i] = _hls_d2(x, i, cen[0], chrom[i], cch[0])
    K = 1
    while K < max_groups:
        best = 0
        for i in range(1, n):
            if d[i] > d[best]:
                best = i
        if d[best] <= far2:
            break
        cen[K] = x[best]
        cch[K] = chrom[best]
        for i in range(n):
            d[i] = min(d[i], _hls_d2(x, i, cen[K], chrom[i], cch[K]))
        K += 1
    new = np.empty((K, 3))
    cnt = np.zeros(K, np.int64)
    s1 = np.zeros(K, np.int64)
    s2 = np.zeros(K, np.int64)
    hist = np.zeros((K, 256), np.int64)
    for i in range(n):
        labels[i] = 0
    for _ in range(iterations):
        for i in range(n):
            bj = 0
            bd = _hls_d2(x, i, cen[0], chrom[i], cch[0])
            for j in range(1, K):
                dj = _hls_d2(x, i, cen[j], chrom[i], cch[j])
                if dj < bd:
                    bd = dj
                    bj = j
            labels[i] = bj
        cnt[:] = 0
        s1[:] = 0
        s2[:] = 0
        hist[:] = 0
        for i in range(n):
            j = labels[i]
            cnt[j] += 1
            s1[j] += samples[i, 1]
            s2[j] += samples[i, 2]
            if chrom[i]:
                hist[j, samples[i, 0]] += 1
        same = True
        for j in range(K):
            new[j] = cen[j]
            if cnt[j] == 0:
                continue
            new[j, 1] = float(s1[j]) / float(cnt[j])
            new[j, 2] = float(s2[j]) / float(cnt[j])
            nc = 0
            for h in range(256):
                nc += hist[j, h]
            cch[j] = nc > 0
            if nc > 0:
                ss = hist[j, 0] * hue_sin[0]
                sc = hist[j, 0] * hue_cos[0]
                for h in range(1, 256):
                    ss += hist[j, h] * hue_sin[h]
                    sc += hist[j, h] * hue_cos[h]
                new[j, 0] = (math.atan2(ss, sc) * 256.0 / (2 * np.pi)) % 256.0
        for j in range(K):
            for a in range(3):
                if not (abs(new[j, a] - cen[j, a]) <= 1e-08 + 1e-05 * abs(cen[j, a])):
                    same = False
        if same:
            break
        for j in range(K):
            cen[j] = new[j]
    return K


@njit(cache=True, parallel=True, error_model="numpy")
def voxel_lut_kernel(hls, lut, bits, human):
    """Per pixel of hls (N, H, W, 3) uint8: bits = lut[voxel], human = bits != 0, with the voxel
    ``h >> 3 << 10 | l >> 3 << 5 | s >> 3`` (as ``colour.voxel_index``); lut (32768,) uint64,
    bits (N, H, W) uint64, human (N, H, W) bool. Parallel over image rows."""
    N, H, W = bits.shape
    for k in prange(N * H):
        n = k // H
        y = k - n * H
        for x in range(W):
            v = ((np.int64(hls[n, y, x, 0]) >> 3) << 10) | ((np.int64(hls[n, y, x, 1]) >> 3) << 5) \
                | (np.int64(hls[n, y, x, 2]) >> 3)
            b = lut[v]
            bits[n, y, x] = b
            human[n, y, x] = b != 0


@njit(cache=True, parallel=True, error_model="numpy")
def gate_masks_kernel(fg, bits, near, mask, seed):
    """mask = fg & (bits != 0), seed = (bits & near) != 0 per pixel: fg (N, H, W) bool, bits and
    near (N, H, W) uint64; mask, seed (N, H, W) bool. Parallel over image rows."""
    N, H, W = bits.shape
    for k in prange(N * H):
        n = k // H
        y = k - n * H
        for x in range(W):
            b = bits[n, y, x]
            mask[n, y, x] = fg[n, y, x] and b != 0
            seed[n, y, x] = (b & near[n, y, x]) != 0


@njit(cache=True, parallel=True, error_model="numpy")
def keep_bits_kernel(keep, bits, out, human):
    """out = bits where keep else 0, human = out != 0: keep (N, H, W) bool, bits, out (N, H, W)
    uint64, human (N, H, W) bool. Parallel over image rows."""
    N, H, W = bits.shape
    zero = np.uint64(0)
    for k in prange(N * H):
        n = k // H
        y = k - n * H
        for x in range(W):
            b = bits[n, y, x] if keep[n, y, x] else zero
            out[n, y, x] = b
            human[n, y, x] = b != zero


@njit(cache=True, error_model="numpy")
def or_bit_kernel(out, tile, y0, x0, h, w, q):
    """out[y0 + y, x0 + x] |= 1 << q where tile[y, x] != 0, y < h, x < w: out (H, W) uint64 and
    tile (>= h, >= w) uint8 C-contiguous (a part's near region ORed into the per-pixel part bits,
    ``likelihood.near_part_bits``); branch-free, contiguous rows (vectorizable)."""
    bit = np.uint64(1) << np.uint64(q)
    zero = np.uint64(0)
    for y in range(h):
        orow = out[y0 + y]
        trow = tile[y]
        for x in range(w):
            orow[x0 + x] |= bit if trow[x] != 0 else zero


@njit(cache=True, error_model="numpy")
def touched_labels_kernel(labels, mask, seed, hit):
    """hit (n,) bool (zeroed by the caller) |= the labels (H, W) int32 of the pixels where mask
    and seed (H, W) bool are both set; label 0 (the background) is never hit."""
    H, W = labels.shape
    for y in range(H):
        for x in range(W):
            if seed[y, x] and mask[y, x]:
                hit[labels[y, x]] = True
    hit[0] = False


@njit(cache=True, parallel=True, error_model="numpy")
def hit_labels_kernel(labels, hit, out):
    """out (H, W) bool = hit[labels] (labels (H, W) int32, hit (n,) bool). Parallel over rows."""
    H, W = labels.shape
    for y in prange(H):
        for x in range(W):
            out[y, x] = hit[labels[y, x]]
