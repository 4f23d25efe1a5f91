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


@cuda.jit(device=True)
def thread_row(i, ext, size):
    """(p, c, r, W) of thread i over (P, C, Hm) rows of ``ext`` (P, C, Q, 2, Hm); p = -1 when the
    thread has no row (past the end, or below camera c's image height)."""
    C = ext.shape[1]
    Hm = ext.shape[4]
    if i >= ext.shape[0] * C * Hm:
        return -1, 0, 0, 0
    c = (i // Hm) % C
    r = i % Hm
    if r >= size[c, 1]:
        return -1, 0, 0, 0
    return i // (C * Hm), c, r, size[c, 0]


@cuda.jit(device=True)
def span_words(ext, yr, p, c, q, r, W):
    """(wa, wb, ma, mb) of part q's pixel span in row r: its first / last bit word and their masks
    (wa = wb: the word's mask is ma & mb); wa = -1 when the part has no span there."""
    if r < yr[p, c, q, 0] or r > yr[p, c, q, 1]:
        return -1, 0, uint64(0), uint64(0)
    lo = -ext[p, c, q, 0, r]
    hi = ext[p, c, q, 1, r]
    if not (lo <= hi):
        return -1, 0, uint64(0), uint64(0)
    a, b = _pixel_span(lo, hi, W)
    if a > b:
        return -1, 0, uint64(0), uint64(0)
    full = ~uint64(0)
    return a >> 6, b >> 6, full << uint64(a & 63), full >> uint64(63 - (b & 63))


@cuda.jit(device=True)
def add_counts(counts, p, c, pb, pfb):
    """counts[p, c, :2] += (|P&B|, |P&F&B|) of one row, atomically (skipped when 0)."""
    if pb:
        cuda.atomic.add(counts, (p, c, 0), pb)
    if pfb:
        cuda.atomic.add(counts, (p, c, 1), pfb)


@cuda.jit(device=True)
def pose_camera(i, counts):
    """(p, c) of thread i over the (P, C) pairs of ``counts`` (P, C, K); p = -1 past the end."""
    C = counts.shape[1]
    if i >= counts.shape[0] * C:
        return -1, 0
    return i // C, i % C


@cuda.jit(device=True)
def xor_error(counts, count_fb, p, c):
    """e_S = |P&B| + |F&B| - 2 |P&F&B| of (pose p, camera c) from its counts (P, C, K) and count_fb (C,)."""
    return counts[p, c, 0] + count_fb[c] - 2 * counts[p, c, 1]


@cuda.jit
def count_kernel(ext, yr, size, bits, counts):
    """counts (P, C, 2) int64 += (|P&B|, |P&F&B|) of each row; ext (P, C, Q, 2, Hm), yr (P, C, Q, 2),
    bits (C, Hm, NW, 2) uint64 (``ObservationFrame.bits``)."""
    p, c, r, W = thread_row(cuda.grid(1), ext, size)
    if p < 0:
        return
    NW = bits.shape[2]
    words = cuda.local.array(MAX_WORDS, uint64)
    for w in range(NW):
        words[w] = uint64(0)
    full = ~uint64(0)
    any_bits = False
    for q in range(ext.shape[2]):
        wa, wb, ma, mb = span_words(ext, yr, p, c, q, r, W)
        if wa < 0:
            continue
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
    add_counts(counts, p, c, pb, pfb)


@cuda.jit
def errors_kernel(counts, count_fb, out):
    """out (P, C) int64 = |P&B| + |F&B| - 2 |P&F&B|."""
    p, c = pose_camera(cuda.grid(1), counts)
    if p < 0:
        return
    out[p, c] = xor_error(counts, count_fb, p, c)


def zeros_counts(P: int, C: int):
    return cuda.to_device(np.zeros((P, C, 2), np.int64))
