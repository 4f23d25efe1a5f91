"""Session I/O: session folders, joint tables (CSV) and TRC marker files.

``load_session(path)`` validates a whole session folder (``docs/session-format.md``) and
returns a :class:`Session` that reads frames lazily; ``read_joints_csv`` / ``write_joints_csv``
handle the 15-joint tables, ``read_pose_csv`` / ``write_pose_csv`` the tracker's pose.csv; ``read_trc`` / ``write_trc`` the OpenSim / Pose2Sim marker files.
"""

from pfmocap.io.joints import (
    CSV_COLUMNS,
    JOINT_NAMES,
    N_JOINTS,
    JointTable,
    read_joints_csv,
    write_joints_csv,
)
from pfmocap.io.pose_csv import PoseTable, read_pose_csv, write_pose_csv
from pfmocap.io.session import (
    UP_AXES,
    OccluderRegion,
    Session,
    frame_name,
    load_session,
    write_background_png,
    write_frame_png,
    write_gt_mask_png,
    write_occluders_toml,
    write_session_toml,
    write_subject_toml,
)
from pfmocap.io.trc import (
    POSE2SIM_JOINT_MAP,
    TrcData,
    axis_matrix,
    joints_to_trc,
    read_trc,
    trc_to_joints,
    write_trc,
)

__all__ = [
    "CSV_COLUMNS",
    "JOINT_NAMES",
    "N_JOINTS",
    "POSE2SIM_JOINT_MAP",
    "UP_AXES",
    "JointTable",
    "OccluderRegion",
    "PoseTable",
    "Session",
    "TrcData",
    "axis_matrix",
    "frame_name",
    "joints_to_trc",
    "load_session",
    "read_joints_csv",
    "read_pose_csv",
    "read_trc",
    "trc_to_joints",
    "write_background_png",
    "write_frame_png",
    "write_gt_mask_png",
    "write_joints_csv",
    "write_occluders_toml",
    "write_pose_csv",
    "write_session_toml",
    "write_subject_toml",
    "write_trc",
]
