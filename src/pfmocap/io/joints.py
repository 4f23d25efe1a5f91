"""Joint tables: ``init_joints.csv``, ``groundtruth/joints.csv`` and the tracker's ``joints.csv``.

One row per frame, a header line ``frame,pelvis_x,pelvis_y,pelvis_z,...,r_ankle_z``, positions
in metres in the world frame. An unknown joint is three empty cells (never 0), read back as NaN.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pfmocap._arrays import readonly
from pfmocap.errors import SessionError, check_array
from pfmocap.io._text import read_text

log = logging.getLogger(__name__)

#: The 15 HumanEva evaluation joints, in session-format column order.
JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "thorax", "head",
    "l_shoulder", "l_elbow", "l_wrist",
    "r_shoulder", "r_elbow", "r_wrist",
    "l_hip", "l_knee", "l_ankle",
    "r_hip", "r_knee", "r_ankle",
)
N_JOINTS = len(JOINT_NAMES)

#: The exact header columns of a joint table.
CSV_COLUMNS: tuple[str, ...] = ("frame",) + tuple(
    f"{j}_{a}" for j in JOINT_NAMES for a in ("x", "y", "z")
)
_HEADER = ",".join(CSV_COLUMNS)


@dataclass(frozen=True)
class JointTable:
    """3D joints of several frames.

    Attributes
    ----------
    frames : (F,) int64
        Absolute frame indices, strictly increasing.
    positions : (F, 15, 3) float64
        World positions in metres in ``JOINT_NAMES`` order; NaN = unknown.
    """

    frames: np.ndarray
    positions: np.ndarray

    def __post_init__(self):
        f = check_array("frames", self.frames, (None,), "iu").astype(np.int64)
        p = check_array("positions", self.positions, (f.shape[0], N_JOINTS, 3), "fiu")
        p = np.array(p, dtype=np.float64)
        if f.size > 1 and np.any(np.diff(f) <= 0):
            raise ValueError("JointTable frames must be strictly increasing")
        object.__setattr__(self, "frames", readonly(f, copy=False))
        object.__setattr__(self, "positions", readonly(p, copy=False))

    def __len__(self) -> int:
        return int(self.frames.shape[0])

    def get(self, frame: int) -> np.ndarray | None:
        """The (15, 3) joints of absolute ``frame``, or None when the table has no such row."""
        i = int(np.searchsorted(self.frames, frame))
        if i < len(self.frames) and self.frames[i] == frame:
            return self.positions[i]
        return None


def _parse_row(cells: list[str], path: Path, lineno: int) -> tuple[int, np.ndarray]:
    if len(cells) != len(CSV_COLUMNS):
        raise SessionError(
            f"line {lineno}: expected {len(CSV_COLUMNS)} comma-separated cells, got {len(cells)}", path
        )
    try:
        frame = int(cells[0])
    except ValueError:
        raise SessionError(f"line {lineno}: frame {cells[0]!r} is not an integer", path) from None
    vals = np.full(N_JOINTS * 3, np.nan)
    for k, cell in enumerate(cells[1:]):
        s = cell.strip()
        if s:
            try:
                v = float(s)
            except ValueError:
                raise SessionError(
                    f"line {lineno}: column {CSV_COLUMNS[k + 1]}: {s!r} is not a number", path
                ) from None
            if math.isinf(v):
                raise SessionError(f"line {lineno}: column {CSV_COLUMNS[k + 1]}: infinite value", path)
            vals[k] = v
    pos = vals.reshape(N_JOINTS, 3)
    known = ~np.isnan(pos)
    partial = np.flatnonzero(known.any(axis=1) & ~known.all(axis=1))
    if partial.size:
        names = ", ".join(JOINT_NAMES[j] for j in partial)
        raise SessionError(
            f"line {lineno}: joint(s) {names} have only some of x, y, z "
            "(an unknown joint must leave all three cells empty)", path
        )
    return frame, pos


def read_joints_csv(path: str | Path) -> JointTable:
    """Read a joint table, validating the header exactly; empty cells become NaN.

    Raises :class:`SessionError` naming the file (and line number) on a missing file, a wrong
    header, a malformed row, a joint with only some coordinates, or non-increasing frames.
    """
    p = Path(path)
    text = read_text(p)
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise SessionError("empty file (expected a header line starting with 'frame,pelvis_x')", p)
    header = [c.strip() for c in lines[0].lstrip("\ufeff").split(",")]
    if tuple(header) != CSV_COLUMNS:
        bad = next(
            (i for i, (a, b) in enumerate(zip(header, CSV_COLUMNS)) if a != b),
            min(len(header), len(CSV_COLUMNS)),
        )
        got = header[bad] if bad < len(header) else "<missing>"
        want = CSV_COLUMNS[bad] if bad < len(CSV_COLUMNS) else "<end of line>"
        raise SessionError(
            f"line 1: bad header: column {bad + 1} is {got!r}, expected {want!r} "
            f"(the header is 'frame' then <joint>_x,<joint>_y,<joint>_z for {', '.join(JOINT_NAMES)})", p
        )
    frames: list[int] = []
    rows: list[np.ndarray] = []
    for lineno, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        frame, pos = _parse_row(line.split(","), p, lineno)
        if frames and frame <= frames[-1]:
            raise SessionError(
                f"line {lineno}: frame {frame} does not follow frame {frames[-1]} "
                "(frames must be strictly increasing)", p
            )
        frames.append(frame)
        rows.append(pos)
    positions = np.stack(rows) if rows else np.zeros((0, N_JOINTS, 3))
    return JointTable(np.asarray(frames, dtype=np.int64), positions)


def _format_row(frame: int, pos: np.ndarray) -> str:
    cells = [str(int(frame))]
    for j in range(N_JOINTS):
        if np.isnan(pos[j]).any():
            cells.extend(("", "", ""))
        else:
            cells.extend(f"{v:.6f}" for v in pos[j])
    return ",".join(cells) + "\n"


def write_joints_csv(path: str | Path, frames, positions, append: bool = False) -> None:
    """Write (or append) rows of a joint table; NaN joints become empty cells, never 0.

    Parameters
    ----------
    path : file to write; with ``append=True`` rows are added to an existing file and the
        header is written only when the file is new (or empty).
    frames : (F,) int
        Absolute frame indices.
    positions : (F, 15, 3) float
        World positions in metres; a joint is unknown when any of its coordinates is NaN
        (then all three of its coordinates must be NaN).

    Values are written with 6 decimals (micrometres). The file is flushed before returning so
    that an interrupted run keeps every row written so far.
    """
    p = Path(path)
    f = check_array("frames", frames, (None,), "iu")
    pos = check_array("positions", positions, (f.shape[0], N_JOINTS, 3), "fiu").astype(np.float64)
    nan = np.isnan(pos)
    partial = np.argwhere(nan.any(axis=2) & ~nan.all(axis=2))
    if partial.size:
        i, j = partial[0]
        raise SessionError(
            f"frame {int(f[i])}: joint {JOINT_NAMES[j]} has NaN in only some coordinates", p
        )
    if np.isinf(pos).any():
        raise SessionError("positions contain infinite values", p)
    if f.size > 1 and np.any(np.diff(f) <= 0):
        raise SessionError("frames to write must be strictly increasing", p)
    new = not (append and p.exists() and p.stat().st_size > 0)
    if not new:
        with open(p, "rb+") as fh:
            first = fh.readline().decode("utf-8", "replace").strip().lstrip("\ufeff")
            if first != _HEADER:
                raise SessionError("cannot append: the existing file has a different header", p)
            fh.seek(0, os.SEEK_END)
            size = fh.tell()
            fh.seek(size - 1)
            if fh.read(1) != b"\n":
                # an interrupted write left a partial row: drop it so the file stays valid
                data = p.read_bytes()
                keep = data.rfind(b"\n") + 1
                log.warning("%s: dropping a partial last row (interrupted write?)", p)
                fh.truncate(keep)
                size = keep
            fh.seek(max(0, size - 4096))
            tail = fh.read(size - fh.tell()).decode("utf-8", "replace").splitlines()
            last = tail[-1].split(",", 1)[0].strip() if tail else ""
            if f.size and last.lstrip("-").isdigit() and int(f[0]) <= int(last):
                raise SessionError(
                    f"cannot append frame {int(f[0])}: the file already ends at frame {last} "
                    "(frames must be strictly increasing)", p
                )
    if new and p.parent != Path(""):
        p.parent.mkdir(parents=True, exist_ok=True)
    with open(p, "w" if new else "a", newline="\n") as fh:
        if new:
            fh.write(_HEADER + "\n")
        for i in range(f.shape[0]):
            fh.write(_format_row(int(f[i]), pos[i]))
        fh.flush()


__all__ = ["CSV_COLUMNS", "JOINT_NAMES", "N_JOINTS", "JointTable", "read_joints_csv", "write_joints_csv"]
