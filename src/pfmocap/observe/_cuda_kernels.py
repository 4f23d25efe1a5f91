"""CUDA kernels of the silhouette error (private; numba-cuda; see ``pfmocap.tracking.gpu``).

One thread per (pose, camera, image row): the row's spans of every part (from the fold-edge
extents of ``pfmocap.render._cuda.extents_kernel``) are ORed into bit words, counted against
the bit-packed B and F & B rows with popcount, and summed per (pose, camera) atomically.
Integer results equal ``silhouette_edges_kernel`` exactly (tested on the CUDA simulator).
"""

from __future__ import annotations

import numpy as np
from numba import cuda, uint64

from pfmocap.render._cuda import _pixel_span

MAX_WORDS = 64  # rows up to 4096 pixels


@cuda.jit
def count_kernel(ext, yr, size, bits, counts):
    """counts (P, C, 2) int64 += (|P&B|, |P&F&B|) of each row; ext (P, C, Q, 2, Hm), yr (P, C, Q, 2),
    bits (C, Hm, NW, 2) uint64 (``ObservationFrame.bits``)."""
    i = cuda.grid(1)
    P = ext.shape[0]
    C = ext.shape[1]
    Q = ext.shape[2]
    Hm = ext.shape[4]
    if i >= P * C * Hm:
        return
    p = i // (C * Hm)
    c = (i // Hm) % C
    r = i % Hm
    W = size[c, 0]
    if r >= size[c, 1]:
        return
    NW = bits.shape[2]
    words = cuda.local.array(MAX_WORDS, uint64)
    for w in range(NW):
        words[w] = uint64(0)
    full = ~uint64(0)
    any_bits = False
    for q in range(Q):
        if r < yr[p, c, q, 0] or r > yr[p, c, q, 1]:
            continue
        lo = -ext[p, c, q, 0, r]
        hi = ext[p, c, q, 1, r]
        if not (lo <= hi):
            continue
        a, b = _pixel_span(lo, hi, W)
        if a > b:
            continue
        wa = a >> 6
        wb = b >> 6
        ma = full << uint64(a & 63)
        mb = full >> uint64(63 - (b & 63))
        if wa == wb:
            words[wa] |= ma & mb
        else:
            words[wa] |= ma
            words[wb] |= mb
            for w in range(wa + 1, wb):
                words[w] = full
        any_bits = True
    if not any_bits:
        return
    pb = 0
    pfb = 0
    for w in range(NW):
        m = words[w]
        pb += cuda.popc(m & bits[c, r, w, 0])
        pfb += cuda.popc(m & bits[c, r, w, 1])
    if pb:
        cuda.atomic.add(counts, (p, c, 0), pb)
    if pfb:
        cuda.atomic.add(counts, (p, c, 1), pfb)


@cuda.jit
def errors_kernel(counts, count_fb, out):
    """out (P, C) int64 = |P&B| + |F&B| - 2 |P&F&B|."""
    i = cuda.grid(1)
    P = counts.shape[0]
    C = counts.shape[1]
    if i >= P * C:
        return
    p = i // C
    c = i % C
    out[p, c] = counts[p, c, 0] + count_fb[c] - 2 * counts[p, c, 1]


def zeros_counts(P: int, C: int):
    return cuda.to_device(np.zeros((P, C, 2), np.int64))
