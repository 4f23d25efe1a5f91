"""Zero-phase low-pass filtering of tracked joint trajectories (as Pose2Sim and anipose offer).

A tracker that decides every frame on its own leaves frame-to-frame jitter in the joints; a
zero-phase Butterworth low-pass (``scipy.signal.filtfilt``: forward and backward, no lag)
removes it. Pose2Sim filters its triangulated keypoints the same way (Butterworth, 6 Hz) before
OpenSim. The raw output is always kept: :func:`write_filtered` writes ``joints_filtered.csv`` and
``joints_filtered.trc`` / ``joints_filtered.c3d`` NEXT TO ``joints.csv`` / ``joints.trc`` /
``joints.c3d``.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from pfmocap.errors import OutputError, check_array
from pfmocap.tracking.config import OutputConfig

log = logging.getLogger(__name__)

__all__ = ["DEFAULT_CUTOFF_HZ", "FILTER_ORDER", "filter_joints", "filter_track_output", "lowpass", "output_fps",
           "write_filtered"]

#: Butterworth design order (applied forward and backward: the response is squared, an
#: effective 8th order; Pose2Sim's "order 4" is a design order 2 run the same way:
#: :func:`pfmocap.bench.peers.pose2sim_butterworth`).
FILTER_ORDER = 4
#: Cut-off of ``pfmocap filter`` / ``eval --filter`` when none is given: the default of
#: ``[output] filter_hz`` (:class:`pfmocap.tracking.config.OutputConfig`, Pose2Sim's default; on
#: humaneva-walk and the Pose2Sim demo 6 and 10 Hz both lower the error, 3 Hz raises it: README).
DEFAULT_CUTOFF_HZ = OutputConfig().filter_hz


def lowpass(x: np.ndarray, fps: float, cutoff_hz: float, order: int = FILTER_ORDER) -> np.ndarray:
    """Zero-phase Butterworth low-pass of each series over its known runs (NaN runs break it).

    A run too short for the filter's padding, or a cut-off at or above the Nyquist frequency,
    is left as it is.

    Parameters
    ----------
    x : (F, J, 3) float joints, NaN = unknown
    fps : frame rate (Hz)
    cutoff_hz : cut-off frequency (Hz)

    Returns
    -------
    (F, J, 3) float, a new array
    """
    from scipy.signal import butter, filtfilt

    x = check_array("x", x, (None, None, 3), "f").astype(np.float64)
    out = x.reshape(x.shape[0], -1).copy()
    if not 0 < cutoff_hz < 0.5 * fps:
        return out.reshape(x.shape)
    b, a = butter(order, cutoff_hz / (0.5 * fps))
    pad = 3 * max(len(a), len(b))
    for k in range(out.shape[1]):
        v = out[:, k]
        ok = np.isfinite(v)
        edges = np.flatnonzero(np.diff(np.r_[0, ok.astype(np.int8), 0]))
        for s, e in zip(edges[::2], edges[1::2]):
            if e - s > pad:
                v[s:e] = filtfilt(b, a, v[s:e])
    return out.reshape(x.shape)


def filter_joints(table, fps: float, cutoff_hz: float = DEFAULT_CUTOFF_HZ, order: int = FILTER_ORDER):
    """A :class:`~pfmocap.io.joints.JointTable` with every coordinate low-passed (:func:`lowpass`).

    The rows must be consecutive frames (a gap in the frame indices is refused: the filter
    assumes one sample per frame).
    """
    from pfmocap.io.joints import JointTable

    f = np.asarray(table.frames, np.int64)
    if f.size > 1 and np.any(np.diff(f) != 1):
        raise OutputError(f"frames are not consecutive ({int(f[0])}..{int(f[-1])}, {f.size} rows): "
                          "cannot filter over a gap")
    return JointTable(f, lowpass(np.asarray(table.positions, float), fps, cutoff_hz, order))


def output_fps(out_dir) -> float:
    """The frame rate of a ``pfmocap track`` output (its joints.trc's DataRate)."""
    from pfmocap.io.trc import read_trc

    p = Path(out_dir) / "joints.trc"
    if not p.is_file():
        raise OutputError(f"{Path(out_dir)}: no joints.trc (the frame rate is read from it)")
    return float(read_trc(p).rate)


def write_filtered(out_dir, cutoff_hz: float = DEFAULT_CUTOFF_HZ, order: int = FILTER_ORDER) -> list[Path]:
    """Write ``OUT/joints_filtered.csv``, ``.trc`` and ``.c3d`` (the raw files stay).

    Returns the paths written. Raises OutputError when OUT has no joints.csv / joints.trc.
    """
    from pfmocap.io.c3d import joints_to_c3d, write_c3d
    from pfmocap.io.joints import read_joints_csv, write_joints_csv
    from pfmocap.io.trc import joints_to_trc, read_trc, trc_to_joints, write_trc

    out = Path(out_dir)
    if not (out / "joints.csv").is_file():
        raise OutputError(f"{out}: no joints.csv (not a pfmocap track output)")
    fps = output_fps(out)
    filt = filter_joints(read_joints_csv(out / "joints.csv"), fps, cutoff_hz, order)
    write_joints_csv(out / "joints_filtered.csv", filt.frames, filt.positions)
    # joints.trc holds the model frame's axes: the filter is linear and per coordinate, so its
    # rows are filtered alike (and read back into the same axes)
    ft = filter_joints(trc_to_joints(read_trc(out / "joints.trc")), fps, cutoff_hz, order)
    write_trc(out / "joints_filtered.trc", joints_to_trc(ft, fps))
    write_c3d(out / "joints_filtered.c3d", joints_to_c3d(filt, fps))
    return [out / "joints_filtered.csv", out / "joints_filtered.trc", out / "joints_filtered.c3d"]


def filter_track_output(out_dir, config) -> list[Path]:
    """What ``pfmocap track`` / ``batch`` write at the end per ``config.output.filter_hz``
    (a :class:`~pfmocap.tracking.config.TrackConfig`): :func:`write_filtered` at that cut-off
    (the raw files stay), or nothing when it is 0 or OUT holds no tracked frame.

    A cut-off at or above half the frame rate, or a run too short for the filter's padding,
    leaves the joints as tracked (one log line says so). Returns the paths written.
    """
    from pfmocap.io.joints import read_joints_csv

    hz = float(config.output.filter_hz)
    out = Path(out_dir)
    if hz <= 0 or not (out / "joints.csv").is_file() or not len(read_joints_csv(out / "joints.csv").frames):
        return []
    fps = output_fps(out)
    if hz >= 0.5 * fps:
        log.warning("%s: output.filter_hz %g is at or above half the frame rate (%g fps): "
                    "joints_filtered.* = the joints as tracked", out, hz, fps)
    paths = write_filtered(out, hz, FILTER_ORDER)
    log.info("%s: joints low-passed at %g Hz -> %s", out, hz, ", ".join(p.name for p in paths))
    return paths
