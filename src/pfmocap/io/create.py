"""Create a session folder from videos (or image folders) and a calibration.

``create_session(out, sources, rig)`` writes ``session.toml``, ``calibration.toml`` and
``videos/<cam>.<ext>`` (linked or copied) or ``frames/<cam>/NNNNNN.png`` per
``docs/session-format.md``, plus ``import.toml`` saying where everything came from and what was
changed. It is the one writer behind ``pfmocap session new`` and ``pfmocap import pose2sim``.

Rules (each applied change is one log line):

- **Cameras <-> sources**: a source (video file stem or image folder name) belongs to the
  calibration camera of the same name after normalization (case, separators and leading zeros of
  numbers ignored: ``cam01`` = ``cam_01`` = ``Cam-1``); when names do not match but the counts do,
  sources and cameras are paired in sorted order (Pose2Sim's own rule). The session's camera
  names are the source names.
- **Image size** (:func:`reconcile_size`): the video (image) decides. A size equal up to a
  common scale factor scales the intrinsics; otherwise a difference of at most
  :data:`MAX_PAD_PX` pixels per axis is either a **letterbox** or codec padding / cropping.
  Letterbox: the calibrated image scaled to fit the video (one factor, aspect kept) and centred
  between black bands, recognized by the first frame: the bands the fit leaves (e.g. 1088x1920
  -> 1080x1906 in a 1080x1920 video: 7 rows top and bottom) are black and the rows inside them
  are not; the intrinsics are scaled and shifted by the band. Else padding / cropping at the
  right and bottom edge (1080 <-> 1088 = 68 x 16): the intrinsics are kept (pixel coordinates
  from the top-left corner unchanged) and only the size is replaced; anything else is an error.
- **Frames**: every camera must have the same number of frames (videos: an error; image
  folders: the common first frames are used, one log line); fps from the videos unless given.
"""

from __future__ import annotations

import logging
import os
import re
import shutil
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pfmocap.errors import SessionError
from pfmocap.io.session import VIDEO_SUFFIXES, frame_name, write_session_toml

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
#: Largest size difference (px, per axis) taken as codec padding / cropping (see module doc).
MAX_PAD_PX = 16
MODES = ("link", "copy")


@dataclass(frozen=True)
class VideoSource:
    """One camera's images: a video file or a folder of image files.

    Attributes
    ----------
    name : the camera name in the session (the file stem / folder name).
    path : the video file or the image folder.
    size : (width, height) of its images.
    count : number of frames.
    fps : frame rate of a video (None for image folders or when unknown).
    images : the image files of a folder, in frame order (empty for a video).
    """

    name: str
    path: Path
    size: tuple[int, int]
    count: int
    fps: float | None = None
    images: tuple[Path, ...] = ()

    @property
    def is_video(self) -> bool:
        return not self.images


def _natural_key(p: Path):
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", p.name)]


def probe_video(path: str | Path, name: str | None = None) -> VideoSource:
    """Size, frame count and fps of one video file (from its header)."""
    import cv2

    path = Path(path)
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise SessionError("cannot open video", path)
        w = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        h = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        n = round(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        fps = float(cap.get(cv2.CAP_PROP_FPS))
    finally:
        cap.release()
    if w <= 0 or h <= 0 or n <= 0:
        raise SessionError(f"video reports size {w}x{h} and {n} frames", path)
    return VideoSource(name or path.stem, path, (w, h), n, fps if fps > 0 else None)


def probe_image_folder(path: str | Path, name: str | None = None) -> VideoSource:
    """The image files of a folder (natural sort order), the size of the first one."""
    import cv2

    path = Path(path)
    files = sorted((p for p in path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES),
                   key=_natural_key)
    if not files:
        raise SessionError(f"no image files ({', '.join(IMAGE_SUFFIXES)})", path)
    img = cv2.imread(str(files[0]), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise SessionError("unreadable image", files[0])
    return VideoSource(name or path.name, path, (int(img.shape[1]), int(img.shape[0])), len(files),
                       None, tuple(files))


def first_image(source: VideoSource):
    """The first frame of a source (H, W, 3) uint8 BGR, or None when it cannot be read."""
    import cv2

    if source.is_video:
        cap = cv2.VideoCapture(str(source.path))
        try:
            ok, img = cap.read()
        finally:
            cap.release()
        return img if ok else None
    return cv2.imread(str(source.images[0]), cv2.IMREAD_COLOR)


def find_sources(folder: str | Path) -> list[VideoSource]:
    """The cameras of a folder: its video files, else its sub-folders holding images."""
    folder = Path(folder)
    if not folder.is_dir():
        raise SessionError("video folder not found", folder)
    vids: dict[str, Path] = {}
    for p in sorted(folder.iterdir()):
        if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES:
            if p.stem in vids:
                raise SessionError(f"two videos for camera {p.stem!r}: {vids[p.stem].name}, {p.name}", folder)
            vids[p.stem] = p
    if vids:
        return [probe_video(p, n) for n, p in vids.items()]
    dirs = [p for p in sorted(folder.iterdir(), key=_natural_key)
            if p.is_dir() and any(q.suffix.lower() in IMAGE_SUFFIXES for q in p.iterdir())]
    if not dirs:
        raise SessionError(f"no videos ({', '.join(VIDEO_SUFFIXES)}) and no folders of images", folder)
    return [probe_image_folder(p) for p in dirs]


def normalize_camera_name(name: str) -> str:
    """``Cam_01`` -> ``cam1``: lower case, no separators, numbers without leading zeros."""
    s = re.sub(r"[^0-9a-z]", "", str(name).lower())
    return re.sub(r"\d+", lambda m: str(int(m.group())), s)


def match_cameras(rig, sources: list[VideoSource], where: Path | None = None) -> list[tuple]:
    """Pair calibration cameras with sources: [(camera, source), ...] in the sources' order."""
    cams = list(rig.cameras)
    by_norm: dict[str, list] = {}
    for c in cams:
        by_norm.setdefault(normalize_camera_name(c.name), []).append(c)
    pairs = []
    for s in sources:
        hit = by_norm.get(normalize_camera_name(s.name), [])
        if len(hit) != 1:
            break
        pairs.append((hit[0], s))
    if len(pairs) == len(sources) and len({id(c) for c, _ in pairs}) == len(pairs):
        if len(pairs) < len(cams):
            unused = [c.name for c in cams if all(c is not p for p, _ in pairs)]
            log.info("calibration camera(s) %s have no video: left out", unused)
        return pairs
    if len(sources) != len(cams):
        raise SessionError(
            f"{len(sources)} video sources ({', '.join(s.name for s in sources)}) but "
            f"{len(cams)} calibrated cameras ({', '.join(c.name for c in cams)}), and the names "
            "do not match", where)
    srt_s = sorted(sources, key=lambda s: _natural_key(Path(s.name)))
    srt_c = sorted(cams, key=lambda c: _natural_key(Path(c.name)))
    log.warning("camera names do not match the sources: paired in sorted order %s",
                ", ".join(f"{c.name}={s.name}" for c, s in zip(srt_c, srt_s, strict=True)))
    order = {s.name: i for i, s in enumerate(sources)}
    return sorted(zip(srt_c, srt_s, strict=True), key=lambda cs: order[cs[1].name])


#: A letterbox band is black: its mean (brightest channel, 0..255) below this, and the rows /
#: columns inside it at least :data:`LETTERBOX_CONTRAST` brighter.
LETTERBOX_DARK = 30.0
LETTERBOX_CONTRAST = 15.0


def letterbox_fit(cal_size, size) -> tuple[float, float, float]:
    """``(scale, pad_x, pad_y)``: the calibrated image (``cal_size``) scaled to fit ``size``
    (aspect kept) and centred; ``pad_*`` the width of each band (pixels, may be fractional)."""
    (cw, ch), (w, h) = (tuple(float(v) for v in cal_size), tuple(float(v) for v in size))
    f = min(w / cw, h / ch)
    return f, 0.5 * (w - f * cw), 0.5 * (h - f * ch)


def is_letterboxed(image, cal_size) -> bool:
    """Whether ``image`` (H, W[, 3]) holds the calibrated image (``cal_size``) letterboxed: the
    bands of :func:`letterbox_fit` (at least 2 px) are black (mean < :data:`LETTERBOX_DARK`; the
    row / column at a band's inner edge is left out, a codec blurs it) and the image just inside
    them is not (:data:`LETTERBOX_CONTRAST` brighter)."""
    img = np.asarray(image, np.float64)
    g = img.max(axis=2) if img.ndim == 3 else img
    h, w = g.shape
    _, px, py = letterbox_fit(cal_size, (w, h))
    bands = []
    for pad, n, axis in ((py, h, 0), (px, w, 1)):
        k = int(np.floor(pad)) - 1  # full band rows / columns without the blurred inner edge
        if pad < 1.0:
            continue
        if k < 1:
            return False
        line = g.mean(axis=1 - axis)  # (n,) mean per row (axis 0) or column (axis 1)
        bands.append((line[:k], line[k + 2:2 * k + 2]))  # top / left band and inside it
        bands.append((line[n - k:], line[n - 2 * k - 2:n - k - 2]))  # bottom / right
    if not bands:
        return False
    return all(b.mean() < LETTERBOX_DARK and inner.mean() >= b.mean() + LETTERBOX_CONTRAST
               for b, inner in bands)


def letterboxed_camera(cam, size):
    """The camera of its image scaled to fit ``size`` and centred (:func:`letterbox_fit`):
    ``x' = f (x + 0.5) - 0.5 + pad`` per axis (pixel-centre convention)."""
    f, px, py = letterbox_fit(cam.size, size)
    K = np.array(cam.K, np.float64)
    K[0, 0] *= f
    K[1, 1] *= f
    K[0, 1] *= f
    K[0, 2] = f * (K[0, 2] + 0.5) - 0.5 + px
    K[1, 2] = f * (K[1, 2] + 0.5) - 0.5 + py
    return cam.replace(K=K, size=(int(size[0]), int(size[1])))


def reconcile_size(cam, size: tuple[int, int], image=None):
    """The camera for images of ``size = (w, h)`` (the rule in the module doc).

    ``image``: a frame of the video (H, W[, 3]), to recognize a letterbox (without it a small
    difference is taken as padding / cropping).

    Returns ``(camera, how)`` with ``how`` one of ``"same"``, ``"scaled"``, ``"letterboxed"``,
    ``"padded"``; raises :class:`~pfmocap.errors.CalibrationError` when the sizes are not
    compatible.
    """
    from pfmocap.errors import CalibrationError

    w, h = (int(v) for v in size)
    cw, ch = (int(v) for v in cam.size)
    if (w, h) == (cw, ch):
        return cam, "same"
    sx, sy = w / cw, h / ch
    if abs(sx - sy) <= 0.005 * max(sx, sy) and abs(sx - 1.0) > 0.02:
        return cam.scaled(2.0 / (sx + sy)).replace(size=(w, h)), "scaled"  # scaled(f): 1/f size
    if abs(w - cw) <= MAX_PAD_PX and abs(h - ch) <= MAX_PAD_PX:
        if image is not None and tuple(np.shape(image)[1::-1]) == (w, h) and is_letterboxed(image, (cw, ch)):
            return letterboxed_camera(cam, (w, h)), "letterboxed"
        return cam.replace(size=(w, h)), "padded"
    raise CalibrationError(
        f"camera {cam.name}: images are {w}x{h}, the calibration is for {cw}x{ch} (neither a common "
        f"scale nor padding of <= {MAX_PAD_PX} px): calibrate at the video size")


def _link_or_copy(src: Path, dst: Path, mode: str) -> str:
    dst.parent.mkdir(parents=True, exist_ok=True)
    if dst.is_symlink() or dst.exists():
        dst.unlink()
    if mode == "link":
        try:
            os.symlink(src.resolve(), dst)
            return "link"
        except OSError as exc:  # a file system without symbolic links
            log.warning("cannot link %s (%s): copying", dst, exc)
    shutil.copy2(src, dst)
    return "copy"


def _write_images(src: VideoSource, root: Path, first: int, count: int, mode: str) -> str:
    import cv2

    d = root / "frames" / src.name
    d.mkdir(parents=True, exist_ok=True)
    how = mode
    for i, p in enumerate(src.images[:count]):
        dst = d / frame_name(first + i)
        if p.suffix.lower() == ".png":
            how = _link_or_copy(p, dst, mode)
            continue
        img = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if img is None:
            raise SessionError(f"camera {src.name}: unreadable image", p)
        if dst.is_symlink() or dst.exists():
            dst.unlink()
        if not cv2.imwrite(str(dst), img):
            raise SessionError("cannot write image", dst)
        how = "converted to png"
    return how


def create_session(out: str | Path, sources: list[VideoSource] | str | Path, rig, fps: float | None = None,
                   up: str = "z", mode: str = "link", overwrite: bool = False,
                   provenance: Mapping | None = None) -> Path:
    """Write a session folder ``out`` from camera sources and a calibrated rig.

    Parameters
    ----------
    sources : the cameras' :class:`VideoSource` list, or a folder for :func:`find_sources`.
    rig : a :class:`~pfmocap.cameras.camera.CameraRig` (any format pfmocap reads).
    fps : frame rate; default from the videos (they must agree).
    up : the world up axis of the calibration.
    mode : ``"link"`` (symbolic links to the videos / png images) or ``"copy"``.
    overwrite : replace a session already at ``out`` (its cache is kept).
    provenance : extra entries for ``import.toml``.

    Returns the session folder; it passes :func:`pfmocap.io.session.load_session`.
    """
    import tomli_w

    from pfmocap.cameras.calibration import write_calibration_toml
    from pfmocap.cameras.camera import CameraRig

    if mode not in MODES:
        raise SessionError(f"mode must be one of {MODES}, got {mode!r}")
    out = Path(out)
    if not isinstance(sources, list):
        sources = find_sources(sources)
    if (out / "session.toml").exists() and not overwrite:
        raise SessionError("a session already exists here (overwrite it with --force)", out)
    pairs = match_cameras(rig, sources, out)

    # frames
    counts = {s.name: s.count for _, s in pairs}
    count = min(counts.values())
    if len(set(counts.values())) > 1:
        listing = ", ".join(f"{n}: {c}" for n, c in counts.items())
        if any(s.is_video for _, s in pairs):
            raise SessionError(f"the videos have different frame counts ({listing}); trim them to one "
                               "length", out)
        log.warning("image folders have different frame counts (%s): using the first %d", listing, count)
    # fps
    if fps is None:
        rates = sorted({round(s.fps, 3) for _, s in pairs if s.fps})
        if not rates:
            raise SessionError("the frame rate is unknown (image folders): give --fps", out)
        if rates[-1] - rates[0] > 0.01 * rates[-1]:
            raise SessionError(f"the videos have different frame rates {rates}: give --fps", out)
        fps = float(np.median([s.fps for _, s in pairs if s.fps]))
    # sizes
    cams, changed = [], []
    for cam, s in pairs:
        first = None if tuple(cam.size) == tuple(s.size) else first_image(s)
        c, how = reconcile_size(cam, s.size, first)
        cams.append(c.replace(name=s.name))
        if how != "same":
            why = {"padded": "padding / cropping at the right or bottom edge: intrinsics kept",
                   "scaled": "same aspect: intrinsics scaled",
                   "letterboxed": "scaled to fit between black bands (letterbox, seen in the first frame): "
                                  "intrinsics scaled and shifted"}[how]
            changed.append(f"{s.name} {cam.size[0]}x{cam.size[1]} -> {s.size[0]}x{s.size[1]} ({why})")
    if changed:
        log.warning("%s: calibration sizes differ from the videos, the video size is used (rule: "
                    "pfmocap.io.create.reconcile_size): %s", out, "; ".join(changed))
    new_rig = CameraRig(tuple(cams))

    for sub in ("videos", "frames"):
        if (out / sub).is_dir() and overwrite:
            shutil.rmtree(out / sub)
    out.mkdir(parents=True, exist_ok=True)
    write_session_toml(out, fps=float(fps), up=up, first=0, count=int(count))
    write_calibration_toml(out / "calibration.toml", new_rig)
    hows = set()
    for _, s in pairs:
        if s.is_video:
            hows.add(_link_or_copy(s.path, out / "videos" / f"{s.name}{s.path.suffix.lower()}", mode))
        else:
            hows.add(_write_images(s, out, 0, count, mode))
    how_text = "/".join(sorted(hows))
    log.info("%s: %d cameras, %d frames at %g fps; images %s", out, len(pairs), count, fps, how_text)
    prov = {
        "images": how_text,
        "sources": {s.name: str(s.path.resolve()) for _, s in pairs},
        "calibration_cameras": {s.name: str(c.name) for c, s in pairs},
        "size_changes": changed,
    }
    prov.update(dict(provenance or {}))
    (out / "import.toml").write_text(tomli_w.dumps(prov))
    return out


def record_import(root: str | Path, key: str, value) -> Path:
    """Add (or replace) one entry of a session's ``import.toml`` (e.g. a check made after the import).

    Raises
    ------
    SessionError
        When the session has no readable ``import.toml``.
    """
    import tomllib

    import tomli_w

    path = Path(root) / "import.toml"
    try:
        d = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise SessionError(f"cannot read ({exc.__class__.__name__}: {exc})", path) from None
    d[str(key)] = value
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(tomli_w.dumps(d))
    tmp.replace(path)
    return path


__all__ = [
    "IMAGE_SUFFIXES",
    "MAX_PAD_PX",
    "VideoSource",
    "create_session",
    "find_sources",
    "first_image",
    "is_letterboxed",
    "letterbox_fit",
    "letterboxed_camera",
    "match_cameras",
    "normalize_camera_name",
    "probe_image_folder",
    "probe_video",
    "reconcile_size",
    "record_import",
]
