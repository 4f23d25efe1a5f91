"""C3D files (Vicon, Qualisys, Visual3D, OpenSim, Pose2Sim): marker trajectories, read and written
with ezc3d.

A C3D file's 3D points are held in the same record as a TRC file's markers,
:class:`pfmocap.io.trc.TrcData`, so that one set of conversions serves both: positions (F, M, 3)
in the file's ``POINT:UNITS`` (C3D's usual ``mm``), ``frames`` 1-based like TRC's ``Frame#``
(the C3D header's first frame), ``rate`` = ``POINT:RATE``. A point whose residual is negative
(C3D's "not seen") reads as NaN, and NaN is written with residual -1.

Axes: marker systems write C3D in their lab frame, usually z-up; pfmocap writes its world frame
as it is (``joints.csv``'s axes, the cameras' calibration frame), so a tracked ``joints.c3d``
lies in the same frame as a marker system's C3D of a rig calibrated in one lab frame.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from pfmocap.errors import SessionError
from pfmocap.io.joints import JOINT_NAMES, JointTable
from pfmocap.io.trc import TrcData, joint_marker_map, trc_to_joints

log = logging.getLogger(__name__)

__all__ = ["joints_to_c3d", "read_c3d", "read_c3d_joints", "write_c3d"]

#: The world axes of each C3D axis: pfmocap writes its world frame unchanged.
C3D_AXES = ("x", "y", "z")


def _value(params: dict, group: str, name: str):
    try:
        return params[group][name]["value"]
    except KeyError:
        return None


def read_c3d(path: str | Path) -> TrcData:
    """The 3D points of a C3D file as :class:`~pfmocap.io.trc.TrcData` (file units and axes).

    Raises :class:`~pfmocap.errors.SessionError` naming the file when it is missing, not a C3D
    file, or holds no 3D points.
    """
    import ezc3d

    p = Path(path)
    if not p.is_file():
        raise SessionError("no such C3D file", p)
    try:
        c = ezc3d.c3d(str(p))
    except (OSError, RuntimeError, ValueError) as exc:
        raise SessionError(f"not a readable C3D file ({exc})", p) from None
    params = c["parameters"]
    labels = _value(params, "POINT", "LABELS")
    points = np.asarray(c["data"]["points"], dtype=np.float64)  # (4, M, F)
    if labels is None or points.ndim != 3 or points.shape[1] == 0:
        raise SessionError("the C3D file holds no 3D points", p)
    labels = [str(n).strip() for n in labels][: points.shape[1]]
    if len(labels) < points.shape[1]:  # more points than labels: C3D's own default names
        labels += [f"uname*{i + 1}" for i in range(len(labels), points.shape[1])]
    pos = np.transpose(points[:3], (2, 1, 0)).copy()  # (F, M, 3)
    residuals = c["data"]["meta_points"]["residuals"]
    if np.size(residuals):
        pos[np.transpose(np.asarray(residuals)[0]) < 0] = np.nan
    units = _value(params, "POINT", "UNITS")
    units = str(units[0]).strip().lower() if units is not None and len(units) else ""
    if units not in ("m", "mm", "cm"):
        log.warning("%s: POINT:UNITS is %r, not m / mm / cm: read as mm (C3D's usual unit)", p, units)
        units = "mm"
    rate = float(c["header"]["points"]["frame_rate"])
    if not rate > 0:
        raise SessionError(f"POINT:RATE is {rate!r}: a C3D file of 3D points needs a frame rate > 0", p)
    n = pos.shape[0]
    first = int(c["header"]["points"]["first_frame"]) + 1  # ezc3d's header is 0-based
    frames = np.arange(first, first + n, dtype=np.int64)
    return TrcData(tuple(labels), frames, (frames - 1) / rate, pos, rate=rate, units=units)


def write_c3d(path: str | Path, data: TrcData) -> Path:
    """Write ``data``'s markers as a C3D file of 3D points (float, NaN -> residual -1).

    C3D stores a first frame and a count: ``data.frames[0]`` becomes the header's first frame
    (1-based, like TRC's ``Frame#``) and frames missing between the first and the last one
    (gaps) are written as points not seen.
    """
    import ezc3d

    p = Path(path)
    positions = data.positions
    if len(data.frames) and np.any(np.diff(data.frames) != 1):
        if np.any(np.diff(data.frames) <= 0):
            raise ValueError(f"{p}: frames must increase, got {data.frames.tolist()[:8]}...")
        full = np.full((int(data.frames[-1] - data.frames[0]) + 1,) + positions.shape[1:], np.nan)
        full[data.frames - data.frames[0]] = positions
        positions = full
    n, m = positions.shape[:2]
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [float(data.rate)]
    c["parameters"]["POINT"]["LABELS"]["value"] = tuple(data.marker_names)
    c["parameters"]["POINT"]["UNITS"]["value"] = [data.units]
    pts = np.ones((4, m, n))
    pts[:3] = np.transpose(positions, (2, 1, 0))
    missing = np.isnan(positions).any(axis=2)  # (F, M)
    pts[:3, missing.T] = np.nan
    c["data"]["points"] = pts
    c["data"]["meta_points"] = {"residuals": np.where(missing.T, -1.0, 0.0)[None],
                                "camera_masks": np.zeros((7, m, n), dtype=bool)}
    if n:
        c["header"]["points"]["first_frame"] = int(data.frames[0]) - 1
        c["header"]["points"]["last_frame"] = int(data.frames[0]) - 1 + n - 1
    p.parent.mkdir(parents=True, exist_ok=True)
    c.write(str(p))
    return p


def joints_to_c3d(table: JointTable, fps: float, units: str = "mm", frame_offset: int = 1,
                  marker_names=JOINT_NAMES) -> TrcData:
    """A joint table (world, metres) as C3D points: world axes unchanged, ``units`` (mm)."""
    from pfmocap.io.trc import joints_to_trc

    return joints_to_trc(table, fps, axes=C3D_AXES, units=units, frame_offset=frame_offset,
                         marker_names=marker_names)


def read_c3d_joints(path: str | Path, axes=C3D_AXES, frame_offset: int = 1) -> JointTable:
    """The 15 joints of a C3D file: points named like pfmocap's joints (its own ``joints.c3d``) or
    Pose2Sim's keypoints (``RHip``, ``Neck``, ...: :data:`~pfmocap.io.trc.POSE2SIM_JOINT_MAP`).

    ``axes`` are the world axes of the file's axes (see :func:`pfmocap.io.trc.axis_matrix`);
    the default reads the file's frame as the world frame.
    """
    data = read_c3d(path)
    return trc_to_joints(data, axes=axes, frame_offset=frame_offset,
                         marker_map=joint_marker_map(data.marker_names, path, "C3D points"))
