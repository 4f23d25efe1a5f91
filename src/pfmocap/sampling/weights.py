"""Particle weights from errors, as in Bandouch & Beetz (sec. 3.1), with annealing exponents.

``w_i = (1 - NORM(e)_i) ** beta`` where NORM maps the errors of the current set linearly onto
[0, 1] between the lowest and the highest error (all-equal errors give uniform weights).
The best particle always gets weight 1 before normalization, the worst 0; ``beta`` (the
annealing exponent of a layer) sharpens the distribution.

Several error terms (Bandouch & Beetz eq. 2, shape and appearance): errors (P, K) with term
weights a (K,) give ``u = sum_k a_k (1 - NORM(e_k)) / sum_k a_k`` (each term normalized over
the current set on its own), and ``w = u ** beta``; one term is the rule above.

Adaptive beta (Deutscher & Reid): pick beta so the effective sample size
``ESS(beta) = (sum w)^2 / sum w^2`` is a target fraction of P. With ``w = exp(-beta * l)``,
``d log ESS / d beta = 2 (E_2beta[l] - E_beta[l]) <= 0`` (a tempered mean of ``l`` falls as the
temperature falls), so ESS is monotone non-increasing in beta and a bisection (on log beta)
finds the crossing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pfmocap.errors import ShapeError, check_array

BETA_MIN = 1e-3
BETA_MAX = 1e3


def normalized_errors(errors: np.ndarray) -> np.ndarray:
    """NORM(e): errors (P,) mapped linearly onto [0, 1] (all equal -> zeros)."""
    e = check_array("errors", errors, (None,), "fiu").astype(float)
    if e.size == 0 or not np.all(np.isfinite(e)):
        raise ShapeError("errors: need a non-empty finite array")
    lo, hi = e.min(), e.max()
    if hi <= lo:
        return np.zeros_like(e)
    return (e - lo) / (hi - lo)


def combined_fitness(errors: np.ndarray, term_weights=None) -> np.ndarray:
    """Fitness u (P,) in [0, 1] (higher = better) of errors (P,) or error terms (P, K).

    One term: ``1 - NORM(e)``. K terms with ``term_weights`` a (K,):
    ``sum_k a_k (1 - NORM(e[:, k])) / sum_k a_k`` (eq. 2 with a = (alpha, beta), the
    appearance term given as an error whose NORM is 1 - NORM(c_A)).
    """
    e = np.asarray(errors)
    if e.ndim == 1:
        if term_weights is not None and len(term_weights) != 1:
            raise ShapeError(f"errors: 1 term but {len(term_weights)} term weights")
        return 1.0 - normalized_errors(e)
    e = check_array("errors", e, (None, None), "fiu")
    K = e.shape[1]
    a = np.ones(K) if term_weights is None else np.asarray(term_weights, float)
    if a.shape != (K,) or np.any(a < 0) or not a.sum() > 0:
        raise ShapeError(f"term_weights: need {K} weights >= 0 with a positive sum, got {a.tolist()}")
    u = np.zeros(e.shape[0])
    for k in range(K):
        if a[k] > 0:
            u += a[k] * (1.0 - normalized_errors(e[:, k]))
    return u / a.sum()


def _weights_from_u(u: np.ndarray, beta: float) -> np.ndarray:
    # u / max(u): the same weights, and no underflow to 0 / 0 at a large beta when no particle
    # is best in every term (several terms: max(u) < 1); one term has max(u) = 1 (unchanged)
    top = float(u.max()) if u.size else 1.0
    if 0.0 < top < 1.0:
        u = u / top
    w = u**beta if beta != 1.0 else u.copy()
    return w / w.sum()


def weights_from_errors(errors: np.ndarray, beta: float = 1.0) -> np.ndarray:
    """Normalized weights (P,) ``(1 - NORM(e)) ** beta`` from errors (P,)."""
    if not beta >= 0:
        raise ValueError(f"beta must be >= 0, got {beta}")
    return _weights_from_u(1.0 - normalized_errors(errors), float(beta))


def effective_sample_size(weights: np.ndarray) -> float:
    """ESS = (sum w)^2 / sum w^2 of weights (P,)."""
    w = check_array("weights", weights, (None,), "fiu").astype(float)
    s2 = float(np.sum(w * w))
    return float(w.sum() ** 2 / s2) if s2 > 0 else 0.0


def _ess_grid(logu: np.ndarray, log_betas: np.ndarray) -> np.ndarray:
    """ESS (K,) for each of K betas; ``logu`` (P,) has max 0 (the best particle)."""
    w = np.exp(np.exp(log_betas)[:, None] * logu[None, :])
    return w.sum(axis=1) ** 2 / np.einsum("kp,kp->k", w, w)


def adaptive_beta(errors: np.ndarray, target_fraction: float = 0.5, *, beta_min: float = BETA_MIN,
                  beta_max: float = BETA_MAX, rounds: int = 3, grid: int = 16) -> float:
    """The beta in [beta_min, beta_max] with ESS(beta) = ``target_fraction * P``.

    ESS is monotone in beta (module docstring), so a vectorized bisection finds the crossing:
    each of ``rounds`` rounds evaluates ESS on ``grid`` log-spaced betas of the current bracket
    (the first round on the whole range, ends included) and keeps the sub-interval where ESS
    crosses the target; the result is interpolated linearly in log beta (ESS within ~0.5 % of
    target). When even ``beta_max`` keeps the ESS above target it returns ``beta_max``; when
    ``beta_min`` is already below, ``beta_min``. All-equal errors return 1.0 (the weights are
    uniform for every beta).
    """
    return _adaptive_beta_u(1.0 - normalized_errors(errors), target_fraction, beta_min, beta_max,
                            rounds, grid)


def _adaptive_beta_u(u, target_fraction, beta_min=BETA_MIN, beta_max=BETA_MAX, rounds=3, grid=16):
    if not 0.0 < target_fraction <= 1.0:
        raise ValueError(f"target_fraction must be in (0, 1], got {target_fraction}")
    if np.all(u == 1.0):
        return 1.0
    target = target_fraction * u.size
    with np.errstate(divide="ignore"):
        logu = np.log(u)  # -inf for the worst particle(s): weight 0 for every beta > 0
    logu = logu - logu.max()  # max 0 (several terms: max(u) < 1), the same ESS
    lo, hi = np.log(beta_min), np.log(beta_max)
    frac = np.linspace(0.0, 1.0, grid)
    for r in range(rounds):
        lb = lo + (hi - lo) * frac
        ess = _ess_grid(logu, lb)
        if r == 0:
            if ess[-1] >= target:
                return float(beta_max)
            if ess[0] <= target:
                return float(beta_min)
        k = int(np.searchsorted(-ess, -target))  # first grid point with ESS <= target
        k = min(max(k, 1), grid - 1)
        lo, hi = lb[k - 1], lb[k]
        e_lo, e_hi = ess[k - 1], ess[k]
    t = 0.0 if e_lo == e_hi else (e_lo - target) / (e_lo - e_hi)
    return float(np.exp(lo + min(max(t, 0.0), 1.0) * (hi - lo)))


@dataclass(frozen=True, eq=False)
class LayerWeights:
    """The weighting of one annealing layer: weights (P,), the beta used and the ESS."""

    weights: np.ndarray
    beta: float
    ess: float


def weigh(errors: np.ndarray, beta: float | None = None, target_fraction: float = 0.5,
          term_weights=None) -> LayerWeights:
    """Weights of one layer from errors (P,) (or terms (P, K) with ``term_weights``, see
    :func:`combined_fitness`): fixed ``beta``, or adaptive when ``beta`` is None."""
    u = combined_fitness(errors, term_weights)
    if beta is None:
        b = _adaptive_beta_u(u, target_fraction)
    elif not beta >= 0:
        raise ValueError(f"beta must be >= 0, got {beta}")
    else:
        b = float(beta)
    w = _weights_from_u(u, b)
    return LayerWeights(w, b, float(1.0 / np.dot(w, w)))
