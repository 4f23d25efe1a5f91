"""Gaussian diffusion of particles on a subset of DOFs, inside the search-space limits.

Limits are respected by *reflection*: a sample that leaves ``[lower, upper]`` is mirrored back
at the bound it crossed (repeatedly, i.e. folded with period ``2 (upper - lower)``). Unlike
clipping this never piles probability mass onto the bound, and unlike rejection it costs
nothing; frozen DOFs (``lower == upper``) stay at their value.

The three noise models of the annealed particle filter (Bandouch & Beetz sec. 3.1):

* ``constant``: per-DOF std ``sigma * alpha ** m`` at annealing layer ``m`` (0 = motion model);
* ``variance``: per-DOF weighted std of the last layer's particle set times ``scale``;
* ``covariance``: the full weighted covariance of the last layer's set times ``scale ** 2``,
  sampled through its Cholesky factor (with a diagonal jitter that keeps it positive definite).
"""

from __future__ import annotations

import numpy as np

from pfmocap.errors import ShapeError, check_array


def reflect_into(x: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Fold values ``x`` (N, d) into ``[lower, upper]`` (d,) by mirroring at the bounds.

    Only the (few) values outside the limits are folded; frozen DOFs (``lower == upper``)
    are set to their value. Returns a new array.
    """
    x = check_array("x", x, (None, np.shape(lower)[0]), "fiu")
    return _reflect_inplace(np.array(x, dtype=float), lower, upper)


def _reflect_inplace(x: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    lower = np.asarray(lower, float)
    upper = np.asarray(upper, float)
    bad = (x < lower) | (x > upper)
    if bad.any():
        rows, cols = np.nonzero(bad)
        lo, width = lower[cols], (upper - lower)[cols]
        v = x[rows, cols] - lo
        free = width > 0
        period = np.where(free, 2.0 * width, 1.0)
        v = np.mod(v, period)
        v = np.minimum(v, period - v)
        # rounding at the bounds (mod of an exact multiple) can land a hair outside
        x[rows, cols] = np.where(free, np.clip(v + lo, lo, lo + width), lo)
    return x


def _check(poses, dofs, lower, upper):
    poses = check_array("poses", poses, (None, None), "f")
    d = poses.shape[1]
    lower = check_array("lower", lower, (d,), "fiu")
    upper = check_array("upper", upper, (d,), "fiu")
    dofs = np.asarray(dofs, dtype=np.intp)
    if dofs.ndim != 1 or (dofs.size and (dofs.min() < 0 or dofs.max() >= d)):
        raise ShapeError(f"dofs: need 1-D indices in [0, {d})")
    return poses, dofs, lower, upper


def diffuse(rng: np.random.Generator, poses: np.ndarray, std: np.ndarray, dofs: np.ndarray,
            lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Add independent Gaussian noise to the DOFs ``dofs`` of every particle, reflected into limits.

    Parameters
    ----------
    poses : (P, D) float
    std : (d,) float
        Standard deviation per diffused DOF, ``d = len(dofs)``.
    dofs : (d,) int
    lower, upper : (D,) float

    Returns
    -------
    (P, D) float: a new array (the other DOFs are copied unchanged).
    """
    poses, dofs, lower, upper = _check(poses, dofs, lower, upper)
    std = check_array("std", std, (dofs.size,), "fiu")
    if dofs.size == 0:
        return poses.copy()
    noise = rng.standard_normal((poses.shape[0], dofs.size))
    noise *= std
    if _is_all(dofs, poses.shape[1]):  # no fancy indexing on the common all-DOF path
        noise += poses
        return _reflect_inplace(noise, lower, upper)
    out = poses.copy()
    noise += poses[:, dofs]
    out[:, dofs] = _reflect_inplace(noise, lower[dofs], upper[dofs])
    return out


def _is_all(dofs: np.ndarray, d: int) -> bool:
    return dofs.size == d and dofs[0] == 0 and dofs[-1] == d - 1 and bool(np.all(np.diff(dofs) == 1))


def diffuse_cov(rng: np.random.Generator, poses: np.ndarray, cov: np.ndarray, dofs: np.ndarray,
                lower: np.ndarray, upper: np.ndarray, jitter: float = 1e-10) -> np.ndarray:
    """Add correlated Gaussian noise ``N(0, cov)`` to the DOFs ``dofs``, reflected into limits.

    Parameters
    ----------
    poses : (P, D) float
    cov : (d, d) float
        Symmetric positive semi-definite covariance of the noise on ``dofs``.
    dofs : (d,) int
    lower, upper : (D,) float
    jitter : float
        Added to the diagonal, relative to its mean, if the Cholesky factorization fails.
    """
    poses, dofs, lower, upper = _check(poses, dofs, lower, upper)
    cov = check_array("cov", cov, (dofs.size, dofs.size), "fiu").astype(float)
    out = poses.copy()
    if dofs.size == 0:
        return out
    chol = cholesky_jittered(cov, jitter)
    noise = rng.standard_normal((poses.shape[0], dofs.size)) @ chol.T
    noise += poses[:, dofs]
    out[:, dofs] = _reflect_inplace(noise, lower[dofs], upper[dofs])
    return out


def cholesky_jittered(cov: np.ndarray, jitter: float = 1e-10) -> np.ndarray:
    """Lower Cholesky factor of ``cov`` (d, d), adding growing diagonal jitter until it succeeds."""
    cov = 0.5 * (cov + cov.T)
    scale = float(np.mean(np.diag(cov))) if cov.size else 0.0
    scale = scale if scale > 0 else 1.0
    eps = jitter
    eye = np.eye(cov.shape[0])
    for _ in range(12):
        try:
            return np.linalg.cholesky(cov + eps * scale * eye)
        except np.linalg.LinAlgError:
            eps = max(eps * 100.0, 1e-12)
    # numerically hopeless: fall back to the (clipped) diagonal
    return np.diag(np.sqrt(np.clip(np.diag(cov), 0.0, None)))


def weighted_std(poses: np.ndarray, weights: np.ndarray, dofs: np.ndarray) -> np.ndarray:
    """Weighted per-DOF standard deviation (d,) of ``poses`` (P, D) on ``dofs`` (d,)."""
    x = poses[:, dofs]
    mu = weights @ x
    return np.sqrt(np.maximum(weights @ (x - mu) ** 2, 0.0))


def weighted_cov(poses: np.ndarray, weights: np.ndarray, dofs: np.ndarray) -> np.ndarray:
    """Weighted covariance (d, d) of ``poses`` (P, D) on ``dofs`` (d,) (weights sum to 1)."""
    x = poses[:, dofs]
    xc = x - weights @ x
    return (xc * weights[:, None]).T @ xc


def layer_noise(rng: np.random.Generator, variant: str, poses: np.ndarray, weights: np.ndarray,
                source: np.ndarray, dofs: np.ndarray, sigma: np.ndarray, layer: int,
                lower: np.ndarray, upper: np.ndarray, alpha: float, scale: float,
                floor: float) -> np.ndarray:
    """Diffuse ``poses`` (P, D) on ``dofs`` with one of the three APF noise models.

    ``source`` (P', D) with ``weights`` (P',) is the last layer's weighted set that the
    ``variance`` / ``covariance`` models measure; ``sigma`` (D,) is the motion-model std
    (``constant``: ``sigma * alpha ** layer``; the others never go below ``floor * sigma``
    per DOF so a collapsed set can still move).
    """
    sig = sigma[dofs]
    if variant == "constant":
        return diffuse(rng, poses, sig * alpha**layer, dofs, lower, upper)
    if variant == "variance":
        std = np.maximum(scale * weighted_std(source, weights, dofs), floor * sig)
        return diffuse(rng, poses, std, dofs, lower, upper)
    if variant == "covariance":
        cov = (scale * scale) * weighted_cov(source, weights, dofs)
        cov[np.diag_indices_from(cov)] += (floor * sig) ** 2
        return diffuse_cov(rng, poses, cov, dofs, lower, upper)
    raise ValueError(f"unknown diffusion variant {variant!r}")
