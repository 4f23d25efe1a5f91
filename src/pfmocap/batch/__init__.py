"""Many sessions at once: one Ray task per session on a local Ray or a cluster, summary, resume."""

from pfmocap.batch.runner import BatchOptions, BatchProgress, BatchResult, frames_written, run_batch
from pfmocap.batch.sessions import BatchItem, find_sessions, frame_count
from pfmocap.batch.summary import write_summary
from pfmocap.batch.task import SessionReport, track_session

__all__ = ["BatchItem", "BatchOptions", "BatchProgress", "BatchResult", "SessionReport", "find_sessions",
           "frame_count", "frames_written", "run_batch", "track_session", "write_summary"]
