"""How a track starts: body size and first pose from approximate joints, then widened passes.

Two steps, each usable alone:

1. :meth:`Initializer.body`: body size + first pose fitted to the first frame's joints
   (:func:`pfmocap.body.fit.fit_to_joints`).
2. :meth:`Initializer.state`: particles around a pose, refined on that frame by ``passes``
   widened sampling passes scored by the silhouettes plus a posture prior from the joints
   (:class:`pfmocap.tracking.scoring.PostureAnchor`). A re-initialization after a tracking
   loss calls this step again with a pose (and joints) of the frame where it restarts.

Where the joints come from is a :class:`JointsSource`: ``joints(frame) -> (15, 3)`` in the
model frame, NaN = unknown. :class:`InitJointsFile` reads ``init_joints.csv``; an automatic
source (e.g. triangulated 2D landmarks) only has to provide the same method.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from pfmocap.body.fit import fit_to_joints
from pfmocap.body.shape import BodySize
from pfmocap.body.skeleton import ROOT_TRANSLATION
from pfmocap.errors import SessionError
from pfmocap.sampling.state import ParticleSet, SearchSpace
from pfmocap.tracking.config import TrackConfig
from pfmocap.tracking.scoring import PostureAnchor

log = logging.getLogger(__name__)


class JointsSource(Protocol):
    """Approximate joints of a frame: what the initialization fits the body to (an optional
    ``noise_m`` attribute: their expected error in m per axis, default 0.01)."""

    def joints(self, frame: int) -> np.ndarray:
        """(15, 3) float joints of ``frame`` in the MODEL frame (metres, NaN = unknown)."""
        ...


class InitJointsFile:
    """The session's ``init_joints.csv`` (its first row: the first frame), in the model frame.

    Parameters
    ----------
    session : pfmocap.io.session.Session
    A : (3, 3) world -> model rotation

    Attributes
    ----------
    noise_m : float
        Expected error of a joint (m per axis): the file is "a few centimetres off"
        (docs/session-format.md); the size fit weighs its prior by it.
    """

    noise_m = 0.03

    def __init__(self, session, A: np.ndarray):
        self.session = session
        self.A = np.asarray(A, float)

    def joints(self, frame: int) -> np.ndarray:
        init = self.session.init_joints
        if init is None or len(init.frames) == 0:
            raise SessionError("no init_joints.csv: the tracker needs approximate joints of the first "
                               "frame to start (see docs/session-format.md)", self.session.root)
        return init.positions[0] @ self.A.T


@dataclass(frozen=True, eq=False)
class BodyStart:
    """The fitted body and first pose.

    Attributes
    ----------
    size : BodySize
    pose : (D,) float, model frame
    meta : dict, what ``state.npz`` stores to rebuild ``size`` on resume
    """

    size: BodySize
    pose: np.ndarray
    meta: dict


def widened(space: SearchSpace, root_sigma_m: float, rot_scale: float) -> SearchSpace:
    """The same space with a wider motion model (first-frame search): every std times
    ``rot_scale``, the root translation's at least ``root_sigma_m``."""
    sigma = space.sigma * rot_scale
    sigma[ROOT_TRANSLATION] = np.maximum(space.sigma[ROOT_TRANSLATION], root_sigma_m)
    return dataclasses.replace(space, sigma=sigma)


class Initializer:
    """Starts (or restarts) a track.

    Parameters
    ----------
    skeleton : Skeleton
    space : SearchSpace, the tracker's (unwidened) search space
    strategy : a sampling strategy (``step(rng, state, score_fn, space)``)
    config : TrackConfig (``init``)
    source : JointsSource
    rng : ``rng(frame, salt) -> numpy.random.Generator``, the tracker's per-frame generators
    subject : dict, ``subject.toml`` (``height_m``, ``sex``), may be empty
    pose_offset : (3,) metres added to the fitted root position (convergence tests), or None
    """

    def __init__(self, skeleton, space: SearchSpace, strategy, config: TrackConfig, source: JointsSource,
                 rng: Callable[[int, int], np.random.Generator], subject: dict | None = None,
                 pose_offset=None):
        self.skeleton = skeleton
        self.space = space
        self.strategy = strategy
        self.config = config
        self.source = source
        self.rng = rng
        self.subject = subject or {}
        self.pose_offset = None if pose_offset is None else np.asarray(pose_offset, float)

    def body(self, frame: int) -> BodyStart:
        """Body size and first pose (model frame) fitted to the joints of ``frame``."""
        height = self.subject.get("height_m")
        sex = self.subject.get("sex")
        noise = float(getattr(self.source, "noise_m", 0.01))
        fit = fit_to_joints(self.skeleton, self.source.joints(frame), height_m=height, sex=sex, noise_m=noise)
        pose = fit.pose.copy()
        if self.pose_offset is not None:
            pose[ROOT_TRANSLATION] += self.pose_offset
        log.info("initial fit: height %.3f m, joint residual median %.1f mm", fit.size.height,
                 1e3 * np.nanmedian(fit.residual_m))
        meta = {"coeffs": fit.coeffs.tolist(), "reference_height": fit.reference_height,
                "sex": sex or ""}
        return BodyStart(fit.size, pose, meta)

    def state(self, pose: np.ndarray, frame: int, score, joints: np.ndarray | None = None):
        """Particles around ``pose``, refined on ``frame`` by the widened passes.

        Parameters
        ----------
        pose : (D,) model-frame pose to start from
        frame : int
        score : the frame's score_fn (silhouettes); wrapped by the posture prior of ``joints``
        joints : (15, 3) model-frame joints of the frame for the posture prior (default: the
            source's); the prior is skipped when its weight is 0 or the pelvis is unknown

        Returns
        -------
        (ParticleSet, StepInfo or None): the last pass's step, its ``evaluations`` and
        ``plan.layers`` summed over the passes (the frame's cost)
        """
        cfg = self.config.init
        rng = self.rng(frame, 1)
        P = self.strategy.plan(self.space).particles
        poses = np.repeat(np.asarray(pose, float)[None], P, axis=0)
        poses[:, ROOT_TRANSLATION] += rng.normal(scale=cfg.spread_m, size=(P, 3))
        state = ParticleSet.uniform(self.skeleton.clip(poses))
        anchor = self.source.joints(frame) if joints is None else joints
        if cfg.anchor_weight > 0 and np.all(np.isfinite(anchor[0])):  # the prior needs the pelvis
            score = PostureAnchor(score, anchor, cfg.anchor_weight, cfg.anchor_free_m)
        info = None
        evaluations = layers = 0
        for k in range(cfg.passes):
            t = 1.0 - k / max(cfg.passes, 1)
            space = widened(self.space, cfg.root_sigma_m * t, 1.0 + (cfg.rot_sigma_scale - 1.0) * t)
            state, info = self.strategy.step(self.rng(frame, 2 + k), state, score, space)
            evaluations += info.evaluations
            layers += info.plan.layers
        if info is not None:  # the frame's record: what all passes spent, not only the last one
            info = dataclasses.replace(info, evaluations=evaluations,
                                       plan=dataclasses.replace(info.plan, evaluations=evaluations, layers=layers))
        return state, info
