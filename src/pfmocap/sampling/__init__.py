"""Particle-filter sampling strategies over ``(P, D)`` poses and a score function.

Knows nothing of bodies or cameras. See :mod:`pfmocap.sampling.strategies` for the
strategies (``sir``, ``apf``, ``ps``, ``hierarchical``): each takes a budget of score
evaluations per frame and plans its particles and layers from it (``strategy.plan(space)``).
"""

from pfmocap.sampling.diffusion import diffuse, diffuse_cov, reflect_into
from pfmocap.sampling.resampling import (
                                         RESAMPLERS,
                                         get_resampler,
                                         multinomial,
                                         residual,
                                         stratified,
                                         systematic,
)
from pfmocap.sampling.state import (
                                         BudgetError,
                                         CountingScore,
                                         Hierarchy,
                                         LayerInfo,
                                         ParticleSet,
                                         PipelineInfo,
                                         Plan,
                                         ScoreError,
                                         ScoreFn,
                                         SearchSpace,
                                         StepInfo,
)
from pfmocap.sampling.strategies import (
                                         DEFAULT_BUDGET,
                                         STRATEGIES,
                                         Apf,
                                         ApfConfig,
                                         Hierarchical,
                                         HierarchicalConfig,
                                         Ps,
                                         PsConfig,
                                         Sir,
                                         SirConfig,
                                         make_strategy,
)
from pfmocap.sampling.weights import (
                                         LayerWeights,
                                         adaptive_beta,
                                         effective_sample_size,
                                         normalized_errors,
                                         weigh,
                                         weights_from_errors,
)

__all__ = [
    "DEFAULT_BUDGET", "RESAMPLERS", "STRATEGIES", "Apf", "ApfConfig", "BudgetError", "CountingScore",
    "Hierarchical", "HierarchicalConfig", "Hierarchy", "LayerInfo", "LayerWeights", "ParticleSet",
    "PipelineInfo", "Plan", "Ps",
    "PsConfig", "ScoreError", "ScoreFn", "SearchSpace", "Sir", "SirConfig", "StepInfo", "adaptive_beta",
    "diffuse", "diffuse_cov", "effective_sample_size", "get_resampler", "make_strategy", "multinomial",
    "normalized_errors", "reflect_into", "residual", "stratified", "systematic", "weigh",
    "weights_from_errors",
]
