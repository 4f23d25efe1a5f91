"""The output folder ``OUT/`` of a track, and resuming an interrupted one.

Written frame by frame (see docs/session-format.md): ``joints.csv`` (world frame),
``pose.csv`` (model frame), ``diagnostics.csv`` and the particle state ``state.npz``
(rewritten atomically after every frame). ``run.toml`` holds the resolved configuration (``[config]``), the strategy's
plan of particles and layers from its budget (``[plan]``) and
what produced the output (the session's identity and the frame range,
:mod:`pfmocap.tracking.identity`); a rerun of the same work resumes after the frame of
``state.npz`` (rows written after it are dropped) or extends the range without a gap; other
work (another session, changed inputs, another configuration, a gap) is refused with one line
naming ``--restart``. ``motion.bvh`` and ``joints.trc``
are written from pose.csv / joints.csv when the run finishes.
"""

from __future__ import annotations

import csv
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pfmocap._config import from_dict, load_toml, to_dict, write_toml
from pfmocap.body.bvh import motion_to_bvh, write_bvh
from pfmocap.body.shape import BodySize, size_from_coefficients
from pfmocap.errors import ConfigError, OutputError
from pfmocap.io.c3d import joints_to_c3d, write_c3d
from pfmocap.io.joints import JointTable, read_joints_csv, write_joints_csv
from pfmocap.io.pose_csv import PoseTable, read_pose_csv, write_pose_csv
from pfmocap.io.trc import joints_to_trc, write_trc
from pfmocap.sampling.state import ParticleSet
from pfmocap.tracking.config import TrackConfig
from pfmocap.tracking.health import HEALTH_COLUMNS

log = logging.getLogger(__name__)


def _config_diff(old: dict, new: dict, prefix: str = "") -> str:
    """The keys that differ between two config dicts, e.g. ``"budget 8000 -> 640, init.passes"``."""
    out = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k), new.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            sub = _config_diff(a, b, f"{prefix}{k}.")
            if sub:
                out.append(sub)
        elif a != b:
            out.append(f"{prefix}{k} {a!r} -> {b!r}" if not isinstance(a, dict | list) and
                       not isinstance(b, dict | list) else f"{prefix}{k}")
    return ", ".join(out[:4]) + (f" and {len(out) - 4} more" if len(out) > 4 else "")


#: diagnostics.csv: per frame the seconds, the score evaluations, particles per layer and
#: sequential layers the step actually ran (the first frame: summed over the init passes)
DIAG_COLUMNS = ("frame", "seconds", "evaluations", "particles", "layers", "best_error_px", "estimate_error_px",
                *HEALTH_COLUMNS)
ROW_FILES = ("joints", "pose", "diag")  # appended one row per frame
EXTRA = "extra_"  # prefix of SavedState.extra arrays in state.npz


@dataclass(frozen=True, eq=False)
class SavedState:
    """What ``state.npz`` holds: the particle set after ``frame``, the body size's meta and the
    arrays other parts of the tracker keep with it (``extra``, e.g. the appearance model)."""

    state: ParticleSet
    frame: int
    meta: dict
    extra: dict = field(default_factory=dict)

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
    record : dict, the ``[pfmocap]`` table of run.toml: ``session`` (its path, for the reader),
        ``frames`` ([start, stop) of this run) and ``identity`` (:func:`~pfmocap.tracking.identity.run_identity`
        of the session's inputs); without ``identity`` (a caller that has no session) the inputs
        are not compared.
    session : the session (to compare the frame files of the earlier run's range on resume)
    plan : pfmocap.sampling.Plan or None, the ``[plan]`` table (particles, layers, evaluations)

    ``open`` takes an exclusive lock on ``OUT/.lock`` for as long as the folder is open (until
    :meth:`close` or the process ends, a SIGKILL included), so a second run into the same OUT
    is refused instead of interleaving its rows with the first.
    """

    LOCK = ".lock"

    def __init__(self, out_dir, config: TrackConfig, record: dict, session=None, plan=None):
        self.dir = Path(out_dir)
        self.config = config
        self.record = dict(record)
        self.session = session
        self.plan = plan
        self._lock = None
        o = self.dir
        self.paths = {"joints": o / "joints.csv", "pose": o / "pose.csv", "diag": o / "diagnostics.csv",
                      "state": o / "state.npz", "run": o / "run.toml", "bvh": o / "motion.bvh",
                      "trc": o / "joints.trc", "c3d": o / "joints.c3d"}

    # ----------------------------------------------------------------- start
    def open(self, restart: bool = False) -> SavedState | None:
        """Create and lock OUT, check an earlier run there, write run.toml.

        Returns the saved state to resume from (rows after its frame are dropped), or None
        for a fresh run (earlier rows are removed). Raises :class:`OutputError` (one line naming
        ``--restart``) when OUT holds other work: another session or changed inputs, another
        configuration, a frame range that would leave a gap, an unreadable state (unless
        ``restart``). Nothing in OUT is changed when it refuses.
        """
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"{self.dir}: cannot create the output folder: {exc.strerror or exc}") from None
        self._acquire_lock()
        try:
            if restart:
                for p in self.paths.values():
                    p.unlink(missing_ok=True)
            last = self._check_earlier()
            doc = {"pfmocap": self.record, "config": to_dict(self.config)}
            if self.plan is not None:
                doc["plan"] = to_dict(self.plan)
            write_toml(self.paths["run"], doc,
                       header="pfmocap track: the fully resolved configuration of this output\n"
                              "[plan]: particles per layer and layers the strategy plans from config.budget")
            if last is None:
                for k in ROW_FILES:
                    self.paths[k].unlink(missing_ok=True)
                self.paths["state"].unlink(missing_ok=True)
                return None
            saved = self.read_state()
            for k in ROW_FILES:
                self._truncate(self.paths[k], saved.frame)
            return saved
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Release the lock on OUT (idempotent)."""
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def _acquire_lock(self) -> None:
        import fcntl

        path = self.dir / self.LOCK
        try:
            fh = open(path, "a")  # noqa: SIM115 - held open: the lock lives as long as the file
        except OSError as exc:
            raise OutputError(f"{self.dir}: the output folder is not writable ({exc.strerror or exc})") from None
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            raise OutputError(f"{self.dir}: another pfmocap run is writing this output folder; wait for it "
                              "or use another output folder") from None
        self._lock = fh

    def _check_earlier(self) -> int | None:
        """The last saved frame of a compatible earlier run to resume, or None for a fresh run.

        Updates ``record["frames"]`` to the range the output holds after this run.
        """
        from pfmocap.tracking.identity import RESTART, check_rerun, read_saved_frame, run_identity

        state, run = self.paths["state"], self.paths["run"]
        rows = [self.paths[k] for k in ROW_FILES if self.paths[k].exists()]
        if not run.exists():
            if state.exists() or rows:
                raise OutputError(f"{self.dir}: holds tracking output without its run.toml (not known what "
                                  f"produced it); {RESTART}")
            return None
        try:
            earlier = load_toml(run)
        except (ConfigError, OSError, UnicodeDecodeError, ValueError) as exc:
            raise OutputError(f"{run}: unreadable ({exc}); {RESTART}") from None
        old_cfg_dict = earlier.get("config", {})
        try:
            old_cfg = from_dict(TrackConfig, old_cfg_dict, where=str(run))
        except (ConfigError, TypeError, ValueError):
            old_cfg = None
        last = read_saved_frame(state) if state.exists() else None
        if old_cfg != self.config and (last is not None or rows):
            what = _config_diff(old_cfg_dict, to_dict(self.config))
            raise OutputError(f"{self.dir}: holds a run with a different configuration ({what}; see its "
                              f"run.toml); {RESTART}")
        if "identity" in self.record:
            old_rec = earlier.get("pfmocap", {})
            if last is None and not rows:
                return None  # a run.toml alone (a refused or an empty start): nothing to keep
            rng = check_rerun(self.dir, old_rec if isinstance(old_rec, dict) else {}, self.record, last,
                              self.session, self.config.masks)
            if list(rng) != list(self.record["frames"]) and self.session is not None:
                self.record["identity"] = run_identity(self.session, rng, self.config.masks)
            self.record["frames"] = [int(rng[0]), int(rng[1])]
        return last

    @staticmethod
    def _truncate(path: Path, last_frame: int) -> None:
        """Drop rows after ``last_frame`` (written after the last saved state).

        The kept lines are written back byte for byte (a resumed run's files equal an
        uninterrupted run's); a last line cut by a kill mid-write is dropped too.
        """
        if not path.exists():
            return
        data = path.read_bytes()
        lines = data.splitlines(keepends=True)
        keep = lines[:1]
        for ln in lines[1:]:
            head = ln.split(b",", 1)[0]
            if not ln.endswith(b"\n") or not head.strip().lstrip(b"-").isdigit():
                continue  # a partial line (killed mid-write) or a blank one
            if int(head) <= last_frame:
                keep.append(ln)
        out = b"".join(keep)
        if out != data:
            tmp = path.with_name(path.name + ".tmp")
            tmp.write_bytes(out)
            os.replace(tmp, path)

    # ----------------------------------------------------------------- particle state
    def read_state(self) -> SavedState:
        st = np.load(self.paths["state"])
        meta = {"coeffs": st["coeffs"].tolist(), "reference_height": float(st["reference_height"]),
                "sex": str(st["sex"])}
        errors = st["errors"] if st["errors"].size else None
        extra = {k[len(EXTRA):]: st[k] for k in st.files if k.startswith(EXTRA)}
        return SavedState(ParticleSet(st["poses"], st["weights"], errors), int(st["frame"]), meta, extra)

    def write_state(self, state: ParticleSet, frame: int, meta: dict, extra: dict | None = None) -> None:
        """Replace state.npz atomically (an interrupted write leaves the previous one).

        ``extra``: named arrays kept with the state of this frame (read back as ``SavedState.extra``).
        """
        path = self.paths["state"]
        tmp = path.with_suffix(".tmp.npz")
        more = {EXTRA + k: np.asarray(v) for k, v in (extra or {}).items()}
        np.savez(tmp, poses=state.poses, weights=state.weights,
                 errors=state.errors if state.errors is not None else np.zeros(0),
                 frame=frame, coeffs=np.asarray(meta["coeffs"]),
                 reference_height=meta["reference_height"], sex=meta["sex"], **more)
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
        """Write motion.bvh, joints.trc and joints.c3d from the rows in OUT; returns those rows."""
        table, joints = self.read_rows()
        if len(table.frames):
            # BVH in the world frame only when the world is z-up (the model frame otherwise)
            write_bvh(self.paths["bvh"], motion_to_bvh(skeleton, size, table.poses, fps))
            # TRC for OpenSim / Pose2Sim users: Y-up, (X, Y, Z)_trc = (y, z, x) of the z-up model frame
            model_joints = JointTable(joints.frames, joints.positions @ A.T)
            write_trc(self.paths["trc"], joints_to_trc(model_joints, fps))
            # C3D for biomechanics tools (Visual3D, Vicon, Qualisys): the world frame, mm
            write_c3d(self.paths["c3d"], joints_to_c3d(joints, fps))
        return table, joints


@dataclass(frozen=True)
class TrackedRun:
    """What a ``pfmocap track`` output holds, read back from OUT alone.

    Attributes
    ----------
    config : the TrackConfig in run.toml; size : the body size in state.npz
    poses : pose.csv (model frame); joints : joints.csv (world frame)
    rows : (F, 2) int64, the (pose.csv row, joints.csv row) of every frame in both files (an
        interrupted run may hold a row in one file and not yet in the other)
    """

    config: TrackConfig
    size: BodySize
    poses: PoseTable
    joints: JointTable
    rows: np.ndarray


def read_tracked_run(out_dir, need_joints: bool = True, body_only: bool = False) -> TrackedRun:
    """Read a ``pfmocap track`` output (run.toml, state.npz, pose.csv and joints.csv).

    ``body_only``: a reader that needs only the body model from run.toml (``dof``) reads a
    run.toml this version does not fully know (another pfmocap version's keys) with a logged
    warning: ``config`` is then the defaults with run.toml's ``dof``.

    Raises
    ------
    OutputError
        When a file is missing ("not a pfmocap track output") or no frame is in both files.
    ConfigError
        When run.toml's configuration is invalid (without ``body_only``, or its ``dof`` is).
    """
    out = Path(out_dir)
    names = ("run.toml", "state.npz", "pose.csv") + (("joints.csv",) if need_joints else ())
    if not all((out / n).is_file() for n in names):
        raise OutputError(f"{out}: not a pfmocap track output ({', '.join(names[:-1])} and {names[-1]} needed)")
    run = out / "run.toml"
    table = load_toml(run).get("config", {})
    try:
        cfg = from_dict(TrackConfig, table, where=str(run))
    except ConfigError as exc:
        if not body_only:
            raise
        cfg = from_dict(TrackConfig, {"dof": table["dof"]} if "dof" in table else {}, where=str(run))
        log.warning("%s; only its body model (dof = %r) is read", exc, cfg.dof)
    folder = OutputFolder(out, cfg, {})
    size = folder.read_state().size()
    table, joints = folder.read_rows()
    jrow = {int(f): i for i, f in enumerate(joints.frames)}
    rows = np.array([(i, jrow[int(f)]) for i, f in enumerate(table.frames) if int(f) in jrow], np.int64)
    if not len(rows):
        raise OutputError(f"{out}: no tracked frame in both pose.csv and joints.csv")
    return TrackedRun(cfg, size, table, joints, rows.reshape(-1, 2))


def read_neck_top(out_dir) -> tuple[np.ndarray, np.ndarray]:
    """The tracked model's neck top (:func:`pfmocap.body.kinematics.neck_top`) in every frame
    of a ``pfmocap track`` output, from OUT alone (run.toml: the body model; state.npz: the
    body size; pose.csv: the poses; joints.csv: the world frame).

    pose.csv is in the model frame; the world -> model rotation is the one (of the six up axes
    a session may have) under which the model's joints ARE joints.csv's (checked, not fitted).

    Returns
    -------
    frames : (F,) int64
    points : (F, 3) float64, world frame (metres)

    Raises
    ------
    OutputError
        When OUT lacks run.toml / state.npz / pose.csv / joints.csv, or no up axis reproduces
        joints.csv.
    """
    from pfmocap.body.kinematics import forward_kinematics, joint_positions, neck_top
    from pfmocap.body.skeleton import make_skeleton
    from pfmocap.tracking.frames import _UP, world_to_model

    out = Path(out_dir)
    tracked = read_tracked_run(out, body_only=True)
    cfg, size, table, joints = tracked.config, tracked.size, tracked.poses, tracked.joints
    ip, ij = tracked.rows[:, 0], tracked.rows[:, 1]
    skeleton = make_skeleton(cfg.dof)
    T = forward_kinematics(skeleton, size, np.asarray(table.poses, float)[ip])
    model_joints = joint_positions(skeleton, size, T)  # (F, 15, 3) model frame
    world_joints = np.asarray(joints.positions)[ij]
    ok = np.all(np.isfinite(world_joints), axis=-1)
    for up in _UP:
        A = world_to_model(up)
        if np.allclose(model_joints[ok], world_joints[ok] @ A.T, atol=2e-3):  # joints.csv's rounding
            return table.frames[ip].astype(np.int64), neck_top(skeleton, T) @ A
    raise OutputError(f"{out}: pose.csv does not reproduce joints.csv under any up axis (an output of "
                      "another body model or pfmocap version?)")
