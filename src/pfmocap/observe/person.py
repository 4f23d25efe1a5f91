"""The learned person detector: 2D body landmarks AND the person mask from one model call.

MediaPipe Pose (the ``mediapipe`` 0.10.14 wheel, ``pose_landmark_full.tflite`` +
``pose_detection.tflite``, both shipped in the wheel: nothing is downloaded, ever) gives per
image the 33 BlazePose landmarks of ONE person and that person's segmentation mask. The
MediaPipe graph tracks over time (the region of the previous frame seeds the next), which keeps
it on the subject when other people walk through the background: use one
:class:`PersonDetector` per camera and feed it that camera's frames in order.

- :class:`PersonDetector` (context manager): ``detect(image_bgr) -> PersonObservation``.
- :func:`detect_session`: every camera and frame of a session, cached per camera and frame under
  :func:`person_camera_cache_dir` (``SESSION/cache/person/<cam>-<source>/NNNNNN.npz`` with the landmarks,
  ``NNNNNN.png`` with the mask as 0..255); :func:`read_person_mask` reads one cached mask.
- :func:`landmarks_to_joints`: the 33 landmarks -> pfmocap's 15 HumanEva joints by the one
  MediaPipe rule, :data:`pfmocap.body.landmarks.MEDIAPIPE_POSE`, in 2D or 3D.

Coordinates: pixel (0, 0) is the centre of the top-left pixel (the session-format convention;
MediaPipe's normalized x = 0 is the left image edge, so ``u = x * W - 0.5``).
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import warnings
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Self

import numpy as np

from pfmocap.body.landmarks import MEDIAPIPE_POSE
from pfmocap.errors import ConfigError, PfmocapError, SessionError, check_array

log = logging.getLogger(__name__)

#: The 33 BlazePose landmarks in MediaPipe's order (one definition:
#: :data:`pfmocap.body.landmarks.MEDIAPIPE_NAMES`).
LANDMARK_NAMES: tuple[str, ...] = MEDIAPIPE_POSE.names
N_LANDMARKS = len(LANDMARK_NAMES)

_L = {n: i for i, n in enumerate(LANDMARK_NAMES)}

_MODEL_FILES = ("modules/pose_landmark/pose_landmark_full.tflite",
                "modules/pose_detection/pose_detection.tflite")


@dataclass(frozen=True)
class PersonConfig:
    """Settings of the MediaPipe person detector (defaults here only).

    static_image_mode : False: track over the frames of a camera (faster, stays on the subject);
        True: detect the person anew in every image.
    model_complexity : 1 (``pose_landmark_full``, the only model the wheel ships; the others
        would be downloaded, which pfmocap never does).
    smooth : MediaPipe's temporal filters of landmarks and mask (off: per-frame observations,
        the tracker does the temporal part).
    min_detection_confidence, min_tracking_confidence : MediaPipe's thresholds in [0, 1].
    """

    static_image_mode: bool = False
    model_complexity: int = 1
    smooth: bool = False
    min_detection_confidence: float = 0.5
    min_tracking_confidence: float = 0.5

    def __post_init__(self):
        if self.model_complexity != 1:
            raise ConfigError(
                f"person: model_complexity must be 1 (the model shipped in the mediapipe wheel), "
                f"got {self.model_complexity!r}")
        for k in ("min_detection_confidence", "min_tracking_confidence"):
            v = getattr(self, k)
            if not 0.0 <= v <= 1.0:
                raise ConfigError(f"person: {k} must be in [0, 1], got {v!r}")


@dataclass(frozen=True)
class PersonObservation:
    """What the detector saw of the person in one image.

    Attributes
    ----------
    landmarks : (33, 2) float64 pixel coordinates (u, v) of :data:`LANDMARK_NAMES` in the full
        image (may lie outside it); NaN when no person was found.
    visibility : (33,) float32 in [0, 1], MediaPipe's visibility; 0 when no person was found.
    mask : (H, W) float32 person probability in [0, 1], or None (no person found, or not read).
    """

    landmarks: np.ndarray
    visibility: np.ndarray
    mask: np.ndarray | None = None

    def __post_init__(self):
        lm = check_array("landmarks", self.landmarks, (N_LANDMARKS, 2), "f")
        vis = check_array("visibility", self.visibility, (N_LANDMARKS,), "f")
        object.__setattr__(self, "landmarks", np.asarray(lm, np.float64))
        object.__setattr__(self, "visibility", np.asarray(vis, np.float32))
        if self.mask is not None:
            m = check_array("mask", self.mask, (None, None), "f")
            object.__setattr__(self, "mask", np.asarray(m, np.float32))

    @property
    def found(self) -> bool:
        """True when a person was detected."""
        return bool(np.all(np.isfinite(self.landmarks)))

    @classmethod
    def empty(cls, shape: tuple[int, int] | None = None) -> PersonObservation:
        """No person: NaN landmarks, zero visibility, no mask."""
        return cls(np.full((N_LANDMARKS, 2), np.nan), np.zeros(N_LANDMARKS, np.float32), None)


def _check_models() -> None:
    import mediapipe

    root = Path(mediapipe.__file__).parent
    missing = [f for f in _MODEL_FILES if not (root / f).is_file()]
    if missing:
        raise PfmocapError(
            f"the mediapipe package at {root} lacks {', '.join(missing)}; pfmocap does not download "
            "models: reinstall mediapipe==0.10.14 (make install)")


@contextlib.contextmanager
def _quiet_native_stderr():
    """Silence file descriptor 2 for a moment: MediaPipe's C++ side (TFLite, absl) prints
    informational lines there on the first call of every graph, which a user need not read.
    ``PFMOCAP_DEBUG=1`` keeps them."""
    if os.environ.get("PFMOCAP_DEBUG"):
        yield
        return
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):  # no real stderr (embedded, closed)
        yield
        return
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 2)
        os.close(devnull)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def _import_mediapipe():
    # MediaPipe's C++ side logs to stderr through glog/absl; keep it to errors
    os.environ.setdefault("GLOG_minloglevel", "2")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import mediapipe as mp
    return mp


class PersonDetector:
    """MediaPipe Pose for ONE camera (its graph tracks the person over that camera's frames).

    Use as a context manager (or call :meth:`close`)::

        with PersonDetector() as det:
            obs = det.detect(image_bgr)
    """

    def __init__(self, config: PersonConfig = PersonConfig()):
        self.config = config
        mp = _import_mediapipe()
        _check_models()
        self._pose = mp.solutions.pose.Pose(
            static_image_mode=config.static_image_mode,
            model_complexity=config.model_complexity,
            smooth_landmarks=config.smooth,
            enable_segmentation=True,
            smooth_segmentation=config.smooth,
            min_detection_confidence=config.min_detection_confidence,
            min_tracking_confidence=config.min_tracking_confidence,
        )
        self._first = True  # the graph's first call prints TFLite's start-up lines (silenced)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Release the MediaPipe graph."""
        if self._pose is not None:
            self._pose.close()
            self._pose = None

    def detect(self, image_bgr) -> PersonObservation:
        """Landmarks and mask of the person in one image.

        Parameters
        ----------
        image_bgr : (H, W, 3) uint8 BGR (OpenCV order).

        Returns
        -------
        PersonObservation, with ``mask`` (H, W) float32 when a person was found.
        """
        import cv2

        img = check_array("image_bgr", image_bgr, (None, None, 3), "u")
        if img.dtype != np.uint8:
            raise PfmocapError(f"image_bgr must be uint8, got {img.dtype}")
        if self._pose is None:
            raise PfmocapError("PersonDetector is closed")
        H, W = img.shape[:2]
        rgb = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_BGR2RGB)
        quiet = _quiet_native_stderr() if self._first else contextlib.nullcontext()
        with warnings.catch_warnings(), quiet:  # protobuf's deprecation notice on every call
            warnings.filterwarnings("ignore", message=r"SymbolDatabase\.GetPrototype", category=UserWarning)
            res = self._pose.process(rgb)
        self._first = False
        if res.pose_landmarks is None:
            return PersonObservation.empty()
        lm = res.pose_landmarks.landmark
        xy = np.array([(p.x, p.y) for p in lm], np.float64)
        uv = xy * np.array([W, H], np.float64) - 0.5
        vis = np.clip(np.array([p.visibility for p in lm], np.float32), 0.0, 1.0)
        mask = None
        if res.segmentation_mask is not None:
            mask = np.clip(np.asarray(res.segmentation_mask, np.float32), 0.0, 1.0)
        return PersonObservation(uv, vis, mask)


def landmarks_to_joints(landmarks, visibility=None):
    """The 15 HumanEva joints from BlazePose landmarks (2D pixels or 3D points), by the one
    MediaPipe rule :data:`pfmocap.body.landmarks.MEDIAPIPE_POSE` (the tracker's).

    Parameters
    ----------
    landmarks : (..., 33, D) float, D = 2 or 3; NaN = unknown.
    visibility : (..., 33) float, optional.

    Returns
    -------
    joints : (..., 15, D) float64 (NaN if a landmark the joint's rule reads is NaN).
    confidence : (..., 15) float64, the smallest visibility of a joint's landmarks (1 without
        ``visibility``; 0 where the joint is NaN).
    """
    lm = np.asarray(landmarks, np.float64)
    if lm.ndim < 2 or lm.shape[-2] != N_LANDMARKS or lm.shape[-1] not in (2, 3):
        check_array("landmarks", lm, (N_LANDMARKS, 2))  # raises the ShapeError
    if visibility is None:
        vis = np.ones(lm.shape[:-1], np.float64)
    else:
        vis = np.asarray(visibility, np.float64)
        if vis.shape != lm.shape[:-1]:
            check_array("visibility", vis, lm.shape[:-1])
    return MEDIAPIPE_POSE.to_joints(lm), MEDIAPIPE_POSE.joint_confidence(vis, lm)


# ---------------------------------------------------------------------------------- cache
def person_cache_dir(session) -> Path:
    """Root of the person-detector cache of a session: ``SESSION/cache/person``.

    The one place that names it: a session with a ``person_cache_dir`` attribute uses that, one
    with ``cache_path(kind)`` (the session's cache root, e.g. from ``--cache DIR``) uses
    ``cache_path("person")``.
    """
    custom = getattr(session, "person_cache_dir", None)
    if custom is not None:
        return Path(custom)
    if hasattr(session, "cache_path"):
        return Path(session.cache_path("person"))
    return Path(session.root) / "cache" / "person"


def _frame_stem(frame: int) -> str:
    return f"{int(frame):06d}"


#: Version of what this module writes to the person cache (part of its key): bump it when the
#: cached landmarks / masks change for the same inputs, config and mediapipe.
PERSON_CACHE_VERSION = "person-1"


def _mediapipe_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("mediapipe")
    except PackageNotFoundError:  # pragma: no cover - a dependency
        return "absent"


def _camera_files(session, cam: str) -> list[Path]:
    """The image inputs of one camera (its video, or its frame files)."""
    if getattr(session, "source", None) == "videos":
        return [Path(session.video_paths[cam])]
    if hasattr(session, "frame_path"):
        return [session.frame_path(cam, int(f)) for f in session.frame_indices]
    return []


def person_cache_key(session, cam: str, config: PersonConfig):
    """The :class:`pfmocap.io.cache.CacheKey` of one camera's person cache: the camera's frame
    files (or video), the detector settings, the mediapipe version and :data:`PERSON_CACHE_VERSION`."""
    from pfmocap.io.cache import CacheKey

    return CacheKey.build("person", f"{PERSON_CACHE_VERSION}+mediapipe-{_mediapipe_version()}",
                          {"detector": "mediapipe-pose", **asdict(config)},
                          {"frames": _camera_files(session, cam)}, root=getattr(session, "root", None))


def person_camera_cache_dir(session, cam: str) -> Path:
    """One camera's person cache: ``<person_cache_dir>/<cam>-<source>/`` (``<source>``:
    :func:`pfmocap.io.cache.source_slot` of the camera's video or frame files, i.e. their real
    paths), so sessions sharing one ``--cache DIR`` keep apart and a session re-imported from
    the same (linked) videos finds its detections again."""
    from pfmocap.io.cache import source_slot

    return person_cache_dir(session) / f"{cam}-{source_slot(_camera_files(session, cam))}"


def _cam_cache(session, cam: str, config: PersonConfig) -> Path:
    """The camera's cache folder (its manifest.json says what it holds); stale entries (other
    frames, settings or mediapipe) are deleted with one warning."""
    from pfmocap.io.cache import open_cache

    d = person_camera_cache_dir(session, cam)
    open_cache(d, person_cache_key(session, cam, config), "rebuild", entries=("[0-9]*.npz", "[0-9]*.png"))
    (d / "config.json").unlink(missing_ok=True)  # the manifest of earlier pfmocap versions
    return d


def _write_cached(d: Path, frame: int, obs: PersonObservation) -> None:
    import cv2

    stem = _frame_stem(frame)
    png = d / f"{stem}.png"
    if obs.mask is not None:
        if not cv2.imwrite(str(png), np.round(obs.mask * 255.0).astype(np.uint8)):
            raise SessionError(f"cannot write person mask of frame {frame}", png)
    elif png.exists():
        png.unlink()
    tmp = d / f"{stem}.tmp.npz"
    np.savez(tmp, landmarks=obs.landmarks, visibility=obs.visibility,
             has_mask=np.bool_(obs.mask is not None))
    tmp.replace(d / f"{stem}.npz")  # the npz last: its presence means the frame is complete


def _read_cached(d: Path, frame: int, with_mask: bool) -> PersonObservation | None:
    p = d / f"{_frame_stem(frame)}.npz"
    if not p.is_file():
        return None
    try:
        with np.load(p) as z:
            lm, vis, has_mask = z["landmarks"], z["visibility"], bool(z["has_mask"])
    except (OSError, ValueError, KeyError) as exc:
        log.warning("%s: unreadable cache entry (%s); recomputing", p, exc)
        return None
    mask = None
    if with_mask and has_mask:
        mask = _read_mask_png(d / f"{_frame_stem(frame)}.png")
        if mask is None:
            return None
    return PersonObservation(lm, vis, mask)


def _read_mask_png(p: Path) -> np.ndarray | None:
    import cv2

    m = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
    return None if m is None else m.astype(np.float32) / 255.0


@dataclass(frozen=True)
class SessionLandmarks:
    """Landmarks of every camera and frame of a session.

    Attributes
    ----------
    cameras : C camera names.
    frames : (F,) int64 absolute frame indices.
    landmarks : (C, F, 33, 2) float64 pixels; NaN where no person was found.
    visibility : (C, F, 33) float32; 0 where no person was found.
    """

    cameras: tuple[str, ...]
    frames: np.ndarray
    landmarks: np.ndarray
    visibility: np.ndarray

    @property
    def found(self) -> np.ndarray:
        """(C, F) bool: a person was found."""
        return np.all(np.isfinite(self.landmarks), axis=(-1, -2))

    def joints(self):
        """(C, F, 15, 2) pixel joints and (C, F, 15) confidences (:func:`landmarks_to_joints`)."""
        return landmarks_to_joints(self.landmarks, self.visibility)


class PersonObserver:
    """Cached person observations of a session, one live :class:`PersonDetector` per camera.

    ``observe(cam, frame)`` reads the cache or runs the camera's detector; the detector is
    restarted when a camera's frames do not come one after another (so a cached result only
    depends on the contiguous run of frames before it). Use as a context manager.
    """

    def __init__(self, session, config: PersonConfig = PersonConfig()):
        self.session = session
        self.config = config
        self._dirs: dict[str, Path] = {}
        self._dets: dict[str, tuple[PersonDetector, int]] = {}

    def cache_dir(self, cam: str) -> Path:
        """The camera's cache folder (checked against the configuration once)."""
        if cam not in self._dirs:
            self._dirs[cam] = _cam_cache(self.session, cam, self.config)
        return self._dirs[cam]

    def cached(self, cam: str, frame: int, with_mask: bool = True) -> PersonObservation | None:
        """The cached observation of one camera-frame, or None."""
        return _read_cached(self.cache_dir(cam), int(frame), with_mask)

    def observe(self, cam: str, frame: int, with_mask: bool = True, force: bool = False) -> PersonObservation:
        """The observation of one camera-frame: cached, else detected (and cached)."""
        frame = int(frame)
        if not force:
            obs = self.cached(cam, frame, with_mask)
            if obs is not None:
                return obs
        det, last = self._dets.get(cam, (None, None))
        if det is None or last != frame - 1:
            if det is not None:
                det.close()
            det = PersonDetector(self.config)
        obs = det.detect(self.session.read_frame(cam, frame))
        self._dets[cam] = (det, frame)
        _write_cached(self.cache_dir(cam), frame, obs)
        return obs

    def mask(self, cam: str, frame: int) -> np.ndarray:
        """(H, W) float32 person probability (zeros when no person was found)."""
        obs = self.observe(cam, frame)
        if obs.mask is not None:
            return obs.mask
        w, h = self.session.image_size(cam)
        return np.zeros((h, w), np.float32)

    def close(self) -> None:
        """Release the detectors."""
        for det, _ in self._dets.values():
            det.close()
        self._dets.clear()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def detect_session(session, config: PersonConfig = PersonConfig(), cameras=None, frames=None,
                   force: bool = False, progress: bool = False) -> SessionLandmarks:
    """Run the detector over the frames of a session's cameras; read / write the cache.

    Each camera gets its own :class:`PersonDetector`, fed the frames that are not cached yet in
    increasing order. The landmarks go to ``<cam folder>/NNNNNN.npz``
    (:func:`person_camera_cache_dir`), the mask to ``NNNNNN.png`` (0..255); the folder's
    ``manifest.json`` names the inputs and configuration, and a cache of other inputs or
    another configuration is recomputed.

    Parameters
    ----------
    session : a :class:`pfmocap.io.session.Session`.
    cameras : camera names (default all); frames : absolute frame indices (default all).
    force : recompute even what is cached.
    """
    cams = tuple(session.camera_names if cameras is None else (str(c) for c in cameras))
    idx = np.asarray(session.frame_indices if frames is None else list(frames), np.int64)
    C, F = len(cams), len(idx)
    lms = np.full((C, F, N_LANDMARKS, 2), np.nan)
    vis = np.zeros((C, F, N_LANDMARKS), np.float32)
    from pfmocap._progress import progress_bar

    with PersonObserver(session, config) as obs_:
        for ci, cam in enumerate(cams):
            order = np.argsort(idx, kind="stable")
            it = progress_bar(order, progress, desc=f"person {cam}", leave=False)
            n_lost = 0
            for fi in it:
                o = obs_.observe(cam, int(idx[fi]), with_mask=False, force=force)
                lms[ci, fi], vis[ci, fi] = o.landmarks, o.visibility
                n_lost += not o.found
            if n_lost:
                log.info("camera %s: no person found in %d of %d frames", cam, n_lost, F)
    return SessionLandmarks(cams, idx, lms, vis)


def detect_people(image_bgr, max_people: int = 3, config: PersonConfig = PersonConfig(),
                  detector: PersonDetector | None = None) -> list[PersonObservation]:
    """Up to ``max_people`` people in one image, most salient first (a single-person model run
    again with each person found painted out).

    The detector finds one person; its segmentation (dilated by 2 % of the image height) is
    filled with mid grey and the image searched again, until no person is found, the one found
    is one already found (landmarks within 10 % of its image height, median), or
    ``max_people`` are found. Overlapping people may be found as one. Every image is detected
    alone (``static_image_mode``).

    Parameters
    ----------
    image_bgr : (H, W, 3) uint8 BGR
    max_people : int >= 1
    config : the detector's settings (``static_image_mode`` is set)
    detector : a static-image :class:`PersonDetector` to reuse (else one is made and closed)

    Returns
    -------
    list of :class:`PersonObservation` (found ones only, with masks)
    """
    import cv2

    img = check_array("image_bgr", image_bgr, (None, None, 3), "u")
    if int(max_people) < 1:
        raise ValueError(f"detect_people: max_people must be >= 1, got {max_people}")
    own = detector is None
    det = PersonDetector(replace(config, static_image_mode=True)) if own else detector
    try:
        work = np.array(img, np.uint8, copy=True)
        H = work.shape[0]
        r = max(1, round(0.02 * H))
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        found: list[PersonObservation] = []
        while len(found) < int(max_people):
            obs = det.detect(work)
            if not obs.found:
                break
            if any(_same_person(obs, o) for o in found):
                break
            found.append(obs)
            if obs.mask is None:
                break
            region = cv2.dilate((obs.mask > 0.5).astype(np.uint8), kernel) > 0
            if not region.any():
                break
            work[region] = 128
        return found
    finally:
        if own:
            det.close()


def _same_person(a: PersonObservation, b: PersonObservation, min_visibility: float = 0.5) -> bool:
    """Landmarks within 10 % of the person's image height (median over the visible ones)."""
    ok = (a.visibility >= min_visibility) & (b.visibility >= min_visibility)
    if ok.sum() < 4:
        return False
    v = b.landmarks[ok, 1]
    h = max(float(v.max() - v.min()), 1.0)
    return float(np.median(np.linalg.norm(a.landmarks[ok] - b.landmarks[ok], axis=1))) < 0.1 * h


def read_person_observation(session, cam: str, frame: int, config: PersonConfig = PersonConfig(),
                            compute: bool = True) -> PersonObservation:
    """One camera-frame's observation with its mask: from the cache, else detected and cached.

    A frame detected here alone starts a fresh MediaPipe graph (no tracking from earlier
    frames): use :func:`detect_session` or a :class:`PersonObserver` for a sequence.
    """
    with PersonObserver(session, config) as po:
        obs = po.cached(cam, frame)
        if obs is None and not compute:
            raise SessionError(f"camera {cam}, frame {frame}: no cached person observation", po.cache_dir(cam))
        return obs if obs is not None else po.observe(cam, frame)


def read_person_mask(session, cam: str, frame: int, config: PersonConfig = PersonConfig()):
    """(H, W) float32 person probability of one camera-frame (zeros when no person was found)."""
    with PersonObserver(session, config) as po:
        return po.mask(cam, frame)


__all__ = [
    "LANDMARK_NAMES",
    "N_LANDMARKS",
    "PersonConfig",
    "PersonDetector",
    "PersonObservation",
    "PersonObserver",
    "SessionLandmarks",
    "detect_people",
    "detect_session",
    "landmarks_to_joints",
    "person_cache_dir",
    "person_camera_cache_dir",
    "read_person_mask",
    "read_person_observation",
]
