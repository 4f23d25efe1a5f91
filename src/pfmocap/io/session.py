"""Session folders: validate the whole folder once (``load_session``), then read frames lazily.

The folder layout is the contract in ``docs/session-format.md``. Everything wrong with a
session is reported as a :class:`~pfmocap.errors.SessionError` naming the file and the problem
(several problems collected into one message where that is cheap); a missing optional part is
one ``logging`` info line.
"""

from __future__ import annotations

import logging
import math
import re
import threading
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pfmocap._arrays import readonly
from pfmocap.errors import CalibrationError, SessionError, check_array
from pfmocap.io.joints import JointTable, read_joints_csv

log = logging.getLogger(__name__)

UP_AXES: dict[str, tuple[float, float, float]] = {
    "x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0),
    "-x": (-1.0, 0.0, 0.0), "-y": (0.0, -1.0, 0.0), "-z": (0.0, 0.0, -1.0),
}
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv")
_FRAME_RE = re.compile(r"^(\d{6})\.png$")
_SESSION_KEYS = ("fps", "up", "first", "count")
_MAX_LISTED = 5

#: Plausible human stature (m): subject.toml's height_m and the body model agree on it.
STATURE_RANGE_M = (0.5, 2.6)
#: Joints of one row spread wider than this (m, per axis) mean the table is not in metres
#: (a person spans < 3 m; centimetres and millimetres give > 30).
MAX_JOINT_SPAN_M = 10.0


@dataclass(frozen=True)
class OccluderRegion:
    """One image region of ``occluders.toml`` where a static object may hide the person.

    Attributes
    ----------
    camera : camera name.
    label : what the object is ("table", "door", ...).
    polygon : (N, 2) float64 pixel coordinates (x, y), N >= 3.
    """

    camera: str
    label: str
    polygon: np.ndarray

    def __post_init__(self):
        poly = check_array("polygon", self.polygon, (None, 2), "fiu")
        object.__setattr__(self, "polygon", readonly(poly, np.float64))


def frame_name(frame: int) -> str:
    """File name of an absolute frame index: ``000042.png``."""
    return f"{int(frame):06d}.png"


def _rel(root: Path, p: Path) -> str:
    try:
        return str(p.relative_to(root))
    except ValueError:
        return str(p)


def _exc_text(root: Path, exc: SessionError) -> str:
    """The message of ``exc`` with its path relative to the session root."""
    text = str(exc)
    if exc.path is not None and text.startswith(f"{exc.path}: "):
        return f"{_rel(root, exc.path)}: {text[len(str(exc.path)) + 2:]}"
    return text


def _listing(items: Iterable) -> str:
    items = list(items)
    shown = ", ".join(str(i) for i in items[:_MAX_LISTED])
    return shown + (f", ... ({len(items)} in all)" if len(items) > _MAX_LISTED else "")


def _load_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise SessionError("file not found", path) from None
    except tomllib.TOMLDecodeError as exc:
        raise SessionError(f"invalid TOML: {exc}", path) from None
    except UnicodeDecodeError as exc:
        raise SessionError(f"not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start}); "
                           "save it as UTF-8", path) from None
    except IsADirectoryError:
        raise SessionError("is a folder, expected a file", path) from None
    except OSError as exc:
        raise SessionError(f"cannot read: {exc.strerror or exc}", path) from None


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _check_session_values(fps, up, first, count) -> list[str]:
    problems = []
    if not _is_number(fps) or not math.isfinite(fps) or fps <= 0:
        problems.append(f"fps must be a number > 0, got {fps!r}")
    if up not in UP_AXES:
        problems.append(f"up must be one of {list(UP_AXES)}, got {up!r}")
    if not _is_int(first) or first < 0:
        problems.append(f"first must be an integer >= 0, got {first!r}")
    if not _is_int(count) or count <= 0:
        problems.append(f"count must be an integer > 0, got {count!r}")
    return problems


def _read_session_toml(path: Path) -> tuple[float, str, int, int]:
    d = _load_toml(path)
    if "fps" not in d:
        raise SessionError("missing required key 'fps'", path)
    if "count" not in d:
        raise SessionError("missing required key 'count' (number of frames)", path)
    unknown = sorted(set(d) - set(_SESSION_KEYS))
    if unknown:
        log.warning("%s: ignoring unknown key(s) %s", path, unknown)
    fps, up, first, count = d["fps"], d.get("up", "z"), d.get("first", 0), d["count"]
    problems = _check_session_values(fps, up, first, count)
    if problems:
        raise SessionError("; ".join(problems), path)
    return float(fps), str(up), int(first), int(count)


def _read_rig(path: Path):
    """The camera rig of ``calibration.toml``, via ``pfmocap.cameras.calibration.read_calibration``.

    ``Camera`` / ``CameraRig`` validate every camera (size, K, dist, R, t, unique names) and the
    reader names the file in those errors.
    """
    if not path.is_file():
        raise CalibrationError("file not found (calibration.toml is required)", path)
    from pfmocap.cameras.calibration import read_calibration

    try:
        return read_calibration(path)
    except SessionError:
        raise
    except (ValueError, KeyError, TypeError, IndexError) as exc:
        raise CalibrationError(f"invalid calibration: {exc}", path) from exc


def _cam_size(cam) -> tuple[int, int]:
    w, h = cam.size
    return int(w), int(h)


def _read_occluders(path: Path, names: list[str], out: list[str] | None = None) -> tuple[OccluderRegion, ...]:
    """Regions of ``occluders.toml``; problems go to ``out`` (prefixed by the file) or are raised."""
    d = _load_toml(path)
    problems: list[str] = []
    unknown = sorted(set(d) - {"region"})
    if unknown:
        problems.append(f"unknown top-level key(s) {unknown} (regions are [[region]] tables)")
    regions_raw = d.get("region", [])
    if not isinstance(regions_raw, list):
        raise SessionError("'region' must be an array of tables ([[region]])", path)
    regions = []
    for i, r in enumerate(regions_raw):
        where = f"region {i}"
        if not isinstance(r, dict):
            problems.append(f"{where}: not a table")
            continue
        extra = sorted(set(r) - {"camera", "label", "polygon"})
        if extra:
            problems.append(f"{where}: unknown key(s) {extra}")
        cam = r.get("camera")
        if not isinstance(cam, str):
            problems.append(f"{where}: 'camera' must be a camera name, got {cam!r}")
            continue
        if cam not in names:
            problems.append(f"{where}: unknown camera {cam!r} (cameras: {', '.join(names)})")
            continue
        label = r.get("label", f"region{i}")
        if not isinstance(label, str):
            problems.append(f"{where}: 'label' must be a string, got {label!r}")
            continue
        poly = r.get("polygon")
        try:
            arr = np.asarray(poly, dtype=np.float64)
        except (TypeError, ValueError):
            arr = np.zeros((0,))
        if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 3:
            problems.append(f"{where} ({cam}, {label}): 'polygon' must be a list of >= 3 [x, y] points")
            continue
        if not np.all(np.isfinite(arr)):
            problems.append(f"{where} ({cam}, {label}): polygon has non-finite coordinates")
            continue
        regions.append(OccluderRegion(cam, label, arr))
    _report(path, problems, out)
    return tuple(regions)


def _report(path: Path, problems: list[str], out: list[str] | None, name: str | None = None) -> None:
    if not problems:
        return
    if out is None:
        raise SessionError("; ".join(problems), path)
    out.extend(f"{name or path.name}: {q}" for q in problems)


def _read_subject(path: Path, out: list[str] | None = None) -> dict:
    d = _load_toml(path)
    problems: list[str] = []
    if "height_m" in d:
        h = d["height_m"]
        lo, hi = STATURE_RANGE_M
        if not _is_number(h) or not (lo <= h <= hi):
            problems.append(f"height_m must be a number between {lo} and {hi} (metres), got {h!r}")
    if "sex" in d and d["sex"] not in ("m", "f"):
        problems.append(f"sex must be 'm' or 'f', got {d['sex']!r}")
    _report(path, problems, out)
    return dict(d)


def _read_image(path: Path, flags: int):
    import cv2

    img = cv2.imread(str(path), flags)
    return img


@dataclass(frozen=True, repr=False)
class Session:
    """A validated session folder (see ``docs/session-format.md``); frames are read lazily.

    Build it with :func:`load_session`. ``read_frame`` on a ``videos/`` session keeps one open
    ``cv2.VideoCapture`` per camera and reads sequentially, seeking only when needed; call
    :meth:`close` (or use the session as a context manager) to release them.
    :meth:`prefetch_frame` decodes a frame's images ahead (from a background thread; a lock per
    camera serializes the reads of one camera).
    """

    root: Path
    fps: float
    up: str
    first: int
    count: int
    rig: Any
    source: str  # "frames" or "videos"
    occluders: tuple[OccluderRegion, ...] = ()
    init_joints: JointTable | None = None
    subject: dict = field(default_factory=dict)
    groundtruth: JointTable | None = None
    background_paths: dict = field(default_factory=dict, repr=False)
    gt_mask_cameras: tuple[str, ...] = ()
    video_paths: dict = field(default_factory=dict, repr=False)
    cache_dir: Path | None = None
    _captures: dict = field(default_factory=dict, repr=False, compare=False)
    _memo: dict = field(default_factory=dict, init=False, repr=False, compare=False)
    #: per camera: the read lock, and the (frame, image) decoded ahead by :meth:`prefetch_frame`
    _locks: dict = field(default_factory=dict, init=False, repr=False, compare=False)
    _ahead: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __repr__(self) -> str:
        return (f"Session(root={str(self.root)!r}, fps={self.fps:g}, up={self.up!r}, first={self.first}, "
                f"count={self.count}, cameras={list(self.camera_names)}, source={self.source!r}, "
                f"occluders={len(self.occluders)}, backgrounds={self.has_backgrounds}, "
                f"groundtruth={self.groundtruth is not None})")

    # ---- geometry and indices -------------------------------------------------------------
    @property
    def camera_names(self) -> tuple[str, ...]:
        """Camera names in calibration order."""
        return tuple(str(n) for n in self.rig.names)

    @property
    def up_vector(self) -> np.ndarray:
        """(3,) float64 unit vector of the world up axis."""
        return np.array(UP_AXES[self.up], dtype=np.float64)

    @property
    def frame_indices(self) -> np.ndarray:
        """(F,) int64 absolute frame indices ``first .. first + count - 1``."""
        return np.arange(self.first, self.first + self.count, dtype=np.int64)

    @property
    def has_backgrounds(self) -> bool:
        """True when every camera has at least one background plate."""
        return all(self.background_paths.get(n) for n in self.camera_names)

    def has_background(self, cam: str | int) -> bool:
        """True when camera ``cam`` has at least one background plate."""
        return bool(self.background_paths.get(self._cam(cam)))

    @property
    def has_gt_masks(self) -> bool:
        """True when ``groundtruth/masks/`` has a folder for every camera."""
        return set(self.gt_mask_cameras) == set(self.camera_names)

    @property
    def cache_root(self) -> Path:
        """Folder of every cache of this session: ``--cache DIR`` or ``SESSION/cache``."""
        return Path(self.cache_dir) if self.cache_dir is not None else self.root / "cache"

    def cache_path(self, kind: str) -> Path:
        """Folder of one cache (``masks``, ``person``, ...): ``<cache_root>/<kind>``."""
        return self.cache_root / kind

    @property
    def mask_cache_dir(self) -> Path:
        """Folder for cached foreground masks: ``<cache_root>/masks/<source>/<cam>/NNNNNN.png``.

        ``<source>`` (:func:`pfmocap.io.cache.source_slot`): the resolved real paths of the
        frame files or videos and plates, and the frame range (a temporal-median background
        depends on it), so sessions sharing one ``--cache DIR`` keep apart and a session
        re-imported from the same (linked) videos finds its masks again.
        """
        slot = self._memo.get("mask_source")
        if slot is None:  # once per session: mask_path asks for every mask
            from pfmocap.io.cache import source_slot

            files = self.input_files()
            slot = source_slot(files["frames"] + files["plates"], {"first": self.first, "count": self.count})
            self._memo["mask_source"] = slot
        return self.cache_path("masks") / slot

    @property
    def person_cache_dir(self) -> Path:
        """Folder of the person-detector cache: ``<cache_root>/person``."""
        return self.cache_path("person")

    def input_files(self) -> dict[str, list[Path]]:
        """The image inputs of the session: ``{"frames": [...], "plates": [...]}`` (frame files or
        videos in camera order, then the background plates); for cache keys and OUT identity."""
        if self.source == "videos":
            frames = [Path(self.video_paths[n]) for n in self.camera_names]
        else:
            frames = [self.frame_path(n, int(f)) for n in self.camera_names for f in self.frame_indices]
        plates = [Path(p) for n in self.camera_names for p in self.background_paths.get(n, ())]
        return {"frames": frames, "plates": plates}

    def occluders_for(self, cam: str | int) -> tuple[OccluderRegion, ...]:
        """The occluder regions of one camera."""
        name = self._cam(cam)
        return tuple(r for r in self.occluders if r.camera == name)

    def image_size(self, cam: str | int) -> tuple[int, int]:
        """(width, height) of camera ``cam``."""
        return _cam_size(self.rig.cameras[self.camera_names.index(self._cam(cam))])

    # ---- reading --------------------------------------------------------------------------
    def _cam(self, cam: str | int) -> str:
        names = self.camera_names
        if isinstance(cam, (int, np.integer)) and not isinstance(cam, bool):
            if not 0 <= int(cam) < len(names):
                raise SessionError(f"camera index {cam} out of range (0..{len(names) - 1})", self.root)
            return names[int(cam)]
        if cam not in names:
            raise SessionError(f"unknown camera {cam!r} (cameras: {', '.join(names)})", self.root)
        return str(cam)

    def _check_frame(self, name: str, frame: int) -> int:
        f = int(frame)
        if not self.first <= f < self.first + self.count:
            raise SessionError(
                f"camera {name}: frame {f} outside the session range "
                f"{self.first}..{self.first + self.count - 1}", self.root
            )
        return f

    def frame_path(self, cam: str | int, frame: int) -> Path:
        """Path of ``frames/<cam>/NNNNNN.png`` (frames/ sessions)."""
        return self.root / "frames" / self._cam(cam) / frame_name(frame)

    def _lock(self, name: str) -> threading.Lock:
        lock = self._locks.get(name)
        return lock if lock is not None else self._locks.setdefault(name, threading.Lock())

    def read_frame(self, cam: str | int, frame: int) -> np.ndarray:
        """The (H, W, 3) uint8 BGR image of camera ``cam`` (name or index) at absolute ``frame``
        (the image :meth:`prefetch_frame` decoded, when it did: handed over, not copied, so a
        second read of that frame decodes it again, as without prefetching)."""
        name = self._cam(cam)
        f = self._check_frame(name, frame)
        with self._lock(name):
            ahead = self._ahead.get(name)
            if ahead is not None and ahead[0] == f:
                del self._ahead[name]
                return ahead[1]
            return self._decode(name, f)

    def prefetch_frame(self, frame: int) -> None:
        """Decode every camera's image of absolute ``frame`` ahead of its :meth:`read_frame` (run
        from a background thread while the current frame is tracked; the images are the same).

        A video is read only where its open capture stands exactly at ``frame`` (the next frame
        of a sequential read), so the reads stay in order and no seek is added; a camera whose frame
        cannot be read is skipped (its ``read_frame`` raises as without prefetching). The image
        is kept (one frame per camera) until it is read or another frame is prefetched.
        """
        for name in self.camera_names:
            f = self._check_frame(name, frame)
            with self._lock(name):
                ahead = self._ahead.get(name)
                if ahead is not None and ahead[0] == f:
                    continue
                if self.source == "videos":
                    entry = self._captures.get(name)
                    if entry is None or entry[1] != f - self.first:
                        continue  # not open, or standing elsewhere: reading now would seek
                try:
                    img = self._decode(name, f)
                except SessionError:
                    continue
                self._ahead[name] = (f, img)

    def _decode(self, name: str, f: int) -> np.ndarray:
        """Read and check one image (the caller holds the camera's lock)."""
        if self.source == "videos":
            img = self._read_video_frame(name, f)
            where = self.video_paths[name]
        else:
            import cv2

            where = self.frame_path(name, f)
            img = _read_image(where, cv2.IMREAD_COLOR)
            if img is None:
                raise SessionError(f"camera {name}, frame {f}: missing or unreadable image", where)
        w, h = self.image_size(name)
        if img.shape[:2] != (h, w):
            raise SessionError(
                f"camera {name}, frame {f}: image is {img.shape[1]}x{img.shape[0]}, "
                f"calibration says {w}x{h}", where
            )
        if img.dtype != np.uint8:
            img = np.clip(img, 0, 255).astype(np.uint8)
        return img

    def _read_video_frame(self, name: str, frame: int) -> np.ndarray:
        import cv2

        path = self.video_paths[name]
        idx = frame - self.first
        entry = self._captures.get(name)
        if entry is None:
            cap = cv2.VideoCapture(str(path))
            if not cap.isOpened():
                raise SessionError(f"camera {name}: cannot open video", path)
            entry = [cap, 0]
            self._captures[name] = entry
        cap, pos = entry
        if idx != pos:
            if pos < idx <= pos + 16:  # short skip forward: grab, exact and cheap
                while pos < idx and cap.grab():
                    pos += 1
            else:
                cap.set(cv2.CAP_PROP_POS_FRAMES, idx)
                pos = idx
        ok, img = cap.read()
        if not ok or img is None:
            entry[1] = -1  # unknown position: seek next time
            raise SessionError(f"camera {name}, frame {frame}: cannot read video frame {idx}", path)
        entry[1] = pos + 1
        if img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        return img

    def iter_frames(self, frame: int) -> list[np.ndarray]:
        """The images of every camera at absolute ``frame``: a list of (H, W, 3) uint8 BGR."""
        return [self.read_frame(n, frame) for n in self.camera_names]

    def read_backgrounds(self, cam: str | int) -> list[np.ndarray]:
        """The background plates of camera ``cam``: a list of (H, W, 3) uint8 BGR (empty if none)."""
        import cv2

        name = self._cam(cam)
        out = []
        for p in self.background_paths.get(name, ()):
            img = _read_image(p, cv2.IMREAD_COLOR)
            if img is None:
                raise SessionError(f"camera {name}: unreadable background image", p)
            out.append(img)
        return out

    read_background = read_backgrounds  # architecture.md spelling

    def read_gt_mask(self, cam: str | int, frame: int) -> np.ndarray | None:
        """The (H, W) bool ground-truth silhouette of ``cam`` at ``frame``, or None if there is none."""
        import cv2

        name = self._cam(cam)
        f = self._check_frame(name, frame)
        p = self.root / "groundtruth" / "masks" / name / frame_name(f)
        if not p.is_file():
            return None
        m = _read_image(p, cv2.IMREAD_GRAYSCALE)
        if m is None:
            raise SessionError(f"camera {name}, frame {f}: unreadable mask image", p)
        w, h = self.image_size(name)
        if m.shape != (h, w):
            raise SessionError(
                f"camera {name}, frame {f}: mask is {m.shape[1]}x{m.shape[0]}, calibration says {w}x{h}", p
            )
        return m > 127

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_captures"] = {}  # open video captures do not pickle; reopened on demand
        state["_locks"] = {}
        state["_ahead"] = {}
        return state

    def __setstate__(self, state):
        for k, v in state.items():
            object.__setattr__(self, k, v)

    def close(self) -> None:
        """Release the open video captures."""
        for name, (cap, _) in list(self._captures.items()):
            with self._lock(name):
                cap.release()
        self._captures.clear()
        self._ahead.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _not_cameras(where: str, found: Iterable[str], names: list[str], problems: list[str]) -> None:
    """A problem naming the ``found`` folders / files that are no camera of the calibration."""
    extra = [n for n in found if n not in names]
    if extra:
        problems.append(f"{where}{extra} are not cameras of calibration.toml ({names})")


def _scan_frames(root: Path, names: list[str], first: int, count: int, problems: list[str]):
    frames_dir = root / "frames"
    present = sorted(p.name for p in frames_dir.iterdir() if p.is_dir())
    missing = [n for n in names if n not in present]
    if missing:
        problems.append(f"frames/: missing camera folder(s) {missing} (calibration cameras: {names})")
    _not_cameras("frames/: folder(s) ", present, names, problems)
    expected = set(range(first, first + count))
    for n in names:
        if n in missing:
            continue
        got = set()
        for p in (frames_dir / n).iterdir():
            m = _FRAME_RE.match(p.name)
            if m:
                got.add(int(m.group(1)))
        if got == expected:
            continue
        lack = sorted(expected - got)
        over = sorted(got - expected)
        msg = f"frames/{n}: {len(got)} frames, session.toml says count = {count} from first = {first}"
        if lack:
            msg += f"; missing {_listing(frame_name(f) for f in lack)}"
        if over:
            msg += f"; outside the range {_listing(frame_name(f) for f in over)}"
        problems.append(msg)


def _scan_videos(root: Path, names: list[str], count: int, rig, problems: list[str]) -> dict:
    import cv2

    vdir = root / "videos"
    found: dict[str, Path] = {}
    for p in sorted(vdir.iterdir()):
        if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES:
            if p.stem in found and found[p.stem].suffix.lower() == ".mp4":
                continue
            found[p.stem] = p
    missing = [n for n in names if n not in found]
    if missing:
        problems.append(f"videos/: no video for camera(s) {missing} (expected videos/<cam>.mp4)")
    _not_cameras("videos/: video(s) ", found, names, problems)
    for cam in rig.cameras:
        n = str(cam.name)
        if n not in found:
            continue
        p = found[n]
        cap = cv2.VideoCapture(str(p))
        try:
            if not cap.isOpened():
                problems.append(f"{_rel(root, p)}: cannot open video")
                continue
            nf = round(cap.get(cv2.CAP_PROP_FRAME_COUNT))
            vw = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
            vh = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        finally:
            cap.release()
        if nf != count:
            problems.append(f"{_rel(root, p)}: {nf} frames, session.toml says count = {count}")
        w, h = _cam_size(cam)
        if (vw, vh) != (w, h):
            problems.append(f"{_rel(root, p)}: video is {vw}x{vh}, calibration says {w}x{h} for camera {n}")
    return found


def _check_image(root: Path, p: Path, size: tuple[int, int], problems: list[str], where: str = "") -> None:
    """Problem if the image ``p`` is unreadable or not ``size = (w, h)`` (``where`` ends the message)."""
    import cv2

    img = _read_image(p, cv2.IMREAD_UNCHANGED)
    w, h = size
    if img is None:
        problems.append(f"{_rel(root, p)}: unreadable image")
    elif img.shape[:2] != (h, w):
        problems.append(
            f"{_rel(root, p)}: image is {img.shape[1]}x{img.shape[0]}, calibration says {w}x{h}{where}"
        )


def _scan_backgrounds(root: Path, rig, problems: list[str]) -> dict:
    bdir = root / "background"
    names = [str(n) for n in rig.names]
    if not bdir.is_dir():
        log.info("%s: no background/ folder: foreground masks come from the frames themselves", root)
        return {}
    paths: dict[str, list[Path]] = {}
    for p in sorted(bdir.iterdir()):
        if p.is_file() and p.suffix.lower() == ".png":
            paths.setdefault(p.stem, []).append(p)
        elif p.is_dir():
            paths.setdefault(p.name, []).extend(sorted(q for q in p.iterdir() if q.suffix.lower() == ".png"))
    _not_cameras("background/: ", paths, names, problems)
    for cam in rig.cameras:
        n = str(cam.name)
        if not paths.get(n):
            log.info("%s: camera %s has no background plate", root, n)
            continue
        for p in paths[n]:
            _check_image(root, p, _cam_size(cam), problems)
    return {n: tuple(paths.get(n, ())) for n in names}


def _check_table_range(table: JointTable, path: str, first: int, count: int, problems: list[str]) -> None:
    if len(table) == 0:
        problems.append(f"{path}: no rows")
        return
    pos = np.asarray(table.positions)
    span = np.zeros(len(table))
    for i, row in enumerate(pos):
        known = row[np.all(np.isfinite(row), axis=1)]
        if len(known) >= 2:
            span[i] = float(np.max(known.max(axis=0) - known.min(axis=0)))
    if span.max() > MAX_JOINT_SPAN_M:
        i = int(np.argmax(span))
        unit = "millimetres" if span[i] > 300 else "centimetres" if span[i] > 30 else "another unit"
        problems.append(
            f"{path}: the joints of frame {int(table.frames[i])} span {span[i]:.1f} m: the table looks like "
            f"{unit}; joint tables are in metres"
        )
    out = table.frames[(table.frames < first) | (table.frames >= first + count)]
    if out.size:
        problems.append(
            f"{path}: frame(s) {_listing(out.tolist())} outside the session range {first}..{first + count - 1}"
        )


def _read_optional(root: Path, name: str, read, default, problems: list[str], without: str):
    """``read(ROOT/name)`` for an optional part; a missing one logs what is done ``without`` it.

    A :class:`SessionError` reading it goes to ``problems`` (relative to the root) and gives
    ``default``, like a missing part, so that every problem of the folder is collected.
    """
    p = root / name
    if not p.is_file():
        log.info("%s: no %s: %s", root, name, without)
        return default
    try:
        return read(p)
    except SessionError as exc:
        problems.append(_exc_text(root, exc))
        return default


def load_session(path: str | Path, cache_dir: str | Path | None = None) -> Session:
    """Validate a whole session folder and return a :class:`Session`.

    Parameters
    ----------
    path : the session folder (layout in ``docs/session-format.md``).
    cache_dir : the folder of the session's caches (default ``SESSION/cache``; masks go to
        ``<cache_dir>/masks``): ``--cache DIR`` for a read-only session.

    Raises
    ------
    SessionError
        Naming the file and the problem (several problems collected where cheap);
        :class:`CalibrationError` for ``calibration.toml``.
    """
    root = Path(path)
    if not root.is_dir():
        raise SessionError("session folder not found", root)
    fps, up, first, count = _read_session_toml(root / "session.toml")
    rig = _read_rig(root / "calibration.toml")
    names = [str(n) for n in rig.names]
    problems: list[str] = []

    # ---- images: frames/ or videos/ -------------------------------------------------------
    video_paths: dict[str, Path] = {}
    if (root / "frames").is_dir():
        source = "frames"
        if (root / "videos").is_dir():
            log.info("%s: both frames/ and videos/ exist: reading frames/", root)
        _scan_frames(root, names, first, count, problems)
        if not problems:
            for cam in rig.cameras:
                n = str(cam.name)
                _check_image(root, root / "frames" / n / frame_name(first), _cam_size(cam), problems,
                             f" for camera {n}")
    elif (root / "videos").is_dir():
        source = "videos"
        video_paths = _scan_videos(root, names, count, rig, problems)
    else:
        raise SessionError("neither frames/ nor videos/ exists (one of them is required)", root)

    # ---- optional parts -------------------------------------------------------------------
    backgrounds = _scan_backgrounds(root, rig, problems)

    def joints(p: Path) -> JointTable:
        table = read_joints_csv(p)
        _check_table_range(table, _rel(root, p), first, count, problems)
        return table

    occluders: tuple[OccluderRegion, ...] = _read_optional(
        root, "occluders.toml", lambda p: _read_occluders(p, names, problems), (), problems,
        "no blocking layer (every pixel counts)")
    init_joints = _read_optional(root, "init_joints.csv", joints, None, problems,
                                 "pfmocap track starts from the person detector's triangulated landmarks")
    subject: dict = _read_optional(root, "subject.toml", lambda p: _read_subject(p, problems), {},
                                   problems, "body size from default proportions")
    groundtruth = _read_optional(root, "groundtruth/joints.csv", joints, None, problems,
                                 "no evaluation against ground truth")

    gt_mask_cameras: tuple[str, ...] = ()
    mdir = root / "groundtruth" / "masks"
    if mdir.is_dir():
        present = sorted(q.name for q in mdir.iterdir() if q.is_dir())
        _not_cameras("groundtruth/masks/: ", present, names, problems)
        gt_mask_cameras = tuple(n for n in names if n in present)
    else:
        log.info("%s: no groundtruth/masks/: no silhouette evaluation", root)

    if problems:
        if len(problems) == 1:
            raise SessionError(problems[0], root)
        raise SessionError(
            f"{len(problems)} problems:\n" + "\n".join(f"  - {q}" for q in problems), root
        )
    return Session(
        root=root, fps=fps, up=up, first=first, count=count, rig=rig, source=source,
        occluders=occluders, init_joints=init_joints, subject=subject, groundtruth=groundtruth,
        background_paths=backgrounds, gt_mask_cameras=gt_mask_cameras, video_paths=video_paths,
        cache_dir=None if cache_dir is None else Path(cache_dir),
    )


# ---- writers (used by synth and tests; load_session round-trips what they write) ----------

def write_session_toml(root: str | Path, fps: float, up: str = "z", first: int = 0, count: int = 1) -> Path:
    """Write ``ROOT/session.toml`` (creating ROOT); values are validated like ``load_session`` does."""
    import tomli_w

    root = Path(root)
    fps_v = float(fps) if _is_number(fps) else fps
    first_v = int(first) if isinstance(first, np.integer) else first
    count_v = int(count) if isinstance(count, np.integer) else count
    problems = _check_session_values(fps_v, up, first_v, count_v)
    if problems:
        raise SessionError("; ".join(problems), root / "session.toml")
    root.mkdir(parents=True, exist_ok=True)
    p = root / "session.toml"
    p.write_text(tomli_w.dumps({"fps": fps_v, "up": up, "first": first_v, "count": count_v}))
    return p


def write_occluders_toml(path: str | Path, regions: Iterable) -> Path:
    """Write ``occluders.toml`` from :class:`OccluderRegion` objects or dicts (camera, label, polygon)."""
    import tomli_w

    out = []
    for r in regions:
        if isinstance(r, dict):
            r = OccluderRegion(r["camera"], r.get("label", f"region{len(out)}"), np.asarray(r["polygon"]))
        out.append({"camera": r.camera, "label": r.label,
                     "polygon": [[float(x), float(y)] for x, y in r.polygon]})
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(tomli_w.dumps({"region": out}))
    return p


def write_subject_toml(path: str | Path, subject: dict) -> Path:
    """Write ``subject.toml`` (e.g. ``{"height_m": 1.78, "sex": "m"}``)."""
    import tomli_w

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    clean = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in subject.items()}
    p.write_text(tomli_w.dumps(clean))
    return p


def _write_png(p: Path, img: np.ndarray) -> Path:
    import cv2

    p.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(p), img):
        raise SessionError("cannot write image", p)
    return p


def write_frame_png(root: str | Path, cam: str, frame: int, img) -> Path:
    """Write ``ROOT/frames/<cam>/NNNNNN.png``.

    Parameters
    ----------
    img : (H, W, 3) uint8 BGR
    """
    a = check_array("img", img, (None, None, 3), "u")
    return _write_png(Path(root) / "frames" / str(cam) / frame_name(frame), a)


def write_background_png(root: str | Path, cam: str, img, index: int | None = None) -> Path:
    """Write ``ROOT/background/<cam>.png`` (or ``background/<cam>/NNNNNN.png`` when ``index`` is given).

    Parameters
    ----------
    img : (H, W, 3) uint8 BGR
    """
    a = check_array("img", img, (None, None, 3), "u")
    root = Path(root)
    p = root / "background" / f"{cam}.png" if index is None else root / "background" / str(cam) / frame_name(index)
    return _write_png(p, a)


def write_gt_mask_png(root: str | Path, cam: str, frame: int, mask) -> Path:
    """Write ``ROOT/groundtruth/masks/<cam>/NNNNNN.png`` as 0/255.

    Parameters
    ----------
    mask : (H, W) bool
    """
    m = check_array("mask", mask, (None, None), "b")
    return _write_png(Path(root) / "groundtruth" / "masks" / str(cam) / frame_name(frame),
                      m.astype(np.uint8) * 255)


__all__ = [
    "MAX_JOINT_SPAN_M",
    "STATURE_RANGE_M",
    "UP_AXES",
    "OccluderRegion",
    "Session",
    "frame_name",
    "load_session",
    "write_background_png",
    "write_frame_png",
    "write_gt_mask_png",
    "write_occluders_toml",
    "write_session_toml",
    "write_subject_toml",
]
