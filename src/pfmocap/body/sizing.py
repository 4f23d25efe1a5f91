"""Body size from many frames of approximate joints (not one noisy frame).

Triangulated detector joints are noisy by 1-3 cm per frame and now and then plainly wrong (a
limb exchanged, a joint on the wrong person). Segment lengths between joints of one rigid
segment do not change with the pose, so over frames they are repeated measurements:

1. per frame, the lengths of :data:`SEGMENTS` (thigh, shank, upper arm, forearm on both sides,
   hip and shoulder width, pelvis -> thorax, thorax -> head top);
2. per segment, a robust centre over the frames: frames whose length is more than
   ``outlier_k`` MADs (+ 1 cm) from the median are dropped, then the median of the rest, less
   the lengthening by noise across the segment (``sigma^2 / L``, ``sigma`` the robust spread);
3. the size coefficients (:func:`pfmocap.body.shape.size_from_coefficients`, every length
   mode of :data:`SEGMENT_MODES`: whole-body and per-segment) are fitted so that the model's
   segment lengths (its joints at the default pose) match those robust lengths: maximum a
   posteriori, each segment weighted by its measurement's precision over the frames (and by
   :data:`SEGMENT_WEIGHTS`: joints whose detector definition differs from the model's count
   less), each coefficient with its standard-normal anthropometric prior.

Used by the tracker's automatic start: the size from several frames (or a static trial), then
the first frame's pose alone fitted with ``fit_to_joints(..., size_coeffs=...)``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from pfmocap._arrays import readonly
from pfmocap.body.kinematics import JOINT_NAMES, forward_kinematics, joint_positions
from pfmocap.body.shape import N_SIZE_COEFFS, SIZE_COEFF_BOUNDS, BodySize, size_from_coefficients
from pfmocap.body.skeleton import Skeleton
from pfmocap.errors import SessionError, check_array

__all__ = ["SEGMENTS", "SEGMENT_MODES", "SEGMENT_WEIGHTS", "SizeEstimate", "estimate_size", "segment_lengths"]

log = logging.getLogger(__name__)

_J = {n: i for i, n in enumerate(JOINT_NAMES)}

#: Rigid segments between two of the 15 joints (pose independent lengths).
SEGMENTS: tuple[tuple[str, str], ...] = (
    ("l_hip", "l_knee"), ("r_hip", "r_knee"), ("l_knee", "l_ankle"), ("r_knee", "r_ankle"),
    ("l_shoulder", "l_elbow"), ("r_shoulder", "r_elbow"), ("l_elbow", "l_wrist"), ("r_elbow", "r_wrist"),
    ("l_hip", "r_hip"), ("l_shoulder", "r_shoulder"), ("pelvis", "thorax"), ("thorax", "head"),
)
_SEG = np.array([[_J[a], _J[b]] for a, b in SEGMENTS])

#: Default weight of each segment in the size fit: limbs 1; hip width, trunk 0.5 (detector hips
#: sit outside the joint centres, the thorax is the shoulder midpoint); head 0.25 (extrapolated).
SEGMENT_WEIGHTS: tuple[float, ...] = (1.0,) * 8 + (0.5, 0.5, 0.5, 0.25)

#: The size coefficients that segment lengths measure (:mod:`pfmocap.body.shape`): every length
#: and width mode but the girths, the ankle height and the shoulder drop (no segment of
#: :data:`SEGMENTS` shows them; the silhouettes do, :mod:`pfmocap.tracking.sizing`).
SEGMENT_MODES: tuple[int, ...] = (0, 1, 2, 3, 5, 6, 7, 8, 9, 10, 11, 12)
_DEFINITION_M = 0.01  # a detector's / a clicker's joint vs the model's joint centre (per segment)

# segment length / stature at the average body (for the reference height)
_RATIO = {("l_hip", "l_knee"): 0.235, ("l_knee", "l_ankle"): 0.246, ("l_shoulder", "l_elbow"): 0.186,
          ("l_elbow", "l_wrist"): 0.146}


def segment_lengths(joints) -> np.ndarray:
    """Lengths of :data:`SEGMENTS` in every frame.

    Parameters
    ----------
    joints : (F, 15, 3) float, NaN = unknown

    Returns
    -------
    (F, S) float, NaN where an end joint is unknown
    """
    j = check_array("joints", joints, (None, 15, 3), "fiu").astype(np.float64)
    return np.linalg.norm(j[:, _SEG[:, 0]] - j[:, _SEG[:, 1]], axis=-1)


@dataclass(frozen=True, eq=False)
class SizeEstimate:
    """Result of :func:`estimate_size`.

    Attributes
    ----------
    size : BodySize
    coeffs : (K,) float, reference_height : float (``size_from_coefficients(coeffs, reference_height)``)
    lengths : (S,) float, the robust segment lengths measured (NaN: never measured)
    spread : (S,) float, their robust standard deviation over the frames (1.4826 MAD)
    model_lengths : (S,) float, the fitted model's segment lengths
    frames_used : (F, S) bool, which frame's measurement entered each segment's median
    """

    size: BodySize
    coeffs: np.ndarray
    reference_height: float
    lengths: np.ndarray
    spread: np.ndarray
    model_lengths: np.ndarray
    frames_used: np.ndarray

    @property
    def residual_m(self) -> np.ndarray:
        """(S,) model minus measured segment lengths."""
        return self.model_lengths - self.lengths


def _robust_lengths(L: np.ndarray, k: float):
    """(F, S) -> robust centre (S,), spread (S,), used (F, S)."""
    ok = np.isfinite(L) & (L > 0)
    med = np.array([np.median(L[ok[:, s], s]) if ok[:, s].any() else np.nan for s in range(L.shape[1])])
    mad = np.array([np.median(np.abs(L[ok[:, s], s] - med[s])) if ok[:, s].any() else np.nan
                    for s in range(L.shape[1])])
    with np.errstate(invalid="ignore"):
        used = ok & (np.abs(L - med) <= k * 1.4826 * mad + 0.01)
    centre = np.array([np.median(L[used[:, s], s]) if used[:, s].any() else np.nan for s in range(L.shape[1])])
    spread = np.array([1.4826 * np.median(np.abs(L[used[:, s], s] - centre[s])) if used[:, s].any() else np.nan
                       for s in range(L.shape[1])])
    return centre, spread, used


def _model_lengths(skeleton: Skeleton, C: np.ndarray, h_ref: float, sex) -> np.ndarray:
    """(N, K) coefficient vectors -> (N, S) model segment lengths at the default pose."""
    out = np.empty((C.shape[0], len(SEGMENTS)))
    pose = skeleton.default[None]
    for n in range(C.shape[0]):
        size = size_from_coefficients(np.clip(C[n], SIZE_COEFF_BOUNDS[:, 0], SIZE_COEFF_BOUNDS[:, 1]), h_ref, sex)
        J = joint_positions(skeleton, size, forward_kinematics(skeleton, size, pose))
        out[n] = segment_lengths(J)[0]
    return out


def estimate_size(skeleton: Skeleton, joints, height_m: float | None = None, sex: str | None = None,
                  weights=SEGMENT_WEIGHTS, noise_m: float = 0.01, outlier_k: float = 3.0,
                  min_frames: int = 1, modes=None) -> SizeEstimate:
    """Body size from the joints of several frames (robust segment lengths -> size coefficients).

    A maximum a posteriori fit: each coefficient has its standard-normal prior (the
    anthropometric spread of its proportion, :mod:`pfmocap.body.shape`), each measured
    segment a Gaussian likelihood whose std is its measurement's over the frames used
    (``sqrt(2) noise_m`` or the observed spread, whichever is larger, over ``sqrt(frames)``)
    plus 1 cm for the difference between a joint's definition and the model's joint centre,
    divided by ``sqrt(weight)``. One frame of 3 cm noise moves a segment's coefficient little;
    a hundred frames measure it.

    Parameters
    ----------
    skeleton : Skeleton
    joints : (F, 15, 3) float
        Joints of F frames (world or model frame: only distances are used); NaN = unknown.
    height_m : float, optional
        Known stature (the stature coefficient is then held at 0 and ``height_m`` is the
        reference height); estimated from the limb lengths when None.
    sex : optional, as :func:`pfmocap.body.shape.size_from_coefficients`
    weights : (S,) float
        Weight of each of :data:`SEGMENTS` in the fit (0 = not used).
    noise_m : float
        Expected noise of a joint (m per axis) in one frame.
    outlier_k : float
        Frames further than ``outlier_k`` robust standard deviations (+ 1 cm) from a segment's
        median are not used for that segment.
    min_frames : int
        A segment measured in fewer frames is not used.
    modes : sequence of int, optional
        The size coefficients fitted (default :data:`SEGMENT_MODES`, less the stature when
        ``height_m`` is given); the others stay 0.

    Returns
    -------
    SizeEstimate

    Raises
    ------
    SessionError
        When no limb segment (thigh, shank, upper arm, forearm) is measured at all.
    """
    L = segment_lengths(joints)
    w = check_array("weights", weights, (len(SEGMENTS),), "fiu").astype(np.float64)
    centre, spread, used = _robust_lengths(L, float(outlier_k))
    # noise perpendicular to a segment lengthens it on average by ~sigma^2 / L (sigma ~ spread)
    centre = np.where(np.isfinite(spread), centre - np.nan_to_num(spread) ** 2 / centre, centre)
    n_used = used.sum(axis=0)
    use = np.isfinite(centre) & (n_used >= int(min_frames)) & (w > 0)
    if height_m is not None:
        h_ref = float(height_m)
    else:
        est = []
        for (a, b), r in _RATIO.items():
            for side in ("l", "r"):
                key = (side + a[1:], side + b[1:])
                s = SEGMENTS.index(key)
                if use[s]:
                    est.append(centre[s] / r)
        if not est:
            raise SessionError("estimate_size: no limb segment (thigh, shank, upper arm, forearm) "
                               f"is measured in any of the {L.shape[0]} frames")
        h_ref = float(np.clip(np.median(est), 1.0, 2.3))
    free = np.array(SEGMENT_MODES if modes is None else modes, dtype=np.int64)
    if height_m is not None:
        free = free[free != 0]
    lo, hi = SIZE_COEFF_BOUNDS[free, 0], SIZE_COEFF_BOUNDS[free, 1]
    meas = np.maximum(np.sqrt(2.0) * float(noise_m), np.nan_to_num(spread)) / np.sqrt(np.maximum(n_used, 1))
    sigma = np.sqrt(_DEFINITION_M ** 2 + meas ** 2) / np.sqrt(np.where(w > 0, w, 1.0))
    inv = 1.0 / sigma[use]

    def coeffs_of(X):
        C = np.zeros((X.shape[0], N_SIZE_COEFFS))
        C[:, free] = X
        return C

    def res_batch(X):
        M = _model_lengths(skeleton, coeffs_of(X), h_ref, sex)[:, use]
        return np.concatenate([(M - centre[use]) * inv, X], axis=1)

    def jac(x):
        h = 1e-6
        X = np.repeat(x[None], x.size + 1, axis=0)
        steps = np.where(x + h <= hi, h, -h)
        X[1 + np.arange(x.size), np.arange(x.size)] += steps
        R = res_batch(X)
        return ((R[1:] - R[0]) / steps[:, None]).T

    sol = least_squares(lambda x: res_batch(x[None])[0], np.zeros(free.size), jac=jac, bounds=(lo, hi),
                        method="trf", xtol=1e-10, ftol=1e-10, gtol=1e-10, max_nfev=100)
    c = coeffs_of(sol.x[None])[0]
    size = size_from_coefficients(c, h_ref, sex)
    model = _model_lengths(skeleton, c[None], h_ref, sex)[0]
    log.info("body size from %d frames: height %.3f m (segments used %d of %d)", L.shape[0], size.height,
             int(use.sum()), len(SEGMENTS))
    return SizeEstimate(size=size, coeffs=readonly(c), reference_height=h_ref, lengths=readonly(centre),
                        spread=readonly(spread), model_lengths=readonly(model),
                        frames_used=readonly(used))
