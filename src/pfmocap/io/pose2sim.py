"""Pose2Sim projects and trials -> pfmocap sessions (``pfmocap import pose2sim``).

A *trial* is a folder with ``videos/`` holding one video per camera (``cam01.mp4``, ...) or one
folder of images per camera. A *project* is a trial, or a folder whose sub-folders (up to
three levels: Pose2Sim's batch layout ``Session/Participant/Trial``) are trials; each trial
becomes one session.

The calibration of a trial is searched from the trial folder up to the project folder; at each
level first ``calibration/``, then the folder itself, for ``Calib*.toml`` / ``calibration*.toml``
(Pose2Sim's own format, preferred: it is what Pose2Sim triangulated with) and then
``*.qca.txt`` (Qualisys); the nearest level wins. Two candidates of the same kind at one level
are an error unless one is named (``calibration=``). So the demo layout (``Calib.qca.txt`` and
its converted toml at the project root, trials ``balancing/`` and ``static/``) and the standard
one (``calibration/Calib*.toml`` beside ``videos/``) both work.

A Pose2Sim ``Config.toml`` of the trial or the project (nearest wins) gives the subject's
height (``[project] participant_height``, when a number) -> ``subject.toml`` and the frame
rate (``frame_rate``, when a number). The world of a Pose2Sim calibration is z-up.

Camera matching, image sizes, link / copy: :mod:`pfmocap.io.create`.

The 2D keypoints a trial's Pose2Sim run started from (``pose2d/<cam>_json/<cam>.NNNN.json``,
OpenPose's json: ``people[].pose_keypoints_2d`` = x, y, confidence per keypoint):
:func:`find_pose2d`, :func:`pose2d_files`, :func:`read_openpose_people`
(:mod:`pfmocap.observe.keypoint_sync` checks their numbering against the videos).
"""

from __future__ import annotations

import json
import logging
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pfmocap.errors import SessionError
from pfmocap.io.create import create_session, find_sources, normalize_camera_name

log = logging.getLogger(__name__)

_MAX_DEPTH = 3
_SKIP_DIRS = {"calibration", "videos", "pose", "pose2d", "pose-3d", "pose-associated", "kinematics",
              "cache", "frames"}


@dataclass(frozen=True)
class Pose2SimTrial:
    """One trial of a Pose2Sim project.

    Attributes
    ----------
    name : the session name (the trial folder, relative to the project, ``/`` -> ``_``).
    root : the trial folder.
    videos : its ``videos/`` folder.
    calibration : the calibration file found for it.
    config : the nearest Pose2Sim ``Config.toml`` (or None).
    """

    name: str
    root: Path
    videos: Path
    calibration: Path
    config: Path | None = None


def _is_trial(d: Path) -> bool:
    v = d / "videos"
    if not v.is_dir():
        return False
    try:
        find_sources(v)
    except SessionError:
        return False
    return True


def _calibration_candidates(d: Path) -> list[list[Path]]:
    """Calibration files of one level, in preference order: [tomls, qualisys files]."""
    tomls, qcas = [], []
    for base in (d / "calibration", d):
        if not base.is_dir():
            continue
        for p in sorted(base.iterdir()):
            if not p.is_file():
                continue
            low = p.name.lower()
            if low.endswith(".toml") and (low.startswith("calib")):
                tomls.append(p)
            elif low.endswith((".qca.txt", ".qca")):
                qcas.append(p)
        if tomls or qcas:
            break  # calibration/ of this level wins over the level's own files
    return [tomls, qcas]


def find_calibration(trial: Path, project: Path) -> Path:
    """The calibration file of ``trial``: nearest level from the trial up to ``project``."""
    trial, project = trial.resolve(), project.resolve()
    d = trial
    while True:
        for kind in _calibration_candidates(d):
            if len(kind) == 1:
                return kind[0]
            if len(kind) > 1:
                raise SessionError(
                    f"several calibration files: {', '.join(p.name for p in kind)}; name one with "
                    "--calibration", d)
        if d == project or project not in d.parents:
            break
        d = d.parent
    raise SessionError(
        "no calibration found (calibration/Calib*.toml, Calib*.toml or *.qca.txt in the trial "
        "folder or above it, up to the project)", trial)


def _find_config(trial: Path, project: Path) -> Path | None:
    d = trial.resolve()
    project = project.resolve()
    while True:
        if (d / "Config.toml").is_file():
            return d / "Config.toml"
        if d == project or project not in d.parents:
            return None
        d = d.parent


def find_trials(project: str | Path, calibration: str | Path | None = None) -> list[Pose2SimTrial]:
    """The trials of a Pose2Sim project or trial folder (see the module doc)."""
    project = Path(project)
    if not project.is_dir():
        raise SessionError("Pose2Sim project folder not found", project)
    roots: list[Path] = []
    if _is_trial(project):
        roots = [project]
    else:
        level = [project]
        for _ in range(_MAX_DEPTH):
            nxt = []
            for d in level:
                for sub in sorted(p for p in d.iterdir() if p.is_dir()):
                    if sub.name.lower() in _SKIP_DIRS or sub.name.startswith("."):
                        continue
                    (roots if _is_trial(sub) else nxt).append(sub)
            level = nxt
    if not roots:
        raise SessionError("no trial found (a trial is a folder with videos/ holding one video or "
                           "image folder per camera)", project)
    trials = []
    for r in roots:
        rel = r.resolve().relative_to(project.resolve())
        name = "_".join(rel.parts) if rel.parts else project.resolve().name
        cal = Path(calibration) if calibration is not None else find_calibration(r, project)
        trials.append(Pose2SimTrial(name, r, r / "videos", cal, _find_config(r, project)))
    return trials


def _config_values(path: Path | None) -> dict:
    if path is None:
        return {}
    try:
        d = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        log.warning("%s: cannot read (%s): ignored", path, exc)
        return {}
    proj = d.get("project", {}) if isinstance(d.get("project"), dict) else {}
    out = {}
    h = proj.get("participant_height")
    if isinstance(h, (int, float)) and not isinstance(h, bool) and 0.3 < h < 3.0:
        out["height_m"] = float(h)
    fr = proj.get("frame_rate")
    if isinstance(fr, (int, float)) and not isinstance(fr, bool) and fr > 0:
        out["fps"] = float(fr)
    return out


def import_pose2sim(project: str | Path, out: str | Path, mode: str = "link", fps: float | None = None,
                    up: str = "z", calibration: str | Path | None = None,
                    overwrite: bool = False) -> list[Path]:
    """Write one session per trial of a Pose2Sim project.

    ``out`` is the session when ``project`` is itself a trial, else the folder of the sessions
    ``out/<trial name>/``. Returns the session folders written.
    """
    from pfmocap.cameras.calibration import read_calibration
    from pfmocap.io.session import write_subject_toml

    project, out = Path(project), Path(out)
    trials = find_trials(project, calibration)
    single = len(trials) == 1 and trials[0].root.resolve() == project.resolve()
    written = []
    for t in trials:
        dst = out if single else out / t.name
        rig = read_calibration(t.calibration)
        cfg = _config_values(t.config)
        log.info("trial %s: videos %s, calibration %s", t.name, t.videos, t.calibration)
        create_session(dst, t.videos, rig, fps=fps if fps is not None else cfg.get("fps"), up=up,
                       mode=mode, overwrite=overwrite,
                       provenance={"importer": "pose2sim", "trial": str(t.root.resolve()),
                                   "calibration": str(t.calibration.resolve())})
        if "height_m" in cfg:
            write_subject_toml(dst / "subject.toml", {"height_m": cfg["height_m"]})
        written.append(dst)
    return written


def find_pose2d(folder: str | Path, cameras) -> dict[str, Path]:
    """The keypoint folder of each camera in a ``pose2d/`` folder: ``{camera: folder}``.

    A sub-folder ``<name>_json`` (or ``<name>``) belongs to the camera whose normalized name
    (:func:`pfmocap.io.create.normalize_camera_name`) is ``<name>``'s; cameras without one are
    left out (an empty dict when ``folder`` is not a folder).
    """
    folder = Path(folder)
    if not folder.is_dir():
        return {}
    by_name = {normalize_camera_name(c): c for c in cameras}
    out = {}
    for d in sorted(p for p in folder.iterdir() if p.is_dir()):
        stem = d.name[:-5] if d.name.lower().endswith("_json") else d.name
        cam = by_name.get(normalize_camera_name(stem))
        if cam is not None and cam not in out:
            out[cam] = d
    return out


_NUMBER = re.compile(r"(\d+)(?!.*\d)")


def pose2d_files(folder: str | Path) -> dict[int, Path]:
    """``{frame number: json file}`` of one camera's keypoint folder (the last number in the name)."""
    out = {}
    for p in sorted(Path(folder).glob("*.json")):
        m = _NUMBER.search(p.stem)
        if m is not None:
            out.setdefault(int(m.group(1)), p)
    return out


def read_openpose_people(path: str | Path) -> np.ndarray:
    """The people of one OpenPose json file: ``(N, K, 3)`` float (x, y, confidence; pixels).

    Raises
    ------
    SessionError
        When the file is not an OpenPose json (no ``people`` list, keypoints not triples).
    """
    path = Path(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
        people = [np.asarray(p["pose_keypoints_2d"], np.float64) for p in d["people"]]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise SessionError(f"not an OpenPose keypoint file ({exc.__class__.__name__}: {exc})", path) from None
    if not people:
        return np.zeros((0, 0, 3))
    k = {p.size for p in people}
    if len(k) != 1 or next(iter(k)) % 3:
        raise SessionError(f"OpenPose keypoints of unequal length or not (x, y, confidence) triples: {sorted(k)}",
                           path)
    return np.stack([p.reshape(-1, 3) for p in people])


def recorded_frame_shift(session_root: str | Path) -> int | None:
    """The ``[pose2d] frame_shift`` that ``pfmocap import pose2sim`` recorded in a session's
    ``import.toml`` (:mod:`pfmocap.observe.keypoint_sync`), or None (no file, no check, undecided)."""
    path = Path(session_root) / "import.toml"
    try:
        d = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return None
    v = d.get("pose2d", {}).get("frame_shift") if isinstance(d.get("pose2d"), dict) else None
    return int(v) if isinstance(v, int) and not isinstance(v, bool) else None


__all__ = ["Pose2SimTrial", "find_calibration", "find_pose2d", "find_trials", "import_pose2sim", "pose2d_files",
           "read_openpose_people", "recorded_frame_shift"]
