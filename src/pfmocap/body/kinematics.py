"""Forward kinematics over the parents array, batched over particles (smplx ``lbs`` style).

Only the bones are looped over (21 of them); every operation inside is over the whole
``(P, ...)`` batch. A bone's world transform is ``T_world[parent] @ [R_local | offset]``,
the root's is ``[R_root | translation]`` (see :mod:`pfmocap.body.skeleton` for the DOF axes).
"""

from __future__ import annotations

import numpy as np

from pfmocap.body.shape import BodySize
from pfmocap.body.skeleton import N_FULL_DOF, Skeleton
from pfmocap.errors import ShapeError, check_array
from pfmocap.io.joints import JOINT_NAMES  # the 15 evaluation joints (re-exported)

__all__ = [
    "JOINT_BONES",
    "JOINT_NAMES",
    "forward_kinematics",
    "forward_kinematics_numpy",
    "forward_kinematics_reference",
    "joint_positions",
    "neck_top",
]

#: Bone whose origin is each joint (pelvis: midpoint of the thighs; head: head top point).
JOINT_BONES: tuple[str, ...] = (
    "pelvis", "neck", "head",
    "l_upper_arm", "l_forearm", "l_hand",
    "r_upper_arm", "r_forearm", "r_hand",
    "l_thigh", "l_shank", "l_foot",
    "r_thigh", "r_shank", "r_foot",
)


def _bone_plan(skeleton: Skeleton):
    """Per bone: list of (full dof index, is_rot, axis index, sign)."""
    plan: list[list[tuple[int, bool, int, float]]] = [[] for _ in skeleton.bone_names]
    for k in range(N_FULL_DOF):
        ax = skeleton.dof_axis[k]
        a = int(np.argmax(np.abs(ax)))
        plan[int(skeleton.full_dof_bone[k])].append((k, bool(skeleton.dof_is_rot[k]), a, float(ax[a])))
    return plan


def _kernel_tables(skeleton: Skeleton) -> tuple:
    """The kernel's DOF tables: parents, per-bone ranges into the DOF order, axes, signs, is_rot."""
    bone = np.asarray(skeleton.full_dof_bone)
    order = np.argsort(bone, kind="stable").astype(np.int64)
    start = np.searchsorted(bone[order], np.arange(skeleton.n_bones + 1)).astype(np.int64)
    ax = np.argmax(np.abs(skeleton.dof_axis), axis=1).astype(np.int64)
    sign = skeleton.dof_axis[np.arange(N_FULL_DOF), ax].astype(np.float64)
    return (np.ascontiguousarray(skeleton.parents, dtype=np.int64), start, order, ax, sign,
            np.ascontiguousarray(skeleton.dof_is_rot, dtype=np.bool_))


_CACHE: dict[tuple, object] = {}


def _per_variant(build, skeleton: Skeleton):
    """``build(skeleton)``, computed once per skeleton variant."""
    key = (build.__name__, skeleton.variant)
    out = _CACHE.get(key)
    if out is None:
        out = _CACHE[key] = build(skeleton)
    return out


def _full_poses(skeleton: Skeleton, poses) -> np.ndarray:
    """Checked ``poses (P, D)`` of ``skeleton`` expanded to all 51 DOFs, float64 ``(P, 51)``."""
    q = check_array("poses", poses, (None, skeleton.n_dofs), "fiu")
    return skeleton.expand(q.astype(np.float64))


_PARALLEL_MIN = 256  # smaller batches run serially (thread start-up costs more than it saves)


def forward_kinematics(skeleton: Skeleton, size: BodySize, poses: np.ndarray, partial=None) -> np.ndarray:
    """World transforms of every bone for a batch of poses (numba kernel, parallel over P).

    Parameters
    ----------
    skeleton : Skeleton
    size : BodySize
    poses : (P, D) float
        Active-DOF poses of ``skeleton`` (``D = skeleton.n_dofs``).
    partial : (whole (P,) bool, bones (k,) int), optional
        Every bone of the poses with ``whole``; of the others only ``bones`` and their ancestors
        (their other bones' rows of the result are NOT written: uninitialized); the written rows
        equal the full computation bit for bit. For the incremental likelihood, which poses only
        the moving parts of the poses that are not their group's representative
        (:func:`pfmocap.body.surface.posed_vertices` ``partial=``).

    Returns
    -------
    (P, B, 4, 4) float64
        Bone-to-world homogeneous transforms (bone origin = its proximal joint centre).
    """
    from pfmocap.body._kernels import (
        fk_kernel,
        fk_kernel_serial,
        fk_partial_kernel,
        fk_partial_kernel_serial,
    )

    full = np.ascontiguousarray(_full_poses(skeleton, poses))
    P, B = full.shape[0], skeleton.n_bones
    parents, start, order, ax, sign, is_rot = _per_variant(_kernel_tables, skeleton)
    off = np.ascontiguousarray(check_array("size.offsets", size.offsets, (B, 3), "f"), dtype=np.float64)
    out = np.empty((P, B, 4, 4))
    scratch = np.empty((P, 3, 3))
    if partial is not None:
        whole = np.ascontiguousarray(check_array("partial[0] (whole)", partial[0], (P,), "b"))
        need = bones_with_ancestors(skeleton, partial[1])
        kern = fk_partial_kernel if P >= _PARALLEL_MIN else fk_partial_kernel_serial
        kern(full, off, parents, start, order, ax, sign, is_rot, scratch, whole, need, out)
        return out
    kern = fk_kernel if P >= _PARALLEL_MIN else fk_kernel_serial
    kern(full, off, parents, start, order, ax, sign, is_rot, scratch, out)
    return out


def bones_with_ancestors(skeleton: Skeleton, bones) -> np.ndarray:
    """(B,) bool: the bones ``bones (k,)`` (int indices) and every ancestor of them."""
    b = np.asarray(bones)
    b = check_array("bones", b if b.size else b.astype(np.int64), (None,), "iu").astype(np.int64)
    B = skeleton.n_bones
    if b.size and (b.min() < 0 or b.max() >= B):
        raise ShapeError(f"bones: bone indices must lie in [0, {B})")
    need = np.zeros(B, bool)
    parents = np.asarray(skeleton.parents)
    for x in b.tolist():
        while x >= 0 and not need[x]:
            need[x] = True
            x = int(parents[x])
    return need


def forward_kinematics_numpy(skeleton: Skeleton, size: BodySize, poses: np.ndarray) -> np.ndarray:
    """Vectorized numpy version of :func:`forward_kinematics` (loops over bones only).

    Parameters
    ----------
    poses : (P, D) float

    Returns
    -------
    (P, B, 4, 4) float64
    """
    full = _full_poses(skeleton, poses)  # (P, 51)
    P = full.shape[0]
    B = skeleton.n_bones
    plan = _per_variant(_bone_plan, skeleton)
    cos = np.cos(full)  # (P, 51)
    sin = np.sin(full)
    off = size.offsets  # (B, 3)
    out = np.zeros((P, B, 4, 4))
    out[:, :, 3, 3] = 1.0
    parents = skeleton.parents
    for b in range(B):
        rl = np.empty((P, 3, 3))  # local rotation, built column-wise
        rl[:] = np.eye(3)
        t = np.broadcast_to(off[b], (P, 3)).copy()
        for k, is_rot, a, sg in plan[b]:
            if not is_rot:
                t[:, a] += sg * full[:, k]
                continue
            i, j = (a + 1) % 3, (a + 2) % 3
            c = cos[:, k, None]  # (P, 1)
            s = sg * sin[:, k, None]
            ci = rl[:, :, i].copy()
            cj = rl[:, :, j]
            rl[:, :, i] = c * ci + s * cj
            rl[:, :, j] = c * cj - s * ci
        p = parents[b]
        if p < 0:
            out[:, b, :3, :3] = rl
            out[:, b, :3, 3] = t
        else:
            rp = out[:, p, :3, :3]  # (P, 3, 3)
            out[:, b, :3, :3] = rp @ rl
            out[:, b, :3, 3] = np.einsum("pij,pj->pi", rp, t) + out[:, p, :3, 3]
    return out


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues rotation matrix (3, 3) about a unit axis."""
    x, y, z = axis
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


def forward_kinematics_reference(skeleton: Skeleton, size: BodySize, poses: np.ndarray) -> np.ndarray:
    """Plain per-particle, per-DOF reference of :func:`forward_kinematics` (slow; for tests).

    Parameters
    ----------
    poses : (P, D) float

    Returns
    -------
    (P, B, 4, 4) float64
    """
    full = _full_poses(skeleton, poses)
    P, B = full.shape[0], skeleton.n_bones
    out = np.zeros((P, B, 4, 4))
    for n in range(P):
        for b in range(B):
            local = np.eye(4)
            local[:3, 3] = size.offsets[b]
            for k in range(N_FULL_DOF):
                if skeleton.full_dof_bone[k] != b:
                    continue
                m = np.eye(4)
                if skeleton.dof_is_rot[k]:
                    m[:3, :3] = _axis_angle(skeleton.dof_axis[k], full[n, k])
                else:
                    m[:3, 3] = skeleton.dof_axis[k] * full[n, k]
                # translations (root only) come first in DOF order, so T(offset) T(t) R1 R2 ...
                local = local @ m
            p = skeleton.parents[b]
            out[n, b] = local if p < 0 else out[n, p] @ local
    return out


def joint_positions(skeleton: Skeleton, size: BodySize, transforms: np.ndarray) -> np.ndarray:
    """The 15 evaluation joints from bone transforms.

    pelvis = midpoint of the two hip joint centres, thorax = base of the neck (neck bone
    origin, between the shoulders), head = TOP of the head (the top of the head surface:
    ``head_top`` up and ``head_front`` forward of the head bone's origin), every other joint =
    its joint centre (origin of the distal bone).

    Parameters
    ----------
    transforms : (P, B, 4, 4) float
        From :func:`forward_kinematics`.

    Returns
    -------
    (P, 15, 3) float64, order :data:`JOINT_NAMES`.
    """
    T = check_array("transforms", transforms, (None, skeleton.n_bones, 4, 4), "f")
    idx = _joint_bone_index(skeleton)
    out = T[:, idx, :3, 3].transpose(1, 0, 2).copy()  # advanced indices first: (15, P, 3) -> (P, 15, 3)
    lt, rt = skeleton.bone_index("l_thigh"), skeleton.bone_index("r_thigh")
    out[:, 0] = 0.5 * (T[:, lt, :3, 3] + T[:, rt, :3, 3])
    h = skeleton.bone_index("head")
    out[:, 2] = T[:, h, :3, 3] + size.head_top * T[:, h, :3, 2] + size.head_front * T[:, h, :3, 0]
    return out


def neck_top(skeleton: Skeleton, transforms: np.ndarray) -> np.ndarray:
    """The top of the neck: the head bone's origin (the head-neck joint, the upper end of the
    cervical spine, nominally 0.065 H above the neck base). It is the point 2D keypoint sets
    call the *upper neck* (MPII, OpenPose BODY_25B's ``UpperNeck``, Pose2Sim's ``Neck`` of
    BODY_25B), which the 15 joints do not hold (their ``thorax`` is the neck BASE).

    Parameters
    ----------
    transforms : (P, B, 4, 4) float
        From :func:`forward_kinematics`.

    Returns
    -------
    (P, 3) float64
    """
    T = check_array("transforms", transforms, (None, skeleton.n_bones, 4, 4), "f")
    return T[:, skeleton.bone_index("head"), :3, 3].astype(np.float64)


def _joint_bone_index(skeleton: Skeleton) -> np.ndarray:
    return np.array([skeleton.bone_index(b) for b in JOINT_BONES], dtype=np.int64)
