"""The articulated body model: skeleton + DOFs, sizes, kinematics, convex surface, fitting, BVH.

Model frame: z up, x forward, y left; metres and radians (see :mod:`pfmocap.body.skeleton`).
"""

from pfmocap.body.asf import read_asf_amc
from pfmocap.body.bvh import BvhMotion, motion_to_bvh, read_bvh, write_bvh
from pfmocap.body.fit import FitResult, estimate_height, fit_to_joints
from pfmocap.body.kinematics import (
    JOINT_NAMES,
    forward_kinematics,
    forward_kinematics_reference,
    joint_positions,
)
from pfmocap.body.shape import SIZE_COEFF_BOUNDS, BodySize, n_size_coeffs, size_from_coefficients
from pfmocap.body.skeleton import Hierarchy, Skeleton, make_skeleton
from pfmocap.body.surface import BodyMesh, build_mesh, posed_vertices

__all__ = [
    "JOINT_NAMES",
    "SIZE_COEFF_BOUNDS",
    "BodyMesh",
    "BodySize",
    "BvhMotion",
    "FitResult",
    "Hierarchy",
    "Skeleton",
    "build_mesh",
    "estimate_height",
    "fit_to_joints",
    "forward_kinematics",
    "forward_kinematics_reference",
    "joint_positions",
    "make_skeleton",
    "motion_to_bvh",
    "n_size_coeffs",
    "posed_vertices",
    "read_asf_amc",
    "read_bvh",
    "size_from_coefficients",
    "write_bvh",
]
