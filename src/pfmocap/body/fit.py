"""Fit body size + pose to 15 known 3D joints (initialization of a tracker, sizing a subject).

Bounded least squares (``scipy.optimize.least_squares``, trust-region reflective) over the
size coefficients and the active pose DOFs, bounds = size-coefficient bounds and joint
limits. Residuals: model joint minus target joint (metres) for every known joint, plus a
weak prior pulling unobservable DOFs (twists, wrist, toes, spine split) to their defaults.
The Jacobian is a forward difference evaluated as ONE batched FK call.

Initialization: root translation = the pelvis joint (the model's root IS the hip-centre
midpoint), root orientation from the hip line (left) and the pelvis->thorax line (up; the
``up`` argument when the thorax is unknown), height from the median of segment-length /
anthropometric-ratio estimates when not given. A few restarts of the limbs are tried when
the first solution leaves a joint more than 2 cm off.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
from scipy.optimize import least_squares

from pfmocap.body.kinematics import JOINT_NAMES, forward_kinematics, joint_positions
from pfmocap.body.shape import (
    JOINT_MODES,
    N_SIZE_COEFFS,
    SIZE_COEFF_BOUNDS,
    BodySize,
    full_coefficients,
    size_from_coefficients,
)
from pfmocap.body.skeleton import Skeleton
from pfmocap.errors import SessionError, check_array

__all__ = ["FitResult", "estimate_height", "fit_to_joints"]

log = logging.getLogger(__name__)

_J = {n: i for i, n in enumerate(JOINT_NAMES)}
# (joint a, joint b, length / height) at the average body (pose independent segments)
_RATIOS = (
    ("l_hip", "l_knee", 0.235), ("r_hip", "r_knee", 0.235),
    ("l_knee", "l_ankle", 0.246), ("r_knee", "r_ankle", 0.246),
    ("l_shoulder", "l_elbow", 0.186), ("r_shoulder", "r_elbow", 0.186),
    ("l_elbow", "l_wrist", 0.146), ("r_elbow", "r_wrist", 0.146),
    ("l_hip", "r_hip", 0.095),
)
_PRIOR_W = 0.003  # metres of residual per radian of deviation from the default
_TR_SOLVER = "exact"


@dataclasses.dataclass(frozen=True, eq=False)
class FitResult:
    """Result of :func:`fit_to_joints`.

    Attributes
    ----------
    size : BodySize
    pose : (D,) float
        Active-DOF pose of the skeleton.
    residual_m : (15,) float
        Distance of every fitted joint to its target (NaN where the target was unknown).
    coeffs : (K,) float
        Fitted size coefficients (relative to ``reference_height``).
    reference_height : float
    """

    size: BodySize
    pose: np.ndarray
    residual_m: np.ndarray
    coeffs: np.ndarray
    reference_height: float

    def __iter__(self):  # ``size, pose, residual_m = fit_to_joints(...)``
        return iter((self.size, self.pose, self.residual_m))


def estimate_height(joints: np.ndarray) -> float:
    """Stature estimate (m) from pose-independent segment lengths of 15 joints (NaN allowed).

    Parameters
    ----------
    joints : (15, 3) float
    """
    j = check_array("joints", joints, (15, 3), "fiu").astype(np.float64)
    est = []
    for a, b, r in _RATIOS:
        d = np.linalg.norm(j[_J[a]] - j[_J[b]])
        if np.isfinite(d) and d > 0:
            est.append(d / r)
    if not est:
        raise SessionError("cannot estimate the height: no known limb segment among the joints")
    return float(np.clip(np.median(est), 1.0, 2.3))


def _root_init(j: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(6,) root tx ty tz yaw pitch roll from pelvis, hips, thorax (fallback: shoulders, up)."""
    known = np.all(np.isfinite(j), axis=1)
    pel = j[_J["pelvis"]] if known[_J["pelvis"]] else np.nanmean(j[known], axis=0)
    if known[_J["l_hip"]] and known[_J["r_hip"]]:
        y = j[_J["l_hip"]] - j[_J["r_hip"]]
        if not known[_J["pelvis"]]:
            pel = 0.5 * (j[_J["l_hip"]] + j[_J["r_hip"]])
    elif known[_J["l_shoulder"]] and known[_J["r_shoulder"]]:
        y = j[_J["l_shoulder"]] - j[_J["r_shoulder"]]
    else:
        y = np.cross(up, [1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.cross(up, [0.0, 1.0, 0.0])
    z = j[_J["thorax"]] - pel if known[_J["thorax"]] else up.copy()
    y = y / np.linalg.norm(y)
    z = z - np.dot(z, y) * y
    nz = np.linalg.norm(z)
    if nz < 1e-9:
        z = up - np.dot(up, y) * y
        nz = np.linalg.norm(z)
    z = z / nz
    x = np.cross(y, z)
    R = np.stack([x, y, z], axis=1)  # = Rz(yaw) Ry(pitch) Rx(roll)
    pitch = np.arcsin(np.clip(-R[2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[1, 0], R[0, 0])
    roll = np.arctan2(R[2, 1], R[2, 2])
    return np.array([*pel, yaw, pitch, roll])


def _rot(axis, angle):
    a = np.asarray(axis, float)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


def _unit(v):
    n = np.linalg.norm(v)
    return v / n if np.isfinite(n) and n > 1e-9 else None


def _limb_init(skeleton: Skeleton, pose: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Analytic limb / neck angles from the joint directions, in the root frame (spine at rest)."""
    pose = pose.copy()
    Rr = _rot([0, 0, 1], pose[3]) @ _rot([0, 1, 0], pose[4]) @ _rot([1, 0, 0], pose[5])

    def local(a, b):
        if not (np.all(np.isfinite(j[_J[a]])) and np.all(np.isfinite(j[_J[b]]))):
            return None
        return _unit(Rr.T @ (j[_J[b]] - j[_J[a]]))

    def setd(name, value):
        if name in skeleton.dof_names:
            k = skeleton.dof_index(name)
            pose[k] = np.clip(value, skeleton.lower[k], skeleton.upper[k])

    d = local("thorax", "head")
    if d is not None:
        setd("neck_bend", np.arcsin(np.clip(d[1], -1, 1)))
        setd("neck_flex", np.arctan2(d[0], d[2]))
    for s, sg in (("l", 1.0), ("r", -1.0)):
        for a, b, c, j1, j2 in (("hip", "knee", "ankle", "hip", "knee"), ("shoulder", "elbow", "wrist",
                                                                         "shoulder", "elbow")):
            d1 = local(f"{s}_{a}", f"{s}_{b}")
            if d1 is None:
                continue
            ab0 = np.arcsin(np.clip(sg * d1[1], -1, 1))
            fl0 = np.arctan2(d1[0], -d1[2])
            d2 = local(f"{s}_{b}", f"{s}_{c}")
            bend_name = f"{s}_{'knee' if j2 == 'knee' else 'elbow'}_flex"
            rot_name = f"{s}_{j1}_rot"
            bax = [0, 1, 0] if j2 == "knee" else [0, -1, 0]
            bend = 0.0 if d2 is None else np.arccos(np.clip(d1 @ d2, -1, 1))
            best = (np.inf, None)
            # two Euler branches give the same segment direction: (f, a) and (f + pi, pi - a)
            for fl, ab in ((fl0, ab0), (fl0 + np.pi, np.pi - ab0), (fl0 - np.pi, np.pi - ab0)):
                cand = pose.copy()
                setd_in = {f"{s}_{j1}_abd": ab, f"{s}_{j1}_flex": fl, bend_name: bend}
                for name, v in setd_in.items():
                    if name in skeleton.dof_names:
                        kk = skeleton.dof_index(name)
                        cand[kk] = np.clip(v, skeleton.lower[kk], skeleton.upper[kk])
                Rp = _rot([0, -1, 0], cand[skeleton.dof_index(f"{s}_{j1}_flex")]) @ _rot(
                    [sg, 0, 0], cand[skeleton.dof_index(f"{s}_{j1}_abd")])
                err = np.linalg.norm(Rp @ np.array([0, 0, -1.0]) - d1)
                if d2 is not None and rot_name in skeleton.dof_names:
                    k = skeleton.dof_index(rot_name)
                    rax = skeleton.dof_axis[list(skeleton.full_dof_names).index(rot_name)]
                    Rb = _rot(bax, cand[skeleton.dof_index(bend_name)])
                    grid = np.linspace(skeleton.lower[k], skeleton.upper[k], 37)
                    errs = [np.linalg.norm(Rp @ _rot(rax, r) @ Rb @ np.array([0, 0, -1.0]) - d2) for r in grid]
                    cand[k] = grid[int(np.argmin(errs))]
                    err += min(errs)
                if err < best[0]:
                    best = (err, cand)
            pose = best[1]
    return pose


def fit_to_joints(
    skeleton: Skeleton,
    joints: np.ndarray,
    height_m: float | None = None,
    up=(0.0, 0.0, 1.0),
    sex: str | None = None,
    restarts: int = 6,
    seed: int = 0,
    noise_m: float = 0.01,
    size_coeffs=None,
) -> FitResult:
    """Fit size coefficients and pose so that the model's 15 joints match ``joints``.

    Parameters
    ----------
    skeleton : Skeleton
    joints : (15, 3) float
        Target joints (world, metres, :data:`JOINT_NAMES` order); NaN rows are unknown.
    height_m : float, optional
        Known stature; the stature coefficient is then held at 0. Estimated when None.
    up : (3,) float
        World up direction (used only when the thorax is unknown).
    sex : {None, "male", "female", "m", "f"}, optional
        Sex-specific width proportions (see :func:`pfmocap.body.shape.size_from_coefficients`).
    noise_m : float
        Expected joint noise (m per axis): weight of the standard-normal prior on the size
        coefficients (small = trust the joints; ~the noise = MAP estimate). The coefficients
        fitted are :data:`pfmocap.body.shape.JOINT_MODES` (the stature's only without ``height_m``).
    restarts : int
        Extra limb restarts tried when a joint stays > 2 cm off (deterministic, ``seed``).
    size_coeffs : (K,) or (5,) float, optional
        A known size (e.g. :func:`pfmocap.body.sizing.estimate_size` over several frames): the
        pose alone is fitted, with ``height_m`` as the reference height (required then).

    Returns
    -------
    FitResult
    """
    j = check_array("joints", joints, (15, 3), "fiu").astype(np.float64)
    upv = check_array("up", up, (3,), "fiu").astype(np.float64)
    upv = upv / np.linalg.norm(upv)
    known = np.all(np.isfinite(j), axis=1)
    if known.sum() < 4:
        raise SessionError(f"fit_to_joints: only {int(known.sum())} of 15 joints are known (need >= 4)")
    h_ref = float(height_m) if height_m is not None else estimate_height(j)
    free_c = np.array([k for k in JOINT_MODES if height_m is None or k != 0], dtype=np.int64)
    base_c = np.zeros(N_SIZE_COEFFS)
    if size_coeffs is not None:
        if height_m is None:
            raise ValueError("fit_to_joints: size_coeffs needs height_m (its reference height)")
        base_c = full_coefficients(size_coeffs)
        free_c = np.arange(0)
    K, D = free_c.size, skeleton.n_dofs
    lo = np.concatenate([SIZE_COEFF_BOUNDS[free_c, 0], skeleton.lower])
    hi = np.concatenate([SIZE_COEFF_BOUNDS[free_c, 1], skeleton.upper])
    target = j[known]
    prior_idx = np.arange(6, D)  # every DOF but the root's
    prior_ref = skeleton.default[prior_idx]

    def unpack(x):
        c = base_c.copy()
        c[free_c] = x[:K]
        return c, x[K:]

    def model_joints(X):  # X (N, K + D) -> (N, 15, 3), all sizes differ: one FK per size
        out = np.empty((X.shape[0], 15, 3))
        # group identical size vectors (the Jacobian's pose columns share the base size)
        keys = [X[n, :K].tobytes() for n in range(X.shape[0])]
        for key in dict.fromkeys(keys):
            rows = np.array([n for n, k in enumerate(keys) if k == key])
            c, _ = unpack(X[rows[0]])
            size = size_from_coefficients(np.clip(c, SIZE_COEFF_BOUNDS[:, 0], SIZE_COEFF_BOUNDS[:, 1]), h_ref, sex)
            T = forward_kinematics(skeleton, size, X[rows, K:])
            out[rows] = joint_positions(skeleton, size, T)
        return out

    def residuals_batch(X):  # (N, M)
        J = model_joints(X)[:, known]
        r_j = (J - target).reshape(X.shape[0], -1)
        r_p = _PRIOR_W * (X[:, K + prior_idx] - prior_ref)
        r_c = noise_m * X[:, :K]
        return np.concatenate([r_j, r_p, r_c], axis=1)

    def fun(x):
        return residuals_batch(x[None])[0]

    def jac(x):
        h = 1e-6
        X = np.repeat(x[None], x.size + 1, axis=0)
        steps = np.where(x + h <= hi, h, -h)
        X[1 + np.arange(x.size), np.arange(x.size)] += steps
        R = residuals_batch(X)
        return ((R[1:] - R[0]) / steps[:, None]).T

    def solve(x0):
        x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
        res = least_squares(fun, x0, jac=jac, bounds=(lo, hi), method="trf", x_scale="jac",
                            tr_solver=_TR_SOLVER, xtol=1e-9, ftol=1e-9, gtol=1e-9, max_nfev=150)
        return res

    x0 = np.concatenate([np.zeros(K), skeleton.default])
    x0[K:K + 6] = _root_init(j, upv)
    x0[K:] = _limb_init(skeleton, x0[K:], j)
    best = solve(x0)
    rng = np.random.default_rng(seed)
    limb = np.arange(K + 6, K + D)

    def stuck(res):  # one joint far worse than the rest: a local minimum, not noise
        d = np.linalg.norm(res.fun[: 3 * known.sum()].reshape(-1, 3), axis=1)
        return d.max() > max(0.02, 4.0 * np.median(d))

    for n in range(restarts):
        if not stuck(best):
            break
        if n % 2 == 0:  # from the analytic start, root orientation and size jittered
            xs = x0.copy()
            xs[K + 3:K + 6] += rng.normal(0, 0.25, 3)
        else:  # around the best so far, limbs jittered
            xs = best.x.copy()
            span = hi[limb] - lo[limb]
            xs[limb] = best.x[limb] + rng.normal(0, 0.15 * (1 + n // 2), limb.size) * span
        xs[:K] = rng.normal(0, 1.0, K)
        xs = np.clip(xs, lo, hi)
        res = solve(xs)
        if res.cost < best.cost:
            best = res
    c, pose = unpack(best.x)
    size = size_from_coefficients(c, h_ref, sex)
    J = joint_positions(skeleton, size, forward_kinematics(skeleton, size, pose[None]))[0]
    resid = np.linalg.norm(J - j, axis=1)
    resid[~known] = np.nan
    if np.nanmax(resid) > 0.05:
        log.warning("fit_to_joints: worst joint %s is %.1f cm off", JOINT_NAMES[int(np.nanargmax(resid))],
                    100 * np.nanmax(resid))
    return FitResult(size=size, pose=pose, residual_m=resid, coeffs=c, reference_height=h_ref)
