"""Foreground masks by background subtraction (per camera and frame), cached as PNGs.

Pipeline per image: normalized colour distance to a background model (per-pixel mean and
robust spread over several plates; one plate: a global noise estimate from the frame's own
residuals) -> shadow suppression (same chromaticity, darker by a bounded factor) ->
morphological open/close -> small-component removal -> filling of small holes only.
Without plates the background is the temporal median of sampled frames (logged once).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pfmocap.errors import SessionError, ShapeError, check_array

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

    def __post_init__(self):
        from pfmocap.errors import ConfigError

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
    and background plate (size + mtime), the resolved SegmentConfig and :data:`MASKS_VERSION`."""
    from pfmocap._config import to_dict
    from pfmocap.io.cache import CacheKey

    files = session.input_files() if hasattr(session, "input_files") else {}
    return CacheKey.build("masks", MASKS_VERSION, to_dict(config), files, root=session.root)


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

    def mask(self, cam: str, frame: int, force: bool = False) -> np.ndarray:
        """(H, W) bool foreground of ``cam`` at ``frame``: read from the cache or computed + written."""
        import cv2

        self.check_cache()
        p = mask_path(self.session, cam, frame)
        if p.is_file() and not force:
            m = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
            if m is None:
                raise SessionError(f"camera {cam}, frame {frame}: unreadable cached mask", p)
            return m > 127
        m = segment_image(self.session.read_frame(cam, frame), self.model(cam), self.config)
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
        ms = [self.mask(c, frame, force) for c in self.session.camera_names]
        Hm = max(m.shape[0] for m in ms)
        Wm = max(m.shape[1] for m in ms)
        out = np.zeros((len(ms), Hm, Wm), bool)
        for i, m in enumerate(ms):
            out[i, :m.shape[0], :m.shape[1]] = m
        return out


@dataclass(frozen=True)
class CameraSegmentStats:
    """Per-camera summary: mean foreground fraction and mean IoU against ground truth (None if none)."""

    camera: str
    frames: int
    foreground_fraction: float
    iou: float | None


def segment_session(session, config: SegmentConfig = SegmentConfig(), force: bool = False,
                    frames=None, progress: bool = False, on_stale: str = "rebuild") -> list[CameraSegmentStats]:
    """Compute (or read cached) masks of every camera and frame; summarize per camera."""
    seg = Segmenter(session, config, on_stale)
    idx = list(session.frame_indices if frames is None else frames)
    stats = []
    it_cams = list(session.camera_names)
    for cam in it_cams:
        fr, ious = [], []
        from pfmocap._progress import progress_bar

        for f in progress_bar(idx, progress, desc=f"segment {cam}", leave=False):
            m = seg.mask(cam, int(f), force)
            fr.append(m.mean())
            gt = session.read_gt_mask(cam, int(f))
            if gt is not None:
                ious.append(iou(m, gt))
        stats.append(CameraSegmentStats(cam, len(idx), float(np.mean(fr)) if fr else 0.0,
                                        float(np.mean(ious)) if ious else None))
    return stats
