"""Are another tool's 2D keypoint files numbered like the videos? (A Pose2Sim trial's ``pose2d/``.)

A Pose2Sim project keeps the 2D keypoints its triangulation started from, one OpenPose json per
camera and frame (``pose2d/<cam>_json/<cam>.NNNN.json``). Everything Pose2Sim derives from them
(its 3D keypoints, its TRC) is numbered like those files. When the keypoints were made from
frames numbered differently from the videos' own (an extra or a missing first frame when the
videos were cut or re-encoded), Pose2Sim's outputs are shifted against the videos, and so
against anything tracked on the videos.

The test needs no keypoint model of ours, only a person mask per video frame: the keypoints of
json ``N`` are compared with the mask of video frame ``N + s`` for a few shifts ``s``. A
keypoint of a frame the subject has already moved on from lies outside the mask more often (the
extremities near the outline do); the fraction of the subject's confident keypoints outside the
mask is smallest at the shift that matches. Per json the subject is the person with the most
confident keypoints inside the mask (other people in view are not compared), for every shift.
Every keypoint counts, whichever keypoint model wrote the files: points well inside the body
are inside at every shift and only dilute the fractions alike.

Decision (:func:`keypoint_frame_shift`): the shift with the smallest fraction over all cameras
(0 on a tie); a shift other than 0 only when its fraction is at most ``margin`` times the fraction at 0 and it
is also the smallest in at least half of the cameras; otherwise 0 when 0 is the smallest, else
undecided (``shift = None``).

:func:`check_pose2d` runs it on a session with the person detector's masks of a few frames
(``pfmocap import pose2sim`` does, and writes the result into ``import.toml``).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pfmocap.errors import check_array

log = logging.getLogger(__name__)

__all__ = ["SHIFTS", "KeypointShift", "check_pose2d", "keypoint_frame_shift", "outside_fraction"]

#: The shifts tried: json ``N`` against video frame ``N + s``.
SHIFTS: tuple[int, ...] = (-2, -1, 0, 1, 2)


@dataclass(frozen=True, eq=False)
class KeypointShift:
    """Result of :func:`keypoint_frame_shift`.

    Attributes
    ----------
    shift : int or None
        Json ``N`` shows video frame ``N + shift`` (0: in step; None: no clear answer). A tool's
        3D output of frame ``N`` then belongs to video frame ``N + shift``: ``pfmocap eval
        --frame-offset shift`` compares them.
    shifts : (S,) the shifts tried
    cameras : (C,) camera names
    frames : the video frames whose masks were used
    outside : (C, S) float, fraction of the subject's confident keypoints outside the mask (NaN:
        none compared)
    counts : (C, S) int, keypoints compared
    """

    shift: int | None
    shifts: tuple[int, ...]
    cameras: tuple[str, ...]
    frames: tuple[int, ...]
    outside: np.ndarray
    counts: np.ndarray

    @property
    def pooled(self) -> np.ndarray:
        """(S,) the fraction outside over all cameras."""
        n = self.counts.sum(axis=0)
        out = np.nansum(np.nan_to_num(self.outside) * self.counts, axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(n > 0, out / np.maximum(n, 1), np.nan)

    def to_dict(self) -> dict:
        """A TOML-ready table (``import.toml``'s ``[pose2d]``)."""
        d = {"frame_shift": "undecided" if self.shift is None else int(self.shift),
             "shifts": [int(s) for s in self.shifts],
             "frames_checked": [int(f) for f in self.frames],
             "outside_percent": [round(100.0 * float(v), 1) if np.isfinite(v) else -1.0 for v in self.pooled],
             "outside_percent_per_camera": {
                 c: [round(100.0 * float(v), 1) if np.isfinite(v) else -1.0 for v in self.outside[i]]
                 for i, c in enumerate(self.cameras)}}
        return d

    def describe(self) -> str:
        """One line: the answer and the pooled fractions per shift."""
        fr = ", ".join(f"{s:+d}: {100 * v:.1f} %" for s, v in zip(self.shifts, self.pooled))
        if self.shift is None:
            what = "no clear frame shift"
        elif self.shift == 0:
            what = "in step with the videos"
        else:
            what = (f"json N shows video frame N{self.shift:+d} (outputs numbered like them are "
                    f"{abs(self.shift)} frame(s) {'behind' if self.shift > 0 else 'ahead of'} the videos)")
        return f"{what}; keypoints outside the person mask of video frame N+s: {fr}"


def outside_fraction(mask, people, min_confidence: float = 0.5) -> tuple[int, int]:
    """(outside, compared) keypoints of the subject: the person with most confident keypoints inside.

    Parameters
    ----------
    mask : (H, W) bool, the person mask of one video frame
    people : (N, K, 3) float, x, y (pixels, pixel centres at integers) and confidence of each
        person's keypoints; N may be 0
    min_confidence : keypoints below it are not compared

    Returns
    -------
    (outside, compared) : int, the subject's confident keypoints inside the image that lie outside
    the mask, and how many were compared (0, 0 without people)
    """
    m = check_array("mask", mask, (None, None), "b")
    p = check_array("people", people, (None, None, 3), "fiu").astype(np.float64)
    H, W = m.shape
    best = (0, 0, -1)  # outside, compared, inside
    for k in range(p.shape[0]):
        x, y, c = p[k, :, 0], p[k, :, 1], p[k, :, 2]
        u, v = np.round(x), np.round(y)
        ok = np.isfinite(x) & np.isfinite(y) & (c >= min_confidence) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
        if not ok.any():
            continue
        inside = m[v[ok].astype(np.int64), u[ok].astype(np.int64)]
        n_in = int(inside.sum())
        if n_in > best[2]:
            best = (int(ok.sum()) - n_in, int(ok.sum()), n_in)
    return best[0], best[1]


def keypoint_frame_shift(cameras: Sequence[str], frames: Sequence[int],
                         mask_of: Callable[[int, int], np.ndarray | None],
                         keypoints_of: Callable[[int, int], np.ndarray | None],
                         shifts: Sequence[int] = SHIFTS, min_confidence: float = 0.5,
                         margin: float = 0.8, min_keypoints: int = 20) -> KeypointShift:
    """The frame shift between keypoint files and videos (module doc).

    Parameters
    ----------
    cameras : (C,) camera names (in the order of the callables' index)
    frames : video frames to use (their masks are asked once each)
    mask_of : ``mask_of(c, frame) -> (H, W) bool`` person mask of video frame ``frame`` of camera
        ``c``, or None (no person: the frame is not used for that camera)
    keypoints_of : ``keypoints_of(c, n) -> (N, K, 3)`` the people of keypoint file ``n`` of camera
        ``c`` (x, y, confidence), or None when there is no such file
    shifts : the shifts tried (json ``n`` vs video frame ``n + s``); must hold 0
    min_confidence : keypoints below it are not compared
    margin : a shift other than 0 must have at most this fraction of the outside share at 0
    min_keypoints : fewer keypoints compared at a shift (all cameras) -> undecided

    Returns
    -------
    KeypointShift
    """
    shifts = tuple(int(s) for s in shifts)
    if 0 not in shifts:
        raise ValueError(f"shifts must hold 0, got {shifts}")
    C, S = len(cameras), len(shifts)
    out = np.zeros((C, S), np.int64)
    cnt = np.zeros((C, S), np.int64)
    used = set()
    for c in range(C):
        for f in frames:
            m = mask_of(c, int(f))
            if m is None:
                continue
            for i, s in enumerate(shifts):
                people = keypoints_of(c, int(f) - s)
                if people is None or len(people) == 0:
                    continue
                o, n = outside_fraction(m, people, min_confidence)
                out[c, i] += o
                cnt[c, i] += n
                used.add(int(f))
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(cnt > 0, out / np.maximum(cnt, 1), np.nan)
    res = KeypointShift(None, shifts, tuple(cameras), tuple(sorted(used)), frac, cnt)
    pooled = res.pooled
    if np.any(cnt.sum(axis=0) < min_keypoints) or not np.all(np.isfinite(pooled)):
        return res
    best = int(np.argmin(pooled))
    zero = shifts.index(0)
    if pooled[zero] <= pooled[best]:  # 0 wins ties
        shift = 0
    else:
        per_cam = [int(np.nanargmin(frac[c])) for c in range(C) if np.all(np.isfinite(frac[c]))]
        agree = sum(b == best for b in per_cam)
        clear = pooled[best] <= margin * pooled[zero] and 2 * agree >= max(len(per_cam), 1)
        shift = shifts[best] if clear else None
    return KeypointShift(shift, shifts, tuple(cameras), res.frames, frac, cnt)


def check_pose2d(session, pose2d: str | Path, n_frames: int = 12, threshold: float = 0.5,
                 progress: bool = False) -> KeypointShift | None:
    """:func:`keypoint_frame_shift` of a session and a Pose2Sim ``pose2d/`` folder.

    The masks are the person detector's (:class:`pfmocap.observe.person.PersonDetector`, each
    image alone) on ``n_frames`` frames spread over the session (2 frames kept from either end),
    thresholded at ``threshold``; the keypoint files are matched to the session's cameras by name
    (:func:`pfmocap.io.pose2sim.find_pose2d`).

    Returns
    -------
    KeypointShift, or None when no camera of the session has a keypoint folder
    """
    from pfmocap._progress import progress_bar
    from pfmocap.io.pose2sim import find_pose2d, pose2d_files, read_openpose_people
    from pfmocap.observe.person import PersonConfig, PersonDetector

    folders = find_pose2d(pose2d, session.camera_names)
    cams = [c for c in session.camera_names if c in folders]
    if not cams:
        return None
    files = {c: pose2d_files(folders[c]) for c in cams}
    idx = np.asarray(session.frame_indices)
    edge = max(abs(s) for s in SHIFTS)
    inner = idx[edge:len(idx) - edge] if len(idx) > 2 * edge else idx
    picks = sorted({int(inner[round(k)]) for k in np.linspace(0, len(inner) - 1, min(n_frames, len(inner)))})
    masks: dict[tuple[int, int], np.ndarray | None] = {}
    with PersonDetector(PersonConfig(static_image_mode=True)) as det:
        for c, f in progress_bar([(c, f) for c in range(len(cams)) for f in picks], progress,
                                 desc="pose2d check", unit="image"):
            obs = det.detect(session.read_frame(cams[c], f))
            masks[c, f] = None if obs.mask is None else obs.mask > threshold

    def keypoints_of(c, n):
        p = files[cams[c]].get(int(n))
        return None if p is None else read_openpose_people(p)

    return keypoint_frame_shift(cams, picks, lambda c, f: masks[c, f], keypoints_of)
