"""The HumanEva error: mean Euclidean distance of 15 joints, per frame, in millimetres.

Per frame, the error is the mean over the joints known in both prediction and ground truth
(NaN cells in either are skipped); a frame with no joint known in both is not evaluated.
The *offset-corrected* error first removes each joint's mean offset (pred - gt) over the
sequence: what remains is tracking error, what was removed is the systematic part that comes
from a different joint definition (e.g. where a hip centre sits inside the body).
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pfmocap.errors import PfmocapError, SessionError, check_array

LOST_MM = 100.0

log = logging.getLogger(__name__)


class EvalError(PfmocapError, ValueError):
    """Prediction and ground truth cannot be compared (no common frame, no common joint)."""


@dataclass(frozen=True, eq=False)
class EvalResult:
    """HumanEva error of a sequence (all distances in mm).

    Attributes
    ----------
    frames : (F,) int
        The matched frame indices (the intersection of both inputs' frames).
    per_frame : (F,) float
        Mean joint error per matched frame (NaN: no joint known in both).
    per_frame_corrected : (F,) float
        The same after removing each joint's mean offset.
    per_joint : (J,) float
        Mean error of each joint over the frames where it is known (NaN: never known).
    joint_offset : (J, 3) float
        Each joint's mean offset pred - gt (mm), the part the corrected error removes.
    """

    frames: np.ndarray
    per_frame: np.ndarray
    per_frame_corrected: np.ndarray
    per_joint: np.ndarray
    joint_offset: np.ndarray
    joint_names: tuple[str, ...]
    pred_frames: int
    gt_frames: int
    lost_mm: float = LOST_MM
    note: str = ""

    @property
    def matched(self) -> int:
        """Frames present in both inputs."""
        return int(self.frames.size)

    @property
    def evaluated(self) -> int:
        """Matched frames with at least one joint known in both."""
        return int(np.count_nonzero(np.isfinite(self.per_frame)))

    @property
    def mean(self) -> float:
        return _nanstat(np.nanmean, self.per_frame)

    @property
    def median(self) -> float:
        return _nanstat(np.nanmedian, self.per_frame)

    @property
    def offset_corrected(self) -> float:
        return _nanstat(np.nanmean, self.per_frame_corrected)

    @property
    def offset_corrected_median(self) -> float:
        return _nanstat(np.nanmedian, self.per_frame_corrected)

    @property
    def lost_fraction(self) -> float:
        """Fraction of evaluated frames whose error exceeds ``lost_mm`` ("lost track")."""
        ok = np.isfinite(self.per_frame)
        return float(np.mean(self.per_frame[ok] > self.lost_mm)) if ok.any() else float("nan")

    def as_dict(self) -> dict:
        """JSON-friendly summary (NaN becomes None)."""

        def clean(v):
            v = float(v)
            return None if not np.isfinite(v) else v

        return {
            "mean_mm": clean(self.mean), "median_mm": clean(self.median),
            "offset_corrected_mm": clean(self.offset_corrected),
            "offset_corrected_median_mm": clean(self.offset_corrected_median),
            "lost_fraction": clean(self.lost_fraction), "lost_mm": self.lost_mm,
            "matched_frames": self.matched, "evaluated_frames": self.evaluated,
            "pred_frames": self.pred_frames, "gt_frames": self.gt_frames, "note": self.note,
            "per_joint_mm": {n: clean(v) for n, v in zip(self.joint_names, self.per_joint)},
            "joint_offset_mm": {n: [clean(x) for x in o] for n, o in zip(self.joint_names, self.joint_offset)},
            "frames": self.frames.tolist(),
            "per_frame_mm": [clean(v) for v in self.per_frame],
        }


def _nanstat(fn, a: np.ndarray) -> float:
    return float(fn(a)) if np.any(np.isfinite(a)) else float("nan")


def _masked_mean(d: np.ndarray, ok: np.ndarray, axis: int) -> np.ndarray:
    """Mean of ``d (F, J)`` over ``axis`` where ``ok (F, J)``; NaN where nothing is ``ok``."""
    n = ok.sum(axis=axis)
    s = np.where(ok, d, 0.0).sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, s / np.maximum(n, 1), np.nan)


def humaneva_error(pred: np.ndarray, gt: np.ndarray, pred_frames: np.ndarray | None = None,
                   gt_frames: np.ndarray | None = None, *, lost_mm: float = LOST_MM,
                   joint_names: tuple[str, ...] | None = None) -> EvalResult:
    """HumanEva error of predicted joints against ground truth.

    Parameters
    ----------
    pred : (Fp, J, 3) float
        Predicted joints in metres (J = 15 HumanEva joints unless said), NaN = unknown.
    gt : (Fg, J, 3) float
        Ground-truth joints in metres, NaN = unknown.
    pred_frames : (Fp,) int, optional
    gt_frames : (Fg,) int, optional
        Frame indices; rows are matched by frame (intersection). Without them both arrays
        must have the same length and rows match by position (frames 0..F-1).
    lost_mm : float
        A frame above this error counts as "lost track".
    joint_names : tuple of J str, optional
        Defaults to ``pfmocap.io.joints.JOINT_NAMES`` for 15 joints.
    """
    pred = check_array("pred", pred, (None, None, 3), "fiu").astype(float)
    gt = check_array("gt", gt, (None, pred.shape[1], 3), "fiu").astype(float)
    if (pred_frames is None) != (gt_frames is None):
        raise EvalError("give frame indices for both pred and gt, or for neither")
    if pred_frames is None:
        if pred.shape[0] != gt.shape[0]:
            raise EvalError(f"pred has {pred.shape[0]} frames, gt {gt.shape[0]}: "
                            "pass frame indices to match them")
        pf = gf = np.arange(pred.shape[0])
    else:
        pf = check_array("pred_frames", pred_frames, (pred.shape[0],), "iu").astype(np.int64)
        gf = check_array("gt_frames", gt_frames, (gt.shape[0],), "iu").astype(np.int64)
        for name, f in (("pred_frames", pf), ("gt_frames", gf)):
            if len(np.unique(f)) != len(f):
                raise EvalError(f"{name}: duplicate frame indices")
    frames, ip, ig = np.intersect1d(pf, gf, assume_unique=True, return_indices=True)
    if frames.size == 0:
        raise EvalError(f"no common frame: pred has frames {_span(pf)}, gt has {_span(gf)}")
    p, g = pred[ip] * 1000.0, gt[ig] * 1000.0
    ok = np.all(np.isfinite(p), axis=2) & np.all(np.isfinite(g), axis=2)  # (F, J)
    if not ok.any():
        raise EvalError(f"no joint is known in both pred and gt in the {frames.size} common frames")
    diff = np.where(ok[..., None], p - g, 0.0)
    d = np.linalg.norm(diff, axis=2)
    per_frame = _masked_mean(d, ok, axis=1)
    per_joint = _masked_mean(d, ok, axis=0)
    count = ok.sum(axis=0)  # (J,)
    with np.errstate(invalid="ignore", divide="ignore"):
        offset = np.where(count[:, None] > 0, diff.sum(axis=0) / np.maximum(count, 1)[:, None], np.nan)
    corrected = np.linalg.norm(np.where(ok[..., None], diff - np.nan_to_num(offset)[None], 0.0), axis=2)
    if joint_names is None:
        if pred.shape[1] == 15:
            from pfmocap.io.joints import JOINT_NAMES

            joint_names = tuple(JOINT_NAMES)
        else:
            joint_names = tuple(f"joint{j}" for j in range(pred.shape[1]))
    if len(joint_names) != pred.shape[1]:
        raise EvalError(f"{len(joint_names)} joint names for {pred.shape[1]} joints")
    return EvalResult(frames, per_frame, _masked_mean(corrected, ok, axis=1), per_joint, offset,
                      tuple(joint_names), int(pf.size), int(gf.size), float(lost_mm))


def _span(f: np.ndarray) -> str:
    return f"{int(f.min())}..{int(f.max())} ({f.size})" if f.size else "none"


def resolve_joints_path(path: str | Path) -> Path:
    """A joints.csv file, or the one inside an OUT folder (OUT/joints.csv) or a SESSION
    folder (SESSION/groundtruth/joints.csv)."""
    p = Path(path)
    if p.is_dir():
        for cand in (p / "joints.csv", p / "groundtruth" / "joints.csv"):
            if cand.is_file():
                return cand
        raise SessionError("folder has neither joints.csv nor groundtruth/joints.csv", p)
    if not p.is_file():
        raise SessionError("no such file or folder", p)
    return p


#: ``evaluate_files(neck=...)``: how the model is compared with a Pose2Sim ``Neck``.
NECK_CHOICES = ("top", "thorax")


def evaluate_files(pred_path: str | Path, gt_path: str | Path, *, lost_mm: float = LOST_MM,
                   neck: str = "top", filter_hz: float | None = None, fps: float | None = None,
                   frame_offset: int = 0) -> EvalResult:
    """:func:`humaneva_error` of two joints.csv files (or OUT / SESSION folders holding them) or
    TRC files (pfmocap's joints.trc, or Pose2Sim's keypoints: :func:`pfmocap.io.trc.read_trc_joints`)
    or C3D files (pfmocap's joints.c3d, or C3D points named like Pose2Sim's keypoints, read in
    the file's frame: :func:`pfmocap.io.c3d.read_c3d_joints`).

    Pose2Sim's keypoints are a 2D detector's (BODY_25B), not the model's joints; where the
    model has the SAME anatomical point it is compared with that point. One such point differs
    from the 15 joints: Pose2Sim's ``Neck`` is BODY_25B's *upper neck* (the top of the neck),
    while the model's ``thorax`` is the neck BASE, ~0.065 H (10-12 cm) lower. With
    ``neck="top"`` (default) and ``pred_path`` a ``pfmocap track`` output, the ``Neck`` is
    compared with the model's neck top (:func:`pfmocap.tracking.output.read_neck_top`; the
    joint is then named ``neck_top`` in the result); ``neck="thorax"`` compares it with
    ``thorax`` as joints.csv holds it. Every other keypoint is compared with the joint of the
    same name (Pose2Sim's ``Head`` is the head top, as the model's ``head``; its hips are the
    detector's hip keypoints, which sit above / outside the hip joint centres: no model point
    is defined for them, the offset-corrected error removes that part).

    ``filter_hz``: the prediction (neck top included) is low-passed first
    (:func:`pfmocap.export.filtering.filter_joints`, zero-phase Butterworth) at ``fps`` (default:
    the OUT folder's joints.trc rate); the ground truth is not touched.

    ``frame_offset``: the ground truth's frame ``f`` is compared with the prediction's frame ``f +
    frame_offset`` (a reference whose frame numbering is off from the videos'; 0: as numbered).
    Only the frames both then have are scored.
    """
    from pfmocap.io.c3d import read_c3d_joints
    from pfmocap.io.joints import JOINT_NAMES, JointTable, read_joints_csv
    from pfmocap.io.trc import is_pose2sim_trc, read_trc_joints

    if neck not in NECK_CHOICES:
        raise ValueError(f"neck must be one of {NECK_CHOICES}, got {neck!r}")

    def read(p: Path):
        readers = {".trc": read_trc_joints, ".c3d": read_c3d_joints}
        return readers.get(p.suffix.lower(), read_joints_csv)(p)

    pp, gp = resolve_joints_path(pred_path), resolve_joints_path(gt_path)
    pred, gt = read(pp), read(gp)
    names, note = tuple(JOINT_NAMES), ""
    if (neck == "top" and gp.suffix.lower() == ".trc" and is_pose2sim_trc(gp) and Path(pred_path).is_dir()
            and (Path(pred_path) / "pose.csv").is_file()):
        from pfmocap.errors import OutputError
        from pfmocap.tracking.output import read_neck_top

        try:
            frames, top = read_neck_top(pred_path)
        except OutputError as exc:  # e.g. an output of another body model: the joints as written
            log.warning("%s; Pose2Sim's Neck is compared with the thorax joint instead", exc)
            note = "Pose2Sim's Neck vs the model's thorax (the neck top could not be read back)"
        else:
            row = {int(f): i for i, f in enumerate(frames)}
            th = JOINT_NAMES.index("thorax")
            pos = np.array(pred.positions)
            pos[:, th] = [top[row[int(f)]] if int(f) in row else np.nan for f in pred.frames]
            pred = JointTable(pred.frames, pos)
            names = names[:th] + ("neck_top",) + names[th + 1:]
            note = "Pose2Sim's Neck (upper neck) vs the model's neck top (not its thorax, the neck base)"
    if int(frame_offset) != frame_offset:
        raise ValueError(f"frame_offset must be a whole number of frames, got {frame_offset!r}")
    if frame_offset:
        gt = JointTable(gt.frames + int(frame_offset), gt.positions)
        note = "; ".join(x for x in (note, f"reference frame f compared with tracked frame f {int(frame_offset):+d}") if x)
    if filter_hz:
        from pfmocap.export.filtering import filter_joints, output_fps

        if fps is None:
            if not Path(pred_path).is_dir():
                raise EvalError(f"{pp}: give the frame rate to filter a joints file (fps=...)")
            fps = output_fps(pred_path)
        pred = filter_joints(pred, fps, filter_hz)
        note = "; ".join(x for x in (note, f"prediction low-passed at {filter_hz:g} Hz (zero-phase Butterworth)") if x)
    try:
        res = humaneva_error(pred.positions, gt.positions, pred.frames, gt.frames,
                             lost_mm=lost_mm, joint_names=names)
    except EvalError as exc:
        raise EvalError(f"{pp} vs {gp}: {exc}") from exc
    return dataclasses.replace(res, note=note) if note else res


def format_table(res: EvalResult) -> str:
    """Human-readable summary table of an :class:`EvalResult`."""

    def mm(v):
        return "   n/a" if not np.isfinite(v) else f"{v:6.1f}"

    lines = [
        (f"frames matched      {res.matched} (pred {res.pred_frames}, gt {res.gt_frames}; "
         f"evaluated {res.evaluated})"),
        f"mean error          {mm(res.mean)} mm",
        f"median error        {mm(res.median)} mm",
        f"offset-corrected    {mm(res.offset_corrected)} mm (median {mm(res.offset_corrected_median).strip()} mm)",
        f"lost (> {res.lost_mm:.0f} mm)      {100.0 * res.lost_fraction:5.1f} % of frames",
        "",
        f"{'joint':<12s} {'mean mm':>8s} {'offset x':>9s} {'offset y':>9s} {'offset z':>9s}",
    ]
    if res.note:
        lines.insert(5, f"compared           {res.note}")
    for n, e, o in zip(res.joint_names, res.per_joint, res.joint_offset):
        lines.append(f"{n:<12s} {mm(e):>8s} " + " ".join(f"{mm(x):>9s}" for x in o))
    return "\n".join(lines)
