"""Refine camera extrinsics from 2D observations of the same points (a small bundle adjustment).

A rig calibrated once (a checkerboard, a wand) drifts: a camera is bumped, a trial is recorded
with another calibration's file. The subject's own 2D keypoints, seen by several cameras in many
frames, then say where each camera looks. :func:`refine_extrinsics` minimizes the pixel error of
every observation of ``N`` unknown 3D points over the rotations and translations of the cameras
(intrinsics and distortion kept), robustly:

1. The points are first triangulated robustly (:func:`~pfmocap.cameras.triangulation.triangulate_robust`
   at ``select_px``, generous: a camera that is off by 20-30 px must not be rejected as an
   outlier before it is corrected); an observation farther than ``select_px`` from its point
   (a left/right exchange, another person, a guessed hidden limb) is left out.
2. ``scipy.optimize.least_squares`` (trust-region reflective, sparse Jacobian by finite
   differences) over every free camera's turn in its own frame (pan and tilt; roll only with
   ``roll``), with ``translation`` its centre, and every point, with
   a soft-L1 loss of scale ``loss_px`` (an observation error of a few pixels counts squared,
   a larger one linearly). The observations are selected again at ``select_px`` around the
   result and the problem solved once more.
3. **Gauge**: by default only the orientations are refined, the camera centres kept as
   calibrated: a camera that was bumped turns (a constant image offset is a turn), and with
   the centres fixed nothing is ambiguous. Centres and orientations together (``translation``)
   are ambiguous: pixel errors do not change when the whole world (points and cameras) moves by
   a similarity, and for landmarks of one person in one place a camera's sideways move trades
   almost freely against a turn (measured: the 11 frames of a standing subject turned cameras
   by 2-9 degrees). With two or more ``fixed`` cameras nothing is free; with one, the scale about its
   centre is set so the free cameras' mean distance from it is the given one; without fixed
   cameras, the refined rig is moved by the similarity (Umeyama) that best maps its camera
   centres onto the given ones. So a camera that was only turned keeps its centre and the
   world frame (its up axis, its origin, metres) stays the calibration's.
4. **Fix two cameras when you can**: for landmarks of one person in a small volume one more
   direction is nearly free: the whole point cloud moves and every free camera turns to follow
   it (exact for a single point; a 10 cm move costs only a few pixels of perspective at 4 m),
   so noise and the detector's view-dependent biases decide where the world goes (measured on
   the Pose2Sim demo with every camera free: the subject moved 5 cm against the given
   calibration's world). Two ``fixed`` cameras triangulate the points and remove it: refine
   the camera(s) that disagree (:func:`choose_cameras` names them), keep the others.

The result reports, per camera, the robust residuals before and after and how far each camera
turned and moved, so a change is never silent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pfmocap._arrays import readonly
from pfmocap.cameras.camera import CameraRig, rodrigues, rodrigues_to_matrix
from pfmocap.cameras.triangulation import triangulate_robust
from pfmocap.errors import CalibrationError, check_array

__all__ = ["CameraChoice", "ExtrinsicRefinement", "choose_cameras", "refine_extrinsics"]


@dataclass(frozen=True, eq=False)
class ExtrinsicRefinement:
    """Result of :func:`refine_extrinsics` (axis ``C`` = the rig's cameras).

    Attributes
    ----------
    rig : CameraRig
        The refined rig (same names, sizes, intrinsics and distortion).
    refined : tuple of str
        The cameras whose extrinsics were free.
    gauge : str
        How the similarity ambiguity was fixed (module docstring, step 3).
    observations : (C,) int
        Observations of each camera used in the final solve.
    points : int
        Points with >= 2 used observations.
    before_px, after_px : (C,) float
        Median pixel error of each camera's used observations: before, at the robust
        triangulation with the given rig; after, at the refined points with the refined rig.
    offset_before_px, offset_after_px : (C, 2) float
        Median signed error (observed - projected) per camera: a constant image offset shows
        as a large value here (a camera that turned).
    rotation_deg : (C,) float
        Angle of each camera's change of orientation.
    center_shift_m : (C,) float
        How far each camera centre moved.
    """

    rig: CameraRig
    refined: tuple[str, ...]
    gauge: str
    observations: np.ndarray
    points: int
    before_px: np.ndarray
    after_px: np.ndarray
    offset_before_px: np.ndarray
    offset_after_px: np.ndarray
    rotation_deg: np.ndarray
    center_shift_m: np.ndarray

    def as_dict(self) -> dict:
        """Plain numbers per camera (for a file's metadata, JSON)."""
        out = {"refined": list(self.refined), "gauge": self.gauge, "points": int(self.points), "cameras": {}}
        for c, name in enumerate(self.rig.names):
            out["cameras"][name] = {
                "observations": int(self.observations[c]),
                "residual_before_px": round(float(self.before_px[c]), 3),
                "residual_after_px": round(float(self.after_px[c]), 3),
                "offset_before_px": [round(float(v), 3) for v in self.offset_before_px[c]],
                "offset_after_px": [round(float(v), 3) for v in self.offset_after_px[c]],
                "rotation_deg": round(float(self.rotation_deg[c]), 4),
                "center_shift_m": round(float(self.center_shift_m[c]), 5),
            }
        return out


def _project(R: np.ndarray, t: np.ndarray, K: np.ndarray, dist: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Pixels ``(M, 2)`` of points ``X (M, 3)`` by one camera (OpenCV model, as Camera.project)."""
    from pfmocap.cameras.camera import _distort_normalized

    Xc = X @ R.T + t
    with np.errstate(divide="ignore", invalid="ignore"):
        xd, yd = _distort_normalized(Xc[:, 0] / Xc[:, 2], Xc[:, 1] / Xc[:, 2], dist)
    return np.stack([K[0, 0] * xd + K[0, 1] * yd + K[0, 2], K[1, 1] * yd + K[1, 2]], axis=-1)


def _errors(rig: CameraRig, X: np.ndarray, uv: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """(C, N, 2) signed errors observed - projected; NaN where not ``ok`` or X is NaN."""
    fin = np.all(np.isfinite(X), axis=1)
    uvp = rig.project(np.where(fin[:, None], X, 0.0))
    return np.where((ok & fin[None])[..., None], uv - uvp, np.nan)


def _camera_stats(err: np.ndarray, used: np.ndarray):
    """Median error norm (C,) and median signed error (C, 2) over each camera's used observations."""
    C = err.shape[0]
    med, off = np.full(C, np.nan), np.full((C, 2), np.nan)
    for c in range(C):
        e = err[c][used[c]]
        if e.size:
            med[c] = float(np.median(np.linalg.norm(e, axis=1)))
            off[c] = np.median(e, axis=0)
    return med, off


def _similarity(src: np.ndarray, dst: np.ndarray):
    """Umeyama: ``s, R, t`` minimizing ``sum |s R src_i + t - dst_i|^2`` (points (M, 3), M >= 3)."""
    ms, md = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - ms, dst - md
    U, S, Vt = np.linalg.svd(b.T @ a / len(src))
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1.0
    R = U @ D @ Vt
    var = (a * a).sum() / len(src)
    s = float(np.trace(np.diag(S) @ D) / var) if var > 0 else 1.0
    return s, R, md - s * R @ ms


def _solve(rig, free, uv, ok, X0, loss_px, max_nfev, translation, roll=True):
    """One least-squares solve: refined (R, t) per free camera and points (N, 3) (module step 2).

    A free camera's parameters are a turn ``d`` in its own frame (``R = rodrigues(d) R0``: ``d_x``
    tilts, ``d_y`` pans, ``d_z`` rolls; without ``roll`` only the first two) and, with
    ``translation``, its centre (``t = -R c``); without, the centre stays the given one.
    """
    from scipy.optimize import least_squares
    from scipy.sparse import lil_matrix

    C, N = ok.shape
    has = ok.sum(axis=0) >= 2
    pts = np.flatnonzero(has)
    P = pts.size
    k_rot = 3 if roll else 2
    k_cam = k_rot + (3 if translation else 0)
    col_of = {c: k_cam * k for k, c in enumerate(free)}
    n_cam = k_cam * len(free)
    obs_c, obs_p = np.nonzero(ok[:, pts])  # observation (camera, point-in-pts)
    M = obs_c.size
    target = uv[:, pts][obs_c, obs_p]  # (M, 2)
    cams = list(rig)
    x_cam = [np.r_[np.zeros(k_rot), cams[c].center if translation else []] for c in free]
    x0 = np.concatenate(x_cam + [X0[pts].ravel()])
    sel = [np.flatnonzero(obs_c == c) for c in range(C)]

    def unpack(x):
        Rt = {}
        for c in free:
            p = x[col_of[c]:col_of[c] + k_cam]
            d = np.r_[p[:k_rot], 0.0][:3]
            R = rodrigues_to_matrix(d) @ cams[c].R
            Rt[c] = (R, -R @ (p[k_rot:k_rot + 3] if translation else cams[c].center))
        return Rt, x[n_cam:].reshape(P, 3)

    def fun(x):
        Rt, X = unpack(x)
        r = np.empty((M, 2))
        for c in range(C):
            i = sel[c]
            if i.size == 0:
                continue
            R, t = Rt.get(c, (cams[c].R, cams[c].t))
            r[i] = _project(R, t, cams[c].K, cams[c].dist, X[obs_p[i]]) - target[i]
        return r.ravel()

    J = lil_matrix((2 * M, n_cam + 3 * P), dtype=np.int8)
    rows = np.arange(M)
    for k in range(3):
        J[2 * rows, n_cam + 3 * obs_p + k] = 1
        J[2 * rows + 1, n_cam + 3 * obs_p + k] = 1
    for c in free:
        i = sel[c]
        for k in range(k_cam):
            J[2 * i, col_of[c] + k] = 1
            J[2 * i + 1, col_of[c] + k] = 1
    res = least_squares(fun, x0, jac_sparsity=J.tocsr(), loss="soft_l1", f_scale=float(loss_px),
                        x_scale="jac", max_nfev=max_nfev, method="trf", ftol=1e-10, xtol=1e-10)
    Rt, Xp = unpack(res.x)
    X = np.full((N, 3), np.nan)
    X[pts] = Xp
    return Rt, X


def refine_extrinsics(rig: CameraRig, uv, weights=None, *, cameras=None, fixed=(), translation: bool = False,
                      roll: bool = False, select_px: float = 40.0, loss_px: float = 4.0, min_confidence: float = 0.5,
                      max_nfev: int = 200) -> ExtrinsicRefinement:
    """Refine the rotations and translations of ``rig``'s cameras from observations of ``N`` points.

    Parameters
    ----------
    rig : CameraRig
        The ``C`` cameras as calibrated (intrinsics and distortion are kept).
    uv : array (C, N, 2)
        Distorted pixel observations of the same ``N`` points (e.g. every landmark of every
        frame); NaN = not seen.
    weights : array (C, N), optional
        Detector confidences; an observation below ``min_confidence`` is not used.
    cameras : sequence of str, optional
        The cameras to refine (default: every camera not in ``fixed``).
    fixed : sequence of str
        Cameras kept exactly as given.
    translation : bool
        Also refine the camera centres (default: orientations only, the centres kept as
        calibrated). The centres need landmarks spread through the volume (a subject that
        moves around): for one person standing in one place they trade against the
        orientations (module docstring, step 3).
    roll : bool
        Also turn the cameras about their optical axes (default: pan and tilt only). One
        person near the image centre barely shows a roll (1 degree moves a point 100 px from the
        centre by 1.7 px), so the detector's biases decide it: measured on a synthetic
        HumanEva rig with one camera panned by 1.4 degrees, refining with roll left a 1.3
        degree roll error.
    select_px : float
        An observation farther than this from its point (robust triangulation with the given
        rig, then the refined solution) is left out.
    loss_px : float
        Scale of the soft-L1 loss (pixels).
    max_nfev : int
        Function evaluations per least-squares solve.

    Raises
    ------
    CalibrationError
        A camera named that the rig does not have, no camera to refine, or a camera to refine
        with fewer than 12 observations that agree.
    """
    C = len(rig)
    uv = check_array("uv", uv, (C, None, 2), "fiu").astype(np.float64)
    N = uv.shape[1]
    ok = np.all(np.isfinite(uv), axis=2)
    if weights is not None:
        w = check_array("weights", weights, (C, N), "fiu").astype(np.float64)
        ok &= np.isfinite(w) & (w >= float(min_confidence))
    names = rig.names
    for n in list(fixed) + list(cameras or ()):
        if n not in names:
            raise CalibrationError(f"camera {n!r} is not in the calibration ({', '.join(names)})")
    fixed_i = [names.index(n) for n in fixed]
    free = [c for c in range(C) if c not in fixed_i] if cameras is None else \
        [names.index(n) for n in cameras if names.index(n) not in fixed_i]
    if not free:
        raise CalibrationError("no camera to refine (every camera is fixed)")
    kept = [c for c in range(C) if c not in free]

    tri = triangulate_robust(rig, uv, valid=ok, threshold_px=float(select_px))
    X = np.asarray(tri.points)
    err0 = _errors(rig, X, uv, ok)
    used = ok & (np.linalg.norm(np.nan_to_num(err0, nan=np.inf), axis=2) < select_px)
    for c in free:
        if used[c].sum() < 12:
            raise CalibrationError(f"camera {names[c]}: only {int(used[c].sum())} observations agree with the "
                                   f"other cameras within {select_px:g} px (>= 12 needed to refine it)")
    before, off_before = _camera_stats(err0, used)

    cur, X, _, used = _refine_rounds(rig, free, uv, ok, used, X, select_px, loss_px, max_nfev, translation, roll)

    # gauge (module step 3): a similarity of the world, applied to the free cameras and the points
    if not translation:
        gauge = "camera centres kept as calibrated" + (
            f"; {', '.join(names[c] for c in kept)} fixed" if kept else "; every camera turned (module step 4)")
    elif len(kept) >= 2:
        gauge = f"fixed cameras {', '.join(names[c] for c in kept)}"
    else:
        if len(kept) == 1:
            o = rig[kept[0]].center
            d0 = np.mean([np.linalg.norm(rig[c].center - o) for c in free])
            d1 = np.mean([np.linalg.norm(cur[c].center - o) for c in free])
            s, Rg, tg = d0 / d1, np.eye(3), o - (d0 / d1) * o
            gauge = (f"fixed camera {names[kept[0]]}, scale: the other cameras' mean distance "
                     "from it as given")
        else:
            s, Rg, tg = _similarity(cur.centers, rig.centers)
            gauge = "the similarity mapping the refined camera centres onto the given ones"
        # X' = s Rg X + tg; a camera (R, t) then sees X' as R Rg^T (X' - tg) / s + t, i.e.
        # R' = R Rg^T, t' = s t - R' tg (pixels unchanged: the camera coordinates scale by s)
        cams = []
        for c, cam in enumerate(cur):
            if c in free:
                R2 = cam.R @ Rg.T
                cams.append(cam.replace(R=R2, t=s * cam.t - R2 @ tg))
            else:
                cams.append(cam)
        cur = CameraRig(tuple(cams))
        X = s * X @ Rg.T + tg
    err1 = _errors(cur, X, uv, ok)
    after, off_after = _camera_stats(err1, used)
    rot = np.array([np.degrees(np.linalg.norm(rodrigues(b.R @ a.R.T))) for a, b in zip(rig, cur)])
    shift = np.linalg.norm(cur.centers - rig.centers, axis=1)
    return ExtrinsicRefinement(cur, tuple(names[c] for c in free), gauge, readonly(used.sum(axis=1)),
                               int((used.sum(axis=0) >= 2).sum()), readonly(before), readonly(after),
                               readonly(off_before), readonly(off_after), readonly(rot), readonly(shift))


@dataclass(frozen=True)
class CameraChoice:
    """Result of :func:`choose_cameras`.

    Attributes
    ----------
    cameras : tuple of str
        The cameras to refine (empty: none lowers the error enough).
    baseline_px : float
        Mean over the cameras of the median residual with no camera refined (points re-fitted).
    steps : tuple of dict
        Per greedy step, ``{camera name: mean residual px with it refined too}`` for every
        candidate tried.
    """

    cameras: tuple[str, ...]
    baseline_px: float
    steps: tuple[dict, ...]


def _refine_rounds(rig, free, uv, ok, used, X, select_px, loss_px, max_nfev, translation, roll):
    """Two rounds of: solve the ``free`` cameras and the points on the ``used`` observations,
    then re-select the observations within ``select_px`` of the refined rig.

    Returns (rig, points (N, 3), errors (C, N, 2), used (C, N))."""
    cur = rig
    for _ in range(2):
        Rt, X = _solve(cur, free, uv, used, X, loss_px, max_nfev, translation, roll)
        cur = CameraRig(tuple(cam.replace(R=Rt[c][0], t=Rt[c][1]) if c in Rt else cam for c, cam in enumerate(cur)))
        e = _errors(cur, X, uv, ok)
        used = ok & (np.linalg.norm(np.nan_to_num(e, nan=np.inf), axis=2) < select_px)
    return cur, X, e, used


def _mean_residual(rig, free, uv, ok, select_px, loss_px, max_nfev, translation, roll) -> float:
    """Mean over cameras of the median residual after refining ``free`` (indices; may be empty)."""
    X = np.asarray(triangulate_robust(rig, uv, valid=ok, threshold_px=float(select_px)).points)
    e = _errors(rig, X, uv, ok)
    used = ok & (np.linalg.norm(np.nan_to_num(e, nan=np.inf), axis=2) < select_px)
    _, X, e, used = _refine_rounds(rig, free, uv, ok, used, X, select_px, loss_px, max_nfev, translation, roll)
    med, _ = _camera_stats(e, used)
    return float(np.nanmean(med))


def choose_cameras(rig: CameraRig, uv, weights=None, *, min_gain: float = 0.15, translation: bool = False,
                   roll: bool = False, select_px: float = 40.0, loss_px: float = 4.0, min_confidence: float = 0.5,
                   max_nfev: int = 200) -> CameraChoice:
    """Which cameras to refine: greedily, the one whose refinement (the others fixed) lowers the
    mean residual most, while it lowers it by at least ``min_gain`` (relative), keeping two
    cameras fixed.

    Why not the camera with the largest residual: one turned camera pulls the points and its
    error spreads over the others, and with four cameras the leave-one-out residual of a GOOD
    camera can be the largest (measured on a synthetic HumanEva rig with one camera turned by
    1.5 degrees: the leave-one-out named two good cameras, refining them turned them by 3 degrees
    and moved the subject 10 cm; refining one camera at a time names the turned one: 3.9 px
    against 5.1-5.4 px for the others).

    Parameters are those of :func:`refine_extrinsics`.
    """
    C = len(rig)
    uv = check_array("uv", uv, (C, None, 2), "fiu").astype(np.float64)
    ok = np.all(np.isfinite(uv), axis=2)
    if weights is not None:
        w = check_array("weights", weights, (C, uv.shape[1]), "fiu").astype(np.float64)
        ok &= np.isfinite(w) & (w >= float(min_confidence))
    args = (select_px, loss_px, max_nfev, translation, roll)
    base = cur = _mean_residual(rig, [], uv, ok, *args)
    chosen: list[int] = []
    steps = []
    while len(chosen) < C - 2:
        trial = {c: _mean_residual(rig, chosen + [c], uv, ok, *args) for c in range(C) if c not in chosen}
        steps.append({rig.names[c]: round(v, 3) for c, v in trial.items()})
        best = min(trial, key=trial.get)
        if not trial[best] <= (1.0 - float(min_gain)) * cur:
            break
        chosen.append(best)
        cur = trial[best]
    return CameraChoice(tuple(rig.names[c] for c in chosen), base, tuple(steps))
