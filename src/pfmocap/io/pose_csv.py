"""``pose.csv``: every degree of freedom of the body model per frame, in named columns.

One row per frame: ``frame,<dof_0>,<dof_1>,...`` with radians for rotations and metres for
translations (the DOF names of :class:`pfmocap.body.skeleton.Skeleton`). Rows are appended
and flushed one frame at a time so that an interrupted run keeps every frame written so far.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pfmocap.errors import SessionError, check_array


@dataclass(frozen=True)
class PoseTable:
    """Poses read from a pose.csv.

    Attributes
    ----------
    frames : (F,) int64
    dof_names : tuple of D str
    poses : (F, D) float64
    """

    frames: np.ndarray
    dof_names: tuple[str, ...]
    poses: np.ndarray


def write_pose_csv(path, frames, poses, dof_names, append: bool = False) -> None:
    """Write (or append) pose rows.

    Parameters
    ----------
    frames : (F,) int
    poses : (F, D) float
    dof_names : sequence of D str
    append : bool
        Append to an existing file (its header must match) instead of overwriting.
    """
    path = Path(path)
    frames = check_array("frames", frames, (None,), "iu")
    poses = check_array("poses", poses, (frames.shape[0], len(dof_names)), "f")
    header = ["frame", *dof_names]
    new = not (append and path.exists() and path.stat().st_size > 0)
    if not new:
        with open(path, newline="") as fh:
            existing = next(csv.reader(fh), [])
        if existing != header:
            raise SessionError("pose.csv header does not match the body model's DOFs", path)
    with open(path, "w" if new else "a", newline="") as fh:
        w = csv.writer(fh)
        if new:
            w.writerow(header)
        for f, row in zip(frames, poses):
            w.writerow([int(f), *(f"{v:.7f}" for v in row)])
        fh.flush()


def read_pose_csv(path) -> PoseTable:
    """Read a pose.csv written by :func:`write_pose_csv`."""
    path = Path(path)
    if not path.exists():
        raise SessionError("file not found", path)
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows or rows[0][:1] != ["frame"]:
        raise SessionError("not a pose.csv (first column must be 'frame')", path)
    names = tuple(rows[0][1:])
    frames, poses = [], []
    for lineno, r in enumerate(rows[1:], start=2):
        if len(r) != len(names) + 1:
            raise SessionError(f"line {lineno}: expected {len(names) + 1} values, got {len(r)}", path)
        try:
            frames.append(int(r[0]))
            poses.append([float(v) for v in r[1:]])
        except ValueError as exc:
            raise SessionError(f"line {lineno}: {exc}", path) from exc
    return PoseTable(np.asarray(frames, dtype=np.int64), names,
                     np.asarray(poses, dtype=np.float64).reshape(len(frames), len(names)))
