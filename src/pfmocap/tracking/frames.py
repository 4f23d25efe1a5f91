"""Coordinate frames and per-frame observations of a session, as the tracker sees them.

The body model is z-up. A session whose world ``up`` is another axis is tracked in a
*model frame* ``X_m = A X_w`` with ``A`` a rotation taking the world up axis to +z; cameras
are re-expressed there (``R' = R A^T``) and joints are rotated back on output.

:class:`FrameObservation` is one frame's observation (masks, prepared silhouettes, images),
built once per frame and shared by every score of that frame (:class:`FrameCache`).
"""

from __future__ import annotations

import logging
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from pfmocap.cameras.arrays import CameraArrays
from pfmocap.errors import SessionError
from pfmocap.observe.blocking import BlockingLayer
from pfmocap.observe.segment import SegmentConfig, Segmenter
from pfmocap.observe.silhouette import ObservationFrame

log = logging.getLogger(__name__)

#: ``ObservationSource.keypoints(reference=PREVIOUS)``: check against the last healthy estimate.
PREVIOUS = object()

_UP = {"x": (0, 1.0), "y": (1, 1.0), "z": (2, 1.0), "-x": (0, -1.0), "-y": (1, -1.0), "-z": (2, -1.0)}


def world_to_model(up: str) -> np.ndarray:
    """(3, 3) rotation ``A`` with ``A @ up_world = (0, 0, 1)`` (identity for ``"z"``)."""
    if up not in _UP:
        raise SessionError(f"unknown up axis {up!r}; expected one of {sorted(_UP)}")
    axis, sign = _UP[up]
    # cyclic permutation bringing `axis` to z, then a 180 deg turn about x for negative axes
    perm = {0: [1, 2, 0], 1: [2, 0, 1], 2: [0, 1, 2]}[axis]
    A = np.eye(3)[perm]
    if sign < 0:
        A = np.diag([1.0, -1.0, -1.0]) @ A
    return A


def model_cameras(rig, A: np.ndarray) -> CameraArrays:
    """The rig's cameras as stacked arrays in the model frame (``R' = R A^T``)."""
    return rig.arrays().transformed(A)


class ObservationSource:
    """Foreground masks and the blocking layer of every frame of a session.

    ``masks = "segment"``: background subtraction (cached under the session's mask cache);
    ``"groundtruth"``: the session's ``groundtruth/masks`` (synthetic sessions, ablations).
    ``observation``: the layers (:data:`pfmocap.tracking.appearance.OBSERVATIONS`); ``shape``
    has no blocking layer. ``appearance``: the run's
    :class:`~pfmocap.tracking.appearance.AppearanceLayer` (set by the tracker once the body is
    known; None: no colour term).
    """

    def __init__(self, session, masks: str = "segment", segment: SegmentConfig | None = None,
                 observation: str = "static"):
        self.session = session
        self.kind = masks
        self.observation = observation
        self.appearance = None
        if masks == "groundtruth" and not session.has_gt_masks:
            raise SessionError("masks = 'groundtruth' but the session has no groundtruth/masks",
                               session.root)
        self.segmenter = Segmenter(session, segment or SegmentConfig()) if masks == "segment" else None
        self.detections = None  # a DetectedJoints (set by the tracker): the keypoints of a frame
        # world joints of the last estimate the silhouettes called healthy (set by the tracker):
        # detections far from it are another person (HealthConfig.other_person_ratio)
        self.subject_joints = None
        self.other_person_ratio = 0.0
        self.min_confidence = 0.5
        self._other_views: set[str] = set()
        sizes = np.array([session.image_size(c) for c in session.camera_names])
        regions = [(r.camera, r.polygon) for r in session.occluders]
        self.blocking = BlockingLayer.static(session.camera_names, sizes, regions)
        self._pool: ThreadPoolExecutor | None = None
        self._ahead = None  # (frame, Future of the frame's masks or None)

    def prefetch(self, frame: int, images: bool) -> None:
        """Start reading ``frame``'s foreground masks (when they are read from files: the mask
        cache or ground truth, never segmented here) and, with ``images``, its camera images
        (:meth:`pfmocap.io.session.Session.prefetch_frame`) in a background thread, so the
        next :meth:`foreground` / image read of that frame finds them: the same arrays, read
        while this frame is tracked (``engine.prefetch``)."""
        frame = int(frame)
        if self._ahead is not None and self._ahead[0] == frame:
            return
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="pfmocap-prefetch")
        self._ahead = (frame, self._pool.submit(self._read_ahead, frame, images))

    def _read_ahead(self, frame: int, images: bool):
        if self.segmenter is not None:
            fg = self.segmenter.cached_frame_masks(frame)
        else:
            fg = self._foreground(frame)
        if images:
            self._images_ahead(frame)
        return fg

    def prefetch_images(self, frame: int):
        """Try reading ``frame``'s images ahead again (after a :meth:`prefetch` that found a video
        capture not yet at that frame, e.g. before the current frame's images were read); returns
        the background job's Future."""
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="pfmocap-prefetch")
        return self._pool.submit(self._images_ahead, int(frame))

    def _images_ahead(self, frame: int) -> None:
        try:
            self.session.prefetch_frame(frame)
        except SessionError:  # read (and raised) again where the images are needed
            pass

    def close(self) -> None:
        """Wait for a read ahead in flight and stop the background thread (if one ran)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        self._ahead = None

    def keypoints(self, frame: int, reference=PREVIOUS):
        """The detector's 2D joints of ``frame``, ``(uv (C, 15, 2), confidence (C, 15))``, with
        a view's left/right exchange undone and the views of another person dropped (confidence
        0), or None without a detector.

        ``reference``: the (15, 3) world joints the detections are checked against
        (:func:`pfmocap.tracking.health.other_person_views`); by default the subject's last
        healthy estimate (``subject_joints``); None: every view as detected.
        """
        from pfmocap.tracking.health import other_person_views, repair_left_right

        if self.detections is None:
            return None
        uv, conf = self.detections.joints_2d(frame)
        ref = self.subject_joints if reference is PREVIOUS else reference
        if ref is None:
            return uv, conf
        uv, conf, _ = repair_left_right(self.session.rig, ref, uv, conf, self.min_confidence)
        if self.other_person_ratio <= 0:
            return uv, conf
        other = other_person_views(self.session.rig, ref, uv, conf, self.other_person_ratio, self.min_confidence)
        names = self.session.camera_names
        for c in np.flatnonzero(other):
            if names[c] not in self._other_views:
                log.info("frame %d: camera %s: the detected person is not the tracked subject (farther than "
                         "%.2f of its height from the estimate): its landmarks are not used while that lasts",
                         frame, names[c], self.other_person_ratio)
        self._other_views = {names[c] for c in np.flatnonzero(other)}
        return uv, np.where(other[:, None], 0.0, conf)

    def foreground(self, frame: int) -> np.ndarray:
        """(C, H, W) bool foreground masks of ``frame`` (padded to the largest camera)."""
        out = None
        if self._ahead is not None and self._ahead[0] == int(frame):
            fut = self._ahead[1]
            self._ahead = None
            out = fut.result()  # an error of the read is raised here, as without prefetching
        if out is None:
            out = self._foreground(frame)
        if not out.any() and getattr(self, "_unobserved", None) != frame:
            self._unobserved = frame  # once per frame (a frame is scored more than once)
            log.warning("frame %d: no foreground in any camera: this frame's pose is not observed "
                        "(its error 0 means nothing)", frame)
        return out

    def _foreground(self, frame: int) -> np.ndarray:
        if self.segmenter is not None:
            return self.segmenter.frame_masks(frame)
        block = self.blocking.mask
        out = np.zeros(block.shape, bool)
        for c, cam in enumerate(self.session.camera_names):
            m = self.session.read_gt_mask(cam, frame)
            if m is None:
                raise SessionError(f"camera {cam}, frame {frame}: ground-truth mask missing",
                                   self.session.root)
            out[c, :m.shape[0], :m.shape[1]] = m
        return out


class FrameObservation:
    """Everything the likelihood sees of one frame, built ONCE per frame and shared.

    The masks are read (or segmented) on first use and kept; the silhouette observation (its
    bit rows) is prepared on first use and kept, so every score of the frame (the strategy's
    layers, the estimate's score, the first frame's anchor, overlays) uses the same arrays.
    An extra likelihood term (appearance, ...) adds its own per-frame data here as another
    cached property (e.g. the camera ``images``), and its score in
    :func:`pfmocap.tracking.scoring.make_score`.

    Parameters
    ----------
    source : ObservationSource
    frame : int, absolute frame index
    scale : int, the likelihood's mask downsampling (``LikelihoodConfig.scale``)
    """

    def __init__(self, source: ObservationSource, frame: int, scale: int = 1):
        self.source = source
        self.frame = int(frame)
        self.scale = int(scale)
        self._fg = None
        self._silhouettes: dict = {}
        self._images = None
        #: seconds spent building this observation: ``io`` (masks read / segmented, images
        #: read), ``prepare`` (bit rows, prefix sums, downsampled masks)
        self.seconds = {"io": 0.0, "prepare": 0.0}
        self._layered = None
        self._no_block = None

    @property
    def foreground(self) -> np.ndarray:
        """(C, H, W) bool foreground masks at full resolution."""
        if self._fg is None:
            t0 = time.perf_counter()
            self._fg = self.source.foreground(self.frame)
            self.seconds["io"] += time.perf_counter() - t0
        return self._fg

    @property
    def blocking(self) -> np.ndarray:
        """(C, H, W) bool static blocking layer at full resolution (True = pixel counts; all
        True for ``observation = "shape"``)."""
        if self.source.observation == "shape":
            if self._no_block is None:
                self._no_block = np.ones(self.source.blocking.mask.shape, bool)
            return self._no_block
        return self.source.blocking.mask

    @property
    def layered(self):
        """The appearance / dynamic blocking layers of the frame
        (:class:`~pfmocap.tracking.appearance.LayeredFrame`), or None without a learned
        appearance model. Rebuilt when the model changed since."""
        app = self.source.appearance
        if app is None or not app.model.is_learned:
            return None
        if self._layered is None or self._layered.version != app.version:
            self._layered = app.layer(self.frame, self.foreground, self.images)
        return self._layered

    @property
    def appearance(self):
        """The frame's :class:`~pfmocap.observe.appearance.AppearanceFrame` (None: shape only)."""
        lay = self.layered
        return None if lay is None else lay.appearance

    @property
    def silhouette(self) -> ObservationFrame:
        """The prepared silhouette observation (downsampled by ``scale``): of the layered
        foreground / blocking (I'_F, I''_B) when the appearance layers are active, else of
        (I_F, I_B)."""
        return self.silhouette_at(self.scale)

    def silhouette_at(self, scale: int) -> ObservationFrame:
        """The prepared silhouette observation downsampled by ``scale`` (coarse-to-fine layers),
        built from the full-resolution masks on first use and kept (bit rows included); of the
        layered masks (I'_F, I''_B) while the appearance layers are active (kept per model version;
        a layered frame built at the likelihood's scale > 1 serves that scale only, other scales
        get the plain (I_F, I_B))."""
        scale = int(scale)
        lay = self.layered
        if lay is not None and scale == self.scale:
            return lay.appearance.obs
        if lay is not None and lay.scale == 1:
            key, fg, block = (lay.version, scale), lay.fg, lay.block
        else:
            key, fg, block = scale, None, None
        obs = self._silhouettes.get(key)
        if obs is None:
            if fg is None:
                fg, block = self.foreground, self.blocking
            t0 = time.perf_counter()
            obs = self._silhouettes[key] = ObservationFrame.build(fg, block, scale=scale)
            obs.bits  # noqa: B018  (the bit rows, once per frame and scale)
            self.seconds["prepare"] += time.perf_counter() - t0
        return obs

    @property
    def keypoints(self):
        """The detector's 2D joints of the frame, ``(uv (C, 15, 2), confidence (C, 15))``, or
        None without a detector (the keypoint term of the likelihood)."""
        return self.source.keypoints(self.frame)

    @property
    def images(self) -> list:
        """The frame's camera images, (H, W, 3) uint8 BGR per camera (read on first use)."""
        if self._images is None:
            t0 = time.perf_counter()
            s = self.source.session
            self._images = [s.read_frame(cam, self.frame) for cam in s.camera_names]
            self.seconds["io"] += time.perf_counter() - t0
        return self._images


class FrameCache:
    """The current frame's :class:`FrameObservation` (one kept: frames are visited in order)."""

    def __init__(self, source: ObservationSource, scale: int = 1):
        self.source = source
        self.scale = int(scale)
        self._current: FrameObservation | None = None

    def prefetch(self, frame: int, images: bool) -> None:
        """Read ``frame``'s masks (and images) ahead in a background thread (:meth:`ObservationSource.prefetch`)."""
        self.source.prefetch(frame, images)

    def get(self, frame: int) -> FrameObservation:
        """The observation of ``frame``, built on first request."""
        if self._current is None or self._current.frame != int(frame):
            self._current = FrameObservation(self.source, frame, self.scale)
        return self._current
