"""``pose.csv`` (re-exported): the format lives in :mod:`pfmocap.io.pose_csv`, one place per file format."""

from pfmocap.io.pose_csv import PoseTable, read_pose_csv, write_pose_csv

__all__ = ["PoseTable", "read_pose_csv", "write_pose_csv"]
