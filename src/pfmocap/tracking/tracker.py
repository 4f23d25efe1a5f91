"""The tracker's frame loop: propagate the previous posterior and refine it on each frame.

Per frame: the frame's observation is built once (:class:`~pfmocap.tracking.frames.FrameObservation`),
its score once (:func:`~pfmocap.tracking.scoring.make_score`, replaceable through
``score_factory``), and the sampling strategy (:mod:`pfmocap.sampling`) steps the particle
set against it; the estimate is scored by the same score. The parts, each readable alone:

- :mod:`pfmocap.tracking.initialize`: body size and first pose from approximate joints,
  widened first-frame passes (and the hook for a re-initialization);
  :mod:`pfmocap.tracking.sizing`: the size refined on the silhouettes of the first frames;
- :mod:`pfmocap.tracking.output`: OUT/ (rows appended per frame, ``state.npz``, run.toml,
  resume, motion.bvh / joints.trc at the end); :mod:`pfmocap.tracking.overlays` the pictures;
- :mod:`pfmocap.tracking.scoring`: poses -> errors; :mod:`pfmocap.tracking.frames`: model
  frame, masks and per-frame observations.

Per-frame random generators are derived from ``(seed, frame)``, so a resumed run equals an
uninterrupted one.
"""

from __future__ import annotations

import itertools
import logging
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from pfmocap.body.skeleton import make_skeleton
from pfmocap.errors import ConfigError, SessionError
from pfmocap.sampling.state import SearchSpace, primary_errors
from pfmocap.tracking.appearance import AppearanceLayer, uses_appearance
from pfmocap.tracking.config import TrackConfig
from pfmocap.tracking.frames import FrameCache, ObservationSource, model_cameras, world_to_model
from pfmocap.tracking.health import Health, assess, landmark_residual, silhouette_ratio
from pfmocap.tracking.initialize import (
    DetectedJoints,
    Initializer,
    JointsSource,
    spread_frames,
)
from pfmocap.tracking.initialize import (
    joints_source as default_joints_source,
)
from pfmocap.tracking.output import DIAG_COLUMNS, OutputFolder
from pfmocap.tracking.scoring import BodyModel, ScoreFactory, SilhouetteScore, make_score
from pfmocap.tracking.sizing import refine_start

__all__ = ["DIAG_COLUMNS", "TrackResult", "Tracker", "search_space", "track"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrackResult:
    """What a run produced.

    Attributes
    ----------
    out_dir : Path
    frames : (F,) int64, every frame in OUT (resumed ones included)
    joints : (F, 15, 3) float64, world frame
    poses : (F, D) float64, model frame
    seconds_per_frame : float, median over the frames tracked in this call (NaN if none)
    resumed_from : int or None, first frame tracked in this call when the run resumed
    stage_seconds : dict, seconds per stage summed over the frames tracked in this call: ``io``
        (masks read / segmented), ``prepare`` (bit rows, prefix sums, coarse masks), ``fk``
        (FK + posed vertices), ``render`` (projection, spans, XOR counts), ``sampling`` (the
        rest of a frame: resampling, diffusion, weights, the estimate)
    render_seconds : dict, the ``render`` stage split by batch kind (scores that report it):
        ``full`` (every part rendered: the torso and all-DOF layers), ``limbs`` (incremental:
        the limb layers)
    """

    out_dir: Path
    frames: np.ndarray
    joints: np.ndarray
    poses: np.ndarray
    seconds_per_frame: float
    resumed_from: int | None
    stage_seconds: dict = field(default_factory=dict)
    render_seconds: dict = field(default_factory=dict)


STAGES = ("io", "prepare", "fk", "render", "sampling")


def search_space(skeleton, fps: float) -> SearchSpace:
    """The sampler's view of a skeleton: limits, inter-frame std at ``fps``, partitions, hierarchy."""
    return SearchSpace(skeleton.lower, skeleton.upper, skeleton.std_per_frame(fps),
                       skeleton.partitions, skeleton.hierarchy)


def _frame_range(session, frames) -> np.ndarray:
    idx = np.asarray(session.frame_indices)
    if frames is None:
        return idx
    a, b = frames
    a = idx[0] if a is None else int(a)
    b = idx[-1] + 1 if b is None else int(b)
    if not (idx[0] <= a < b <= idx[-1] + 1):
        raise ConfigError(f"frames {a}:{b} outside the session's {idx[0]}:{idx[-1] + 1}")
    return idx[(idx >= a) & (idx < b)]


class Tracker:
    """Tracks one session into one output folder.

    Parameters
    ----------
    session : pfmocap.io.session.Session
    out_dir : path of OUT/
    config : TrackConfig
    frames : (start, stop) absolute frame range (stop exclusive), or None for all
    init_pose_offset : (3,) metres added to the initial root position (convergence tests)
    joints_source : JointsSource for the initialization (default by ``config.init.source``:
        init_joints.csv when the session has one, else the person detector)
    score_factory : ``factory(body, cams, obs, config) -> score_fn`` (default :func:`make_score`)
    size_session : a static trial (Session, same subject) to measure the body size on (its
        detector joints over all its frames), optional
    """

    def __init__(self, session, out_dir, config: TrackConfig | None = None, frames=None,
                 init_pose_offset=None, joints_source: JointsSource | None = None,
                 score_factory: ScoreFactory | None = None, size_session=None):
        config = TrackConfig() if config is None else config
        lik = config.likelihood.resolved([session.image_size(c) for c in session.camera_names])
        if lik is not config.likelihood:
            log.info("likelihood.scale auto -> %d (longest image side %d px)", lik.scale,
                     min(max(session.image_size(c)) for c in session.camera_names))
            config = replace(config, likelihood=lik)
        self.session = session
        self.out = Path(out_dir)
        self.config = config
        self.frames = _frame_range(session, frames)
        self.A = world_to_model(session.up)
        self.cams = model_cameras(session.rig, self.A)
        self.skeleton = make_skeleton(config.dof)
        self.space = search_space(self.skeleton, session.fps)
        self.strategy = config.build_strategy()
        #: particles per layer and layers the strategy plans from the budget (run.toml [plan])
        self.plan = self.strategy.plan(self.space)
        self.source = ObservationSource(session, config.masks, config.segment, config.observation)
        self.observations = FrameCache(self.source, config.likelihood.scale)
        self.score_factory = make_score if score_factory is None else score_factory
        source = joints_source if joints_source is not None else default_joints_source(
            session, self.A, config, frames=self.frames)
        kp = config.keypoints.resolved(detector_start=isinstance(source, DetectedJoints))
        if kp is not config.keypoints:
            log.info("keypoints.weight auto -> %g (start from %s)", kp.weight,
                     "the person detector" if isinstance(source, DetectedJoints) else "given joints")
            config = replace(config, keypoints=kp)
            self.config = config
        self.initializer = Initializer(self.skeleton, self.space, self.strategy, config, source, self._rng,
                                       session.subject, init_pose_offset)
        self.size_session = size_session
        self.detections = self._detections(source)
        self.source.detections = self.detections
        self.source.other_person_ratio = self.config.health.other_person_ratio
        self.source.min_confidence = self.config.init.min_confidence
        self.body: BodyModel | None = None

    def _detections(self, source) -> DetectedJoints | None:
        """The detector's joints for the health measure and re-initialization (or None)."""
        mode = self.config.health.landmarks
        if mode == "off":
            return None
        if isinstance(source, DetectedJoints):
            return source
        if mode == "on" or self.config.keypoints.weight > 0:
            cfg = self.config
            return DetectedJoints(self.session, self.A, frames=self.frames,
                                  person=getattr(cfg.segment, "person", None),
                                  threshold_px=cfg.init.threshold_px, min_confidence=cfg.init.min_confidence)
        return None

    def size_joints(self):
        """Joints of the frames the body size is measured on: the static trial's when given,
        else ``init.size_frames`` frames of the range when the detector gives the start, else
        None (size from the first frame's joints)."""
        if self.size_session is not None:
            s = self.size_session
            static = DetectedJoints(s, world_to_model(s.up), person=getattr(self.config.segment, "person", None),
                                    threshold_px=self.config.init.threshold_px,
                                    min_confidence=self.config.init.min_confidence,
                                    other_person_ratio=self.config.health.other_person_ratio)
            log.info("body size from the static trial %s (%d frames)", s.root, len(s.frame_indices))
            static.choose_subject(int(s.frame_indices[0]))
            return static.joints_many(s.frame_indices)
        source = self.initializer.source
        if isinstance(source, DetectedJoints):
            return source.joints_many(spread_frames(self.frames, self.config.init.size_frames))
        return None

    def health(self, frame: int, est, joints_world) -> Health:
        """The frame's :class:`~pfmocap.tracking.health.Health` of the estimate ``est``."""
        obs = self.observation(frame).silhouette
        sil = SilhouetteScore(self.body, self.cams, obs, self.config.chunk, near=self.config.likelihood.near)
        ratio = silhouette_ratio(float(sil(est[None])[0]), float(np.sum(obs.count_fb)))
        px = rel = float("nan")
        if self.detections is not None:  # views of another person left out while the silhouettes agree
            healthy = ratio <= self.config.health.max_silhouette_ratio
            uv, conf = self.source.keypoints(frame, reference=joints_world if healthy else None)
            px, rel = landmark_residual(self.session.rig, joints_world, uv, conf, self.config.init.min_confidence)
        return assess(ratio, px, rel, self.config.health)

    def reinitialize(self, frame: int, score, meta: dict):
        """A fresh start on ``frame`` from the detector's joints: (state, info) or None when the
        frame has no triangulated joints."""
        if self.detections is None:
            return None
        try:
            _, conf = self.source.keypoints(frame)  # not from a view on another person
            joints = self.detections.joints(frame, views=conf.max(axis=1) > 0)
            pose = self.initializer.refit(meta, joints)
        except SessionError as exc:
            log.info("frame %d: no re-initialization (%s)", frame, exc)
            return None
        return self.initializer.state(pose, frame, score, joints)

    # ----------------------------------------------------------------- per frame
    def observation(self, frame: int):
        """The frame's :class:`~pfmocap.tracking.frames.FrameObservation` (built once)."""
        return self.observations.get(frame)

    def score_fn(self, frame: int):
        """The frame's score (``score_fn(poses (P, D)) -> errors (P,)``), on its cached observation."""
        return self.score_factory(self.body, self.cams, self.observation(frame), self.config)

    def _attach_body(self, size) -> None:
        """Build the body model (and, with a colour term, the empty appearance model on it)."""
        self.body = BodyModel.build(self.skeleton, size)
        if uses_appearance(self.config.observation):
            lk = self.config.likelihood
            self.source.appearance = AppearanceLayer(self.body, self.cams, self.source.blocking,
                                                     self.config.observation, self.config.appearance,
                                                     lk.scale, lk.near)

    def learn_appearance(self, frame: int, pose: np.ndarray, initial: bool = False) -> dict | None:
        """Learn (first frame) or refine the appearance model from the frame's estimate."""
        app = self.source.appearance
        if app is None:
            return None
        obs = self.observation(frame)
        return app.learn(frame, pose, obs.foreground, obs.images, obs.silhouette, initial=initial)

    def _rng(self, frame: int, salt: int = 0) -> np.random.Generator:
        return np.random.default_rng([self.config.seed, int(frame) + 1_000_000 * salt])

    def initialize(self):
        """Body size, first pose (model frame) and the size's meta from the first frame's joints."""
        start = self.initializer.body(int(self.frames[0]))
        return start.size, start.pose, start.meta

    # ----------------------------------------------------------------- main loop
    def run(self, progress: bool = True, restart: bool = False, on_open=None) -> TrackResult:
        out = OutputFolder(self.out, self.config, self.record(), self.session, self.plan)
        log.info("%s", self.plan)
        saved = out.open(restart)
        try:
            if on_open is not None:
                on_open()
            return self._run(out, saved, progress)
        finally:
            self.source.close()
            out.close()

    def record(self) -> dict:
        """The ``[pfmocap]`` table of run.toml: the session, this run's frame range and the
        identity of the inputs (:func:`~pfmocap.tracking.identity.run_identity`)."""
        from pfmocap.tracking.identity import run_identity

        rng = (int(self.frames[0]), int(self.frames[-1]) + 1)
        record = {"session": str(Path(self.session.root).resolve()), "frames": list(rng),
                  "identity": run_identity(self.session, rng, self.config.masks),
                  "start": type(self.initializer.source).__name__}
        if self.size_session is not None:
            record["size_from"] = str(Path(self.size_session.root).resolve())
        return record

    def _run(self, out: OutputFolder, saved, progress: bool) -> TrackResult:
        from pfmocap._progress import progress_bar

        todo = list(self.frames)
        resumed_from = None
        state = None
        if saved is not None:
            meta = saved.meta
            self._attach_body(saved.size())
            if self.source.appearance is not None and not self.source.appearance.restore(saved.extra):
                log.info("resuming without a saved appearance model: it learns again on the next frame")
            state = saved.state
            todo = [f for f in todo if f > saved.frame]
            resumed_from = int(todo[0]) if todo else None
            log.info("resuming %s after frame %d (%d frames left)", self.out, saved.frame, len(todo))
        else:
            if isinstance(self.initializer.source, DetectedJoints):
                self.initializer.source.progress = progress
            try:
                if isinstance(self.initializer.source, DetectedJoints):  # a bystander is not the subject
                    self.initializer.source.choose_subject(int(todo[0]))
                    self.source.subject_joints = self.initializer.source.subject_world
                size_joints = self.size_joints()
                start = self.initializer.body(int(todo[0]), size_joints)
            except SessionError as exc:
                if isinstance(self.initializer.source, DetectedJoints) and self.session.init_joints is None:
                    raise SessionError(f"no init_joints.csv and the automatic start failed: {exc}",
                                       self.session.root) from exc
                raise
            start = refine_start(self, start, todo, measured=size_joints is not None and len(size_joints) > 1)
            meta = start.meta
            self._attach_body(start.size)

        times = []
        stages = dict.fromkeys(STAGES, 0.0)
        split = {"full": 0.0, "limbs": 0.0}
        last_reinit = -10**9
        hc = self.config.health
        bar = progress_bar(todo, progress, desc="track", unit="frame")
        ahead = dict(itertools.pairwise(todo)) if self.config.engine.prefetch else {}
        images = uses_appearance(self.config.observation)
        for frame in bar:
            t0 = time.perf_counter()
            score = self.score_fn(frame)
            if frame in ahead:  # this frame's masks and images are read by now: read the next one's
                self.observations.prefetch(ahead[frame], images)
            first = state is None
            if first:  # first frame of a fresh run
                state, info = self.initializer.state(start.pose, frame, score)
            else:
                state, info = self.strategy.step(self._rng(frame), state, score, self.space)
            est = info.estimate
            evaluations = info.evaluations
            joints_w = self.body.joints(est[None])[0] @ self.A  # A is orthonormal: X_w = A^T X_m
            health = self.health(frame, est, joints_w)
            status = "ok"
            if health.lost:
                status = "lost"
                again = None
                if hc.reinit and frame - last_reinit >= hc.cooldown:
                    again = self.reinitialize(frame, score, meta)
                    last_reinit = frame
                if again is not None:
                    est2 = again[1].estimate
                    evaluations += again[1].evaluations
                    joints2 = self.body.joints(est2[None])[0] @ self.A
                    health2 = self.health(frame, est2, joints2)
                    if health2.badness(hc) < health.badness(hc):
                        state, info, est, joints_w = again[0], again[1], est2, joints2
                        log.warning("frame %d: track lost (%s); re-initialized from the frame's landmarks "
                                    "(%s)", frame, _health_text(health), _health_text(health2))
                        health, status = health2, "reinit"
                    else:
                        log.warning("frame %d: track lost (%s); a re-initialization was not better (%s)",
                                    frame, _health_text(health), _health_text(health2))
                else:
                    log.warning("frame %d: track lost (%s)", frame, _health_text(health))
            score_est = float(primary_errors(score(est[None]))[0])
            healthy = health.silhouette_ratio <= hc.max_silhouette_ratio
            self.source.subject_joints = joints_w if healthy else None  # the next frame's reference
            self.learn_appearance(frame, est, initial=first)
            if first and images and frame in ahead:  # the first frame's images were read only now
                self.source.prefetch_images(ahead[frame])
            dt = time.perf_counter() - t0
            times.append(dt)
            self._account(stages, dt, self.observation(frame), score)
            sec = getattr(score, "seconds", {})
            for k in split:
                split[k] += float(sec.get("render_" + k, 0.0))
            ran = info.plan
            out.append(frame, joints_w, est, self.skeleton.dof_names,
                       {"seconds": f"{dt:.4f}", "evaluations": evaluations, "particles": ran.particles,
                        "layers": ran.layers, "best_error_px": f"{info.best_error:.1f}",
                        "estimate_error_px": f"{score_est:.1f}", **health.row(status)})
            app = self.source.appearance
            out.write_state(state, frame, meta, None if app is None else app.state())
            bar.set_postfix(err_px=f"{score_est:.0f}", s_per_frame=f"{dt:.2f}", status=status)
        bar.close()

        table, joints = out.finish(self.skeleton, self.body.size, self.session.fps, self.A)
        if len(table.frames) and self.config.output.overlays:
            from pfmocap.tracking.overlays import write_overlays

            every = self.config.output.overlay_every
            picks = table.frames[::every] if every else table.frames[-1:]
            for f in picks:
                i = int(np.flatnonzero(table.frames == f)[0])
                write_overlays(self, int(f), table.poses[i], joints.positions[i])
        spf = float(np.median(times)) if times else float("nan")
        if times:
            log.info("seconds per stage over %d frames: %s", len(times),
                     ", ".join(f"{k} {v:.2f}" for k, v in stages.items())
                     + f" (render: full {split['full']:.2f}, limbs {split['limbs']:.2f})")
        return TrackResult(self.out, table.frames, joints.positions, table.poses, spf, resumed_from, stages,
                           split)

    @staticmethod
    def _account(stages: dict, dt: float, obs, score) -> None:
        """Add one frame's stage seconds: the observation's ``io`` / ``prepare``, the score's
        ``fk`` / ``render`` (a score without ``seconds`` counts as sampling); the rest is sampling."""
        spent = 0.0
        for src in (getattr(obs, "seconds", {}), getattr(score, "seconds", {})):
            for k in ("io", "prepare", "fk", "render"):
                if k in src:
                    stages[k] += src[k]
                    spent += src[k]
        stages["sampling"] += max(0.0, dt - spent)


def _health_text(h: Health) -> str:
    return f"silhouette ratio {h.silhouette_ratio:.2f}, landmarks {h.landmark_px:.0f} px / {h.landmark_ratio:.3f}"


def track(session, out_dir, config: TrackConfig | None = None, frames=None, progress: bool = True,
          restart: bool = False, init_pose_offset=None, size_session=None, on_open=None) -> TrackResult:
    """Track ``session`` into ``out_dir`` (resuming a compatible earlier run there); body size
    from the static trial ``size_session`` when given; ``on_open()`` is called once the output
    folder is this run's (locked, resumable or fresh), before anything is tracked."""
    return Tracker(session, out_dir, config, frames, init_pose_offset,
                   size_session=size_session).run(progress, restart, on_open=on_open)
