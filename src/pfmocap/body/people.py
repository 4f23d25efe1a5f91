"""Several people in view: which detections across the cameras are one person, and which is the subject.

A single-person detector finds the most salient person of each image, and a bystander nearer a
camera than the subject is the most salient there: a start triangulated from those detections
is the bystander's, and the tracker follows the wrong person from frame one. With several
detections per camera (:func:`pfmocap.observe.person.detect_people`) the views are associated:

1. **Seeds**: every pair of cameras and every pair of their candidates is triangulated
   (:func:`pfmocap.body.landmarks.triangulate_joints`, robust); a seed holds when both views'
   landmarks reproject within ``max_ratio`` of the candidate's image height (median).
2. **Growth**: every other camera adds its candidate that reprojects best, when within
   ``max_ratio``; the person is triangulated again from all its views.
3. **People**: seeds sorted by views (most first), then residual; a seed is a new person when
   it uses no candidate an accepted person uses.

The subject (:func:`central_person`) is the person nearest the rig's view centre
(:meth:`pfmocap.cameras.camera.CameraRig.view_centre`), where the cameras look together: a
motion-capture rig is set up around the person it records.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from pfmocap._arrays import readonly
from pfmocap.body.landmarks import MEDIAPIPE_POSE, LandmarkLayout, seen_views, triangulate_joints
from pfmocap.errors import SessionError, check_array

__all__ = ["Person", "associate_people", "central_person"]


@dataclass(frozen=True, eq=False)
class Person:
    """One person seen by several cameras.

    Attributes
    ----------
    picks : (C,) int, the candidate of each camera that shows this person (-1: none)
    joints : (15, 3) float, world joints triangulated from those views (NaN = unknown)
    residual : float, the largest over its views of the median landmark reprojection error
        relative to the candidate's image height
    """

    picks: np.ndarray
    joints: np.ndarray
    residual: float

    @property
    def n_views(self) -> int:
        return int(np.sum(self.picks >= 0))

    @property
    def centre(self) -> np.ndarray:
        """(3,) mean of the known joints."""
        return np.nanmean(self.joints, axis=0)


def _image_height(uv: np.ndarray, ok: np.ndarray) -> float:
    """Vertical extent (pixels) of a candidate's confident landmarks."""
    v = uv[ok, 1]
    return float(v.max() - v.min()) if v.size >= 2 else 0.0


def _view_ratio(cam, points: np.ndarray, uv: np.ndarray, ok: np.ndarray) -> float:
    """Median reprojection distance of ``points`` (N, 3) to one candidate's landmarks
    (N, 2), relative to its image height (inf when nothing compares)."""
    m = ok & np.all(np.isfinite(points), axis=1)
    h = _image_height(uv, ok)
    if m.sum() < 4 or h <= 0:
        return np.inf
    d = np.linalg.norm(cam.project(points[m]) - uv[m], axis=1)
    return float(np.median(d)) / h


def associate_people(rig, uv, confidence, layout: LandmarkLayout = MEDIAPIPE_POSE, *,
                     threshold_px: float = 20.0, min_confidence: float = 0.5,
                     max_ratio: float = 0.08) -> list[Person]:
    """The people that the candidates of several cameras show (see the module docstring).

    Parameters
    ----------
    rig : CameraRig (C cameras), world frame
    uv : (C, K, N, 2) float, each camera's up to K candidates' landmarks (distorted pixels),
        NaN = no such candidate
    confidence : (C, K, N) float, their visibilities (0 = no such candidate)
    layout : the landmarks' :class:`~pfmocap.body.landmarks.LandmarkLayout`
    threshold_px, min_confidence : :func:`~pfmocap.body.landmarks.triangulate_joints`'s
    max_ratio : a view belongs to a person when its landmarks reproject within this fraction
        of the candidate's image height (median)

    Returns
    -------
    list of :class:`Person`, most views first (then smallest residual); their picks are disjoint
    """
    C = len(rig)
    uv = check_array("uv", uv, (C, None, layout.n, 2), "fiu").astype(np.float64)
    K = uv.shape[1]
    conf = check_array("confidence", confidence, (C, K, layout.n), "fiu").astype(np.float64)
    conf = np.nan_to_num(conf, nan=0.0)
    ok = (conf >= float(min_confidence)) & np.all(np.isfinite(uv), axis=-1)  # (C, K, N)
    seen = np.stack([seen_views(conf[:, k], layout, min_confidence) for k in range(K)], axis=1)  # (C, K)

    def triangulate(picks: np.ndarray):
        sel_uv = np.full((C, layout.n, 2), np.nan)
        sel_conf = np.zeros((C, layout.n))
        for c in np.flatnonzero(picks >= 0):
            sel_uv[c], sel_conf[c] = uv[c, picks[c]], conf[c, picks[c]]
        try:
            tri = triangulate_joints(rig, sel_uv, sel_conf, layout, threshold_px=threshold_px,
                                     min_confidence=min_confidence)
        except SessionError:
            return None
        return tri

    def ratios(points: np.ndarray) -> np.ndarray:
        """(C, K) relative reprojection residual of every candidate at ``points``."""
        out = np.full((C, K), np.inf)
        for c, k in zip(*np.nonzero(seen)):
            out[c, k] = _view_ratio(rig[c], points, uv[c, k], ok[c, k])
        return out

    seeds: list[Person] = []
    for a, b in itertools.combinations(range(C), 2):
        for ka, kb in itertools.product(np.flatnonzero(seen[a]), np.flatnonzero(seen[b])):
            picks = np.full(C, -1, np.int64)
            picks[a], picks[b] = ka, kb
            tri = triangulate(picks)
            if tri is None:
                continue
            r = ratios(tri.landmarks.points)
            if max(r[a, ka], r[b, kb]) > max_ratio:
                continue
            for c in range(C):  # grow: the best fitting candidate of every other camera
                if c in (a, b) or not seen[c].any():
                    continue
                k = int(np.argmin(r[c]))
                if r[c, k] <= max_ratio:
                    picks[c] = k
            if (picks >= 0).sum() > 2:
                grown = triangulate(picks)
                if grown is not None:
                    tri = grown
                    r = ratios(tri.landmarks.points)
            used = np.flatnonzero(picks >= 0)
            residual = float(max(r[c, picks[c]] for c in used))
            if residual > max_ratio:  # the regrown fit lost a view: keep the pair's seed only
                continue
            seeds.append(Person(readonly(picks), readonly(np.asarray(tri.joints, float)), residual))
    seeds.sort(key=lambda p: (-p.n_views, p.residual))
    people: list[Person] = []
    taken = np.zeros((C, K), bool)
    for p in seeds:
        cams = np.flatnonzero(p.picks >= 0)
        if taken[cams, p.picks[cams]].any():
            continue
        taken[cams, p.picks[cams]] = True
        people.append(p)
    return people


def central_person(rig, people: list[Person]) -> int:
    """Index of the person nearest the rig's view centre (the subject of a capture set up
    around it); ValueError for no people."""
    if not people:
        raise ValueError("central_person: no people")
    centre = rig.view_centre()
    d = [float(np.linalg.norm(p.centre - centre)) for p in people]
    return int(np.argmin(d))
