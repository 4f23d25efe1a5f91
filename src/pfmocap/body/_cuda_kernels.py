"""CUDA kernels of the body model (private; numba-cuda; see ``pfmocap.tracking.gpu``).

Forward kinematics (one thread per pose) and posed vertices (one thread per (pose, vertex)),
the same operations in the same order as ``pfmocap.body._kernels``. The DOF cosines / sines
come from :func:`trig`, the host's libm through numba (the functions the CPU kernel calls),
so the transforms do not depend on the GPU's own cos / sin.
"""

from __future__ import annotations

import math

from numba import cuda, njit, prange


@njit(cache=True, parallel=True)
def trig(full, cs, sn):
    """cs, sn (P, 51) = cos, sin of full (P, 51) poses (the CPU FK's math.cos / math.sin)."""
    for p in prange(full.shape[0]):
        for k in range(full.shape[1]):
            cs[p, k] = math.cos(full[p, k])
            sn[p, k] = math.sin(full[p, k])


@cuda.jit
def fk_kernel(full, cs, sn, offsets, parents, bone_start, dof_order, dof_axis, dof_sign, dof_is_rot, scratch, out):
    """out (P, B, 4, 4) bone-to-world transforms, one thread per pose (see ``_kernels.fk_kernel``)."""
    p = cuda.grid(1)
    if p >= full.shape[0]:
        return
    B = offsets.shape[0]
    M = scratch[p]
    for b in range(B):
        for r in range(3):
            for c in range(3):
                M[r, c] = 1.0 if r == c else 0.0
        t0 = offsets[b, 0]
        t1 = offsets[b, 1]
        t2 = offsets[b, 2]
        for kk in range(bone_start[b], bone_start[b + 1]):
            k = dof_order[kk]
            a = dof_axis[k]
            v = full[p, k]
            if not dof_is_rot[k]:
                if a == 0:
                    t0 += dof_sign[k] * v
                elif a == 1:
                    t1 += dof_sign[k] * v
                else:
                    t2 += dof_sign[k] * v
                continue
            c_ = cs[p, k]
            s_ = dof_sign[k] * sn[p, k]
            i = (a + 1) % 3
            j = (a + 2) % 3
            for r in range(3):
                mi = M[r, i]
                mj = M[r, j]
                M[r, i] = c_ * mi + s_ * mj
                M[r, j] = c_ * mj - s_ * mi
        par = parents[b]
        if par < 0:
            for r in range(3):
                for c in range(3):
                    out[p, b, r, c] = M[r, c]
            out[p, b, 0, 3] = t0
            out[p, b, 1, 3] = t1
            out[p, b, 2, 3] = t2
        else:
            for r in range(3):
                for c in range(3):
                    out[p, b, r, c] = (out[p, par, r, 0] * M[0, c] + out[p, par, r, 1] * M[1, c]
                                       + out[p, par, r, 2] * M[2, c])
                out[p, b, r, 3] = (out[p, par, r, 0] * t0 + out[p, par, r, 1] * t1
                                   + out[p, par, r, 2] * t2 + out[p, par, r, 3])
        out[p, b, 3, 0] = 0.0
        out[p, b, 3, 1] = 0.0
        out[p, b, 3, 2] = 0.0
        out[p, b, 3, 3] = 1.0


@cuda.jit
def posed_kernel(transforms, vertices, vertex_bone, out):
    """out (P, V, 3) world vertices, one thread per (pose, vertex) (see ``_kernels.posed_kernel``)."""
    i = cuda.grid(1)
    P = transforms.shape[0]
    V = vertices.shape[0]
    if i >= P * V:
        return
    p = i // V
    v = i - p * V
    b = vertex_bone[v]
    x = vertices[v, 0]
    y = vertices[v, 1]
    z = vertices[v, 2]
    for r in range(3):
        out[p, v, r] = (transforms[p, b, r, 0] * x + transforms[p, b, r, 1] * y
                        + transforms[p, b, r, 2] * z + transforms[p, b, r, 3])
