"""Multi-view triangulation with outlier rejection (detected 2D keypoints -> 3D points).

A 2D detector is wrong in some views: a limb hidden behind the body is guessed, a person seen
from behind gets left and right exchanged, a view misses the point. :func:`triangulate_robust`
treats every point independently:

1. **Hypotheses over camera subsets**: every pair of views that observe the point (all
   ``C (C - 1) / 2`` of them: exhaustive, deterministic RANSAC; ``C <= 8`` gives <= 28 pairs)
   is triangulated by the (weighted) linear DLT of :meth:`CameraRig.triangulate`.
2. **Scoring** (MSAC): a hypothesis costs ``sum_c w_c min(e_c^2, tau^2)`` over the views that
   observe the point, ``e_c`` the pixel reprojection error, ``tau = threshold_px``, ``w_c`` the
   observation's weight (detector confidence). A hypothesis behind one of its two cameras is
   rejected. The cheapest hypothesis wins; its inliers are the views with ``e_c < tau``.
3. **Refit**: the inliers are triangulated together (weighted DLT + Gauss-Newton on the
   weighted pixel error), inliers re-selected at ``tau`` around the refit, ``iterations`` times.
4. A point with fewer than ``min_views`` inliers is NaN (with no inliers).

Optional **left/right exchange** (``swap_pairs``): for symmetric keypoint pairs ``(i, j)``, each
view's two observations are tried exchanged (the pair solved again as above, every candidate in
one batch); a view whose exchange lowers the pair's MSAC cost below ``swap_margin`` x the cost as
given has them exchanged, and every point is solved again. Greedy: per round at most one view
per pair (the best), rounds until nothing improves. The decision is per view and per pair (a
detector that flips a whole person flips every pair); it needs the other views to agree (a pair
flipped in half of the views is ambiguous without weights).

Residuals are reported for every valid observation against the final point (inliers or not),
so callers can judge a view (e.g. a tracking health measure).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from pfmocap._arrays import readonly
from pfmocap.errors import ShapeError, check_array

__all__ = ["RobustTriangulation", "triangulate_robust"]


@dataclass(frozen=True, eq=False)
class RobustTriangulation:
    """Result of :func:`triangulate_robust`.

    Attributes
    ----------
    points : (N, 3) float
        World points; NaN where fewer than ``min_views`` views agree.
    inliers : (C, N) bool
        Views used for each point (after the left/right exchange, when one was made).
    residuals_px : (C, N) float
        Reprojection error of every valid observation at the final point (inlier or not), NaN
        where the view has no valid observation or the point is NaN.
    swapped : (C, S) bool
        For each of the ``S`` swap pairs, whether the view's two observations were exchanged.
    uv : (C, N, 2) float
        The observations used (after the exchanges).
    """

    points: np.ndarray
    inliers: np.ndarray
    residuals_px: np.ndarray
    swapped: np.ndarray
    uv: np.ndarray

    @property
    def n_inliers(self) -> np.ndarray:
        """(N,) int number of inlier views per point."""
        return self.inliers.sum(axis=0)

    def inlier_residual_px(self) -> np.ndarray:
        """(N,) mean pixel residual over each point's inlier views (NaN without inliers)."""
        r = np.where(self.inliers, self.residuals_px, np.nan)
        with np.errstate(invalid="ignore"):
            n = self.inliers.sum(axis=0)
            return np.where(n > 0, np.nansum(r, axis=0) / np.maximum(n, 1), np.nan)


def _pair_hypotheses(rig, uv: np.ndarray, ok: np.ndarray, w: np.ndarray):
    """Triangulate every point from every camera pair in one batched DLT.

    Returns ``X (S, N, 3)`` (NaN where the pair does not observe the point or the point lies
    behind one of the pair's cameras) and the pairs ``(S, 2)``.
    """
    C, N = ok.shape
    pairs = np.array(list(itertools.combinations(range(C), 2)), dtype=np.int64).reshape(-1, 2)
    S = pairs.shape[0]
    sel = np.zeros((S, C), bool)
    sel[np.arange(S), pairs[:, 0]] = True
    sel[np.arange(S), pairs[:, 1]] = True
    valid = (sel[:, :, None] & ok[None]).transpose(1, 0, 2).reshape(C, S * N)  # (C, S*N)
    uv_t = np.broadcast_to(uv[:, None], (C, S, N, 2)).reshape(C, S * N, 2)
    w_t = np.broadcast_to(w[:, None], (C, S, N)).reshape(C, S * N)
    X = rig.triangulate(uv_t, valid, weights=np.where(valid, w_t, 0.0)).reshape(S, N, 3)
    _, z = rig.project_with_depth(np.where(np.isfinite(X), X, 0.0))  # (C, S, N)
    for s, (a, b) in enumerate(pairs):
        behind = (z[a, s] <= 0) | (z[b, s] <= 0)
        X[s, behind] = np.nan
    return X, pairs


def _errors(rig, X: np.ndarray, uv: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Pixel errors ``(C, ..., N)`` of points ``X (..., N, 3)``; NaN where invalid or X is NaN."""
    finite = np.all(np.isfinite(X), axis=-1)
    uvp = rig.project(np.where(finite[..., None], X, 0.0))  # (C, ..., N, 2)
    extra = X.ndim - 2
    obs = uv.reshape(uv.shape[0], *([1] * extra), *uv.shape[1:])
    okb = ok.reshape(ok.shape[0], *([1] * extra), ok.shape[1])
    e = np.linalg.norm(uvp - obs, axis=-1)
    return np.where(okb & finite[None], e, np.nan)


def _msac(e: np.ndarray, w: np.ndarray, tau: float) -> np.ndarray:
    """``sum_c w_c min(e_c^2, tau^2)`` over axis 0 (NaN errors of valid views cost tau^2)."""
    c = np.minimum(np.where(np.isfinite(e), e, tau) ** 2, tau * tau)
    return np.sum(w * c, axis=0)


def _solve(rig, uv, ok, w, tau, min_views, refine, iterations):
    """Steps 1-4 of the module docstring for every point: (X (N, 3), inliers (C, N), e (C, N))."""
    C, N = ok.shape
    X = np.full((N, 3), np.nan)
    inl = np.zeros((C, N), bool)
    if C < 2 or not np.any(ok.sum(axis=0) >= 2):
        return X, inl, _errors(rig, X, uv, ok)
    H, _ = _pair_hypotheses(rig, uv, ok, w)  # (S, N, 3)
    E = _errors(rig, H, uv, ok)  # (C, S, N)
    cost = _msac(E, w[:, None, :] * ok[:, None, :], tau)  # (S, N)
    cost = np.where(np.all(np.isfinite(H), axis=-1), cost, np.inf)
    best = np.argmin(cost, axis=0)  # (N,)
    have = np.isfinite(cost[best, np.arange(N)])
    e_best = E[:, best, np.arange(N)]  # (C, N)
    inl = ok & (e_best < tau) & have[None]
    for _ in range(max(int(iterations), 1)):
        enough = inl.sum(axis=0) >= max(min_views, 2)
        X = rig.triangulate(uv, inl & enough[None], refine=refine, weights=np.where(inl, w, 0.0))
        e = _errors(rig, X, uv, ok)
        new = ok & (e < tau)
        if np.array_equal(new, inl):
            break
        # keep the hypothesis' inliers where the refit lost too many (never drop below 2 views)
        keep = new.sum(axis=0) >= max(min_views, 2)
        inl = np.where(keep[None], new, inl)
    enough = inl.sum(axis=0) >= max(min_views, 2)
    X[~enough] = np.nan
    inl &= enough[None]
    return X, inl, _errors(rig, X, uv, ok)


def _find_swaps(rig, uv, ok, w, e, pairs, tau, min_views, refine, iterations, margin,
                done) -> np.ndarray:
    """(C, S) bool: for each pair, the one view (if any) whose two observations fit best exchanged.

    Every (view, pair) exchange not ``done`` yet is tried as its own 2-point problem (all in one
    batch): the pair solved again with that view's two observations exchanged. The view whose
    exchange lowers the pair's MSAC cost most, and below ``margin`` x its cost as given, wins
    (one per pair and round: two views that each look flipped against the other cannot both
    be exchanged on the same evidence).
    """
    C = ok.shape[0]
    cand = [(c, s) for s, (i, j) in enumerate(pairs) for c in range(C)
            if ok[c, i] and ok[c, j] and not done[c, s]]
    swapped = np.zeros((C, pairs.shape[0]), bool)
    if not cand:
        return swapped
    V = len(cand)
    idx = np.array([[pairs[s][0], pairs[s][1]] for _, s in cand])  # (V, 2)
    uv_v, ok_v, w_v = uv[:, idx], ok[:, idx], w[:, idx]  # (C, V, 2[, 2])
    cams = np.array([c for c, _ in cand])
    rows = np.arange(V)
    for a in (uv_v, ok_v, w_v):
        a[cams, rows, 0], a[cams, rows, 1] = a[cams, rows, 1].copy(), a[cams, rows, 0].copy()
    _, _, e_v = _solve(rig, uv_v.reshape(C, 2 * V, 2), ok_v.reshape(C, 2 * V), w_v.reshape(C, 2 * V),
                       tau, min_views, refine, iterations)
    cost_v = _msac(e_v.reshape(C, V, 2), w_v, tau).sum(axis=-1)  # (V,)
    e0 = e[:, idx]
    cost_0 = _msac(e0, w[:, idx], tau).sum(axis=-1)
    better = cost_v < margin * cost_0
    best: dict[int, int] = {}
    for k in np.flatnonzero(better):
        s = cand[k][1]
        if s not in best or cost_v[k] - cost_0[k] < cost_v[best[s]] - cost_0[best[s]]:
            best[s] = k
    for s, k in best.items():
        swapped[cams[k], s] = True
    return swapped


def triangulate_robust(rig, uv, weights=None, valid=None, *, threshold_px: float = 15.0,
                       min_views: int = 2, refine: int = 3, iterations: int = 3,
                       swap_pairs=(), swap_margin: float = 0.5) -> RobustTriangulation:
    """Triangulate ``N`` points from ``C`` views, rejecting the views that disagree.

    Parameters
    ----------
    rig : CameraRig
        The ``C`` cameras (distortion included).
    uv : array (C, N, 2)
        Distorted pixel observations; NaN = not seen.
    weights : array (C, N), optional
        Observation weights in ``[0, inf)`` (detector confidences / visibilities); 0 = not seen.
    valid : bool array (C, N), optional
        Observations to consider (default: every finite one with a positive weight).
    threshold_px : float
        Reprojection error (pixels) below which a view is an inlier.
    min_views : int
        Fewest inlier views of a point (>= 2).
    refine : int
        Gauss-Newton steps of each refit.
    iterations : int
        Refit / re-select rounds after the best hypothesis.
    swap_pairs : sequence of (i, j)
        Point index pairs that a detector may exchange in a view (left / right keypoints).
    swap_margin : float
        An exchange is made when it lowers the pair's MSAC cost in that view below
        ``swap_margin`` x the cost as given.

    Returns
    -------
    RobustTriangulation
    """
    C = len(rig)
    uv = check_array("uv", uv, (C, None, 2), "fiu").astype(np.float64)
    N = uv.shape[1]
    ok = np.all(np.isfinite(uv), axis=2)
    if valid is not None:
        ok &= check_array("valid", valid, (C, N), "b")
    if weights is None:
        w = np.ones((C, N))
    else:
        w = check_array("weights", weights, (C, N), "fiu").astype(np.float64)
        if np.any(w[ok & np.isfinite(w)] < 0):
            raise ShapeError("weights: must be >= 0")
        ok &= np.isfinite(w) & (w > 0)
        w = np.where(ok, w, 0.0)
    tau = float(threshold_px)
    if not tau > 0:
        raise ValueError(f"threshold_px must be > 0, got {threshold_px!r}")
    if int(min_views) < 2:
        raise ValueError(f"min_views must be >= 2, got {min_views!r}")
    pairs = np.asarray(list(swap_pairs), dtype=np.int64).reshape(-1, 2)
    if pairs.size and (pairs.min() < 0 or pairs.max() >= N):
        raise ShapeError(f"swap_pairs: indices must be in [0, {N}), got {pairs.tolist()}")
    uv = np.where(ok[..., None], uv, np.nan)

    X, inl, e = _solve(rig, uv, ok, w, tau, int(min_views), refine, iterations)
    swapped = np.zeros((C, pairs.shape[0]), bool)
    if pairs.shape[0]:
        uv, ok, w = uv.copy(), ok.copy(), w.copy()
        for _ in range(C):  # greedy: per round at most one more exchanged view per pair
            sw = _find_swaps(rig, uv, ok, w, e, pairs, tau, int(min_views), refine, iterations,
                             float(swap_margin), swapped)
            if not sw.any():
                break
            for s, (i, j) in enumerate(pairs):
                cams = sw[:, s]
                for a in (uv, ok, w):
                    a[cams, i], a[cams, j] = a[cams, j].copy(), a[cams, i].copy()
            swapped |= sw
            X, inl, e = _solve(rig, uv, ok, w, tau, int(min_views), refine, iterations)
    return RobustTriangulation(points=readonly(X), inliers=readonly(inl), residuals_px=readonly(e),
                               swapped=readonly(swapped), uv=readonly(uv))
