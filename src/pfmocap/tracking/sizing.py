"""Body proportions from the silhouettes of several frames (after the joints gave a first size).

The first size comes from approximate joints (:mod:`pfmocap.body.sizing`; one clicked frame is
3 cm noisy, so its per-segment proportions stay near the population mean). The silhouettes of
a few frames show the proportions much better: a model whose shank is 3 cm too short cannot
cover the legs in every view whatever its pose. So:

1. the first ``span`` frames are tracked with the first size at a reduced budget (no output);
2. on ``frames`` of them (spread over the span) the size coefficients of :attr:`SizeConfig.modes`
   are searched coordinate-wise (Gauss-Seidel): for each mode the current value and +-``step``
   prior stds, each scored by the window's silhouette error after a local pose search per frame
   (the tracker's strategy at ``budget`` evaluations, motion std halved, the same random numbers
   for every candidate, on masks at ``scale``) plus the anthropometric prior
   ``prior_weight x |F & B| x c^2`` (every coefficient is standard normal); the minimum of the
   parabola through the three is kept (within +-``step``), the best one's poses start the next;
3. the track then starts again from the first frame with that size and the first frame's pose
   found for it (:class:`~pfmocap.tracking.initialize.BodyStart`, its ``meta`` records the
   size, so a resumed run keeps it).
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import time

import numpy as np

from pfmocap.body.shape import SIZE_COEFF_BOUNDS, SIZE_MODE_NAMES, size_from_coefficients
from pfmocap.sampling.state import ParticleSet
from pfmocap.sampling.strategies import make_strategy
from pfmocap.tracking.config import SILHOUETTE_MODES, SizeConfig
from pfmocap.tracking.frames import FrameObservation
from pfmocap.tracking.initialize import BodyStart
from pfmocap.tracking.scoring import BodyModel

__all__ = ["SILHOUETTE_MODES", "SizeConfig", "SizeSearch", "refine_start"]

log = logging.getLogger(__name__)

def _strategy_at(config, budget: int):
    """The run's strategy at another budget (``budget`` evaluations per frame)."""
    return make_strategy(config.strategy, getattr(config, config.strategy), budget=int(budget))


class SizeSearch:
    """Scores body sizes on a window of frames (silhouettes after a local pose search).

    Parameters
    ----------
    tracker : pfmocap.tracking.tracker.Tracker (skeleton, cameras, observation source, score
        factory, search space, config)
    frames : (W,) frames of the window
    poses : (W, D) a pose of each (model frame), where the local searches start
    reference_height : float, sex : str or None (the size coefficients' reference)
    """

    def __init__(self, tracker, frames, poses, reference_height: float, sex):
        cfg = tracker.config.size
        self.tracker = tracker
        self.cfg = cfg
        self.frames = [int(f) for f in frames]
        self.poses = np.array(poses, float)
        self.h = float(reference_height)
        self.sex = sex
        self.obs = [FrameObservation(tracker.source, f, cfg.scale) for f in self.frames]
        self.strategy = _strategy_at(tracker.config, cfg.budget)
        self.space = dataclasses.replace(tracker.space, sigma=tracker.space.sigma * 0.5)
        fb = float(np.mean([np.sum(o.silhouette.count_fb) for o in self.obs]))
        self.prior_px = cfg.prior_weight * fb * len(self.frames)
        self.evaluations = 0

    def cost(self, coeffs) -> tuple[float, np.ndarray]:
        """(window silhouette error + prior, (W, D) the best poses found) of a size."""
        c = np.asarray(coeffs, float)
        body = BodyModel.build(self.tracker.skeleton, size_from_coefficients(c, self.h, self.sex))
        total, best = 0.0, self.poses.copy()
        for k, obs in enumerate(self.obs):
            score = self.tracker.score_factory(body, self.tracker.cams, obs, self.tracker.config)
            start = float(score(self.poses[k][None])[0])
            state = ParticleSet.uniform(np.repeat(self.poses[k][None], 8, axis=0))
            # the same random numbers for every size: differences are the size's, not the search's
            _, info = self.strategy.step(np.random.default_rng([self.tracker.config.seed, 7, k]), state,
                                         score, self.space)
            self.evaluations += info.evaluations + 1
            if info.best_error < start:
                total += info.best_error
                best[k] = info.best_pose
            else:
                total += start
        return total + self.prior_px * float(np.sum(c * c)), best

    def search(self, coeffs) -> tuple[np.ndarray, float]:
        """Coordinate search from ``coeffs``: (best coefficients, their cost); updates ``poses``.

        Per mode: the cost at the current value and +-step (the same start poses), a parabola
        through the three; its minimum (within +-step) is taken when it is one, else the best of
        the three. The next mode's first cost is that of the value taken.
        """
        c = np.array(coeffs, float)
        lo, hi = SIZE_COEFF_BOUNDS[:, 0], SIZE_COEFF_BOUNDS[:, 1]
        step = self.cfg.step
        for _ in range(self.cfg.sweeps):
            for m in self.cfg.modes:
                xs, results = [], []
                for d in (0.0, -step, step):
                    v = float(np.clip(c[m] + d, lo[m], hi[m]))
                    if d and v == c[m]:
                        continue  # at a bound
                    x = c.copy()
                    x[m] = v
                    xs.append(v)
                    results.append(self.cost(x))
                e = np.array([r[0] for r in results])
                k = int(np.argmin(e))
                v = xs[k]
                if len(xs) == 3:
                    e0, em, ep = e
                    curv = em - 2.0 * e0 + ep
                    if curv > 0:
                        v = float(np.clip(c[m] + 0.5 * step * (em - ep) / curv, c[m] - step, c[m] + step))
                        v = float(np.clip(v, lo[m], hi[m]))
                if v != c[m]:
                    log.info("size: %s %+.2f -> %+.2f (window error %.0f -> about %.0f)", SIZE_MODE_NAMES[m],
                             c[m], v, e[0], e.min())
                c[m] = v
                self.poses = results[k][1]  # the best evaluated one's poses start the next mode
            step *= 0.5
        cost, self.poses = self.cost(c)
        return c, cost


def refine_start(tracker, start: BodyStart, todo, measured: bool = False) -> BodyStart:
    """The start with the body size refined on the silhouettes of the first frames.

    Parameters
    ----------
    tracker : pfmocap.tracking.tracker.Tracker
    start : BodyStart from the joints (:meth:`Initializer.body`)
    todo : the frames to track (the window is taken from the first ``span``)
    measured : whether the joints' size was measured on several frames (the detector's start, a
        static trial): then the search runs only with ``SizeConfig.when = "always"``

    Returns
    -------
    BodyStart : the refined size, the first frame's pose found for it, ``meta`` with the size
    (``size_frames``: the window's frames).
    """
    cfg = tracker.config.size
    todo = [int(f) for f in todo]
    if cfg.frames == 0 or cfg.sweeps == 0 or not cfg.modes or len(todo) < cfg.min_run:
        return start
    if measured and cfg.when == "one_frame":
        log.info("body size measured on several frames of joints: no silhouette size search "
                 "([size] when = \"always\" searches anyway)")
        return start
    span = todo[: max(1, cfg.span)]
    picks = sorted({span[round(i)] for i in np.linspace(0, len(span) - 1, min(cfg.frames, len(span)))})
    t0 = time.perf_counter()
    # 1. the window tracked with the joints' size, at a reduced budget (no output)
    body = BodyModel.build(tracker.skeleton, start.size)
    init = copy.copy(tracker.initializer)
    init.strategy = _strategy_at(tracker.config, cfg.track_budget)
    poses, state = {}, None
    for f in span[: span.index(picks[-1]) + 1]:
        score = tracker.score_factory(body, tracker.cams, tracker.observation(f), tracker.config)
        if state is None:
            state, info = init.state(start.pose, f, score)
        else:
            state, info = init.strategy.step(tracker._rng(f, 3), state, score, tracker.space)
        if f in picks:
            poses[f] = info.estimate
    # 2. the coordinate search on the window
    meta = start.meta
    search = SizeSearch(tracker, picks, [poses[f] for f in picks], meta["reference_height"], meta["sex"] or None)
    c, _ = search.search(np.asarray(meta["coeffs"], float))
    size = size_from_coefficients(c, meta["reference_height"], meta["sex"] or None)
    log.info("body size from the silhouettes of frames %s: height %.3f m -> %.3f m (%d evaluations, %.0f s)",
             picks, start.size.height, size.height, search.evaluations, time.perf_counter() - t0)
    new_meta = dict(meta, coeffs=c.tolist(), size_frames=picks)
    return BodyStart(size, search.poses[0].copy(), new_meta)
