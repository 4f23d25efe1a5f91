"""CUDA kernels of the appearance term (private; numba-cuda; see ``pfmocap.tracking.gpu``).

As ``pfmocap.observe._cuda_kernels.count_kernel`` for e_S, one thread per (pose, camera, image
row): the row's spans of every part are ORed into silhouette bit words and, ANDed with the part's
match rows (``AppearanceFrame.mbits``), into consistent-colour words; |P&B|, |P&F&B| and c_A are
counted with popcount and summed per (pose, camera) atomically. Integer results equal
``pfmocap.observe.appearance._kernels.appearance_edges_kernel`` exactly (tested on the CUDA
simulator).
"""

from __future__ import annotations

from numba import cuda, uint64

from pfmocap.observe._cuda_kernels import (
    MAX_WORDS,
    add_counts,
    pose_camera,
    span_words,
    thread_row,
    xor_error,
)


@cuda.jit
def count_match_kernel(ext, yr, size, bits, mbits, counts):
    """counts (P, C, 3) int64 += (|P&B|, |P&F&B|, c_A) of each row; ext (P, C, Q, 2, Hm), yr (P, C, Q, 2),
    bits (C, Hm, NW, 2) uint64 (``ObservationFrame.bits``), mbits (C, Q, Hm, NW) uint64."""
    p, c, r, W = thread_row(cuda.grid(1), ext, size)
    if p < 0:
        return
    NW = bits.shape[2]
    words = cuda.local.array(MAX_WORDS, uint64)
    awords = cuda.local.array(MAX_WORDS, uint64)
    for w in range(NW):
        words[w] = uint64(0)
        awords[w] = uint64(0)
    full = ~uint64(0)
    any_bits = False
    for q in range(ext.shape[2]):
        wa, wb, ma, mb = span_words(ext, yr, p, c, q, r, W)
        if wa < 0:
            continue
        if wa == wb:
            m = ma & mb
            words[wa] |= m
            awords[wa] |= m & mbits[c, q, r, wa]
        else:
            words[wa] |= ma
            awords[wa] |= ma & mbits[c, q, r, wa]
            words[wb] |= mb
            awords[wb] |= mb & mbits[c, q, r, wb]
            for w in range(wa + 1, wb):
                words[w] = full
                awords[w] |= mbits[c, q, r, w]
        any_bits = True
    if not any_bits:
        return
    pb = 0
    pfb = 0
    pa = 0
    for w in range(NW):
        m = words[w]
        pb += cuda.popc(m & bits[c, r, w, 0])
        pfb += cuda.popc(m & bits[c, r, w, 1])
        pa += cuda.popc(awords[w])
    add_counts(counts, p, c, pb, pfb)
    if pa:
        cuda.atomic.add(counts, (p, c, 2), pa)


@cuda.jit
def terms_kernel(counts, count_fb, out):
    """out (P, C, 2) int64 = [|P&B| + |F&B| - 2 |P&F&B|, c_A]."""
    p, c = pose_camera(cuda.grid(1), counts)
    if p < 0:
        return
    out[p, c, 0] = xor_error(counts, count_fb, p, c)
    out[p, c, 1] = counts[p, c, 2]
