"""What ``pfmocap track`` checks before it writes anything; ``pfmocap session check`` runs the same.

:func:`preflight` takes a loaded session (``load_session`` already validated the folder
contract) and the tracking config and refuses what would give silent garbage:

- hard problems (no override): fewer than 4 known joints in the first row of ``init_joints.csv``
  (the body fit needs 4); without ``init_joints.csv`` (the automatic start, ``init.source``) a
  first frame where the person detector sees the subject in fewer than 2 cameras (named); a
  frame range outside the session;
- plausibility gates, each with an explicit override (``--accept GATE``) where a user may
  mean it:

  ``image-size``     an image side below :data:`MIN_IMAGE_PX` pixels;
  ``colour``         grayscale frames against colour background plates (or the reverse);
  ``foreground``     a camera whose first-frame foreground fraction is outside
                     :data:`FOREGROUND_RANGE` (no person seen, or the whole image changed:
                     no plates and a near-static person, wrong plates, a light switched);
  ``init-residual``  the body fit to init_joints.csv leaves a 75th-percentile joint residual
                     above :data:`MAX_INIT_RESIDUAL_M` (joints of another person, order or
                     unit; not the median: a contorted fit to reversed joints can match half
                     of them within 10 cm, and a few wrong clicks should still pass).

Every problem is collected; the :class:`~pfmocap.errors.SessionError` names each with its
file or camera and the ``--accept`` that overrides it.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field

import numpy as np

from pfmocap._gates import GATES, MIN_IMAGE_PX
from pfmocap.errors import SessionError

log = logging.getLogger(__name__)

#: Plausible foreground fraction of one camera's first frame (a person, not nothing or everything).
FOREGROUND_RANGE = (0.001, 0.6)
#: Largest plausible 75th-percentile joint residual (m) of the initial body fit.
MAX_INIT_RESIDUAL_M = 0.10
#: Joints the body fit needs in the first init_joints.csv row.
MIN_INIT_JOINTS = 4


@dataclass
class PreflightReport:
    """What :func:`preflight` found: ``notes`` (one line each, for ``session check``),
    ``accepted`` (gates that failed but were overridden)."""

    notes: list[str] = field(default_factory=list)
    accepted: list[str] = field(default_factory=list)


def _is_gray(img: np.ndarray) -> bool:
    """True when an image has one channel or three (nearly) equal ones."""
    if img.ndim == 2 or img.shape[2] == 1:
        return True
    a = img[..., :3].astype(np.int16)
    step = max(1, a.shape[0] * a.shape[1] // 50_000)
    flat = a.reshape(-1, 3)[::step]
    return float(np.mean(np.abs(flat[:, 0] - flat[:, 1]) + np.abs(flat[:, 1] - flat[:, 2]) > 6)) < 0.01


def _raw_frame(session, cam: str, frame: int) -> np.ndarray:
    """The first frame as stored (grayscale PNGs stay 2-D); videos via read_frame."""
    if session.source != "frames":
        return session.read_frame(cam, frame)
    import cv2

    img = cv2.imread(str(session.frame_path(cam, frame)), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise SessionError(f"camera {cam}, frame {frame}: unreadable image", session.frame_path(cam, frame))
    return img


def _raw_plate(session, cam: str) -> np.ndarray | None:
    import cv2

    paths = session.background_paths.get(cam, ())
    if not paths:
        return None
    img = cv2.imread(str(paths[0]), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise SessionError(f"camera {cam}: unreadable background image", paths[0])
    return img


def init_row(session) -> tuple[int, np.ndarray]:
    """(frame, (15, 3) world joints) of the first init_joints.csv row; SessionError without one."""
    init = session.init_joints
    if init is None or len(init.frames) == 0:
        raise SessionError("no init_joints.csv: the tracker needs approximate joints of the first frame "
                           "to start (see docs/session-format.md)")
    return int(init.frames[0]), np.asarray(init.positions[0])


def preflight(session, config, frames=None, accept=(), foreground: bool = True) -> PreflightReport:
    """Refuse a session that would track into garbage (see the module docstring).

    Parameters
    ----------
    session : pfmocap.io.session.Session
    config : pfmocap.tracking.config.TrackConfig
    frames : (start, stop) or None, the frame range to track (absolute, stop exclusive).
    accept : gate names of :data:`GATES` to override (their failure becomes a log warning).
    foreground : run the foreground gate (it reads the frames of the background model).

    Returns
    -------
    PreflightReport

    Raises
    ------
    SessionError
        Every problem found, each naming its file or camera (and the ``--accept`` for a gate).
    """
    accept = set(accept)
    unknown = sorted(accept - set(GATES))
    if unknown:
        raise SessionError(f"unknown gate(s) {unknown} for --accept (gates: {', '.join(GATES)})")
    report = PreflightReport()
    problems: list[str] = []

    def gate(name: str, message: str) -> None:
        if name in accept:
            log.warning("%s (accepted: --accept %s)", message, name)
            report.accepted.append(f"{message} (accepted)")
        else:
            problems.append(f"{message} (pass --accept {name} if this is intended)")

    idx = np.asarray(session.frame_indices)
    first = int(idx[0])
    if frames is not None:
        a = first if frames[0] is None else int(frames[0])
        b = int(idx[-1]) + 1 if frames[1] is None else int(frames[1])
        if not (idx[0] <= a < b <= idx[-1] + 1):
            problems.append(f"frames {a}:{b} are not inside the session's {idx[0]}:{idx[-1] + 1}")
        else:
            first = a

    # ---- images ---------------------------------------------------------------------------
    for cam in session.camera_names:
        w, h = session.image_size(cam)
        if min(w, h) < MIN_IMAGE_PX:
            gate("image-size", f"camera {cam}: images are {w}x{h} px, too small to track "
                               f"(the likelihood needs >= {MIN_IMAGE_PX} px a side)")
        plate = _raw_plate(session, cam)
        if plate is not None:
            fg, bg = _is_gray(_raw_frame(session, cam, first)), _is_gray(plate)
            if fg != bg:
                what = ("grayscale", "colour") if fg else ("colour", "grayscale")
                gate("colour", f"camera {cam}: frames are {what[0]} but the background plates are {what[1]}: "
                               "background subtraction compares colours")

    # ---- initialization -------------------------------------------------------------------
    row = None
    has_file = session.init_joints is not None and len(session.init_joints.frames) > 0
    if config.init.source == "detector" or (config.init.source == "auto" and not has_file):
        try:  # the automatic start: the detector must see the subject in >= 2 cameras
            views = automatic_start_views(session, config, first)
            report.notes.append(f"automatic start: subject detected in cameras {', '.join(views)} of frame {first}")
        except SessionError as exc:
            problems.append(f"no init_joints.csv and the automatic start failed: {exc}" if not has_file
                            else f"automatic start failed: {exc}")
    else:
        try:
            f0, row = init_row(session)
        except SessionError as exc:
            problems.append(str(exc))
    if row is not None:
        known = int(np.all(np.isfinite(row), axis=1).sum())
        if known < MIN_INIT_JOINTS:
            problems.append(f"init_joints.csv: frame {f0} has {known} known joint(s); the body fit needs "
                            f">= {MIN_INIT_JOINTS} (an unknown joint is three empty cells)")
        else:
            res = init_residual(session, config, row)
            report.notes.append(f"init fit: 75th-percentile joint residual {1e3 * res:.0f} mm")
            if res > MAX_INIT_RESIDUAL_M:
                gate("init-residual", f"init_joints.csv: the body fit leaves a 75th-percentile joint residual of "
                                      f"{1e3 * res:.0f} mm (> {1e3 * MAX_INIT_RESIDUAL_M:.0f} mm): wrong joint "
                                      "order, units or person?")

    # ---- foreground of the first frame --------------------------------------------------------
    if foreground and config.masks == "segment" and not problems:
        methods = {}
        for cam, frac in first_frame_foreground(session, config.segment, first, methods).items():
            report.notes.append(f"camera {cam}: foreground {100 * frac:.2f} % of frame {first} "
                                f"(masks by {methods[cam]})")
            lo, hi = FOREGROUND_RANGE
            if not lo <= frac <= hi:
                why = ("no person is seen" if frac < lo else "most of the image differs from the background")
                plates = ""
                if methods[cam] == "background" and not session.has_background(cam):
                    plates = (" (no background plates: a near-static person is part of the temporal median; "
                              "[segment] method = \"person\" uses the person model)")
                elif methods[cam] == "person" and frac < lo:
                    plates = " (the person model found nobody: is the person small or cut off in this view?)"
                gate("foreground", f"camera {cam}: the foreground is {100 * frac:.2f} % of frame {first}, "
                                   f"outside {100 * lo:g}..{100 * hi:g} %: {why}{plates}")

    if problems:
        if len(problems) == 1:
            raise SessionError(f"cannot track: {problems[0]}", session.root)
        raise SessionError(f"cannot track ({len(problems)} problems):\n" + "\n".join(f"  - {q}" for q in problems),
                           session.root)
    return report


def automatic_start_views(session, config, frame: int) -> list[str]:
    """Cameras whose detection of ``frame`` enters the automatic start's triangulation (the
    person detector runs on that frame and caches it); SessionError naming the cameras when
    fewer than 2 see the subject."""
    from pfmocap.tracking.frames import world_to_model
    from pfmocap.tracking.initialize import joints_source

    src = joints_source(session, world_to_model(session.up),
                        dataclasses.replace(config, init=dataclasses.replace(config.init, source="detector")),
                        frames=[frame])
    tri = src.triangulated(frame)  # the subject among several people is chosen once, by the tracker
    return [n for n, v in zip(session.camera_names, tri.views) if v]


def init_residual(session, config, row: np.ndarray) -> float:
    """75th percentile of the joint residuals (m) of the tracker's body fit to one init row (world frame)."""
    from pfmocap.body.fit import fit_to_joints
    from pfmocap.body.skeleton import make_skeleton
    from pfmocap.tracking.frames import world_to_model

    A = world_to_model(session.up)
    subject = session.subject or {}
    fit = fit_to_joints(make_skeleton(config.dof), row @ A.T, height_m=subject.get("height_m"),
                        sex=subject.get("sex"))
    return float(np.nanpercentile(fit.residual_m, 75))


def first_frame_foreground(session, segment_config, frame: int, methods: dict | None = None) -> dict[str, float]:
    """Foreground fraction per camera at ``frame`` by the camera's mask method (computed, never
    written to the mask cache); ``methods``, when given, receives each camera's resolved method."""
    from pfmocap.observe.segment import Segmenter

    seg = Segmenter(session, segment_config)
    out = {}
    try:
        for cam in session.camera_names:
            out[cam] = float(seg.compute(cam, frame).mean())
            if methods is not None:
                methods[cam] = seg.method(cam)
    finally:
        seg.close()
    return out


__all__ = [
    "FOREGROUND_RANGE",
    "GATES",
    "MAX_INIT_RESIDUAL_M",
    "MIN_IMAGE_PX",
    "PreflightReport",
    "first_frame_foreground",
    "init_residual",
    "init_row",
    "preflight",
]
