"""Exports of tracked motion: per-DOF pose tables (pose.csv), BVH and TRC.

The joint table (joints.csv) itself is written by :mod:`pfmocap.io.joints`.
"""

from pfmocap.export.pose_csv import PoseTable, read_pose_csv, write_pose_csv

__all__ = ["PoseTable", "read_pose_csv", "write_pose_csv"]
