"""numba kernels of the body model (private; use :mod:`pfmocap.body.kinematics`)."""

from __future__ import annotations

import math

from numba import njit, prange


@njit(cache=True, inline="always")
def _fk_one(p, full, offsets, parents, bone_start, dof_order, dof_axis, dof_sign, dof_is_rot, scratch, out,
            need=None):
    """Transforms of particle ``p`` (see :func:`fk_kernel`); with ``need`` (B,) bool only those
    bones (closed under parents: a needed bone's parent is needed), the same operations per bone."""
    B = offsets.shape[0]
    M = scratch[p]
    for b in range(B):
        if need is not None and not need[b]:
            continue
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


@njit(cache=True, parallel=True)
def fk_partial_kernel(full, offsets, parents, bone_start, dof_order, dof_axis, dof_sign, dof_is_rot, scratch,
                      whole, need, out):
    """:func:`fk_kernel` for the particles with whole[p]; the others only the bones with need[b]
    (closed under parents; the same operations per bone, so the same bits); their other bones'
    rows of out are not written. whole (P,) bool; need (B,) bool."""
    for p in prange(full.shape[0]):
        if whole[p]:
            _fk_one(p, full, offsets, parents, bone_start, dof_order, dof_axis, dof_sign, dof_is_rot, scratch, out)
        else:
            _fk_one(p, full, offsets, parents, bone_start, dof_order, dof_axis, dof_sign, dof_is_rot, scratch, out,
                    need)


@njit(cache=True)
def fk_partial_kernel_serial(full, offsets, parents, bone_start, dof_order, dof_axis, dof_sign, dof_is_rot, scratch,
                             whole, need, out):
    """Serial :func:`fk_partial_kernel` (small batches)."""
    for p in range(full.shape[0]):
        if whole[p]:
            _fk_one(p, full, offsets, parents, bone_start, dof_order, dof_axis, dof_sign, dof_is_rot, scratch, out)
        else:
            _fk_one(p, full, offsets, parents, bone_start, dof_order, dof_axis, dof_sign, dof_is_rot, scratch, out,
                    need)


@njit(cache=True, inline="always")
def _posed_one(p, transforms, vertices, vertex_bone, out, vmask=None):
    """World vertices of particle ``p`` (see :func:`posed_kernel`): per run of vertices of one
    bone, its transform is read once and the run's loop has no gathers (the same operations
    per vertex as a per-vertex lookup, so the same bits)."""
    V = vertices.shape[0]
    v0 = 0
    while v0 < V:
        b = vertex_bone[v0]
        v1 = v0 + 1
        while v1 < V and vertex_bone[v1] == b:
            v1 += 1
        if vmask is not None and not vmask[v0]:  # a run outside the requested parts: left as it is
            v0 = v1
            continue
        r00 = transforms[p, b, 0, 0]
        r01 = transforms[p, b, 0, 1]
        r02 = transforms[p, b, 0, 2]
        t0 = transforms[p, b, 0, 3]
        r10 = transforms[p, b, 1, 0]
        r11 = transforms[p, b, 1, 1]
        r12 = transforms[p, b, 1, 2]
        t1 = transforms[p, b, 1, 3]
        r20 = transforms[p, b, 2, 0]
        r21 = transforms[p, b, 2, 1]
        r22 = transforms[p, b, 2, 2]
        t2 = transforms[p, b, 2, 3]
        for v in range(v0, v1):
            x = vertices[v, 0]
            y = vertices[v, 1]
            z = vertices[v, 2]
            out[p, v, 0] = r00 * x + r01 * y + r02 * z + t0
            out[p, v, 1] = r10 * x + r11 * y + r12 * z + t1
            out[p, v, 2] = r20 * x + r21 * y + r22 * z + t2
        v0 = v1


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


@njit(cache=True, parallel=True)
def posed_partial_kernel(transforms, vertices, vertex_bone, full, vmask, out):
    """:func:`posed_kernel` for the poses with full[p]; the others only the vertex runs with
    vmask[v] (the same operations per vertex, so the same bits); their other rows of out are
    not written. full (P,) bool; vmask (V,) bool, constant over each run of one bone's vertices.
    """
    for p in prange(transforms.shape[0]):
        if full[p]:
            _posed_one(p, transforms, vertices, vertex_bone, out)
        else:
            _posed_one(p, transforms, vertices, vertex_bone, out, vmask)
