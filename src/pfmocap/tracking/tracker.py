"""The tracker: initialize from approximate joints, then sample each frame's pose.

Per frame: the previous posterior is propagated and refined by a sampling strategy
(:mod:`pfmocap.sampling`) against the silhouette likelihood of that frame
(:mod:`pfmocap.tracking.scoring`). Output (``OUT/``, see docs/session-format.md) is written
frame by frame: ``joints.csv``, ``pose.csv``, ``diagnostics.csv`` and the particle state
``state.npz``, so an interrupted run keeps every frame written and a rerun resumes exactly
(per-frame random generators are derived from ``(seed, frame)``). ``motion.bvh``,
``joints.trc`` (OpenSim), overlays and ``run.toml`` complete the folder.
"""

from __future__ import annotations

import csv
import dataclasses
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pfmocap._config import from_dict, load_toml, to_dict, write_toml
from pfmocap.body.fit import fit_to_joints
from pfmocap.body.shape import BodySize, size_from_coefficients
from pfmocap.body.skeleton import make_skeleton
from pfmocap.errors import ConfigError, SessionError
from pfmocap.export.pose_csv import read_pose_csv, write_pose_csv
from pfmocap.io.joints import JointTable, read_joints_csv, write_joints_csv
from pfmocap.io.trc import joints_to_trc, write_trc
from pfmocap.observe.silhouette import ObservationFrame
from pfmocap.sampling.state import Hierarchy, ParticleSet, SearchSpace
from pfmocap.sampling.strategies import make_strategy
from pfmocap.tracking.config import TrackConfig
from pfmocap.tracking.frames import ObservationSource, model_cameras, world_to_model
from pfmocap.tracking.scoring import BodyModel, PostureAnchor, SilhouetteScore

log = logging.getLogger(__name__)

DIAG_COLUMNS = ("frame", "seconds", "evaluations", "best_error_px", "estimate_error_px")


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
    """

    out_dir: Path
    frames: np.ndarray
    joints: np.ndarray
    poses: np.ndarray
    seconds_per_frame: float
    resumed_from: int | None


def search_space(skeleton, fps: float) -> SearchSpace:
    """The sampler's view of a skeleton: limits, inter-frame std at ``fps``, partitions."""
    h = skeleton.hierarchy
    return SearchSpace(skeleton.lower, skeleton.upper, skeleton.std_per_frame(fps),
                       skeleton.partitions, Hierarchy(h.torso_partitions, h.limb_groups))


def _widened(space: SearchSpace, skeleton, root_sigma_m: float, rot_scale: float) -> SearchSpace:
    """The same space with a wider motion model (first-frame search)."""
    sigma = space.sigma * rot_scale
    sigma[:3] = np.maximum(space.sigma[:3], root_sigma_m)
    return dataclasses.replace(space, sigma=sigma)


class Tracker:
    """Tracks one session into one output folder.

    Parameters
    ----------
    session : pfmocap.io.session.Session
    out_dir : path of OUT/
    config : TrackConfig
    frames : (start, stop) absolute frame range (stop exclusive), or None for all
    init_pose_offset : (3,) metres added to the initial root position (convergence tests)
    """

    def __init__(self, session, out_dir, config: TrackConfig | None = None, frames=None,
                 init_pose_offset=None):
        config = TrackConfig() if config is None else config
        self.session = session
        self.out = Path(out_dir)
        self.config = config
        idx = np.asarray(session.frame_indices)
        if frames is not None:
            a, b = frames
            a = idx[0] if a is None else int(a)
            b = idx[-1] + 1 if b is None else int(b)
            if not (idx[0] <= a < b <= idx[-1] + 1):
                raise ConfigError(f"frames {a}:{b} outside the session's {idx[0]}:{idx[-1] + 1}")
            idx = idx[(idx >= a) & (idx < b)]
        self.frames = idx
        self.A = world_to_model(session.up)
        self.cams = model_cameras(session.rig, self.A)
        self.skeleton = make_skeleton(config.dof)
        self.space = search_space(self.skeleton, session.fps)
        self.strategy = make_strategy(config.strategy, config.strategy_config())
        self.source = ObservationSource(session, config.masks, config.segment)
        self.init_pose_offset = None if init_pose_offset is None else np.asarray(init_pose_offset, float)
        self.body: BodyModel | None = None

    # ----------------------------------------------------------------- frames & scoring
    def observation(self, frame: int) -> ObservationFrame:
        """The prepared observation of one frame."""
        fg = self.source.foreground(frame)
        return ObservationFrame.build(fg, self.source.blocking.mask, scale=self.config.likelihood.scale)

    def score_fn(self, frame: int) -> SilhouetteScore:
        return SilhouetteScore(self.body, self.cams, self.observation(frame), self.config.chunk,
                               near=self.config.likelihood.near)

    def _rng(self, frame: int, salt: int = 0) -> np.random.Generator:
        return np.random.default_rng([self.config.seed, int(frame) + 1_000_000 * salt])

    # ----------------------------------------------------------------- initialization
    def _init_joints(self) -> np.ndarray:
        """(15, 3) the first row of init_joints.csv in the model frame (NaN = unknown joint)."""
        init = self.session.init_joints
        if init is None or len(init.frames) == 0:
            raise SessionError("no init_joints.csv: the tracker needs approximate joints of the first "
                               "frame to start (see docs/session-format.md)", self.session.root)
        return init.positions[0] @ self.A.T

    def initialize(self) -> tuple[BodySize, np.ndarray, dict]:
        """Body size and first pose (model frame) from init_joints.csv."""
        subject = self.session.subject or {}
        height = subject.get("height_m")
        row = self._init_joints()
        sex = subject.get("sex")
        fit = fit_to_joints(self.skeleton, row, height_m=height, sex=sex)
        pose = fit.pose.copy()
        if self.init_pose_offset is not None:
            pose[:3] += self.init_pose_offset
        log.info("initial fit: height %.3f m, joint residual median %.1f mm", fit.size.height,
                 1e3 * np.nanmedian(fit.residual_m))
        meta = {"coeffs": fit.coeffs.tolist(), "reference_height": fit.reference_height,
                "sex": sex or ""}
        return fit.size, pose, meta

    def _initial_state(self, pose: np.ndarray, frame: int) -> tuple[ParticleSet, object]:
        """Particles around ``pose``, refined on the first frame by widened passes."""
        cfg = self.config.init
        rng = self._rng(frame, salt=1)
        P = self.config.particles
        poses = np.repeat(pose[None], P, axis=0)
        poses[:, :3] += rng.normal(scale=cfg.spread_m, size=(P, 3))
        state = ParticleSet.uniform(self.skeleton.clip(poses))
        score = self.score_fn(frame)
        anchor = self._init_joints()
        if cfg.anchor_weight > 0 and np.all(np.isfinite(anchor[0])):  # the prior needs the pelvis
            score = PostureAnchor(score, anchor, cfg.anchor_weight, cfg.anchor_free_m)
        info = None
        for k in range(cfg.passes):
            t = 1.0 - k / max(cfg.passes, 1)
            space = _widened(self.space, self.skeleton, cfg.root_sigma_m * t,
                             1.0 + (cfg.rot_sigma_scale - 1.0) * t)
            state, info = self.strategy.step(self._rng(frame, salt=2 + k), state, score, space)
        return state, info

    # ----------------------------------------------------------------- output & resume
    def _paths(self):
        o = self.out
        return {"joints": o / "joints.csv", "pose": o / "pose.csv", "diag": o / "diagnostics.csv",
                "state": o / "state.npz", "run": o / "run.toml", "bvh": o / "motion.bvh",
                "trc": o / "joints.trc"}

    def _run_record(self) -> dict:
        return {"pfmocap": {"session": str(Path(self.session.root).resolve()),
                            "frames": [int(self.frames[0]), int(self.frames[-1]) + 1]},
                "config": to_dict(self.config)}

    def _check_resume(self, paths) -> bool:
        """True when OUT holds a compatible earlier run to resume."""
        if not paths["state"].exists():
            return False
        if paths["run"].exists():
            old = load_toml(paths["run"]).get("config", {})
            try:
                old_cfg = from_dict(TrackConfig, old, where=str(paths["run"]))
            except ConfigError:
                old_cfg = None
            if old_cfg != self.config:
                raise ConfigError(f"{self.out}: holds a run with a different configuration "
                                  "(see its run.toml); use another output folder or --restart")
        return True

    def _write_state(self, path: Path, state: ParticleSet, frame: int, meta: dict) -> None:
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, poses=state.poses, weights=state.weights,
                 errors=state.errors if state.errors is not None else np.zeros(0),
                 frame=frame, coeffs=np.asarray(meta["coeffs"]),
                 reference_height=meta["reference_height"], sex=meta["sex"])
        os.replace(tmp, path)

    def _truncate(self, path: Path, last_frame: int) -> None:
        """Drop rows after ``last_frame`` (written after the last saved state)."""
        if not path.exists():
            return
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
        keep = [rows[0]] + [r for r in rows[1:] if r and int(r[0]) <= last_frame]
        if len(keep) != len(rows):
            with open(path, "w", newline="") as fh:
                csv.writer(fh).writerows(keep)

    # ----------------------------------------------------------------- main loop
    def run(self, progress: bool = True, restart: bool = False) -> TrackResult:
        from tqdm import tqdm

        self.out.mkdir(parents=True, exist_ok=True)
        paths = self._paths()
        if restart:
            for p in paths.values():
                p.unlink(missing_ok=True)
        resume = self._check_resume(paths)
        write_toml(paths["run"], self._run_record(),
                   header="pfmocap track: the fully resolved configuration of this output")
        todo = list(self.frames)
        resumed_from = None
        if resume:
            st = np.load(paths["state"])
            last = int(st["frame"])
            meta = {"coeffs": st["coeffs"].tolist(), "reference_height": float(st["reference_height"]),
                    "sex": str(st["sex"])}
            size = size_from_coefficients(np.asarray(meta["coeffs"]), meta["reference_height"],
                                          meta["sex"] or None)
            self.body = BodyModel.build(self.skeleton, size)
            errors = st["errors"] if st["errors"].size else None
            state = ParticleSet(st["poses"], st["weights"], errors)
            for k in ("joints", "pose", "diag"):
                self._truncate(paths[k], last)
            todo = [f for f in todo if f > last]
            resumed_from = int(todo[0]) if todo else None
            log.info("resuming %s after frame %d (%d frames left)", self.out, last, len(todo))
        else:
            for k in ("joints", "pose", "diag"):
                paths[k].unlink(missing_ok=True)
            size, pose, meta = self.initialize()
            self.body = BodyModel.build(self.skeleton, size)
            state = None
            init_pose = pose

        times = []
        bar = tqdm(todo, desc="track", unit="frame", disable=not progress, dynamic_ncols=True)
        for frame in bar:
            t0 = time.perf_counter()
            if state is None:  # first frame of a fresh run
                state, info = self._initial_state(init_pose, frame)
            else:
                score = self.score_fn(frame)
                state, info = self.strategy.step(self._rng(frame), state, score, self.space)
            est = info.estimate
            score_est = self.score_fn(frame)(est[None])[0]
            dt = time.perf_counter() - t0
            times.append(dt)
            self._append(paths, frame, est, dt, info, score_est)
            self._write_state(paths["state"], state, frame, meta)
            bar.set_postfix(err_px=f"{score_est:.0f}", s_per_frame=f"{dt:.2f}")
        bar.close()
        result = self._finish(paths, times, resumed_from)
        return result

    def _append(self, paths, frame, est, dt, info, score_est) -> None:
        joints_m = self.body.joints(est[None])[0]
        joints_w = joints_m @ self.A  # A is orthonormal: X_w = A^T X_m
        write_joints_csv(paths["joints"], [frame], joints_w[None], append=True)
        write_pose_csv(paths["pose"], [frame], est[None], self.skeleton.dof_names, append=True)
        new = not paths["diag"].exists()
        with open(paths["diag"], "a", newline="") as fh:
            w = csv.writer(fh)
            if new:
                w.writerow(DIAG_COLUMNS)
            w.writerow([frame, f"{dt:.4f}", info.evaluations, f"{info.best_error:.1f}", f"{score_est:.1f}"])

    def _finish(self, paths, times, resumed_from) -> TrackResult:
        from pfmocap.body.bvh import motion_to_bvh, write_bvh

        table = read_pose_csv(paths["pose"])
        joints = read_joints_csv(paths["joints"])
        if len(table.frames):
            # BVH in the world frame only when the world is z-up (the model frame otherwise)
            write_bvh(paths["bvh"], motion_to_bvh(self.skeleton, self.body.size, table.poses,
                                                  self.session.fps))
            # TRC for OpenSim / Pose2Sim users: Y-up, (X, Y, Z)_trc = (y, z, x) of the z-up model frame
            model_joints = JointTable(joints.frames, joints.positions @ self.A.T)
            write_trc(paths["trc"], joints_to_trc(model_joints, self.session.fps))
            if self.config.output.overlays:
                from pfmocap.tracking.overlays import write_overlays

                every = self.config.output.overlay_every
                picks = table.frames[::every] if every else table.frames[-1:]
                for f in picks:
                    i = int(np.flatnonzero(table.frames == f)[0])
                    write_overlays(self, int(f), table.poses[i], joints.positions[i])
        spf = float(np.median(times)) if times else float("nan")
        return TrackResult(self.out, table.frames, joints.positions, table.poses, spf, resumed_from)


def track(session, out_dir, config: TrackConfig | None = None, frames=None, progress: bool = True,
          restart: bool = False, init_pose_offset=None) -> TrackResult:
    """Track ``session`` into ``out_dir`` (resuming a compatible earlier run there)."""
    return Tracker(session, out_dir, config, frames, init_pose_offset).run(progress, restart)
