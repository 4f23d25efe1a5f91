"""The output folder ``OUT/`` of a track, and resuming an interrupted one.

Written frame by frame (see docs/session-format.md): ``joints.csv`` (world frame),
``pose.csv`` (model frame), ``diagnostics.csv`` and the particle state ``state.npz``
(rewritten atomically after every frame). ``run.toml`` holds the resolved configuration; a
rerun with the same configuration resumes after the frame of ``state.npz`` (rows written
after it are dropped), another configuration is refused. ``motion.bvh`` and ``joints.trc``
are written from pose.csv / joints.csv when the run finishes.
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pfmocap._config import from_dict, load_toml, to_dict, write_toml
from pfmocap.body.bvh import motion_to_bvh, write_bvh
from pfmocap.body.shape import BodySize, size_from_coefficients
from pfmocap.errors import ConfigError
from pfmocap.io.joints import JointTable, read_joints_csv, write_joints_csv
from pfmocap.io.pose_csv import PoseTable, read_pose_csv, write_pose_csv
from pfmocap.io.trc import joints_to_trc, write_trc
from pfmocap.sampling.state import ParticleSet
from pfmocap.tracking.config import TrackConfig

DIAG_COLUMNS = ("frame", "seconds", "evaluations", "best_error_px", "estimate_error_px")
ROW_FILES = ("joints", "pose", "diag")  # appended one row per frame


@dataclass(frozen=True, eq=False)
class SavedState:
    """What ``state.npz`` holds: the particle set after ``frame`` and the body size's meta."""

    state: ParticleSet
    frame: int
    meta: dict

    def size(self) -> BodySize:
        """The body size the run was tracking with."""
        m = self.meta
        return size_from_coefficients(np.asarray(m["coeffs"]), m["reference_height"], m["sex"] or None)


class OutputFolder:
    """``OUT/`` of one run.

    Parameters
    ----------
    out_dir : path
    config : TrackConfig, this run's (compared with run.toml's on resume)
    record : dict, the ``[pfmocap]`` table of run.toml (session, frames)
    """

    def __init__(self, out_dir, config: TrackConfig, record: dict):
        self.dir = Path(out_dir)
        self.config = config
        self.record = record
        o = self.dir
        self.paths = {"joints": o / "joints.csv", "pose": o / "pose.csv", "diag": o / "diagnostics.csv",
                      "state": o / "state.npz", "run": o / "run.toml", "bvh": o / "motion.bvh",
                      "trc": o / "joints.trc"}

    # ----------------------------------------------------------------- start
    def open(self, restart: bool = False) -> SavedState | None:
        """Create OUT, check a resumable earlier run, write run.toml.

        Returns the saved state to resume from (rows after its frame are dropped), or None
        for a fresh run (earlier rows are removed). Raises ConfigError when OUT holds a run
        with another configuration (unless ``restart``).
        """
        self.dir.mkdir(parents=True, exist_ok=True)
        if restart:
            for p in self.paths.values():
                p.unlink(missing_ok=True)
        resume = self._check_resume()
        write_toml(self.paths["run"], {"pfmocap": self.record, "config": to_dict(self.config)},
                   header="pfmocap track: the fully resolved configuration of this output")
        if not resume:
            for k in ROW_FILES:
                self.paths[k].unlink(missing_ok=True)
            return None
        saved = self.read_state()
        for k in ROW_FILES:
            self._truncate(self.paths[k], saved.frame)
        return saved

    def _check_resume(self) -> bool:
        """True when OUT holds a compatible earlier run to resume."""
        if not self.paths["state"].exists():
            return False
        run = self.paths["run"]
        if run.exists():
            old = load_toml(run).get("config", {})
            try:
                old_cfg = from_dict(TrackConfig, old, where=str(run))
            except ConfigError:
                old_cfg = None
            if old_cfg != self.config:
                raise ConfigError(f"{self.dir}: holds a run with a different configuration "
                                  "(see its run.toml); use another output folder or --restart")
        return True

    @staticmethod
    def _truncate(path: Path, last_frame: int) -> None:
        """Drop rows after ``last_frame`` (written after the last saved state)."""
        if not path.exists():
            return
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
        keep = [rows[0]] + [r for r in rows[1:] if r and int(r[0]) <= last_frame]
        if len(keep) != len(rows):
            with open(path, "w", newline="") as fh:
                csv.writer(fh).writerows(keep)

    # ----------------------------------------------------------------- particle state
    def read_state(self) -> SavedState:
        st = np.load(self.paths["state"])
        meta = {"coeffs": st["coeffs"].tolist(), "reference_height": float(st["reference_height"]),
                "sex": str(st["sex"])}
        errors = st["errors"] if st["errors"].size else None
        return SavedState(ParticleSet(st["poses"], st["weights"], errors), int(st["frame"]), meta)

    def write_state(self, state: ParticleSet, frame: int, meta: dict) -> None:
        """Replace state.npz atomically (an interrupted write leaves the previous one)."""
        path = self.paths["state"]
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, poses=state.poses, weights=state.weights,
                 errors=state.errors if state.errors is not None else np.zeros(0),
                 frame=frame, coeffs=np.asarray(meta["coeffs"]),
                 reference_height=meta["reference_height"], sex=meta["sex"])
        os.replace(tmp, path)

    # ----------------------------------------------------------------- per frame
    def append(self, frame: int, joints_world: np.ndarray, pose: np.ndarray, dof_names, diag: dict) -> None:
        """Append one frame: joints (15, 3) world, pose (D,) model frame, a diagnostics row
        (keys of :data:`DIAG_COLUMNS` but ``frame``, already formatted or numbers)."""
        write_joints_csv(self.paths["joints"], [frame], joints_world[None], append=True)
        write_pose_csv(self.paths["pose"], [frame], pose[None], dof_names, append=True)
        new = not self.paths["diag"].exists()
        with open(self.paths["diag"], "a", newline="") as fh:
            w = csv.writer(fh)
            if new:
                w.writerow(DIAG_COLUMNS)
            w.writerow([frame, *(diag[c] for c in DIAG_COLUMNS[1:])])

    # ----------------------------------------------------------------- end
    def read_rows(self) -> tuple[PoseTable, JointTable]:
        """Every frame in OUT: pose.csv and joints.csv."""
        return read_pose_csv(self.paths["pose"]), read_joints_csv(self.paths["joints"])

    def finish(self, skeleton, size: BodySize, fps: float, A: np.ndarray) -> tuple[PoseTable, JointTable]:
        """Write motion.bvh and joints.trc from the rows in OUT; returns those rows."""
        table, joints = self.read_rows()
        if len(table.frames):
            # BVH in the world frame only when the world is z-up (the model frame otherwise)
            write_bvh(self.paths["bvh"], motion_to_bvh(skeleton, size, table.poses, fps))
            # TRC for OpenSim / Pose2Sim users: Y-up, (X, Y, Z)_trc = (y, z, x) of the z-up model frame
            model_joints = JointTable(joints.frames, joints.positions @ A.T)
            write_trc(self.paths["trc"], joints_to_trc(model_joints, fps))
        return table, joints
