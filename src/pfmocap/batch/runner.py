"""``run_batch``: many sessions, one Ray task each, on a local Ray or an existing cluster.

Every session is one task running :func:`pfmocap.batch.task.track_session` (the tracker's own
API, so ``OUT_ROOT/<name>/`` is what ``pfmocap track`` writes). A task asks for as many CPUs
as it runs threads (``PFMOCAP_THREADS``, default 1), so Ray never runs more threads than cores
it was given. A task whose worker dies is retried by Ray (``max_retries``) and the tracker
resumes the output folder from its last written frame; an error inside a session is that
session's report, never the batch's end. Sessions an earlier batch finished with the same
configuration are skipped.

Without an address a private Ray instance is started on this machine (no dashboard, no usage
statistics, a small object store, ``workers x threads`` CPUs) and stopped at the end; a Ray
already initialized in this process is used as it is. With an address (``ray://...`` or
``host:port``) the tasks go to that cluster: session folders and OUT_ROOT must then be on a
file system its nodes share.
"""

from __future__ import annotations

import logging
import os
import time
import uuid
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from pfmocap.batch.sessions import BatchItem, frame_count
from pfmocap.batch.summary import write_summary
from pfmocap.batch.task import (
    SessionReport,
    finished_report,
    one_line,
    read_status,
    track_session,
    write_status,
)
from pfmocap.errors import ConfigError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BatchOptions:
    """How a batch runs (not what it computes: that is the TrackConfig).

    workers : sessions tracked at the same time (None: local, every core / threads;
        cluster, its CPUs / threads).
    threads : threads per task = CPUs each task requests (None: ``$PFMOCAP_THREADS`` or 1).
    address : an existing Ray cluster (None: a private local instance).
    max_retries : Ray retries of a task whose worker died (killed, out of memory).
    object_store_mb : object store of the local instance (the batch moves only small reports).
    poll_s : seconds between progress updates.
    """

    workers: int | None = None
    threads: int | None = None
    address: str | None = None
    max_retries: int = 3
    object_store_mb: int = 80
    poll_s: float = 0.5

    def __post_init__(self):
        if self.workers is not None and self.workers < 1:
            raise ConfigError(f"batch: workers must be >= 1, got {self.workers}")
        if self.threads is not None and self.threads < 1:
            raise ConfigError(f"batch: threads must be >= 1, got {self.threads}")
        if self.max_retries < 0:
            raise ConfigError(f"batch: max_retries must be >= 0, got {self.max_retries}")

    def resolved_threads(self) -> int:
        if self.threads is not None:
            return self.threads
        env = os.environ.get("PFMOCAP_THREADS", "").strip()
        try:
            return max(1, int(env)) if env else 1
        except ValueError:
            raise ConfigError(f"PFMOCAP_THREADS must be an integer, got {env!r}") from None


@dataclass
class BatchProgress:
    """What the driver knows at one poll (handed to ``on_progress``).

    frames_total / frames_done : over every session of the batch (skipped ones count as done).
    running : name -> frames in that session's output folder now.
    finished : reports that arrived since the previous call.
    pids : name -> worker pid of each running session (from its batch record).
    """

    sessions_total: int
    frames_total: int
    sessions_done: int = 0
    failed: int = 0
    frames_done: int = 0
    running: dict = field(default_factory=dict)
    finished: list = field(default_factory=list)
    pids: dict = field(default_factory=dict)


@dataclass(frozen=True)
class BatchResult:
    reports: tuple[SessionReport, ...]
    seconds: float
    workers: int
    threads: int

    @property
    def failed(self) -> tuple[SessionReport, ...]:
        return tuple(r for r in self.reports if not r.ok)


def frames_written(out: Path) -> int:
    """Frames in an output folder so far (rows of diagnostics.csv; 0 when there is none)."""
    try:
        with open(Path(out) / "diagnostics.csv", "rb") as fh:
            n = fh.read().count(b"\n")
    except OSError:
        return 0
    return max(0, n - 1)


def _worker_env(threads: int) -> dict:
    return {"PFMOCAP_THREADS": str(threads), "NUMBA_NUM_THREADS": str(threads),
            "OMP_NUM_THREADS": str(threads), "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@contextmanager
def ray_instance(options: BatchOptions, threads: int, workers: int | None):
    """Connect to ``options.address``, or start a private local Ray; yields the worker count."""
    import ray

    if ray.is_initialized():
        cpus = int(ray.cluster_resources().get("CPU", 1))
        yield workers or max(1, cpus // threads)
        return
    env = {"env_vars": _worker_env(threads)}
    if options.address:
        ray.init(address=options.address, runtime_env=env, log_to_driver=False)
        cpus = int(ray.cluster_resources().get("CPU", 1))
        n = workers or max(1, cpus // threads)
    else:
        n = workers or max(1, (os.cpu_count() or 1) // threads)
        if n * threads > (os.cpu_count() or 1):
            log.warning("batch: %d workers x %d threads exceed the %d cores of this machine", n, threads,
                        os.cpu_count() or 1)
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # nothing leaves this machine
        ray.init(num_cpus=n * threads, include_dashboard=False, log_to_driver=False,
                 object_store_memory=options.object_store_mb * 2**20, runtime_env=env,
                 logging_level=logging.WARNING)
    try:
        yield n
    finally:
        ray.shutdown()


def _failed_report(out_root: Path, item: BatchItem, exc: BaseException) -> SessionReport:
    rec = read_status(out_root, item.name) or {}
    text = one_line(exc)
    if "WorkerCrashed" in type(exc).__name__ or "worker" in text.lower() and "died" in text.lower():
        text = f"the worker died {rec.get('attempts', '?')} time(s) (retries exhausted): {text}"
    return SessionReport(item.name, str(item.session), str(out_root / item.name), "failed",
                         frames=frames_written(out_root / item.name), attempts=rec.get("attempts", 1),
                         error=text[:500])


def run_batch(items: list[BatchItem], out_root, config, frames=None, options: BatchOptions | None = None,
              on_progress: Callable[[BatchProgress], None] | None = None, accept=(),
              cache_root=None) -> BatchResult:
    """Track every item into ``out_root/<name>/`` (one Ray task each); write the summary.

    Parameters
    ----------
    items : from :func:`pfmocap.batch.find_sessions`
    out_root : the batch output root (``summary.csv``, ``summary.md``, one folder per session)
    config : pfmocap.tracking.TrackConfig used for every session
    frames : (start, stop) or None, as ``pfmocap track --frames``
    options : BatchOptions
    on_progress : called with a :class:`BatchProgress` at every poll and at the end
    accept : plausibility gates every session may fail, as ``pfmocap track --accept``
    cache_root : each session's caches in ``cache_root/<name>/`` (read-only sessions; None: in
        the session folders)

    Returns
    -------
    BatchResult with one report per item, in the order of ``items``.
    """
    options = options or BatchOptions()
    threads = options.resolved_threads()
    out_root = Path(out_root).resolve()  # workers (other processes, other nodes) see absolute paths
    cache_root = None if cache_root is None else Path(cache_root).resolve()
    out_root.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    totals = {it.name: frame_count(it.session, frames) for it in items}
    reports: dict[str, SessionReport] = {}
    todo = []
    for it in items:
        rep = finished_report(out_root, it, config, frames)
        if rep is not None:
            reports[it.name] = rep
        else:
            todo.append(it)
    prog = BatchProgress(len(items), sum(totals.values()), sessions_done=len(reports),
                         finished=list(reports.values()))
    prog.frames_done = sum(totals[n] for n in reports)
    workers = options.workers or 1
    if todo:
        import ray

        run_id = uuid.uuid4().hex
        with ray_instance(options, threads, options.workers) as workers:
            # the task's own env (merged over the job's): its thread count even on a Ray started elsewhere
            remote = ray.remote(track_session).options(num_cpus=threads, max_retries=options.max_retries,
                                                       retry_exceptions=False,
                                                       runtime_env={"env_vars": _worker_env(threads)})
            queue = list(todo)
            pending: dict = {}
            while queue or pending:
                while queue and len(pending) < workers:
                    it = queue.pop(0)
                    pending[remote.remote(it, out_root, config, frames, threads, run_id, tuple(accept),
                                         cache_root)] = it
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=options.poll_s)
                for ref in ready:
                    it = pending.pop(ref)
                    try:
                        rep = ray.get(ref)
                    except ray.exceptions.RayError as exc:  # the worker died past its retries, ...
                        rep = _failed_report(out_root, it, exc)
                        rec = read_status(out_root, it.name) or {}
                        write_status(out_root, it.name, {**rec, "status": "failed", "report": rep.to_json()})
                    reports[it.name] = rep
                    prog.finished.append(rep)
                    prog.sessions_done += 1
                    prog.failed += not rep.ok
                    prog.frames_done += totals[it.name] if rep.ok else 0
                prog.running = {it.name: frames_written(out_root / it.name) for it in pending.values()}
                prog.pids = {it.name: (read_status(out_root, it.name) or {}).get("pid")
                             for it in pending.values()}
                if on_progress is not None:
                    on_progress(prog)
                    prog.finished = []
    prog.running, prog.pids = {}, {}
    if on_progress is not None:
        on_progress(prog)
    ordered = tuple(reports[it.name] for it in items)
    write_summary(out_root, ordered)
    return BatchResult(ordered, time.perf_counter() - t0, workers, threads)
