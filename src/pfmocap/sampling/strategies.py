"""Sampling strategies for one frame: ``step(rng, state, score_fn, space) -> (state, StepInfo)``.

Every strategy starts from the previous frame's posterior ``state`` (a weighted
:class:`ParticleSet`), resamples it and propagates it with the motion model (every free DOF
diffused by ``space.sigma``; no learned prior), then spends the rest of its per-frame
evaluation budget in its own way. The budget, counted in score evaluations (one pose scored =
1), is the one number strategies are compared by: it is the strategy's own argument
(``make_strategy(name, config, budget=8000)``), not a field of its config, and every strategy
*plans* its particles per layer and its layers from it and its config's layer structure
(:meth:`plan` -> :class:`~pfmocap.sampling.state.Plan`). ``sir``, ``apf`` and ``ps`` use the
budget exactly (the last layer takes the remainder of ``budget // layers``); ``hierarchical``
leaves less than one layer unused. ``StepInfo.evaluations`` and ``StepInfo.plan`` report
what a step ran.

Weights always follow the paper: ``(1 - NORM(e)) ** beta`` with beta chosen per layer so the
effective sample size is ``target_ess * P`` (or a fixed ``beta``). The returned state is the
final *weighted* set (with its errors); the frame estimate is its weighted mean
(``estimate = "mean"``) or its lowest-error particle (``"best"``).

* ``sir``: ``rounds`` SIR rounds of ``budget // rounds`` particles (``rounds = 1``: one big set
  of ``budget`` particles; each further round resamples and diffuses by ``sigma`` again).
* ``apf``: annealed particle filter, ``layers`` layers of ``budget // layers`` particles; layer 0
  is the motion model, layers 1.. diffuse all DOFs by the ``constant`` (``sigma * alpha ** m``) /
  ``variance`` / ``covariance`` noise model (see :mod:`pfmocap.sampling.diffusion`).
* ``ps``: partitioned sampling: for each of the K partitions in order,
  ``layers_per_partition`` layers that diffuse only that partition's DOFs;
  ``P = budget // (K * layers_per_partition)`` (one more layer without factorized motion);
  e.g. 307 particles x 26 layers at 8,000 evaluations for the 13 partitions of 38 DOF.
* ``hierarchical`` (Bandouch & Beetz): a motion-model layer on the torso, then annealing of the
  torso DOFs for up to ``torso_layers`` layers (stopping early when the spread, the mean
  per-DOF std over sigma, falls below ``torso_min_spread``), then for each limb group several
  parallel pipelines (limbs in order, in reverse order, all limbs as one partition, every
  segment on its own), each with an equal share of the P particles and ``layers_per_segment``
  layers per limb segment of a partition (bigger partitions get more layers: every pipeline
  costs the same); the pipelines' final sets are concatenated, reweighted on the same score
  (their errors are comparable: one score function) and resampled, so the fittest particles of
  all pipelines survive. ``P = budget // (1 + torso_layers + sum over groups of the longest
  pipeline)``, e.g. 571 particles x 14 layers at 8,000 evaluations (38 DOF, 3 torso layers);
  budget left by an early torso stop goes to final all-DOF layers (``spend_leftover``).

Factorized motion (``ps``, ``hierarchical``, ``factorized_motion = True``): as in MacCormick &
Isard's partitioned sampling, the motion model is applied partition by partition, each
partition's DOFs diffused by ``sigma`` in the first layer that samples them (DOFs outside every
partition are diffused up front). The prior is the same as diffusing every DOF first (the
diffusions are independent); the difference is that each weighting sees noise only in the DOFs
it is choosing. With ``factorized_motion = False`` they start with an all-DOF motion layer.
``motion_tail``: in those first layers a random fraction of the particles is diffused by
``tail_scale * sigma`` instead of ``sigma`` (a wider tail of the motion model: a limb that the
track lost in one frame has particles that reach the observation again; 0 = off).

Defaults (target_ess 0.2, constant noise with alpha 0.9, torso_layers 6, ...) were chosen on
the 38-DOF toy problem of :mod:`pfmocap.sampling.toy` (per strategy, at budgets 400-2000);
the covariance / variance variants stay available (``variant``, ``torso_variant``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np

from pfmocap._config import from_dict, override
from pfmocap.errors import ConfigError, ShapeError
from pfmocap.sampling.diffusion import diffuse, layer_noise, weighted_std
from pfmocap.sampling.resampling import get_resampler
from pfmocap.sampling.state import (
    CountingScore,
    LayerInfo,
    ParticleSet,
    PipelineInfo,
    Plan,
    ScoreFn,
    SearchSpace,
    StepInfo,
    primary_errors,
)
from pfmocap.sampling.weights import weigh

Variant = Literal["constant", "variance", "covariance"]
Resampler = Literal["multinomial", "stratified", "systematic", "residual"]
Estimate = Literal["mean", "best"]


def _positive(cfg, *names):
    for n in names:
        v = getattr(cfg, n)
        if v is not None and not v > 0:
            raise ConfigError(f"{type(cfg).__name__}.{n} must be > 0, got {v}")


_PIPELINES = ("forward", "reverse", "joint", "segments")


class _StrategyConfig:
    """Validation shared by the strategy configs (they declare their own fields, in TOML order).

    A config holds a strategy's layer structure and noise, never its budget (the strategy's
    own argument). Checks ``target_ess`` in (0, 1], ``beta >= 0`` or None, every field named
    in ``_POSITIVE`` > 0, then the config's own :meth:`_check`.
    """

    _POSITIVE: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self):
        if not 0.0 < self.target_ess <= 1.0:
            raise ConfigError(f"{type(self).__name__}.target_ess must be in (0, 1], got {self.target_ess}")
        if self.beta is not None and not self.beta >= 0:
            raise ConfigError(f"{type(self).__name__}.beta must be >= 0 or None (adaptive)")
        _positive(self, *self._POSITIVE)
        tail = getattr(self, "motion_tail", 0.0)
        if not 0.0 <= tail <= 1.0:
            raise ConfigError(f"{type(self).__name__}.motion_tail must be in [0, 1], got {tail}")
        self._check()

    def _check(self):
        """Checks of one strategy's own fields (after the shared ones)."""


@dataclass(frozen=True)
class SirConfig(_StrategyConfig):
    """Plain sampling-importance-resampling: ``rounds`` rounds of ``budget // rounds`` particles."""

    rounds: int = 1
    target_ess: float = 0.2
    beta: float | None = None
    resampler: Resampler = "systematic"
    estimate: Estimate = "mean"

    _POSITIVE = ("rounds",)


@dataclass(frozen=True)
class ApfConfig(_StrategyConfig):
    """Annealed particle filter: ``layers`` layers of ``budget // layers`` particles.

    ``alpha``: per-layer factor of the ``constant`` variant (std ``sigma * alpha ** m``);
    ``scale``: factor on the set's std / covariance (``variance`` / ``covariance``);
    ``floor``: lowest noise std as a fraction of ``sigma`` for those two.
    """

    layers: int = 10
    variant: Variant = "constant"
    alpha: float = 0.9
    scale: float = 0.5
    floor: float = 0.3
    target_ess: float = 0.2
    beta: float | None = None
    resampler: Resampler = "systematic"
    estimate: Estimate = "mean"

    _POSITIVE = ("layers", "alpha", "scale")


@dataclass(frozen=True)
class PsConfig(_StrategyConfig):
    """Partitioned sampling with ``layers_per_partition`` annealing layers per partition.

    ``motion_tail``, ``tail_scale``: see the module docstring (factorized motion).
    """

    layers_per_partition: int = 2
    factorized_motion: bool = True
    motion_tail: float = 0.0
    tail_scale: float = 3.0
    variant: Variant = "constant"
    alpha: float = 0.9
    scale: float = 1.0
    floor: float = 0.3
    target_ess: float = 0.2
    beta: float | None = None
    resampler: Resampler = "systematic"
    estimate: Estimate = "mean"

    _POSITIVE = ("layers_per_partition", "alpha", "scale", "tail_scale")


@dataclass(frozen=True)
class HierarchicalConfig(_StrategyConfig):
    """The paper's hierarchical sampling (torso stage, then parallel limb pipelines).

    ``pipelines``: which limb pipelines run per limb group, any of ``forward`` (limbs in the
    group's order, one partition each), ``reverse``, ``joint`` (all limbs of the group in one
    partition), ``segments`` (every limb segment its own partition); duplicates (e.g. for a
    one-limb group) run once. Particles are split evenly between a group's pipelines.
    ``motion_tail``, ``tail_scale``: see the module docstring (factorized motion).

    ``group_particles``: particles per layer of each limb group (in the hierarchy's order) as a
    factor of the torso's ``P``; ``()`` = 1 for every group. The budget holds: ``P = budget //
    (1 + torso_layers + sum_g factor_g * layers_g)``, e.g. ``(1, 2)`` gives the arms of the body
    model twice the particles of the torso and the legs.
    """

    torso_layers: int = 6
    torso_min_spread: float = 0.05
    layers_per_segment: int = 1
    factorized_motion: bool = True
    pipelines: tuple[str, ...] = _PIPELINES
    group_particles: tuple[float, ...] = ()
    motion_tail: float = 0.0
    tail_scale: float = 3.0
    torso_variant: Variant = "constant"
    variant: Variant = "constant"
    alpha: float = 0.9
    scale: float = 0.7
    floor: float = 0.3
    spend_leftover: bool = True
    target_ess: float = 0.2
    beta: float | None = None
    resampler: Resampler = "systematic"
    estimate: Estimate = "mean"

    _POSITIVE = ("layers_per_segment", "alpha", "scale", "tail_scale")

    def _check(self):
        if self.torso_layers < 0:
            raise ConfigError("HierarchicalConfig.torso_layers must be >= 0")
        bad = [p for p in self.pipelines if p not in _PIPELINES]
        if bad or not self.pipelines:
            raise ConfigError(f"HierarchicalConfig.pipelines: unknown {bad}; known: {list(_PIPELINES)}")
        object.__setattr__(self, "group_particles", tuple(float(f) for f in self.group_particles))
        if any(not f > 0 for f in self.group_particles):
            raise ConfigError(f"HierarchicalConfig.group_particles must be > 0, got {self.group_particles}")


class _Run:
    """Book-keeping of one step: rng, counted score, layer log."""

    def __init__(self, name, rng, state, score_fn, space, cfg, budget):
        if not isinstance(space, SearchSpace):
            raise TypeError("space must be a pfmocap.sampling.SearchSpace")
        if not isinstance(state, ParticleSet):
            raise TypeError("state must be a pfmocap.sampling.ParticleSet")
        if state.dim != space.dim:
            raise ShapeError(f"state has D={state.dim} DOFs but the search space has D={space.dim}")
        self.name, self.rng, self.state, self.space, self.cfg = name, rng, state, space, cfg
        self.budget = budget
        self.score = CountingScore(score_fn, space.dim, budget)
        self.resample = get_resampler(cfg.resampler)
        self.layers: list[LayerInfo] = []
        self.free = space.free_dofs()

    def evaluate(self, poses, stage, partition, dofs):
        # every pose differs from its resampled ancestor in ``dofs`` only (the moving hint)
        e = self.score(poses, moving=None if len(dofs) == len(self.free) else dofs)
        lw = weigh(e, self.cfg.beta, self.cfg.target_ess, self.score.term_weights)
        sig = self.space.sigma[dofs]
        ok = sig > 0
        spread = (float(np.mean(weighted_std(poses, lw.weights, dofs[ok]) / sig[ok]))
                  if np.any(ok) else 0.0)
        self.layers.append(LayerInfo(stage, partition, len(e), lw.beta, lw.ess, spread, float(primary_errors(e).min())))
        return e, lw

    def propagate(self, n, dofs=None):
        """Motion-model layer: resample the posterior to ``n`` particles, diffuse ``dofs``
        (default: every free DOF) by sigma, score."""
        idx = self.resample(self.state.weights, n, self.rng)
        sp = self.space
        dofs = self.free if dofs is None else dofs
        poses = diffuse(self.rng, self.state.poses[idx], sp.sigma[dofs], dofs, sp.lower, sp.upper)
        e, lw = self.evaluate(poses, "motion", "all" if dofs is self.free else "torso", dofs)
        return poses, e, lw

    def motion(self, poses, dofs):
        """The motion model on ``dofs`` of a partition's first layer: diffusion by ``sigma``; with
        ``motion_tail > 0`` that fraction of the particles (drawn at random) by ``tail_scale *
        sigma`` (a wider tail that lets a lost limb find its way back)."""
        sp, c = self.space, self.cfg
        new = diffuse(self.rng, poses, sp.sigma[dofs], dofs, sp.lower, sp.upper)
        tail = getattr(c, "motion_tail", 0.0)
        if tail > 0:
            wide = self.rng.random(len(poses)) < tail
            if wide.any():
                new[wide] = diffuse(self.rng, poses[wide], sp.sigma[dofs] * c.tail_scale, dofs, sp.lower, sp.upper)
        return new

    def anneal(self, poses, weights, n, dofs, layers, stage, partition, min_spread=None,
               motion_first=False, variant=None, n_last=None):
        """``layers`` annealing layers of ``n`` particles on ``dofs``, starting from a weighted set.

        ``motion_first``: the first layer applies the motion model (std ``sigma``) to ``dofs``
        (factorized motion of partitioned sampling), the following ones the annealing noise.
        ``n_last``: particle count of the last layer (absorbs the budget remainder).
        """
        c, sp = self.cfg, self.space
        e = None
        for m in range(1, layers + 1):
            idx = self.resample(weights, n_last if (m == layers and n_last) else n, self.rng)
            if motion_first and m == 1:
                new = self.motion(poses[idx], dofs)
            else:
                new = layer_noise(self.rng, variant or c.variant, poses[idx], weights, poses, dofs, sp.sigma,
                                  m - 1 if motion_first else m, sp.lower, sp.upper, c.alpha,
                                  c.scale, c.floor)
            e, lw = self.evaluate(new, stage, partition, dofs)
            poses, weights = new, lw.weights
            if min_spread is not None and self.layers[-1].spread < min_spread:
                break
        return poses, weights, e

    def finish(self, poses, weights, errors, particles, layers, pipelines=()):
        """The step's output; ``particles`` per layer and ``layers`` sequential layers as run."""
        out = ParticleSet(poses, weights, errors)
        best = out.best()
        est = out.mean() if self.cfg.estimate == "mean" else best
        plan = Plan(self.name, self.budget, int(particles), int(layers), self.score.used)
        info = StepInfo(self.name, self.score.used, self.budget, est, best,
                        float(np.min(primary_errors(errors))), tuple(self.layers), tuple(pipelines), plan)
        return out, info


#: Score evaluations per frame when none is given (the tracker's default too).
DEFAULT_BUDGET = 8000


def _check_budget(strategy, budget):
    if isinstance(budget, bool) or not isinstance(budget, (int, np.integer)) or budget < 1:
        raise ConfigError(f"{strategy.name}: budget must be an integer > 0 (evaluations per frame), "
                          f"got {budget!r}")


def _coerce_config(cls, config):
    if config is None:
        return cls()
    if isinstance(config, cls):
        return config
    if isinstance(config, dict):
        return from_dict(cls, config, where=cls.__name__)
    raise ConfigError(f"expected a {cls.__name__} or a dict, got {type(config).__name__}")


@dataclass(frozen=True)
class Sir:
    """Sampling-importance-resampling (see module docstring)."""

    config: SirConfig = SirConfig()
    budget: int = DEFAULT_BUDGET
    name = "sir"

    def __post_init__(self):
        _check_budget(self, self.budget)
        if self.budget < self.config.rounds:
            raise ConfigError(f"sir: budget {self.budget} is below one particle per round "
                              f"({self.config.rounds} rounds)")

    def plan(self, space: SearchSpace | None = None) -> Plan:
        """``rounds`` layers of ``budget // rounds`` particles (the last takes the remainder)."""
        r = self.config.rounds
        return Plan(self.name, self.budget, self.budget // r, r, self.budget)

    def step(self, rng: np.random.Generator, state: ParticleSet, score_fn: ScoreFn,
             space: SearchSpace) -> tuple[ParticleSet, StepInfo]:
        plan = self.plan(space)
        run = _Run(self.name, rng, state, score_fn, space, self.config, self.budget)
        n, rounds = plan.particles, plan.layers
        poses, e, lw = run.propagate(n if rounds > 1 else self.budget)
        for r in range(1, rounds):
            idx = run.resample(lw.weights, n if r < rounds - 1 else self.budget - run.score.used, rng)
            poses = diffuse(rng, poses[idx], space.sigma[run.free], run.free, space.lower, space.upper)
            e, lw = run.evaluate(poses, "sir", "all", run.free)
        return run.finish(poses, lw.weights, e, n, rounds)


@dataclass(frozen=True)
class Apf:
    """Annealed particle filter with the constant / variance / covariance noise models."""

    config: ApfConfig = ApfConfig()
    budget: int = DEFAULT_BUDGET
    name = "apf"

    def __post_init__(self):
        _check_budget(self, self.budget)
        if self.budget < self.config.layers:
            raise ConfigError(f"apf: budget {self.budget} is below one particle per layer "
                              f"({self.config.layers} layers)")

    def plan(self, space: SearchSpace | None = None) -> Plan:
        """``layers`` layers of ``budget // layers`` particles (the last takes the remainder)."""
        L = self.config.layers
        return Plan(self.name, self.budget, self.budget // L, L, self.budget)

    def step(self, rng: np.random.Generator, state: ParticleSet, score_fn: ScoreFn,
             space: SearchSpace) -> tuple[ParticleSet, StepInfo]:
        c = self.config
        plan = self.plan(space)
        run = _Run(self.name, rng, state, score_fn, space, c, self.budget)
        n, L = plan.particles, plan.layers
        poses, e, lw = run.propagate(n if L > 1 else self.budget)
        w = lw.weights
        if L > 1:
            poses, w, e = run.anneal(poses, w, n, run.free, L - 1, "anneal", "all",
                                     n_last=self.budget - n * (L - 1))
        return run.finish(poses, w, e, n, L)


@dataclass(frozen=True)
class Ps:
    """Partitioned sampling (MacCormick & Isard) with a few annealing layers per partition."""

    config: PsConfig = PsConfig()
    budget: int = DEFAULT_BUDGET
    name = "ps"

    def __post_init__(self):
        _check_budget(self, self.budget)

    @staticmethod
    def _partitions(space: SearchSpace):
        parts = [(nm, idx[space.upper[idx] > space.lower[idx]]) for nm, idx in space.partitions]
        return [(nm, idx) for nm, idx in parts if idx.size]

    def plan(self, space: SearchSpace) -> Plan:
        """``layers_per_partition`` layers per partition with free DOFs (+ 1 motion layer
        without factorized motion) of ``budget // layers`` particles (the last: the remainder)."""
        c = self.config
        n_layers = (0 if c.factorized_motion else 1) + len(self._partitions(space)) * c.layers_per_partition
        n = self.budget // n_layers
        if n < 1:
            raise ConfigError(f"ps: budget {self.budget} is below one particle per layer ({n_layers} layers)")
        return Plan(self.name, self.budget, n, n_layers, self.budget)

    def step(self, rng: np.random.Generator, state: ParticleSet, score_fn: ScoreFn,
             space: SearchSpace) -> tuple[ParticleSet, StepInfo]:
        c = self.config
        plan = self.plan(space)
        run = _Run(self.name, rng, state, score_fn, space, c, self.budget)
        parts = self._partitions(space)
        fact = c.factorized_motion
        n_layers, n = plan.layers, plan.particles
        if fact:
            # partitions diffuse their own DOFs; DOFs outside every partition move now, unscored
            idx = run.resample(state.weights, n, rng)
            rest = np.setdiff1d(run.free, np.concatenate([p for _, p in parts]))
            poses = diffuse(rng, state.poses[idx], space.sigma[rest], rest, space.lower, space.upper)
            w = np.full(n, 1.0 / n)
        else:
            poses, e, lw = run.propagate(n)
            w = lw.weights
        for k, (nm, idx) in enumerate(parts):
            last = k == len(parts) - 1
            poses, w, e = run.anneal(poses, w, n, idx, c.layers_per_partition, "partition", nm,
                                     motion_first=fact,
                                     n_last=n + self.budget - n * n_layers if last else None)
        return run.finish(poses, w, e, n, n_layers)


def _longest(pipes) -> int:
    """Sequential layers of a limb group's stage: its longest pipeline's."""
    return max(sum(s[2] for s in v) for v in pipes.values())


def _limb_pipelines(group, kinds):
    """Pipelines of one limb group: name -> ordered list of (partition label, names, n_segments)."""
    out = {}
    for kind in kinds:
        if kind == "forward":
            seq = [("+".join(limb), tuple(limb), len(limb)) for limb in group]
        elif kind == "reverse":
            seq = [("+".join(limb), tuple(limb), len(limb)) for limb in reversed(group)]
        elif kind == "joint":
            names = tuple(s for limb in group for s in limb)
            seq = [("+".join(names), names, len(names))]
        else:  # segments
            seq = [(s, (s,), 1) for limb in group for s in limb]
        key = tuple(names for _, names, _ in seq)
        if key not in {tuple(nm for _, nm, _ in v) for v in out.values()}:
            out[kind] = seq
    return out


@dataclass(frozen=True)
class Hierarchical:
    """Hierarchical sampling of Bandouch & Beetz: torso annealing, then parallel limb pipelines."""

    config: HierarchicalConfig = HierarchicalConfig()
    budget: int = DEFAULT_BUDGET
    name = "hierarchical"

    def __post_init__(self):
        _check_budget(self, self.budget)

    def plan(self, space: SearchSpace) -> Plan:
        """``1 + torso_layers + (per limb group, its longest pipeline's layers)`` sequential
        layers of ``P`` particles (a group's pipelines share them; ``group_particles`` scales a
        group's ``P``)."""
        _, groups, n, n_layers = self.stages(space)
        torso_layers = n_layers - sum(_longest(p) for p in groups)
        evals = n * torso_layers + sum(m * _longest(p) for m, p in zip(self.group_counts(space, n), groups))
        if evals > self.budget:
            raise ConfigError(f"hierarchical: budget {self.budget} is too small for one particle per "
                              f"pipeline at group_particles {self.config.group_particles}")
        return Plan(self.name, self.budget, n, n_layers, evals)

    def _factors(self, space: SearchSpace, n_groups: int) -> list[float]:
        f = self.config.group_particles
        if not f:
            return [1.0] * n_groups
        if len(f) != n_groups:
            raise ConfigError(f"hierarchical: group_particles has {len(f)} factors for {n_groups} limb "
                              "groups (one per limb group of the hierarchy, in its order)")
        return list(f)

    def group_counts(self, space: SearchSpace, n: int) -> list[int]:
        """Particles per layer of each limb group's stage (``group_particles`` x ``P``)."""
        groups = self.stages(space)[1]
        return [max(len(p), int(f * n)) for f, p in zip(self._factors(space, len(groups)), groups)]

    def stages(self, space: SearchSpace):
        """The stage plan: (torso dofs, [per group: {pipeline: [(label, dofs, layers)]}], P, layers)."""
        c = self.config
        h = space.hierarchy
        if h is None:
            raise ConfigError("hierarchical strategy: the search space has no hierarchy "
                              "(torso partitions and limb groups)")
        in_limbs = {s for g in h.limb_groups for limb in g for s in limb}
        torso_names = [nm for nm in space.partition_names if nm not in in_limbs]
        covered = np.zeros(space.dim, bool)
        for _, idx in space.partitions:
            covered[idx] = True
        torso = np.union1d(space.dofs(*torso_names), np.flatnonzero(~covered))
        free = space.upper > space.lower
        torso = torso[free[torso]]
        groups = []
        longest = 0
        for g in h.limb_groups:
            pipes = {}
            for kind, seq in _limb_pipelines(g, c.pipelines).items():
                steps = []
                for label, names, nseg in seq:
                    d = space.dofs(*names)
                    d = d[free[d]]
                    if d.size:
                        steps.append((label, d, c.layers_per_segment * nseg))
                if steps:
                    pipes[kind] = steps
            if pipes:
                groups.append(pipes)
                longest += _longest(pipes)
        n_layers = 1 + (c.torso_layers if torso.size else 0) + longest
        if c.group_particles:
            seq = n_layers - longest + sum(f * _longest(p) for f, p in zip(self._factors(space, len(groups)), groups))
            n = int(self.budget // seq)
        else:
            n = self.budget // n_layers
        if n < max([1] + [len(p) for p in groups]):
            raise ConfigError(f"hierarchical: budget {self.budget} is too small for {n_layers} layers "
                              "and one particle per pipeline")
        return torso, groups, n, n_layers

    def step(self, rng: np.random.Generator, state: ParticleSet, score_fn: ScoreFn,
             space: SearchSpace) -> tuple[ParticleSet, StepInfo]:
        c = self.config
        torso, groups, n, _ = self.stages(space)
        group_n = self.group_counts(space, n)
        run = _Run(self.name, rng, state, score_fn, space, c, self.budget)
        fact = c.factorized_motion
        poses, e, lw = run.propagate(n, torso if fact else None)
        w = lw.weights
        if torso.size and c.torso_layers:
            poses, w, e2 = run.anneal(poses, w, n, torso, c.torso_layers, "torso", "torso",
                                      min_spread=c.torso_min_spread, variant=c.torso_variant)
            e = e2 if e2 is not None else e
        n_seq = len(run.layers)  # motion + torso layers run (an early stop runs fewer)
        infos = []
        for gi, pipes in enumerate(groups):
            k, ng = len(pipes), group_n[gi]
            counts = [ng // k + (1 if i < ng % k else 0) for i in range(k)]
            sets = []
            n_seq += max(sum(s[2] for s in steps) for steps in pipes.values())
            for (kind, steps), m in zip(pipes.items(), counts):
                used0 = run.score.used
                p, pw = poses, w
                pe = None
                for label, dofs, layers in steps:
                    p, pw, pe = run.anneal(p, pw, m, dofs, layers, f"limbs{gi}:{kind}", label,
                                           motion_first=fact)
                sets.append((kind, [s[0] for s in steps], p, pe, run.score.used - used0))
            allp = np.concatenate([s[2] for s in sets])
            e = np.concatenate([s[3] for s in sets])
            lwm = weigh(e, c.beta, c.target_ess, run.score.term_weights)
            poses, w = allp, lwm.weights
            start = 0
            for kind, order, p, pe, used in sets:
                stop = start + len(p)
                surv = float(np.sum(w[start:stop]))
                infos.append(PipelineInfo(gi, kind, tuple(order), len(p), used, float(primary_errors(pe).min()),
                                          surv))
                start = stop
        if c.spend_leftover:
            left = int(run.score.remaining)
            extra = left // n
            if extra > 0:
                poses, w, e = run.anneal(poses, w, n, run.free, extra, "leftover", "all",
                                         n_last=left - n * (extra - 1))
                n_seq += extra
        return run.finish(poses, w, e, n, n_seq, infos)


STRATEGIES = {"sir": (Sir, SirConfig), "apf": (Apf, ApfConfig), "ps": (Ps, PsConfig),
              "hierarchical": (Hierarchical, HierarchicalConfig)}


def make_strategy(name: str, config=None, budget: int = DEFAULT_BUDGET, **overrides):
    """A strategy by name (``sir``, ``apf``, ``ps``, ``hierarchical``) with a per-frame budget.

    ``config``: its config dataclass, a dict of overrides (TOML table) or None (defaults);
    ``budget``: score evaluations per frame (the strategy plans its particles and layers from
    it, see ``.plan(space)``); keyword ``overrides`` replace single config fields, e.g.
    ``make_strategy("apf", budget=2000, layers=5)``.
    """
    try:
        cls, cfg_cls = STRATEGIES[name]
    except KeyError:
        raise ConfigError(f"unknown sampling strategy {name!r}; known: {sorted(STRATEGIES)}") from None
    cfg = _coerce_config(cfg_cls, config)
    if overrides:
        cfg = override(cfg, overrides, where=cfg_cls.__name__)
    return cls(cfg, budget)


__all__ = ["DEFAULT_BUDGET", "STRATEGIES", "Apf", "ApfConfig", "Hierarchical", "HierarchicalConfig", "Ps", "PsConfig",
           "Sir", "SirConfig", "make_strategy"]
