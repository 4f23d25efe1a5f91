"""One session of a batch: what a Ray task (or a plain call) runs.

:func:`track_session` checks and tracks one session into ``OUT_ROOT/<name>/`` through the
same API and with the same configuration as ``pfmocap track`` (the same preflight with the same
``--accept`` overrides, then :func:`pfmocap.tracking.track`), so the folder holds the same files
with the same numbers, and a session ``pfmocap track`` refuses fails with the same message. It never raises for a bad session: the error
becomes the report's one-line ``error`` (its traceback goes to the session's ``track.log``).
A record of each attempt lives in ``OUT_ROOT/.batch/<name>.json`` (status, attempts, worker
pid and host, the numba threads in force, the final report): a retried task counts its attempts there, and a rerun of the
batch skips a session whose record says it finished with the same configuration.
"""

from __future__ import annotations

import json
import logging
import math
import os
import socket
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from pfmocap.batch.sessions import BatchItem

log = logging.getLogger(__name__)

STATUS_DIR = ".batch"
LOG_NAME = "track.log"  # the same per-session log file as `pfmocap track`


@dataclass(frozen=True)
class SessionReport:
    """The outcome of one session (one row of ``summary.csv``).

    status : "done" (tracked now), "skipped" (finished by an earlier batch) or "failed".
    frames : frames in the output folder; tracked : frames tracked by this attempt.
    seconds_per_frame : median over the frames tracked (of the run that tracked them).
    cpu_seconds : CPU time of the worker process over this attempt (every thread); well below
        ``seconds`` x threads means the task waited for cores (oversubscribed or shared).
    resumed_from : first frame of this run when it resumed an interrupted one (else None).
    attempts : tries this batch run took (> 1: a worker died and Ray retried the task).
    humaneva_mm, offset_corrected_mm, lost_frames : against ground truth when the session has
        it (lost: frames with error > 100 mm), else None.
    error : the one-line error of a failed session.
    """

    name: str
    session: str
    out: str
    status: str
    frames: int = 0
    tracked: int = 0
    seconds: float = 0.0
    cpu_seconds: float = 0.0
    seconds_per_frame: float = math.nan
    resumed_from: int | None = None
    attempts: int = 1
    humaneva_mm: float | None = None
    offset_corrected_mm: float | None = None
    lost_frames: int | None = None
    error: str = ""
    host: str = field(default="", compare=False)

    @property
    def ok(self) -> bool:
        return self.status != "failed"

    def to_json(self) -> dict:
        d = asdict(self)
        if isinstance(d["seconds_per_frame"], float) and math.isnan(d["seconds_per_frame"]):
            d["seconds_per_frame"] = None
        return d

    @classmethod
    def from_json(cls, d: dict) -> SessionReport:
        d = dict(d)
        if d.get("seconds_per_frame") is None:
            d["seconds_per_frame"] = math.nan
        names = set(cls.__dataclass_fields__)
        return cls(**{k: v for k, v in d.items() if k in names})


def status_path(out_root: Path, name: str) -> Path:
    return Path(out_root) / STATUS_DIR / f"{name}.json"


def read_status(out_root: Path, name: str) -> dict | None:
    """The batch record of session ``name`` (None when absent or unreadable)."""
    p = status_path(out_root, name)
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError):
        return None


def write_status(out_root: Path, name: str, record: dict) -> None:
    p = status_path(out_root, name)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps(record, indent=1, sort_keys=True))
    os.replace(tmp, p)


def config_record(config, frames) -> dict:
    """JSON-comparable view of what a run is (the resolved config and the frame range)."""
    from pfmocap._config import to_dict

    return json.loads(json.dumps({"config": to_dict(config), "frames": list(frames) if frames else None}))


def finished_report(out_root: Path, item: BatchItem, config, frames) -> SessionReport | None:
    """The stored report of ``item`` when an earlier batch finished it with this configuration."""
    rec = read_status(out_root, item.name)
    if not rec or rec.get("status") != "done" or rec.get("run") != config_record(config, frames):
        return None
    if rec.get("session") != str(item.session):
        return None
    out = Path(out_root) / item.name
    if not (out / "joints.csv").is_file() or not (out / "motion.bvh").is_file():
        return None
    if not _same_inputs(out, item, config):
        log.info("batch: %s: the session's inputs changed since it was tracked: not skipped", item.name)
        return None
    rep = SessionReport.from_json(rec["report"])
    return SessionReport(**{**rep.__dict__, "status": "skipped", "tracked": 0, "attempts": 0})


def _same_inputs(out: Path, item: BatchItem, config) -> bool:
    """Whether ``OUT/run.toml``'s identity (the digests of the session's inputs over its frames,
    :mod:`pfmocap.tracking.identity`) matches the session as it is now: a session re-imported or
    re-synthesized in place after a batch finished it is tracked again, not skipped."""
    from pfmocap._config import load_toml
    from pfmocap.errors import PfmocapError
    from pfmocap.io.session import load_session
    from pfmocap.tracking.identity import run_identity

    try:
        recorded = load_toml(out / "run.toml").get("pfmocap", {})
        frames = tuple(int(v) for v in recorded["frames"])
        with load_session(item.session) as session:
            return recorded.get("identity") == run_identity(session, frames, config.masks)
    except (OSError, ValueError, KeyError, TypeError, PfmocapError):  # unreadable: not finished (tracking says why)
        return False


def one_line(exc: BaseException) -> str:
    """A one-line error text: the message of a pfmocap error, else ``Type: message``."""
    from pfmocap.errors import PfmocapError

    text = str(exc) if isinstance(exc, PfmocapError) else f"{type(exc).__name__}: {exc}"
    return " ".join(text.split()) or type(exc).__name__


def _evaluate(session, result) -> dict:
    gt = session.groundtruth
    if gt is None or len(result.frames) == 0:
        return {}
    from pfmocap.evaluate import LOST_MM, humaneva_error

    ev = humaneva_error(result.joints, gt.positions, pred_frames=result.frames, gt_frames=gt.frames)
    lost = int((ev.per_frame > LOST_MM).sum())
    return {"humaneva_mm": round(float(ev.mean), 2), "offset_corrected_mm": round(float(ev.offset_corrected), 2),
            "lost_frames": lost}


def track_session(item: BatchItem, out_root, config, frames=None, threads: int = 1,
                  run_id: str = "", accept=(), cache_root=None) -> SessionReport:
    """Track ``item`` into ``out_root/<name>/`` (resuming what is there) and report.

    Parameters
    ----------
    item : the session and its output name
    out_root : the batch output root
    config : pfmocap.tracking.TrackConfig (the resolved configuration, as ``pfmocap track`` builds it)
    frames : (start, stop) or None, as ``pfmocap track --frames``
    threads : numba / OpenCV threads of this task (its CPU request)
    run_id : identifies one batch invocation (attempts of the same run are counted)
    accept : plausibility gates to override, as ``pfmocap track --accept`` (the session is
        checked by the same :func:`~pfmocap.tracking.preflight.preflight` first)
    cache_root : caches of this session in ``cache_root/<name>/`` (``pfmocap track --cache``;
        None: in the session folder)
    """
    from pfmocap._threads import configure_threads

    out_root = Path(out_root)
    out = out_root / item.name
    out.mkdir(parents=True, exist_ok=True)
    os.environ["PFMOCAP_THREADS"] = str(threads)
    n_threads = configure_threads(threads)
    try:
        import cv2

        cv2.setNumThreads(threads)
    except ImportError:  # pragma: no cover - cv2 is a dependency
        pass
    host = socket.gethostname()
    prev = read_status(out_root, item.name) or {}
    attempts = prev.get("attempts", 0) + 1 if prev.get("run_id") == run_id and run_id else 1
    run = config_record(config, frames)
    c0 = time.process_time()  # the worker's CPU so far: its start-up (imports) and earlier tasks
    write_status(out_root, item.name, {"status": "running", "run_id": run_id, "attempts": attempts,
                                       "pid": os.getpid(), "host": host, "session": str(item.session),
                                       "threads": n_threads, "worker_cpu_before": round(c0, 3), "run": run,
                                       "started": time.time()})
    handler = logging.FileHandler(out / LOG_NAME)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger("pfmocap")
    old_level = root.level
    root.addHandler(handler)
    root.setLevel(logging.INFO if old_level in (logging.NOTSET,) or old_level > logging.INFO else old_level)
    t0 = time.perf_counter()
    base = {"name": item.name, "session": str(item.session), "out": str(out), "attempts": attempts,
            "host": host}
    try:
        log.info("batch: session %s (attempt %d, pid %d on %s, %d thread(s))", item.session, attempts,
                 os.getpid(), host, n_threads)
        from pfmocap.io.session import load_session
        from pfmocap.tracking import track
        from pfmocap.tracking.preflight import preflight

        session = load_session(item.session, cache_dir=None if cache_root is None else Path(cache_root) / item.name)
        preflight(session, config, frames=frames, accept=accept)  # what `pfmocap track` refuses
        result = track(session, out, config, frames=frames, progress=False)
        from pfmocap.export.filtering import filter_track_output

        filter_track_output(out, config)  # [output] filter_hz, as `pfmocap track`
        spf = result.seconds_per_frame
        if math.isnan(spf):  # nothing left to track (an earlier run had written every frame)
            n_new = 0
        elif result.resumed_from is None:
            n_new = len(result.frames)
        else:
            n_new = int((result.frames >= result.resumed_from).sum())
        report = SessionReport(**base, status="done", frames=len(result.frames), tracked=n_new,
                               seconds=round(time.perf_counter() - t0, 3),
                               cpu_seconds=round(time.process_time() - c0, 3), seconds_per_frame=spf,
                               resumed_from=result.resumed_from,
                               **_evaluate(session, result))
        log.info("batch: %s done, %d frames (%d tracked now)", item.name, report.frames, n_new)
    except Exception as exc:  # one failing session must not stop the batch
        log.exception("batch: %s failed", item.name)
        report = SessionReport(**base, status="failed", seconds=round(time.perf_counter() - t0, 3),
                               cpu_seconds=round(time.process_time() - c0, 3),
                               error=one_line(exc))
    finally:
        root.removeHandler(handler)
        root.setLevel(old_level)
        handler.close()
    write_status(out_root, item.name, {"status": report.status, "run_id": run_id, "attempts": attempts,
                                       "pid": os.getpid(), "host": host, "session": str(item.session),
                                       "threads": n_threads, "worker_cpu_before": round(c0, 3), "run": run,
                                       "report": report.to_json()})
    return report
