"""TRC marker files (OpenSim, Pose2Sim): read, write, and convert to/from joint tables.

A TRC file is tab-separated: a ``PathFileType`` line, a line of header keys (``DataRate``,
``CameraRate``, ``NumFrames``, ``NumMarkers``, ``Units``, ``OrigDataRate``,
``OrigDataStartFrame``, ``OrigNumFrames``) and their values, the marker names line
(``Frame#  Time  M1 _ _  M2 _ _ ...``), the ``X1 Y1 Z1 ...`` line, then one row per frame.
Missing values are empty cells (or ``NaN``) and read back as NaN.

OpenSim is Y-up while pfmocap worlds are z-up by default: the conversions take an ``axes``
mapping, the signed world axis of each TRC axis. Pose2Sim's files use
``(X, Y, Z)_trc = (y, z, x)_world``, i.e. ``axes=("y", "z", "x")`` (the default).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pfmocap.errors import SessionError, check_array
from pfmocap.io._text import read_text
from pfmocap.io.joints import JOINT_NAMES, JointTable

_UNITS_TO_M = {"m": 1.0, "mm": 1e-3, "cm": 1e-2}
_HEADER_KEYS = ("DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units",
                "OrigDataRate", "OrigDataStartFrame", "OrigNumFrames")

#: Pose2Sim (HALPE_26 / body) keypoints -> the 15 evaluation joints (a tuple = their mean).
POSE2SIM_JOINT_MAP: dict[str, tuple[str, ...]] = {
    "pelvis": ("RHip", "LHip"), "thorax": ("Neck",), "head": ("Head",),
    "l_shoulder": ("LShoulder",), "l_elbow": ("LElbow",), "l_wrist": ("LWrist",),
    "r_shoulder": ("RShoulder",), "r_elbow": ("RElbow",), "r_wrist": ("RWrist",),
    "l_hip": ("LHip",), "l_knee": ("LKnee",), "l_ankle": ("LAnkle",),
    "r_hip": ("RHip",), "r_knee": ("RKnee",), "r_ankle": ("RAnkle",),
}


@dataclass(frozen=True)
class TrcData:
    """The contents of a TRC file.

    Attributes
    ----------
    marker_names : M marker names.
    frames : (F,) int64 ``Frame#`` column.
    times : (F,) float64 ``Time`` column in seconds.
    positions : (F, M, 3) float64 in ``units``, TRC axes; NaN = missing.
    rate : ``DataRate`` in Hz.
    units : "m", "mm" or "cm".
    camera_rate, orig_rate, orig_start_frame, orig_num_frames : the other header values.
    """

    marker_names: tuple[str, ...]
    frames: np.ndarray
    times: np.ndarray
    positions: np.ndarray
    rate: float
    units: str = "m"
    camera_rate: float | None = None
    orig_rate: float | None = None
    orig_start_frame: int | None = None
    orig_num_frames: int | None = None

    def __post_init__(self):
        m = tuple(str(n) for n in self.marker_names)
        f = check_array("frames", self.frames, (None,), "iu").astype(np.int64)
        t = check_array("times", self.times, (f.shape[0],), "fiu").astype(np.float64)
        p = check_array("positions", self.positions, (f.shape[0], len(m), 3), "fiu").astype(np.float64)
        if self.units not in _UNITS_TO_M:
            raise ValueError(f"TRC units must be one of {list(_UNITS_TO_M)}, got {self.units!r}")
        object.__setattr__(self, "marker_names", m)
        object.__setattr__(self, "frames", f)
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "positions", p)

    def in_metres(self) -> np.ndarray:
        """(F, M, 3) positions converted to metres."""
        return self.positions * _UNITS_TO_M[self.units]

    def marker(self, name: str) -> np.ndarray:
        """(F, 3) trajectory of one marker (in ``units``)."""
        try:
            return self.positions[:, self.marker_names.index(name)]
        except ValueError:
            raise KeyError(f"no marker {name!r}; markers: {', '.join(self.marker_names)}") from None


def _num(s: str, path: Path, what: str, kind=float):
    try:
        return kind(float(s)) if kind is int else kind(s)
    except ValueError:
        raise SessionError(f"header value {what} = {s!r} is not a number", path) from None


def read_trc(path: str | Path) -> TrcData:
    """Read a TRC file; raises :class:`SessionError` with the file (and line) on malformed input."""
    p = Path(path)
    lines = read_text(p).splitlines()
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise SessionError("not a TRC file (expected a 'PathFileType' first line and 5 header lines)", p)
    keys = [k.strip() for k in lines[1].split("\t")]
    vals = [v.strip() for v in lines[2].split("\t")]
    hdr = dict(zip(keys, vals))
    for k in ("DataRate", "NumMarkers", "Units"):
        if k not in hdr:
            raise SessionError(f"line 2: header key {k} missing", p)
    units = hdr["Units"].lower()
    if units not in _UNITS_TO_M:
        raise SessionError(f"line 3: unknown Units {hdr['Units']!r} (expected m, mm or cm)", p)
    n_markers = _num(hdr["NumMarkers"], p, "NumMarkers", int)
    names_cells = lines[3].split("\t")
    if len(names_cells) < 2 or names_cells[0].strip() != "Frame#":
        raise SessionError("line 4: expected 'Frame#<TAB>Time<TAB>marker names'", p)
    names = [c.strip() for c in names_cells[2:] if c.strip()]
    if len(names) != n_markers:
        raise SessionError(f"line 4: {len(names)} marker names, NumMarkers says {n_markers}", p)
    ncol = 2 + 3 * n_markers
    frames, times, rows = [], [], []
    for lineno, line in enumerate(lines[5:], start=6):
        if not line.strip():
            continue
        cells = line.split("\t")
        if len(cells) > ncol and any(c.strip() for c in cells[ncol:]):
            raise SessionError(f"line {lineno}: {len(cells)} cells, expected at most {ncol}", p)
        cells = (cells + [""] * ncol)[:ncol]
        try:
            frames.append(int(float(cells[0])))
            times.append(float(cells[1]))
            rows.append([float(c) if c.strip() else math.nan for c in cells[2:]])
        except ValueError as exc:
            raise SessionError(f"line {lineno}: {exc}", p) from None
    n = len(frames)
    if "NumFrames" in hdr and _num(hdr["NumFrames"], p, "NumFrames", int) != n:
        raise SessionError(f"{n} data rows, NumFrames says {hdr['NumFrames']}", p)
    pos = np.asarray(rows, dtype=np.float64).reshape(n, n_markers, 3)

    def opt(key, kind):
        return _num(hdr[key], p, key, kind) if hdr.get(key, "") not in ("",) else None

    return TrcData(
        marker_names=tuple(names), frames=np.asarray(frames, dtype=np.int64),
        times=np.asarray(times, dtype=np.float64), positions=pos,
        rate=_num(hdr["DataRate"], p, "DataRate"), units=units,
        camera_rate=opt("CameraRate", float), orig_rate=opt("OrigDataRate", float),
        orig_start_frame=opt("OrigDataStartFrame", int), orig_num_frames=opt("OrigNumFrames", int),
    )


def _fmt(v: float) -> str:
    return "" if math.isnan(v) else repr(float(v))


def write_trc(path: str | Path, data: TrcData) -> Path:
    """Write ``data`` as a TRC file (full float precision, empty cells for NaN)."""
    p = Path(path)
    n, m = data.positions.shape[:2]

    def g(v, default):
        v = default if v is None else v
        return str(int(v)) if float(v).is_integer() else repr(float(v))

    header_vals = [g(data.rate, 0), g(data.camera_rate, data.rate), str(n), str(m), data.units,
                   g(data.orig_rate, data.rate),
                   str(int(data.orig_start_frame if data.orig_start_frame is not None else
                           (data.frames[0] if n else 1))),
                   str(int(data.orig_num_frames if data.orig_num_frames is not None else n))]
    out = [
        f"PathFileType\t4\t(X/Y/Z)\t{p.name}",
        "\t".join(_HEADER_KEYS),
        "\t".join(header_vals),
        "\t".join(["Frame#", "Time"] + [c for name in data.marker_names for c in (name, "", "")]),
        "\t".join(["", ""] + [f"{a}{i + 1}" for i in range(m) for a in "XYZ"]),
        "",
    ]
    for i in range(n):
        cells = [str(int(data.frames[i])), repr(float(data.times[i]))]
        cells += [_fmt(v) for v in data.positions[i].ravel()]
        out.append("\t".join(cells))
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text("\n".join(out) + "\n")
    return p


def axis_matrix(axes: tuple[str, str, str]) -> np.ndarray:
    """(3, 3) signed permutation ``M`` with ``X_trc = M @ X_world``.

    ``axes[i]`` is the signed world axis (``"x"``, ``"-y"``, ...) of TRC axis i.
    """
    if len(axes) != 3:
        raise ValueError(f"axes must name 3 world axes, got {axes!r}")
    M = np.zeros((3, 3))
    for i, a in enumerate(axes):
        sign = -1.0 if a.startswith("-") else 1.0
        k = "xyz".find(a.lstrip("+-").lower())
        if k < 0 or len(a.lstrip("+-")) != 1:
            raise ValueError(f"axes[{i}] = {a!r} is not one of x, y, z, -x, -y, -z")
        M[i, k] = sign
    if not np.allclose(np.abs(M).sum(axis=0), 1.0):
        raise ValueError(f"axes {axes!r} must use each world axis once")
    return M


def joints_to_trc(table: JointTable, fps: float, axes=("y", "z", "x"), units: str = "m",
                  frame_offset: int = 1, marker_names=JOINT_NAMES) -> TrcData:
    """Convert a joint table (world, metres) to TRC data.

    ``Frame# = frame + frame_offset`` (TRC frames are 1-based), ``Time = frame / fps``;
    positions are mapped by ``axes`` (see :func:`axis_matrix`) and scaled to ``units``.
    """
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps!r}")
    if units not in _UNITS_TO_M:
        raise ValueError(f"units must be one of {list(_UNITS_TO_M)}, got {units!r}")
    M = axis_matrix(axes)
    pos = table.positions @ M.T / _UNITS_TO_M[units]
    return TrcData(tuple(marker_names), table.frames + frame_offset, table.frames / float(fps), pos,
                   rate=float(fps), units=units)


def trc_to_joints(data: TrcData, axes=("y", "z", "x"), frame_offset: int = 1,
                  marker_map: dict[str, tuple[str, ...] | str] | None = None) -> JointTable:
    """Convert TRC data to a joint table (world axes, metres).

    ``frame = Frame# - frame_offset``. ``marker_map`` maps each of the 15 joint names to a
    marker name or a tuple of markers whose mean it is (e.g. :data:`POSE2SIM_JOINT_MAP`);
    the default expects markers named like the joints. A joint whose markers are absent
    from the file raises ``KeyError``; a joint missing in a frame is NaN.
    """
    mm = {j: (j,) for j in JOINT_NAMES} if marker_map is None else marker_map
    missing = [j for j in JOINT_NAMES if j not in mm]
    if missing:
        raise KeyError(f"marker_map lacks joint(s) {missing}")
    metres = data.in_metres()
    out = np.empty((len(data.frames), len(JOINT_NAMES), 3))
    absent = []
    for k, j in enumerate(JOINT_NAMES):
        ms = (mm[j],) if isinstance(mm[j], str) else tuple(mm[j])
        idx = [data.marker_names.index(m) for m in ms if m in data.marker_names]
        if len(idx) != len(ms):
            absent.extend(m for m in ms if m not in data.marker_names)
            continue
        out[:, k] = metres[:, idx].mean(axis=1)  # NaN in any marker -> NaN joint
    if absent:
        raise KeyError(f"marker(s) {sorted(set(absent))} not in the TRC file "
                       f"(markers: {', '.join(data.marker_names)})")
    M = axis_matrix(axes)
    world = out @ M  # X_world = M.T @ X_trc, row-vector form
    nan = np.isnan(world).any(axis=2)
    world[nan] = np.nan
    return JointTable(data.frames - frame_offset, world)


def is_pose2sim_trc(path: str | Path) -> bool:
    """Whether a TRC file holds Pose2Sim's keypoints (the markers of :data:`POSE2SIM_JOINT_MAP`)
    rather than pfmocap's 15 joints."""
    names = set(read_trc(path).marker_names)
    need = {m for ms in POSE2SIM_JOINT_MAP.values() for m in ms}
    return not set(JOINT_NAMES) <= names and need <= names


def read_trc_joints(path: str | Path, axes=("y", "z", "x"), frame_offset: int = 1) -> JointTable:
    """The 15 joints of a TRC file: pfmocap's own (markers named like the joints) or Pose2Sim's
    keypoints (``RHip``, ``Neck``, ... mapped by :data:`POSE2SIM_JOINT_MAP`)."""
    data = read_trc(path)
    return trc_to_joints(data, axes=axes, frame_offset=frame_offset,
                         marker_map=joint_marker_map(data.marker_names, path, "TRC markers"))


def joint_marker_map(marker_names, path, what: str) -> dict[str, tuple[str, ...]] | None:
    """The ``marker_map`` of :func:`trc_to_joints` for a file with these markers: None when they
    are pfmocap's 15 joints, :data:`POSE2SIM_JOINT_MAP` for Pose2Sim's keypoints; else a
    :class:`SessionError` naming ``path`` (``what``: e.g. ``"TRC markers"``)."""
    names = set(marker_names)
    if set(JOINT_NAMES) <= names:
        return None
    need = {m for ms in POSE2SIM_JOINT_MAP.values() for m in ms}
    if not need <= names:
        raise SessionError(f"{what} are neither pfmocap's 15 joints nor Pose2Sim's keypoints "
                           f"(missing {sorted(need - names)}; found: {', '.join(marker_names)})", Path(path))
    return POSE2SIM_JOINT_MAP


__all__ = [
    "POSE2SIM_JOINT_MAP",
    "TrcData",
    "axis_matrix",
    "is_pose2sim_trc",
    "joint_marker_map",
    "joints_to_trc",
    "read_trc",
    "read_trc_joints",
    "trc_to_joints",
    "write_trc",
]
