"""Detector landmarks -> the 15 evaluation joints, and their robust triangulation.

A 2D person detector (``pfmocap.observe.person``: MediaPipe Pose, 33 landmarks) names points that
are not the body model's joints. :class:`LandmarkLayout` holds a detector's landmark names, its
left/right pairs (a detector may exchange them in a view) and the rule that turns landmark
positions into the 15 joints of :data:`pfmocap.io.joints.JOINT_NAMES`. The rule is linear in the
landmarks (midpoints and one extrapolation), so it applies to 3D points AND to 2D pixels of one
view (then it is exact for the midpoints up to perspective / lens effects, a few pixels).

The MediaPipe rule (:data:`MEDIAPIPE_POSE`), matched to the model's joint definitions
(:func:`pfmocap.body.kinematics.joint_positions`):

=============  ==================================================================================
pelvis         midpoint of the two hip landmarks (23, 24): the model's pelvis IS the midpoint of
               the hip joint centres
thorax         midpoint of the two shoulder landmarks (11, 12) (the model's thorax, the base of
               the neck, sits ~0.02 H above it; the size + pose fit absorbs the offset)
head           head TOP, extrapolated: ``E + 0.6 (E - S)`` with ``E`` the ear midpoint (7, 8)
               and ``S`` the shoulder midpoint. Anthropometry (stature H): shoulder joints at
               ~0.80 H, ears (tragion) ~0.925 H, vertex 1.0 H, so vertex - ear ~ 0.6 x
               (ear - shoulder), along the neck's direction
shoulders,     the landmarks of the same name (11-16)
elbows, wrists
hips, knees,   the landmarks of the same name (23-28)
ankles
=============  ==================================================================================

:func:`triangulate_joints` triangulates the landmarks of one frame with outlier rejection
(:func:`pfmocap.cameras.triangulation.triangulate_robust`, detector visibility as weights,
left/right exchanges repaired, a view that mostly disagrees dropped whole) and maps them to the
15 joints.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pfmocap._arrays import readonly
from pfmocap.cameras.triangulation import RobustTriangulation, triangulate_robust
from pfmocap.errors import SessionError, check_array
from pfmocap.io.joints import JOINT_NAMES

__all__ = ["HEAD_TOP_RATIO", "HUMANEVA_JOINTS", "MEDIAPIPE_NAMES", "MEDIAPIPE_POSE", "LandmarkJoints", "LandmarkLayout",
           "landmark_layout", "seen_views", "triangulate_joints"]

#: vertex - ear = HEAD_TOP_RATIO x (ear - shoulder midpoint), see the module docstring.
HEAD_TOP_RATIO = 0.6

log = logging.getLogger(__name__)

#: The 33 BlazePose landmarks in MediaPipe's order (left / right are the subject's).
MEDIAPIPE_NAMES: tuple[str, ...] = (
    "nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye",
    "right_eye_outer", "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_pinky",
    "right_pinky", "left_index", "right_index", "left_thumb", "right_thumb", "left_hip", "right_hip",
    "left_knee", "right_knee", "left_ankle", "right_ankle", "left_heel", "right_heel",
    "left_foot_index", "right_foot_index",
)


def _mid(p: np.ndarray, a: int, b: int) -> np.ndarray:
    return 0.5 * (p[..., a, :] + p[..., b, :])


def _mediapipe_to_joints(p: np.ndarray) -> np.ndarray:
    """(..., 33, d) MediaPipe landmarks -> (..., 15, d) joints (NaN propagates)."""
    out = np.empty(p.shape[:-2] + (15, p.shape[-1]))
    sh = _mid(p, 11, 12)
    ear = _mid(p, 7, 8)
    out[..., 0, :] = _mid(p, 23, 24)
    out[..., 1, :] = sh
    out[..., 2, :] = ear + HEAD_TOP_RATIO * (ear - sh)
    for k, i in zip(range(3, 15), (11, 13, 15, 12, 14, 16, 23, 25, 27, 24, 26, 28)):
        out[..., k, :] = p[..., i, :]
    return out


def _identity(p: np.ndarray) -> np.ndarray:
    return np.array(p, dtype=np.float64)


@dataclass(frozen=True, eq=False)
class LandmarkLayout:
    """A detector's landmarks and how they become the 15 joints.

    Attributes
    ----------
    name : str
        ``"mediapipe33"`` or ``"joints15"`` (the 15 joints themselves, e.g. synthetic landmarks
        projected from ground truth).
    names : (N,) landmark names.
    swap_pairs : ((i, j), ...) left/right landmark pairs.
    """

    name: str
    names: tuple[str, ...]
    swap_pairs: tuple[tuple[int, int], ...]
    _rule: Callable[[np.ndarray], np.ndarray]

    @property
    def n(self) -> int:
        return len(self.names)

    @property
    def uses(self) -> np.ndarray:
        """(15, N) bool: the landmarks each joint's rule reads."""
        probe = np.zeros((self.n, self.n, 1))
        probe[np.arange(self.n), np.arange(self.n)] = 1.0
        return (np.abs(self._rule(probe)[..., 0]) > 0).T

    def joint_confidence(self, visibility, points=None) -> np.ndarray:
        """Each joint's confidence: the smallest visibility of the landmarks its rule reads.

        Parameters
        ----------
        visibility : array (..., N) float
        points : array (..., N, d), optional: a joint whose rule reads an unknown (NaN)
            landmark gets confidence 0

        Returns
        -------
        array (..., 15) float64
        """
        vis = check_array("visibility", visibility, (..., self.n), "fiu").astype(np.float64)
        conf = np.where(self.uses, vis[..., None, :], np.inf).min(axis=-1)
        if points is not None:
            conf = np.where(np.all(np.isfinite(self.to_joints(points)), axis=-1), conf, 0.0)
        return conf

    def to_joints(self, points) -> np.ndarray:
        """Landmark positions -> the 15 joints (3D points or one view's 2D pixels).

        Parameters
        ----------
        points : array (..., N, d), d = 2 or 3; NaN = unknown

        Returns
        -------
        array (..., 15, d), NaN where a landmark the rule needs is unknown
        """
        p = check_array("points", points, (..., self.n, None), "fiu").astype(np.float64)
        return self._rule(p)


MEDIAPIPE_POSE = LandmarkLayout(
    "mediapipe33", MEDIAPIPE_NAMES,
    tuple((i, MEDIAPIPE_NAMES.index("right" + n[4:])) for i, n in enumerate(MEDIAPIPE_NAMES)
          if n.startswith("left")) + ((9, 10),),
    _mediapipe_to_joints)

HUMANEVA_JOINTS = LandmarkLayout(
    "joints15", JOINT_NAMES,
    tuple((i, JOINT_NAMES.index("r" + n[1:])) for i, n in enumerate(JOINT_NAMES) if n.startswith("l_")),
    _identity)

_LAYOUTS = {la.name: la for la in (MEDIAPIPE_POSE, HUMANEVA_JOINTS)}


def landmark_layout(name: str) -> LandmarkLayout:
    """The layout called ``name`` (``"mediapipe33"`` or ``"joints15"``)."""
    try:
        return _LAYOUTS[name]
    except KeyError:
        raise ValueError(f"unknown landmark layout {name!r}; known: {sorted(_LAYOUTS)}") from None


def seen_views(confidence: np.ndarray, layout: LandmarkLayout, min_confidence: float) -> np.ndarray:
    """(C,) bool: views where the subject was detected (at least 4 of the landmarks that the
    joint rule uses above ``min_confidence``).

    Parameters
    ----------
    confidence : (C, N) float, NaN / 0 = not detected
    """
    conf = check_array("confidence", confidence, (None, layout.n), "fiu").astype(np.float64)
    needed = layout.uses.any(axis=0)  # (N,) landmarks the rule reads
    good = np.nan_to_num(conf, nan=0.0) >= float(min_confidence)
    return (good & needed[None]).sum(axis=1) >= 4


@dataclass(frozen=True, eq=False)
class LandmarkJoints:
    """One frame's joints from multi-view landmarks.

    Attributes
    ----------
    joints : (15, 3) float, NaN where the rule lacks a landmark
    landmarks : RobustTriangulation of the N landmarks (points, inliers, residuals_px, swapped)
    views : (C,) bool, views where the subject was detected (and that agree with the others)
    """

    joints: np.ndarray
    landmarks: RobustTriangulation
    views: np.ndarray


def triangulate_joints(rig, uv, confidence, layout: LandmarkLayout = MEDIAPIPE_POSE, *,
                       threshold_px: float = 20.0, min_confidence: float = 0.5, min_views: int = 2,
                       min_view_inliers: float = 0.5, frame: int | None = None) -> LandmarkJoints:
    """Triangulate one frame's landmarks robustly and map them to the 15 joints.

    Parameters
    ----------
    rig : CameraRig (C cameras)
    uv : (C, N, 2) float, distorted pixels of each view's landmarks, NaN = not detected
    confidence : (C, N) float, detector visibility / confidence in [0, 1] (the weights)
    layout : LandmarkLayout
    threshold_px : inlier reprojection threshold (pixels)
    min_confidence : observations below are not used
    min_views : fewest views that must see the subject (and each landmark)
    min_view_inliers : a view where fewer than this fraction of its used landmarks are inliers
        is dropped whole (its detection is of something else), the rest triangulated again
    frame : for the error message

    Raises
    ------
    SessionError
        When fewer than ``min_views`` cameras see the subject (names the cameras).
    """
    C = len(rig)
    uv = check_array("uv", uv, (C, layout.n, 2), "fiu").astype(np.float64)
    conf = check_array("confidence", confidence, (C, layout.n), "fiu").astype(np.float64)
    views = seen_views(conf, layout, min_confidence)
    if views.sum() < max(int(min_views), 2):
        seen = [n for n, v in zip(rig.names, views) if v]
        unseen = [n for n, v in zip(rig.names, views) if not v]
        where = "" if frame is None else f"frame {frame}: "
        raise SessionError(f"{where}the subject is detected in {len(seen)} camera(s) {seen} "
                           f"(not in {unseen}); automatic initialization needs at least "
                           f"{max(int(min_views), 2)} views")
    w = np.where(np.isfinite(conf) & (conf >= float(min_confidence)) & views[:, None], conf, 0.0)
    tri = triangulate_robust(rig, uv, weights=w, threshold_px=threshold_px, min_views=min_views,
                             swap_pairs=layout.swap_pairs)
    # a view whose detection mostly disagrees found something else (another person, a ghost):
    # drop it whole rather than keep the few landmarks that happen to fit
    used = w > 0
    frac = tri.inliers.sum(axis=1) / np.maximum(used.sum(axis=1), 1)
    drop = views & (frac < float(min_view_inliers))
    if drop.any() and (views & ~drop).sum() >= max(int(min_views), 2):
        log.info("%sview(s) %s: only %s of the landmarks agree with the other views: not used",
                 "" if frame is None else f"frame {frame}: ", [n for n, d in zip(rig.names, drop) if d],
                 [f"{f:.0%}" for f, d in zip(frac, drop) if d])
        views = views & ~drop
        w[drop] = 0.0
        tri = triangulate_robust(rig, uv, weights=w, threshold_px=threshold_px, min_views=min_views,
                                 swap_pairs=layout.swap_pairs)
    joints = layout.to_joints(tri.points)
    return LandmarkJoints(joints=readonly(joints), landmarks=tri, views=readonly(views))
