"""numba kernels of the body model (private; use :mod:`pfmocap.body.kinematics`)."""

from __future__ import annotations

import math

from numba import njit, prange


@njit(cache=True, inline="always")
def _fk_one(p, full, offsets, parents, bone_start, dof_order, dof_axis, dof_sign, dof_is_rot, scratch, out):
    """Transforms of particle ``p`` (see :func:`fk_kernel`)."""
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
            cs = math.cos(v)
            sn = dof_sign[k] * math.sin(v)
            i = (a + 1) % 3
            j = (a + 2) % 3
            for r in range(3):
                mi = M[r, i]
                mj = M[r, j]
                M[r, i] = cs * mi + sn * mj
                M[r, j] = cs * mj - sn * mi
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


@njit(cache=True, parallel=True)
def fk_kernel(full, offsets, parents, bone_start, dof_order, dof_axis, dof_sign, dof_is_rot, scratch, out):
    """Bone-to-world transforms for every particle, parallel over particles.

    full (P, 51) poses; offsets (B, 3); parents (B,); bone_start (B + 1,) ranges into
    dof_order (51,) of each bone's DOFs in order; dof_axis (51,) 0/1/2; dof_sign (51,) +-1;
    dof_is_rot (51,) bool; scratch (P, 3, 3) work space; out (P, B, 4, 4) result.
    """
    for p in prange(full.shape[0]):
        _fk_one(p, full, offsets, parents, bone_start, dof_order, dof_axis, dof_sign, dof_is_rot, scratch, out)


@njit(cache=True)
def fk_kernel_serial(full, offsets, parents, bone_start, dof_order, dof_axis, dof_sign, dof_is_rot, scratch, out):
    """Serial :func:`fk_kernel` (small batches: no thread start-up cost)."""
    for p in range(full.shape[0]):
        _fk_one(p, full, offsets, parents, bone_start, dof_order, dof_axis, dof_sign, dof_is_rot, scratch, out)


@njit(cache=True, inline="always")
def _posed_one(p, transforms, vertices, vertex_bone, out):
    """World vertices of particle ``p`` (see :func:`posed_kernel`)."""
    for v in range(vertices.shape[0]):
        b = vertex_bone[v]
        x = vertices[v, 0]
        y = vertices[v, 1]
        z = vertices[v, 2]
        for r in range(3):
            out[p, v, r] = (transforms[p, b, r, 0] * x + transforms[p, b, r, 1] * y
                            + transforms[p, b, r, 2] * z + transforms[p, b, r, 3])


@njit(cache=True, parallel=True)
def posed_kernel(transforms, vertices, vertex_bone, out):
    """World vertices: out[p, v] = R[p, bone(v)] @ vertices[v] + t[p, bone(v)].

    transforms (P, B, 4, 4); vertices (V, 3) bone-local; vertex_bone (V,); out (P, V, 3).
    """
    for p in prange(transforms.shape[0]):
        _posed_one(p, transforms, vertices, vertex_bone, out)


@njit(cache=True)
def posed_kernel_serial(transforms, vertices, vertex_bone, out):
    """Serial :func:`posed_kernel` (small batches)."""
    for p in range(transforms.shape[0]):
        _posed_one(p, transforms, vertices, vertex_bone, out)
