"""Resampling: pure functions ``(weights (P,), n, rng) -> indices (n,)`` into the particle set.

All four are unbiased (each index ``i`` is drawn ``n * w_i`` times in expectation);
``systematic`` / ``stratified`` / ``residual`` have lower variance than ``multinomial``.
"""

from __future__ import annotations

import numpy as np

from pfmocap.errors import ShapeError, check_array


def _checked(weights: np.ndarray, n: int) -> np.ndarray:
    w = check_array("weights", weights, (None,), "fiu").astype(float)
    total = w.sum() if w.size else 0.0
    if not np.all(np.isfinite(w)) or np.any(w < 0) or not total > 0:
        raise ShapeError("weights: need finite, non-negative weights with a positive sum")
    if int(n) < 0:
        raise ValueError(f"resample count must be >= 0, got {n}")
    return w / total


def _from_uniforms(w: np.ndarray, u: np.ndarray) -> np.ndarray:
    c = np.cumsum(w)
    c[-1] = 1.0
    return np.minimum(np.searchsorted(c, u, side="right"), len(w) - 1).astype(np.intp)


def multinomial(weights: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` i.i.d. draws from the categorical distribution ``weights`` (P,)."""
    w = _checked(weights, n)
    return _from_uniforms(w, rng.random(int(n)))


def stratified(weights: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """One uniform draw in each of ``n`` equal strata of [0, 1)."""
    w = _checked(weights, n)
    n = int(n)
    return _from_uniforms(w, (np.arange(n) + rng.random(n)) / max(n, 1))


def systematic(weights: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """One uniform offset shared by ``n`` equally spaced pointers (lowest variance, O(P + n))."""
    w = _checked(weights, n)
    n = int(n)
    return _from_uniforms(w, (np.arange(n) + rng.random()) / max(n, 1))


def residual(weights: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``floor(n w_i)`` copies of each particle, the remainder drawn multinomially."""
    w = _checked(weights, n)
    n = int(n)
    counts = np.floor(n * w).astype(np.intp)
    rest = n - int(counts.sum())
    idx = np.repeat(np.arange(len(w)), counts)
    if rest > 0:
        r = n * w - counts
        idx = np.concatenate([idx, _from_uniforms(r / r.sum(), rng.random(rest))])
    return idx.astype(np.intp)


RESAMPLERS = {"multinomial": multinomial, "stratified": stratified,
              "systematic": systematic, "residual": residual}


def get_resampler(name: str):
    """The resampling function called ``name`` (one of :data:`RESAMPLERS`)."""
    from pfmocap.errors import ConfigError

    try:
        return RESAMPLERS[name]
    except KeyError:
        raise ConfigError(f"unknown resampler {name!r}; known: {sorted(RESAMPLERS)}") from None
