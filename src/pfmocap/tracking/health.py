"""Per-frame health of a track: is the estimate still on the person?

Two measures, each cheap next to a frame's sampling (:class:`Health`, written to
diagnostics.csv by the tracker):

- ``silhouette_ratio``: the estimate's silhouette error (XOR of model and foreground, pixels
  that count) divided by the foreground area ``|F & B|``. About 0.2-0.4 when the model covers the
  person (masks are never exact); near or above 1 when the model has left the person (the whole
  foreground is missed and the model adds its own area).
- ``landmark_ratio``: the median distance between the estimate's joints projected into each
  camera and the person detector's 2D joints there (confident joints only; not the head,
  whose detector joint is extrapolated), divided by the person's height in that image (the
  extent of the detected joints): resolution and distance independent. ``landmark_px``: the same
  median in pixels. NaN without detections.

:func:`assess` decides *lost* from :class:`pfmocap.tracking.config.HealthConfig`'s thresholds;
the tracker then re-initializes from that frame's landmarks (see
:mod:`pfmocap.tracking.tracker`). While the silhouettes say the estimate is on the person, a
camera whose detection lies far from it is another person (:func:`other_person_views`): its
landmarks are left out of that frame's measure, keypoint term and re-initialization; before
that, a view's left/right exchange of the arms or legs is undone (:func:`repair_left_right`). A keypoint term of the likelihood would use the same 2D joints
(:meth:`pfmocap.tracking.initialize.DetectedJoints.joints_2d`) as one more error term.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pfmocap.io.joints import JOINT_NAMES

__all__ = ["HEALTH_COLUMNS", "Health", "assess", "landmark_residual", "other_person_views", "repair_left_right",
           "silhouette_ratio", "view_residuals"]

#: diagnostics.csv columns written from a :class:`Health`.
HEALTH_COLUMNS = ("silhouette_ratio", "landmark_px", "landmark_ratio", "status")

_SKIP = np.array([n == "head" for n in JOINT_NAMES])


@dataclass(frozen=True)
class Health:
    """One frame's health.

    Attributes
    ----------
    silhouette_ratio : float, silhouette error / foreground area
    landmark_px : float, median 2D joint distance (pixels), NaN without detections
    landmark_ratio : float, the same relative to the person's image height, NaN without
    lost : bool, a threshold exceeded
    """

    silhouette_ratio: float
    landmark_px: float
    landmark_ratio: float
    lost: bool

    def badness(self, config) -> float:
        """The larger of the two measures relative to their thresholds (> 1: lost)."""
        a = self.silhouette_ratio / config.max_silhouette_ratio
        b = self.landmark_ratio / config.max_landmark_ratio if np.isfinite(self.landmark_ratio) else 0.0
        return float(max(a, b))

    def row(self, status: str) -> dict:
        """The diagnostics.csv cells of :data:`HEALTH_COLUMNS`."""
        return {"silhouette_ratio": f"{self.silhouette_ratio:.4f}", "landmark_px": f"{self.landmark_px:.1f}",
                "landmark_ratio": f"{self.landmark_ratio:.4f}", "status": status}


def silhouette_ratio(error: float, foreground_area: float) -> float:
    """Silhouette error relative to the foreground area (inf when there is no foreground)."""
    return float(error) / float(foreground_area) if foreground_area > 0 else float("inf")


def _view_distances(rig, joints_world, uv, confidence, min_confidence):
    """(camera, distances (k,) in pixels, the person's image height) of each view with at least
    4 confident detected joints (not the head): the joints projected vs the detections."""
    for c, cam in enumerate(rig):
        ok = (np.asarray(confidence[c]) >= min_confidence) & np.all(np.isfinite(uv[c]), axis=1) & ~_SKIP
        if ok.sum() < 4:
            continue
        d = np.linalg.norm(cam.project(np.asarray(joints_world, float))[ok] - uv[c][ok], axis=1)
        yield c, d, float(np.ptp(uv[c][ok, 1]))


def view_residuals(rig, joints_world: np.ndarray, uv: np.ndarray, confidence: np.ndarray,
                   min_confidence: float = 0.5) -> np.ndarray:
    """Per camera, the median distance of ``joints_world`` projected to the detected 2D joints
    relative to the person's height in that image.

    Parameters
    ----------
    rig : CameraRig (C cameras), world frame
    joints_world : (15, 3) float
    uv : (C, 15, 2) detected 2D joints (distorted pixels), NaN = not detected
    confidence : (C, 15) float

    Returns
    -------
    (C,) float, NaN where fewer than 4 confident joints (not the head) are detected
    """
    out = np.full(len(rig), np.nan)
    for c, d, height in _view_distances(rig, joints_world, uv, confidence, min_confidence):
        if height > 0:
            out[c] = float(np.median(d)) / height
    return out


#: The 15 joints' left/right limbs (indices into JOINT_NAMES): arms, legs. A detector may
#: exchange one limb pair or both in a view (a person seen from behind).
_LIMBS = tuple(tuple((JOINT_NAMES.index(f"l_{j}"), JOINT_NAMES.index(f"r_{j}")) for j in names)
               for names in (("shoulder", "elbow", "wrist"), ("hip", "knee", "ankle")))


def repair_left_right(rig, joints_world: np.ndarray, uv: np.ndarray, confidence: np.ndarray,
                      min_confidence: float = 0.5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Undo a detector's left/right exchange of the arms or the legs in each view.

    Per camera and limb pair (arms, legs): when the detected joints with left and right
    exchanged lie closer to the projected ``joints_world`` (the subject's estimate) than as
    detected, by more than half, the exchanged ones are taken. The multi-view triangulation
    repairs exchanges between views (:func:`pfmocap.body.landmarks.triangulate_joints`); the
    2D joints of one view (keypoint term, landmark measure) need this.

    Parameters
    ----------
    rig : CameraRig (C cameras), world frame
    joints_world : (15, 3) float, the reference (an estimate of the subject)
    uv : (C, 15, 2) detected 2D joints, NaN = not detected; confidence : (C, 15) float

    Returns
    -------
    uv, confidence : the repaired copies; swapped : (C, 2) bool, arms / legs exchanged per view
    """
    uv = np.array(uv, np.float64)
    conf = np.array(confidence, np.float64)
    swapped = np.zeros((len(rig), len(_LIMBS)), bool)
    for c, cam in enumerate(rig):
        proj = cam.project(np.asarray(joints_world, float))
        for g, pairs in enumerate(_LIMBS):
            a = np.array([i for i, _ in pairs] + [j for _, j in pairs])
            b = np.array([j for _, j in pairs] + [i for i, _ in pairs])
            ok = (conf[c, a] >= min_confidence) & (conf[c, b] >= min_confidence) & np.all(np.isfinite(uv[c, a]), 1) \
                & np.all(np.isfinite(uv[c, b]), 1)
            if ok.sum() < 2:
                continue
            as_detected = np.linalg.norm(uv[c, a[ok]] - proj[a[ok]], axis=1).sum()
            exchanged = np.linalg.norm(uv[c, b[ok]] - proj[a[ok]], axis=1).sum()
            if exchanged < 0.5 * as_detected:
                uv[c, a], uv[c, b] = uv[c, b].copy(), uv[c, a].copy()
                conf[c, a], conf[c, b] = conf[c, b].copy(), conf[c, a].copy()
                swapped[c, g] = True
    return uv, conf, swapped


def other_person_views(rig, joints_world: np.ndarray, uv: np.ndarray, confidence: np.ndarray,
                       max_ratio: float, min_confidence: float = 0.5) -> np.ndarray:
    """Cameras whose detection is not of the tracked subject: (C,) bool.

    A single-person detector follows the most salient person of each view; where another person
    is nearer the camera (a bystander, a second person walking by) its landmarks lie far from a
    healthy estimate of the subject. A view whose relative residual (:func:`view_residuals`)
    exceeds ``max_ratio`` is taken as another person; ``max_ratio <= 0`` takes none.
    """
    if max_ratio <= 0:
        return np.zeros(len(rig), bool)
    rel = view_residuals(rig, joints_world, uv, confidence, min_confidence)
    return np.nan_to_num(rel, nan=0.0) > max_ratio


def landmark_residual(rig, joints_world: np.ndarray, uv: np.ndarray, confidence: np.ndarray,
                      min_confidence: float = 0.5) -> tuple[float, float]:
    """Median reprojection distance of joints to detected 2D joints, in pixels and relative.

    Parameters
    ----------
    rig : CameraRig (C cameras), world frame
    joints_world : (15, 3) float
    uv : (C, 15, 2) detected 2D joints (distorted pixels), NaN = not detected
    confidence : (C, 15) float
    min_confidence : joints below are not compared

    Returns
    -------
    (median pixels, median of pixels / the view's person height); NaN when nothing compares
    """
    px, rel = [], []
    for _, d, height in _view_distances(rig, joints_world, uv, confidence, min_confidence):
        px.append(d)
        if height > 0:
            rel.append(d / height)
    if not px:
        return float("nan"), float("nan")
    return float(np.median(np.concatenate(px))), float(np.median(np.concatenate(rel))) if rel else float("nan")


def assess(silhouette: float, landmark_px: float, landmark_ratio: float, config) -> Health:
    """A :class:`Health` with ``lost`` decided by ``config`` (a HealthConfig)."""
    lost = silhouette > config.max_silhouette_ratio or (
        np.isfinite(landmark_ratio) and landmark_ratio > config.max_landmark_ratio)
    return Health(float(silhouette), float(landmark_px), float(landmark_ratio), bool(lost))
