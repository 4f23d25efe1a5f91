"""How a track starts: body size and first pose from approximate joints, then widened passes.

Two steps, each usable alone:

1. :meth:`Initializer.body`: body size + first pose fitted to the first frame's joints
   (:func:`pfmocap.body.fit.fit_to_joints`).
2. :meth:`Initializer.state`: particles around a pose, refined on that frame by ``passes``
   widened sampling passes scored by the silhouettes plus a posture prior from the joints
   (:class:`pfmocap.tracking.scoring.PostureAnchor`). A re-initialization after a tracking
   loss calls this step again with a pose (and joints) of the frame where it restarts.

Where the joints come from is a :class:`JointsSource`: ``joints(frame) -> (15, 3)`` in the
model frame, NaN = unknown. :class:`InitJointsFile` reads ``init_joints.csv``;
:class:`DetectedJoints` is the automatic start: the person detector's 2D landmarks of every
camera (:func:`pfmocap.observe.person.detect_session`, cached), triangulated per frame with
outlier rejection (:func:`pfmocap.body.landmarks.triangulate_joints`: camera subsets, a
reprojection threshold, left/right exchanges, a view that mostly disagrees dropped) and mapped to
the 15 joints. It also gives the 2D joints per camera (the health measure, a re-initialization)
and the joints of many frames (the body size, :func:`pfmocap.body.sizing.estimate_size`).
:func:`joints_source` picks the source of a session (``init_joints.csv`` when present wins).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from pfmocap.body.fit import fit_to_joints
from pfmocap.body.landmarks import MEDIAPIPE_POSE, LandmarkJoints, triangulate_joints
from pfmocap.body.shape import BodySize
from pfmocap.body.sizing import estimate_size
from pfmocap.body.skeleton import ROOT_TRANSLATION
from pfmocap.errors import SessionError
from pfmocap.sampling.state import ParticleSet, SearchSpace
from pfmocap.tracking.config import TrackConfig
from pfmocap.tracking.scoring import PostureAnchor

log = logging.getLogger(__name__)


class JointsSource(Protocol):
    """Approximate joints of a frame: what the initialization fits the body to (an optional
    ``noise_m`` attribute: their expected error in m per axis, default 0.01)."""

    def joints(self, frame: int) -> np.ndarray:
        """(15, 3) float joints of ``frame`` in the MODEL frame (metres, NaN = unknown)."""
        ...


class InitJointsFile:
    """The session's ``init_joints.csv`` (its first row: the first frame), in the model frame.

    Parameters
    ----------
    session : pfmocap.io.session.Session
    A : (3, 3) world -> model rotation

    Attributes
    ----------
    noise_m : float
        Expected error of a joint (m per axis): the file is "a few centimetres off"
        (docs/session-format.md); the size fit weighs its prior by it.
    """

    noise_m = 0.03

    def __init__(self, session, A: np.ndarray):
        self.session = session
        self.A = np.asarray(A, float)

    def joints(self, frame: int) -> np.ndarray:
        init = self.session.init_joints
        if init is None or len(init.frames) == 0:
            raise SessionError("no init_joints.csv: the tracker needs approximate joints of the first "
                               "frame to start (see docs/session-format.md)", self.session.root)
        return init.positions[0] @ self.A.T


class DetectedJoints:
    """The automatic start: joints triangulated from the person detector's 2D landmarks.

    The detector runs once over ``frames`` of every camera on first use (MediaPipe through
    :func:`pfmocap.observe.person.detect_session`: cached per camera and frame under the
    session's person cache, shared with the person masks); each frame's triangulation is
    computed on first request and kept.

    Parameters
    ----------
    session : pfmocap.io.session.Session
    A : (3, 3) world -> model rotation
    frames : absolute frame indices to detect in one pass (default: all of the session)
    person : pfmocap.observe.person.PersonConfig (the segmentation's, so the cache is shared)
    threshold_px, min_confidence : :func:`pfmocap.body.landmarks.triangulate_joints`'s
    progress : a progress bar over the detector's frames
    detect : ``detect(frames) -> (uv (C, F, N, 2), visibility (C, F, N))`` in the session's
        camera order, replacing the MediaPipe detector (another detector, tests)
    layout : the landmarks' :class:`pfmocap.body.landmarks.LandmarkLayout` (MediaPipe's 33)
    people : ``people(frame) -> (uv (C, K, N, 2), visibility (C, K, N))``, every camera's up to K
        people of one frame (:meth:`choose_subject`; default MediaPipe's
        :func:`pfmocap.observe.person.detect_people` with the MediaPipe detector, none with
        another ``detect``)
    other_person_ratio : after :meth:`choose_subject`, :meth:`joints_many` leaves out a view
        whose detection lies farther than this fraction of the person's image height from the
        subject (:func:`pfmocap.tracking.health.other_person_views`)
    """

    def __init__(self, session, A: np.ndarray, frames=None, person=None, threshold_px: float = 20.0,
                 min_confidence: float = 0.5, progress: bool = False, detect=None, layout=MEDIAPIPE_POSE,
                 people=None, other_person_ratio: float = 0.25):
        self.session = session
        self.A = np.asarray(A, float)
        self.frames = np.asarray(session.frame_indices if frames is None else frames, np.int64)
        self.person = person
        self.threshold_px = float(threshold_px)
        self.min_confidence = float(min_confidence)
        self.progress = progress
        self.layout = layout
        self._detect = self._mediapipe if detect is None else detect
        # every person of one frame (choose_subject): MediaPipe with the MediaPipe detector; none
        # with another detector unless given
        self._people = people if people is not None else (self._mediapipe_people if detect is None else None)
        self.other_person_ratio = float(other_person_ratio)
        self._lm = None
        self._pos: dict[int, int] = {}
        self._tri: dict[int, LandmarkJoints] = {}
        self._override: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # frame -> the subject's (uv, vis)
        #: (15, 3) world joints of the subject chosen among several people (:meth:`choose_subject`)
        self.subject_world: np.ndarray | None = None

    def _mediapipe(self, frames):
        from pfmocap.observe.person import PersonConfig, detect_session

        lm = detect_session(self.session, self.person or PersonConfig(), frames=frames, progress=self.progress)
        return lm.landmarks, lm.visibility

    def choose_subject(self, frame: int, max_people: int = 3):
        """Make sure ``frame``'s landmarks are the subject's when several people are in view.

        Every camera's image of ``frame`` is searched for up to ``max_people`` people
        (:func:`pfmocap.observe.person.detect_people`), the detections are associated across
        the views (:func:`pfmocap.body.people.associate_people`) and the person nearest the
        rig's view centre is the subject (:func:`pfmocap.body.people.central_person`). With
        more than one person, ``frame``'s landmarks become the subject's (a camera that does
        not show the subject has none) and :attr:`subject_world` its (15, 3) world joints; with
        one person or none nothing changes (the tracking detector's landmarks stay). Returns
        the people found (:class:`pfmocap.body.people.Person`, the subject first).
        """
        from pfmocap.body.people import associate_people, central_person

        frame = int(frame)
        if self._people is None:
            return []
        C, N = len(self.session.camera_names), self.layout.n
        uv, vis = self._people(frame, max_people)
        people = associate_people(self.session.rig, uv, vis, self.layout, threshold_px=self.threshold_px,
                                  min_confidence=self.min_confidence)
        if len(people) < 2:
            return people
        i = central_person(self.session.rig, people)
        people = [people[i]] + people[:i] + people[i + 1:]
        subject = people[0]
        sel_uv = np.full((C, N, 2), np.nan)
        sel_vis = np.zeros((C, N), np.float32)
        for c in np.flatnonzero(subject.picks >= 0):
            sel_uv[c], sel_vis[c] = uv[c, subject.picks[c]], vis[c, subject.picks[c]]
        self._override[frame] = (sel_uv, sel_vis)
        self._tri.pop(frame, None)
        self.subject_world = np.asarray(subject.joints)
        names = self.session.camera_names
        log.info("frame %d: %d people in view; the subject is the one nearest the cameras' common view "
                 "centre (seen by %s; pelvis at %s m); other people: %s", frame, len(people),
                 [names[c] for c in np.flatnonzero(subject.picks >= 0)],
                 np.round(subject.joints[0], 2).tolist(),
                 "; ".join(f"pelvis at {np.round(p.joints[0], 2).tolist()} m" for p in people[1:]))
        return people

    def _mediapipe_people(self, frame: int, max_people: int):
        """(C, K, N, 2) landmarks and (C, K, N) visibilities of every camera's people in ``frame``."""
        from pfmocap.observe.person import PersonConfig, PersonDetector, detect_people

        cfg = dataclasses.replace(self.person or PersonConfig(), static_image_mode=True)
        cands = []
        with PersonDetector(cfg) as det:
            for cam in self.session.camera_names:
                cands.append(detect_people(self.session.read_frame(cam, frame), max_people, cfg, det))
        C, N = len(cands), self.layout.n
        K = max(1, max(len(c) for c in cands))
        uv = np.full((C, K, N, 2), np.nan)
        vis = np.zeros((C, K, N))
        for c, found in enumerate(cands):
            for k, o in enumerate(found):
                uv[c, k], vis[c, k] = o.landmarks, o.visibility
        return uv, vis

    def _landmarks(self, frame: int):
        """(C, N, 2) pixels and (C, N) visibility of ``frame``."""
        if int(frame) in self._override:
            return self._override[int(frame)]
        if self._lm is None:
            self._lm = self._detect(self.frames)
            self._pos = {int(f): i for i, f in enumerate(self.frames)}
        i = self._pos.get(int(frame))
        if i is None:  # outside the pass: detected alone (and cached)
            uv, vis = self._detect(np.array([int(frame)]))
            return uv[:, 0], vis[:, 0]
        return self._lm[0][:, i], self._lm[1][:, i]

    def triangulated(self, frame: int, views=None) -> LandmarkJoints:
        """The frame's robust triangulation (WORLD frame).

        ``views``: (C,) bool, the cameras whose landmarks may enter (default all; e.g. not those
        on another person, :func:`pfmocap.tracking.health.other_person_views`).

        Raises
        ------
        SessionError
            When fewer than 2 cameras see the subject (the message names them).
        """
        frame = int(frame)
        if views is not None and not np.all(views):
            uv, vis = self._landmarks(frame)
            vis = np.where(np.asarray(views, bool)[:, None], vis, 0.0)
            return triangulate_joints(self.session.rig, uv, vis, self.layout, threshold_px=self.threshold_px,
                                      min_confidence=self.min_confidence, frame=frame)
        if frame not in self._tri:
            uv, vis = self._landmarks(frame)
            self._tri[frame] = triangulate_joints(self.session.rig, uv, vis, self.layout,
                                                  threshold_px=self.threshold_px,
                                                  min_confidence=self.min_confidence, frame=frame)
        return self._tri[frame]

    def joints(self, frame: int, views=None) -> np.ndarray:
        """(15, 3) joints of ``frame`` in the MODEL frame (NaN = unknown), from ``views`` (see
        :meth:`triangulated`)."""
        return np.asarray(self.triangulated(frame, views).joints) @ self.A.T

    def joints_many(self, frames) -> np.ndarray:
        """(F, 15, 3) model-frame joints of several frames; a frame seen by < 2 cameras is NaN
        (logged). Raises SessionError when no frame has joints."""
        from pfmocap.tracking.health import view_residuals

        out = np.full((len(frames), 15, 3), np.nan)
        failed = []
        ref = self.subject_world  # after choose_subject: views of other people are left out
        for k, f in enumerate(frames):
            f = int(f)
            try:
                if ref is None or f in self._override:
                    tri = self.triangulated(f)
                else:
                    uv, conf = self.joints_2d(f)
                    rel = view_residuals(self.session.rig, ref, uv, conf, self.min_confidence)
                    near = np.isfinite(rel) & (rel <= self.other_person_ratio)  # unjudged views left out
                    if near.sum() < 2:
                        raise SessionError(f"frame {f}: fewer than 2 cameras show the chosen subject")
                    tri = self.triangulated(f, views=near)
                out[k] = np.asarray(tri.joints) @ self.A.T
                if ref is not None:
                    ref = np.asarray(tri.joints)
            except SessionError as exc:
                failed.append(f)
                last = exc
        if failed:
            log.info("%d of %d frames without triangulated joints (e.g. frame %d)", len(failed), len(frames),
                     failed[0])
        if len(failed) == len(frames):
            raise last
        return out

    def joints_2d(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """The detector's 15 joints in every camera's image.

        Returns
        -------
        uv : (C, 15, 2) float pixels (distorted, as detected), NaN = not detected
        confidence : (C, 15) float, the smallest visibility of a joint's landmarks
        """
        uv, vis = self._landmarks(frame)
        return self.layout.to_joints(uv), self.layout.joint_confidence(vis, uv)


def joints_source(session, A: np.ndarray, config: TrackConfig, frames=None, progress: bool = False):
    """The session's :class:`JointsSource` by ``config.init.source``: ``init_joints.csv`` when
    the session has one (``auto``, ``file``), else the person detector (:class:`DetectedJoints`)."""
    kind = config.init.source
    has_file = session.init_joints is not None and len(session.init_joints.frames) > 0
    if kind == "file" or (kind == "auto" and has_file):
        return InitJointsFile(session, A)
    log.info("automatic start: joints from the person detector's landmarks in %d cameras",
             len(session.camera_names))
    segment = getattr(config, "segment", None)
    return DetectedJoints(session, A, frames=frames, person=getattr(segment, "person", None),
                          threshold_px=config.init.threshold_px, min_confidence=config.init.min_confidence,
                          progress=progress, other_person_ratio=config.health.other_person_ratio)


def spread_frames(frames, n: int) -> np.ndarray:
    """``n`` frames spread evenly over ``frames`` (all of them when there are fewer)."""
    frames = np.asarray(frames, np.int64)
    if len(frames) <= n:
        return frames
    return frames[np.unique(np.round(np.linspace(0, len(frames) - 1, n)).astype(int))]


@dataclass(frozen=True, eq=False)
class BodyStart:
    """The fitted body and first pose.

    Attributes
    ----------
    size : BodySize
    pose : (D,) float, model frame
    meta : dict, what ``state.npz`` stores to rebuild ``size`` on resume
    """

    size: BodySize
    pose: np.ndarray
    meta: dict


def widened(space: SearchSpace, root_sigma_m: float, rot_scale: float) -> SearchSpace:
    """The same space with a wider motion model (first-frame search): every std times
    ``rot_scale``, the root translation's at least ``root_sigma_m``."""
    sigma = space.sigma * rot_scale
    sigma[ROOT_TRANSLATION] = np.maximum(space.sigma[ROOT_TRANSLATION], root_sigma_m)
    return dataclasses.replace(space, sigma=sigma)


class Initializer:
    """Starts (or restarts) a track.

    Parameters
    ----------
    skeleton : Skeleton
    space : SearchSpace, the tracker's (unwidened) search space
    strategy : a sampling strategy (``step(rng, state, score_fn, space)``)
    config : TrackConfig (``init``)
    source : JointsSource
    rng : ``rng(frame, salt) -> numpy.random.Generator``, the tracker's per-frame generators
    subject : dict, ``subject.toml`` (``height_m``, ``sex``), may be empty
    pose_offset : (3,) metres added to the fitted root position (convergence tests), or None
    """

    def __init__(self, skeleton, space: SearchSpace, strategy, config: TrackConfig, source: JointsSource,
                 rng: Callable[[int, int], np.random.Generator], subject: dict | None = None,
                 pose_offset=None):
        self.skeleton = skeleton
        self.space = space
        self.strategy = strategy
        self.config = config
        self.source = source
        self.rng = rng
        self.subject = subject or {}
        self.pose_offset = None if pose_offset is None else np.asarray(pose_offset, float)

    def body(self, frame: int, size_joints: np.ndarray | None = None) -> BodyStart:
        """Body size and first pose (model frame) fitted to the joints of ``frame``.

        Parameters
        ----------
        frame : int
        size_joints : (F, 15, 3) joints of several frames (any frame of reference), optional:
            the size is then measured on them (:func:`pfmocap.body.sizing.estimate_size`) and
            only the pose fitted to ``frame``'s joints; else size and pose from ``frame`` alone.
        """
        height = self.subject.get("height_m")
        sex = self.subject.get("sex")
        noise = float(getattr(self.source, "noise_m", 0.01))
        joints = self.source.joints(frame)
        if size_joints is not None:
            est = estimate_size(self.skeleton, size_joints, height_m=height, sex=sex)
            fit = fit_to_joints(self.skeleton, joints, height_m=est.reference_height, sex=sex,
                                size_coeffs=est.coeffs, noise_m=noise)
        else:
            fit = fit_to_joints(self.skeleton, joints, height_m=height, sex=sex, noise_m=noise)
        pose = fit.pose.copy()
        if self.pose_offset is not None:
            pose[ROOT_TRANSLATION] += self.pose_offset
        log.info("initial fit: height %.3f m (%s), joint residual median %.1f mm", fit.size.height,
                 "first frame" if size_joints is None else f"size from {len(size_joints)} frames",
                 1e3 * np.nanmedian(fit.residual_m))
        meta = {"coeffs": fit.coeffs.tolist(), "reference_height": fit.reference_height,
                "sex": sex or ""}
        return BodyStart(fit.size, pose, meta)

    def refit(self, meta: dict, joints: np.ndarray) -> np.ndarray:
        """The pose alone (model frame) fitted to ``joints`` with the body size of the track (a
        re-initialization)."""
        fit = fit_to_joints(self.skeleton, joints, height_m=meta["reference_height"],
                            sex=meta["sex"] or None, size_coeffs=meta["coeffs"])
        return fit.pose

    def state(self, pose: np.ndarray, frame: int, score, joints: np.ndarray | None = None):
        """Particles around ``pose``, refined on ``frame`` by the widened passes.

        Parameters
        ----------
        pose : (D,) model-frame pose to start from
        frame : int
        score : the frame's score_fn (silhouettes); wrapped by the posture prior of ``joints``
        joints : (15, 3) model-frame joints of the frame for the posture prior (default: the
            source's); the prior is skipped when its weight is 0 or the pelvis is unknown

        Returns
        -------
        (ParticleSet, StepInfo or None): the last pass's step, its ``evaluations`` and
        ``plan.layers`` summed over the passes (the frame's cost)
        """
        cfg = self.config.init
        rng = self.rng(frame, 1)
        P = self.strategy.plan(self.space).particles
        poses = np.repeat(np.asarray(pose, float)[None], P, axis=0)
        poses[:, ROOT_TRANSLATION] += rng.normal(scale=cfg.spread_m, size=(P, 3))
        state = ParticleSet.uniform(self.skeleton.clip(poses))
        anchor = self.source.joints(frame) if joints is None else joints
        if cfg.anchor_weight > 0 and np.all(np.isfinite(anchor[0])):  # the prior needs the pelvis
            score = PostureAnchor(score, anchor, cfg.anchor_weight, cfg.anchor_free_m)
        info = None
        evaluations = layers = 0
        for k in range(cfg.passes):
            t = 1.0 - k / max(cfg.passes, 1)
            space = widened(self.space, cfg.root_sigma_m * t, 1.0 + (cfg.rot_sigma_scale - 1.0) * t)
            state, info = self.strategy.step(self.rng(frame, 2 + k), state, score, space)
            evaluations += info.evaluations
            layers += info.plan.layers
        if info is not None:  # the frame's record: what all passes spent, not only the last one
            info = dataclasses.replace(info, evaluations=evaluations,
                                       plan=dataclasses.replace(info.plan, evaluations=evaluations, layers=layers))
        return state, info
