"""Foreground masks by background subtraction (per camera and frame), cached as PNGs.

Pipeline per image: normalized colour distance to a background model (per-pixel mean and
robust spread over several plates; one plate: a global noise estimate from the frame's own
residuals) -> shadow suppression (same chromaticity, darker by a bounded factor) ->
morphological open/close -> small-component removal -> filling of small holes only.
Without plates the background is the temporal median of sampled frames (logged once).

``SegmentConfig.method`` picks the source of the masks (the tracker records it in run.toml):

- ``"background"``: background subtraction only (plates, else the temporal median).
- ``"person"``: the learned person segmentation (:mod:`pfmocap.observe.person`, MediaPipe,
  offline) thresholded at ``person_threshold``: the tracked subject only, no plate needed.
- ``"both"``: background subtraction kept only within ``person_margin`` (a fraction of the image
  height) of the person mask, plus the pixels the model is sure of (``>= person_core``): the
  precise plate silhouette of the subject, without other people or moving objects away from it.
- ``"auto"`` (default): ``"background"`` for a camera with plates (precise, fast: the learned
  model only costs time there and is not more accurate on a plate session, see
  docs/architecture.md), ``"person"`` for one without (the temporal median of a real recording
  contains the person wherever they stood still, and every other person and moving object).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from pfmocap.errors import SessionError, ShapeError, check_array
from pfmocap.observe.person import PersonConfig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SegmentConfig:
    """Background subtraction settings (defaults here only).

    threshold : foreground when the RMS colour distance exceeds this many noise sigmas.
    min_sigma : floor of the noise sigma (grey levels).
    shadow_min_ratio, shadow_max_ratio : brightness ratio I/B range of a shadow.
    shadow_chroma : max difference of normalized chromaticity (r, g, b sum to 1) of a shadow.
    open_radius, close_radius : radii (px) of the elliptic open / close kernels (0: off).
    min_component_frac : components smaller than this fraction of the image are dropped.
    max_hole_frac : holes up to this fraction of the image are filled (larger ones kept).
    median_frames : frames sampled for the temporal-median background when there are no plates.
    method : "auto" | "background" | "person" | "both" (module doc).
    person_threshold : person probability above which a pixel is the person ("person", "both").
    person_margin : "both": background-subtraction pixels count up to this fraction of the image
        height away from the person mask.
    person_core : "both": person probability above which a pixel is foreground even where
        background subtraction misses it (> 1: never).
    person : the detector's settings (:class:`pfmocap.observe.person.PersonConfig`).
    """

    threshold: float = 2.5
    min_sigma: float = 3.0
    shadow_min_ratio: float = 0.4
    shadow_max_ratio: float = 0.95
    shadow_chroma: float = 0.03
    open_radius: int = 0
    close_radius: int = 2
    min_component_frac: float = 0.0005
    max_hole_frac: float = 0.002
    median_frames: int = 25
    method: Literal["auto", "background", "person", "both"] = "auto"
    person_threshold: float = 0.5
    person_margin: float = 0.01
    person_core: float = 0.9
    person: PersonConfig = field(default_factory=PersonConfig)

    def __post_init__(self):
        from pfmocap.errors import ConfigError

        if self.method not in ("auto", "background", "person", "both"):
            raise ConfigError(f"segment: method must be auto, background, person or both, got {self.method!r}")
        if not 0.0 < self.person_threshold < 1.0 or self.person_margin < 0 or self.person_core <= 0:
            raise ConfigError("segment: need 0 < person_threshold < 1, person_margin >= 0, person_core > 0")

        if not self.threshold > 0 or not self.min_sigma > 0:
            raise ConfigError("segment: threshold and min_sigma must be > 0")
        if not 0 < self.shadow_min_ratio <= self.shadow_max_ratio <= 1.0:
            raise ConfigError("segment: need 0 < shadow_min_ratio <= shadow_max_ratio <= 1")
        if self.open_radius < 0 or self.close_radius < 0 or self.median_frames < 1:
            raise ConfigError("segment: radii must be >= 0 and median_frames >= 1")


@dataclass(frozen=True)
class BackgroundModel:
    """Per-pixel background colour statistics.

    Attributes
    ----------
    mean : (H, W, 3) float32 background colour (BGR).
    spread : (H, W, 3) float32 robust per-pixel sigma, or None (single plate: the noise is
        estimated globally from each frame's residuals).
    """

    mean: np.ndarray
    spread: np.ndarray | None = None

    @classmethod
    def from_plates(cls, plates, min_sigma: float = SegmentConfig.min_sigma) -> BackgroundModel:
        """Model from a list of (H, W, 3) plates: mean and robust spread (>= 2 plates)."""
        if len(plates) == 0:
            raise ShapeError("plates: at least one background plate is needed")
        stack = np.stack([check_array(f"plate[{i}]", p, (None, None, 3)) for i, p in enumerate(plates)])
        stack = stack.astype(np.float32)
        if len(stack) == 1:
            return cls(stack[0])
        mean = stack.mean(axis=0)
        if len(stack) >= 5:
            med = np.median(stack, axis=0)
            spread = 1.4826 * np.median(np.abs(stack - med), axis=0)
        else:
            spread = stack.std(axis=0, ddof=1)
        floor = max(float(min_sigma), float(np.median(spread)))
        return cls(mean, np.maximum(spread, floor).astype(np.float32))


def estimate_background(frames) -> np.ndarray:
    """Temporal median of (H, W, 3) frames -> (H, W, 3) uint8 (the person moves, the scene not)."""
    stack = np.stack([check_array(f"frame[{i}]", f, (None, None, 3)) for i, f in enumerate(frames)])
    return np.median(stack, axis=0).round().astype(np.uint8)


def _global_sigma(diff: np.ndarray, min_sigma: float) -> np.ndarray:
    """Per-channel robust noise sigma of residuals (H, W, 3) (MAD; the person is < 50 %)."""
    d = diff.reshape(-1, 3)[:: max(1, diff.shape[0] * diff.shape[1] // 200_000)]
    med = np.median(d, axis=0)
    return np.maximum(1.4826 * np.median(np.abs(d - med), axis=0), min_sigma).astype(np.float32)


def raw_foreground(image, model: BackgroundModel, config: SegmentConfig = SegmentConfig()):
    """Colour-distance foreground and the shadow mask, before clean-up.

    Parameters
    ----------
    image : (H, W, 3) uint8 BGR.

    Returns
    -------
    fg : (H, W) bool (shadows already removed); shadow : (H, W) bool.
    """
    img = check_array("image", image, model.mean.shape).astype(np.float32)
    bg = model.mean
    diff = img - bg
    sigma = model.spread if model.spread is not None else _global_sigma(diff, config.min_sigma)
    dist = np.sqrt(np.mean((diff / sigma) ** 2, axis=2))
    changed = dist > config.threshold
    # shadow: darker by a bounded factor, same chromaticity
    bsum = bg.sum(axis=2) + 1e-3
    isum = img.sum(axis=2) + 1e-3
    ratio = isum / bsum
    chroma = np.abs(img / isum[..., None] - bg / bsum[..., None]).max(axis=2)
    shadow = changed & (ratio >= config.shadow_min_ratio) & (ratio <= config.shadow_max_ratio) & (
        chroma <= config.shadow_chroma)
    return changed & ~shadow, shadow


def clean_mask(mask, config: SegmentConfig = SegmentConfig()) -> np.ndarray:
    """Open, close, drop small components, fill small holes: (H, W) bool -> (H, W) bool."""
    import cv2

    m = check_array("mask", mask, (None, None)).astype(np.uint8)
    H, W = m.shape
    for radius, op in ((config.open_radius, cv2.MORPH_OPEN), (config.close_radius, cv2.MORPH_CLOSE)):
        if radius > 0:
            k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
            m = cv2.morphologyEx(m, op, k, borderType=cv2.BORDER_REPLICATE)
    min_area = config.min_component_frac * H * W
    n, lab, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    keep = np.zeros(n, bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_area
    out = keep[lab]
    # holes: background components not touching the border, small enough
    n, lab, stats, _ = cv2.connectedComponentsWithStats((~out).astype(np.uint8), connectivity=4)
    x, y, w, h, area = (stats[:, i] for i in range(5))
    inner = (x > 0) & (y > 0) & (x + w < W) & (y + h < H)
    fill = inner & (area <= config.max_hole_frac * H * W)
    fill[0] = False  # label 0 is the foreground itself
    out |= fill[lab]
    return out


def segment_image(image, model: BackgroundModel, config: SegmentConfig = SegmentConfig()) -> np.ndarray:
    """Foreground mask of one (H, W, 3) uint8 BGR image -> (H, W) bool."""
    fg, _ = raw_foreground(image, model, config)
    return clean_mask(fg, config)


def combine_person(fg, person, config: SegmentConfig = SegmentConfig()) -> np.ndarray:
    """The ``"both"`` rule: background foreground near the person, plus the person's sure pixels.

    Parameters
    ----------
    fg : (H, W) bool background-subtraction foreground (cleaned).
    person : (H, W) float person probability in [0, 1].

    Returns
    -------
    (H, W) bool, cleaned with :func:`clean_mask`.
    """
    import cv2

    f = check_array("fg", fg, (None, None))
    p = check_array("person", person, f.shape, "f")
    body = (p >= config.person_threshold).astype(np.uint8)
    r = round(config.person_margin * f.shape[0])
    if r > 0:
        body = cv2.dilate(body, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    out = (np.asarray(f, bool) & (body > 0)) | (p >= config.person_core)
    return clean_mask(out, config)


def person_foreground(person, config: SegmentConfig = SegmentConfig()) -> np.ndarray:
    """The ``"person"`` rule: (H, W) float probability -> (H, W) bool, cleaned."""
    p = check_array("person", person, (None, None), "f")
    return clean_mask(p >= config.person_threshold, config)


def iou(a, b) -> float:
    """Intersection over union of two (H, W) bool masks (1.0 when both are empty)."""
    a = np.asarray(a, bool)
    b = np.asarray(b, bool)
    u = np.count_nonzero(a | b)
    return 1.0 if u == 0 else np.count_nonzero(a & b) / u


#: Version of the masks this module writes (part of the cache key): bump it when the output of
#: :func:`segment_image` or of the background model changes for the same inputs and config.
MASKS_VERSION = "segment-1"


def mask_cache_key(session, config: SegmentConfig):
    """The :class:`pfmocap.io.cache.CacheKey` of a session's masks: every frame file (or video)
    and background plate (size + mtime), the resolved SegmentConfig (``method`` and the person
    detector's settings included), :data:`MASKS_VERSION` and, unless ``method`` is
    ``"background"``, the version of the person model (mediapipe)."""
    from pfmocap._config import to_dict
    from pfmocap.io.cache import CacheKey

    version = MASKS_VERSION
    if config.method != "background":
        from pfmocap.observe.person import _mediapipe_version

        version += f"+mediapipe-{_mediapipe_version()}"
    files = session.input_files() if hasattr(session, "input_files") else {}
    return CacheKey.build("masks", version, to_dict(config), files, root=session.root)


def mask_path(session, cam: str, frame: int) -> Path:
    """Cache path of one mask: ``<session.mask_cache_dir>/<cam>/NNNNNN.png``."""
    base = Path(getattr(session, "mask_cache_dir", Path(session.root) / "masks"))
    return base / cam / f"{int(frame):06d}.png"


class Segmenter:
    """Foreground masks of a session (``pfmocap.io.session.Session``), cached on disk.

    Background models are built lazily per camera: from the plates when there are any,
    else from the temporal median of ``config.median_frames`` sampled frames. The cache folder
    carries a manifest (:func:`mask_cache_key`): masks computed from other frames, plates,
    config or code are recomputed (``on_stale="rebuild"``, a warning) or refused
    (``"refuse"``, a :class:`~pfmocap.errors.CacheError`) on first use.
    """

    def __init__(self, session, config: SegmentConfig = SegmentConfig(), on_stale: str = "rebuild"):
        self.session = session
        self.config = config
        self.on_stale = on_stale
        self._models: dict[str, BackgroundModel] = {}
        self._median_logged = False
        self._cache_checked = False
        self._person = None
        self._methods: dict[str, str] = {}

    def check_cache(self) -> Path:
        """Validate (or rebuild) the mask cache against the current inputs once; its folder."""
        from pfmocap.io.cache import open_cache

        folder = Path(getattr(self.session, "mask_cache_dir", Path(self.session.root) / "masks"))
        if not self._cache_checked:
            open_cache(folder, mask_cache_key(self.session, self.config), self.on_stale)
            self._cache_checked = True
        return folder

    def model(self, cam: str) -> BackgroundModel:
        """The background model of camera ``cam``."""
        if cam not in self._models:
            plates = self.session.read_backgrounds(cam)
            if not plates:
                if not self._median_logged:
                    log.warning("%s: no background plates; using the temporal median of up to %d frames",
                                self.session.root, self.config.median_frames)
                    self._median_logged = True
                idx = np.asarray(self.session.frame_indices)
                pick = idx[np.unique(np.linspace(0, len(idx) - 1, min(len(idx), self.config.median_frames))
                                     .round().astype(int))]
                plates = [estimate_background([self.session.read_frame(cam, int(f)) for f in pick])]
            self._models[cam] = BackgroundModel.from_plates(plates, self.config.min_sigma)
        return self._models[cam]

    def method(self, cam: str) -> str:
        """The resolved method of camera ``cam``: ``"background"``, ``"person"`` or ``"both"``."""
        if cam not in self._methods:
            m = self.config.method
            if m == "auto":
                has = getattr(self.session, "has_background", None)
                plates = has(cam) if has is not None else bool(self.session.read_backgrounds(cam))
                m = "background" if plates else "person"
            self._methods[cam] = m
            if len(self._methods) == 1:
                log.info("%s: masks by %s (method %r)", self.session.root,
                         {"background": "background subtraction", "person": "the person model",
                          "both": "background subtraction near the person model"}[m], self.config.method)
        return self._methods[cam]

    def person_mask(self, cam: str, frame: int) -> np.ndarray:
        """(H, W) float32 person probability (:class:`pfmocap.observe.person.PersonObserver`, cached)."""
        return self._observer().mask(cam, frame)

    def _observer(self):
        if self._person is None:
            from pfmocap.observe.person import PersonObserver

            self._person = PersonObserver(self.session, self.config.person)
        return self._person

    def compute(self, cam: str, frame: int) -> np.ndarray:
        """(H, W) bool foreground of ``cam`` at ``frame`` by the camera's method (no mask cache)."""
        m = self.method(cam)
        if m == "person":
            return person_foreground(self.person_mask(cam, frame), self.config)
        fg = segment_image(self.session.read_frame(cam, frame), self.model(cam), self.config)
        if m == "both":
            obs = self._observer().observe(cam, frame)
            if obs.mask is None:  # no person found: the background subtraction alone
                log.info("camera %s, frame %d: no person found; background subtraction only", cam, frame)
            else:
                fg = combine_person(fg, obs.mask, self.config)
        return fg

    def close(self) -> None:
        """Release the person detectors (if any ran)."""
        if self._person is not None:
            self._person.close()
            self._person = None

    def mask(self, cam: str, frame: int, force: bool = False) -> np.ndarray:
        """(H, W) bool foreground of ``cam`` at ``frame``: read from the cache or computed + written."""
        import cv2

        self.check_cache()
        p = mask_path(self.session, cam, frame)
        if p.is_file() and not force:
            return _read_cached_mask(p, cam, frame)
        m = self.compute(cam, frame)
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SessionError(f"cannot create the mask cache ({exc.strerror}); "
                               "a read-only session needs --cache DIR", p.parent) from None
        if not cv2.imwrite(str(p), m.astype(np.uint8) * 255):
            raise SessionError(f"camera {cam}, frame {frame}: cannot write mask "
                               "(a read-only session needs --cache DIR)", p)
        return m

    def frame_masks(self, frame: int, force: bool = False) -> np.ndarray:
        """(C, Hmax, Wmax) bool foreground of every camera at ``frame`` (padded with False)."""
        return _stack_masks([self.mask(c, frame, force) for c in self.session.camera_names])

    def cached_frame_masks(self, frame: int) -> np.ndarray | None:
        """:meth:`frame_masks` of ``frame`` when every camera's mask is in the (already checked)
        cache, else None; reads files only (computes, writes and checks nothing: safe in a
        background thread while :meth:`frame_masks` runs on another frame)."""
        if not self._cache_checked:
            return None
        paths = [mask_path(self.session, c, frame) for c in self.session.camera_names]
        if not all(p.is_file() for p in paths):
            return None
        return _stack_masks([_read_cached_mask(p, c, frame) for p, c in zip(paths, self.session.camera_names)])


def _read_cached_mask(p: Path, cam: str, frame: int) -> np.ndarray:
    """(H, W) bool mask of a cached mask file."""
    import cv2

    m = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
    if m is None:
        raise SessionError(f"camera {cam}, frame {frame}: unreadable cached mask", p)
    return m > 127


def _stack_masks(ms: list) -> np.ndarray:
    """(C, Hmax, Wmax) bool of the (H, W) masks ``ms``, padded with False."""
    Hm = max(m.shape[0] for m in ms)
    Wm = max(m.shape[1] for m in ms)
    out = np.zeros((len(ms), Hm, Wm), bool)
    for i, m in enumerate(ms):
        out[i, :m.shape[0], :m.shape[1]] = m
    return out


@dataclass(frozen=True)
class CameraSegmentStats:
    """Per-camera summary: mean foreground fraction, mean IoU against ground truth (None if none),
    the resolved method and the mean seconds per mask computed (None when all were cached)."""

    camera: str
    frames: int
    foreground_fraction: float
    iou: float | None
    method: str = ""
    seconds: float | None = None


def segment_session(session, config: SegmentConfig = SegmentConfig(), force: bool = False,
                    frames=None, progress: bool = False, on_stale: str = "rebuild") -> list[CameraSegmentStats]:
    """Compute (or read cached) masks of every camera and frame; summarize per camera."""
    seg = Segmenter(session, config, on_stale)
    seg.check_cache()  # stale masks are gone before the loop tells computed from cached ones
    idx = list(session.frame_indices if frames is None else frames)
    stats = []
    it_cams = list(session.camera_names)
    for cam in it_cams:
        fr, ious = [], []
        from pfmocap._progress import progress_bar

        secs = []
        for f in progress_bar(idx, progress, desc=f"segment {cam}", leave=False):
            cached = mask_path(session, cam, int(f)).is_file() and not force
            t0 = time.perf_counter()
            m = seg.mask(cam, int(f), force)
            if not cached:
                secs.append(time.perf_counter() - t0)
            fr.append(m.mean())
            gt = session.read_gt_mask(cam, int(f))
            if gt is not None:
                ious.append(iou(m, gt))
        stats.append(CameraSegmentStats(cam, len(idx), float(np.mean(fr)) if fr else 0.0,
                                        float(np.mean(ious)) if ious else None, seg.method(cam),
                                        float(np.mean(secs)) if secs else None))
    seg.close()
    return stats
