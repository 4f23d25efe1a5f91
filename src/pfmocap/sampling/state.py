"""Particle-filter state, search space, per-frame step info and the evaluation budget.

``sampling`` knows nothing of bodies or cameras: a pose is a row of a ``(P, D)`` float
array and the likelihood is a function ``score_fn(poses (P, D)) -> errors (P,)`` (>= 0,
lower is better, e.g. silhouette XOR pixel counts). The tracker builds a
:class:`SearchSpace` from its body model.

A score function may instead return K error terms ``(P, K)`` (e.g. a shape error and an
appearance error) and declare how they combine with an attribute ``term_weights`` (K,):
the weighting then uses ``sum_k a_k (1 - NORM(e_k)) / sum_k a_k`` over the current set
(:func:`pfmocap.sampling.weights.combined_fitness`); column 0 is the primary error reported
as ``best_error``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from pfmocap._arrays import readonly
from pfmocap._hierarchy import Hierarchy
from pfmocap.errors import ConfigError, PfmocapError, ShapeError, check_array

ScoreFn = Callable[[np.ndarray], np.ndarray]
"""``score_fn(poses (P, D)) -> errors (P,)`` (or terms (P, K) with ``score_fn.term_weights``):
>= 0, lower is better, deterministic.

The ``moving`` protocol (optional): a score function with the attribute ``accepts_moving =
True`` is also called as ``score_fn(poses, moving=dofs)`` where ``dofs (k,) int`` are the only
DOFs in which each pose of the batch differs from the resampled ancestor it was diffused
from (a partitioned layer: the partition's DOFs). It is a hint for speed (e.g. rendering the
unmoved body parts once per ancestor); the errors must not depend on it."""


def primary_errors(errors: np.ndarray) -> np.ndarray:
    """The primary error (P,) of errors (P,) or error terms (P, K) (column 0)."""
    e = np.asarray(errors)
    return e[:, 0] if e.ndim == 2 else e


def term_weights_of(score_fn) -> tuple[float, ...] | None:
    """The ``term_weights`` a score function declares (checked), or None for one error."""
    tw = getattr(score_fn, "term_weights", None)
    if tw is None:
        return None
    tw = tuple(float(a) for a in tw)
    if not tw or any(not np.isfinite(a) or a < 0 for a in tw) or sum(tw) <= 0:
        raise ConfigError(f"score_fn.term_weights: need finite weights >= 0 with a positive sum, got {tw}")
    return tw


class ScoreError(PfmocapError, ValueError):
    """A score function returned something that is not a finite, non-negative ``(P,)`` array."""


class BudgetError(PfmocapError):
    """A strategy asked for more score evaluations than its per-frame budget allows."""


@dataclass(frozen=True, eq=False)
class ParticleSet:
    """A weighted particle set (immutable).

    Parameters
    ----------
    poses : (P, D) float
        One pose per particle.
    weights : (P,) float
        Non-negative, normalized to sum 1 on construction.
    errors : (P,) float, optional
        The score of each pose when known (lets the estimate pick the best particle); or
        (P, K) error terms (then ``best`` is the heaviest particle).
    """

    poses: np.ndarray
    weights: np.ndarray
    errors: np.ndarray | None = None

    def __post_init__(self):
        poses = check_array("ParticleSet.poses", self.poses, (None, None), "fiu").astype(float)
        n = poses.shape[0]
        if n == 0:
            raise ShapeError("ParticleSet.poses: need at least one particle")
        if not np.all(np.isfinite(poses)):
            raise ShapeError("ParticleSet.poses: non-finite values")
        w = check_array("ParticleSet.weights", self.weights, (n,), "fiu").astype(float)
        total = w.sum()
        if not np.all(np.isfinite(w)) or np.any(w < 0) or not total > 0:
            raise ShapeError("ParticleSet.weights: need finite, non-negative weights with a positive sum")
        object.__setattr__(self, "poses", readonly(poses))
        object.__setattr__(self, "weights", readonly(w / total))
        if self.errors is not None:
            shape = (n,) if np.ndim(self.errors) < 2 else (n, None)
            e = check_array("ParticleSet.errors", self.errors, shape, "fiu").astype(float)
            object.__setattr__(self, "errors", readonly(e))

    @classmethod
    def uniform(cls, poses: np.ndarray, errors: np.ndarray | None = None) -> ParticleSet:
        """Equal weights for every row of ``poses`` (P, D)."""
        poses = np.asarray(poses)
        return cls(poses, np.full(len(poses), 1.0 / max(len(poses), 1)), errors)

    @classmethod
    def from_pose(cls, pose: np.ndarray, n: int) -> ParticleSet:
        """``n`` identical copies of one pose (D,): the usual initial state of a tracker."""
        pose = check_array("pose", pose, (None,), "fiu").astype(float)
        return cls.uniform(np.repeat(pose[None, :], int(n), axis=0))

    @property
    def n(self) -> int:
        return self.poses.shape[0]

    @property
    def dim(self) -> int:
        return self.poses.shape[1]

    def mean(self) -> np.ndarray:
        """Weighted mean pose (D,)."""
        return self.weights @ self.poses

    def best(self) -> np.ndarray:
        """The lowest-error pose (D,) (the heaviest particle when errors are unknown)."""
        one = self.errors is not None and self.errors.ndim == 1
        i = int(np.argmin(self.errors)) if one else int(np.argmax(self.weights))
        return self.poses[i].copy()

    def ess(self) -> float:
        """Effective sample size 1 / sum(w^2)."""
        return float(1.0 / np.sum(self.weights**2))


@dataclass(frozen=True, eq=False)
class SearchSpace:
    """Where and how far the samplers search.

    Parameters
    ----------
    lower, upper : (D,) float
        Per-DOF limits (``lower <= upper``; equal limits freeze a DOF).
    sigma : (D,) float
        Per-DOF inter-frame standard deviation of the motion model (already scaled to the fps).
    partitions : sequence of (name, dof indices)
        Ordered, disjoint, in partitioned-sampling order (proximal first).
        Defaults to one partition ``"all"``.
    hierarchy : Hierarchy (:mod:`pfmocap._hierarchy`, e.g. a skeleton's), mapping or None
        Needed only by the ``hierarchical`` strategy.
    """

    lower: np.ndarray
    upper: np.ndarray
    sigma: np.ndarray
    partitions: tuple = ()
    hierarchy: Hierarchy | None = None
    _index: dict = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self):
        lo = check_array("SearchSpace.lower", self.lower, (None,), "fiu").astype(float)
        d = lo.shape[0]
        hi = check_array("SearchSpace.upper", self.upper, (d,), "fiu").astype(float)
        sg = check_array("SearchSpace.sigma", self.sigma, (d,), "fiu").astype(float)
        if d == 0:
            raise ShapeError("SearchSpace: need at least one DOF")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ConfigError("SearchSpace: limits must be finite")
        bad = np.flatnonzero(lo > hi)
        if bad.size:
            raise ConfigError(f"SearchSpace: lower > upper at DOF(s) {bad.tolist()}")
        if not np.all(np.isfinite(sg)) or np.any(sg < 0):
            raise ConfigError("SearchSpace: sigma must be finite and >= 0")
        parts = self.partitions if len(self.partitions) else (("all", np.arange(d)),)
        seen = np.zeros(d, bool)
        out = []
        index = {}
        for item in parts:
            try:
                name, idx = item
            except (TypeError, ValueError) as exc:
                raise ConfigError(f"SearchSpace: partition {item!r} is not (name, indices)") from exc
            idx = np.asarray(idx)
            if idx.ndim != 1 or idx.size == 0 or idx.dtype.kind not in "iu":
                raise ConfigError(f"SearchSpace: partition {name!r} needs a non-empty 1-D int index array")
            if idx.min() < 0 or idx.max() >= d:
                raise ConfigError(f"SearchSpace: partition {name!r} has DOF indices outside [0, {d})")
            if name in index:
                raise ConfigError(f"SearchSpace: duplicate partition name {name!r}")
            if np.any(seen[idx]) or len(np.unique(idx)) != len(idx):
                raise ConfigError(f"SearchSpace: partition {name!r} overlaps another partition")
            seen[idx] = True
            idx = readonly(idx, np.intp)
            index[str(name)] = idx
            out.append((str(name), idx))
        hier = Hierarchy.coerce(self.hierarchy)
        if hier is not None:
            missing = [n for n in hier.names() if n not in index]
            if missing:
                raise ConfigError(f"SearchSpace: hierarchy names unknown partition(s) {missing}")
            if len(set(hier.names())) != len(hier.names()):
                raise ConfigError("SearchSpace: a partition appears twice in the hierarchy")
        for name, v in (("lower", lo), ("upper", hi), ("sigma", sg)):
            object.__setattr__(self, name, readonly(v))
        object.__setattr__(self, "partitions", tuple(out))
        object.__setattr__(self, "hierarchy", hier)
        object.__setattr__(self, "_index", index)

    @property
    def dim(self) -> int:
        return self.lower.shape[0]

    @property
    def partition_names(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.partitions)

    def dofs(self, *names: str) -> np.ndarray:
        """Sorted DOF indices of the union of the named partitions."""
        try:
            parts = [self._index[n] for n in names]
        except KeyError as exc:
            raise ConfigError(f"SearchSpace: unknown partition {exc.args[0]!r}; "
                              f"known: {list(self._index)}") from None
        return np.sort(np.concatenate(parts)) if parts else np.zeros(0, np.intp)

    def free_dofs(self) -> np.ndarray:
        """DOFs with ``upper > lower`` (the others are frozen)."""
        return np.flatnonzero(self.upper > self.lower)


@dataclass(frozen=True)
class LayerInfo:
    """One weighting layer: which stage / partition, its beta, ESS and particle spread."""

    stage: str
    partition: str
    particles: int
    beta: float
    ess: float
    spread: float
    best_error: float


@dataclass(frozen=True)
class PipelineInfo:
    """One parallel limb pipeline of the hierarchical strategy."""

    group: int
    name: str
    order: tuple[str, ...]
    particles: int
    evaluations: int
    best_error: float
    weight_share: float  # fraction of the merged set's weight on this pipeline's particles


@dataclass(frozen=True)
class Plan:
    """How a strategy spends a per-frame budget of score evaluations.

    ``layers`` sequential weighting layers of ``particles`` particles each (the last layer of
    ``sir`` / ``apf`` / ``ps`` takes the remainder of ``budget // layers``; in ``hierarchical``
    the parallel limb pipelines of a layer share its ``particles``), ``evaluations`` in all
    (<= ``budget``). A strategy's ``plan(space)`` is what it intends; ``StepInfo.plan`` what a
    step ran (the hierarchical torso stage may stop early and its leftover layers differ).
    """

    strategy: str
    budget: int
    particles: int
    layers: int
    evaluations: int

    def __str__(self) -> str:
        return (f"{self.strategy}: {self.particles} particles x {self.layers} layers = "
                f"{self.evaluations} of {self.budget} evaluations per frame")


@dataclass(frozen=True, eq=False)
class StepInfo:
    """What one frame's step did.

    ``estimate`` (D,) is the frame's pose estimate (weighted mean or best, per config);
    ``best_pose`` (D,) the lowest-error particle seen in the final set. ``plan``: the
    particles per layer and sequential layers this step ran (``evaluations`` as used).
    """

    strategy: str
    evaluations: int
    budget: int
    estimate: np.ndarray
    best_pose: np.ndarray
    best_error: float
    layers: tuple[LayerInfo, ...] = ()
    pipelines: tuple[PipelineInfo, ...] = ()
    plan: Plan | None = None

    def __post_init__(self):
        object.__setattr__(self, "estimate", readonly(self.estimate, float))
        object.__setattr__(self, "best_pose", readonly(self.best_pose, float))

    @property
    def betas(self) -> np.ndarray:
        return np.array([layer.beta for layer in self.layers])

    @property
    def ess(self) -> np.ndarray:
        return np.array([layer.ess for layer in self.layers])

    @property
    def spread(self) -> np.ndarray:
        return np.array([layer.spread for layer in self.layers])

    def as_dict(self) -> dict:
        """Plain-dict view (JSON-friendly)."""
        d = dataclasses.asdict(self)
        d["estimate"] = self.estimate.tolist()
        d["best_pose"] = self.best_pose.tolist()
        return d


class CountingScore:
    """Wrap a score function: check its in- and output and enforce a per-frame budget.

    Calling it with ``poses (P, D)`` returns ``errors (P,)`` (or ``(P, K)`` terms when the score
    declares ``term_weights`` (K,), kept in :attr:`term_weights`); raises :class:`BudgetError`
    if the call would exceed ``budget`` evaluations (``None`` = unlimited) and
    :class:`ScoreError` if the errors are not finite and >= 0.
    """

    def __init__(self, score_fn: ScoreFn, dim: int, budget: int | None = None):
        self.score_fn = score_fn
        self.dim = int(dim)
        self.budget = None if budget is None else int(budget)
        self.used = 0
        self.calls = 0
        self.term_weights = term_weights_of(score_fn)

    @property
    def remaining(self) -> int | float:
        return float("inf") if self.budget is None else self.budget - self.used

    def __call__(self, poses: np.ndarray, moving: np.ndarray | None = None) -> np.ndarray:
        """``moving``: the DOFs this batch changed from its resampled ancestors (see
        :data:`ScoreFn`); passed on only to a score function with ``accepts_moving = True``."""
        poses = check_array("poses", poses, (None, self.dim), "f")
        n = poses.shape[0]
        if self.budget is not None and self.used + n > self.budget:
            raise BudgetError(f"score budget exceeded: {self.used} used + {n} requested > {self.budget}")
        if moving is not None and getattr(self.score_fn, "accepts_moving", False):
            e = np.asarray(self.score_fn(poses, moving=moving), dtype=float)
        else:
            e = np.asarray(self.score_fn(poses), dtype=float)
        want = (n,) if self.term_weights is None else (n, len(self.term_weights))
        if e.shape != want:
            raise ScoreError(f"score_fn returned shape {e.shape} for {n} poses; expected {want}")
        if not np.all(np.isfinite(e)) or np.any(e < 0):
            raise ScoreError("score_fn returned non-finite or negative errors")
        self.used += n
        self.calls += 1
        return e
