"""Which sessions a batch tracks: session folders, folders of sessions, Pose2Sim batch projects.

A *session folder* holds a ``session.toml`` (docs/session-format.md). A folder without one is
a *folder of sessions*: every direct subfolder with a ``session.toml`` is one session (hidden
folders and ``_``-prefixed ones are skipped). Otherwise a folder with Pose2Sim trials (``videos/``
folders) is a *Pose2Sim project*: its trials are imported into session folders first
(:mod:`pfmocap.batch.pose2sim`). Each session's output goes to ``OUT_ROOT/<name>/``; names
must be unique within one batch.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from pfmocap.errors import ConfigError, SessionError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BatchItem:
    """One session of a batch.

    Attributes
    ----------
    name : the output subfolder name (``OUT_ROOT/<name>/``)
    session : path of the session folder (absolute)
    """

    name: str
    session: Path


def is_session(path: Path) -> bool:
    """True when ``path`` is a session folder (it holds ``session.toml``)."""
    return (Path(path) / "session.toml").is_file()


def _children(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir()
                  if p.is_dir() and not p.name.startswith((".", "_")) and is_session(p))


def find_sessions(paths, import_root: Path | None = None) -> list[BatchItem]:
    """Expand command-line paths into batch items, in the order given (folders sorted by name).

    Parameters
    ----------
    paths : iterable of session folders, folders of sessions or Pose2Sim projects
    import_root : where Pose2Sim trials are imported to (``OUT_ROOT/_sessions``); None: Pose2Sim
        projects are an error

    Raises
    ------
    SessionError : a path that does not exist, a folder holding no session
    ConfigError : two sessions with the same name
    """
    items: list[BatchItem] = []
    for raw in paths:
        p = Path(raw)
        if not p.is_dir():
            raise SessionError("not a folder (expected a session folder or a folder of sessions)", p)
        if is_session(p):
            found = [p]
        else:
            found = _children(p)
            if not found:
                from pfmocap.batch.pose2sim import import_project, pose2sim_trials

                trials = pose2sim_trials(p)
                if not trials:
                    raise SessionError("holds no session.toml, no subfolder with one and no Pose2Sim "
                                       "trial (a folder with videos/)", p)
                if import_root is None:
                    raise SessionError("a Pose2Sim project: import it first (pfmocap import pose2sim)", p)
                found = import_project(p, Path(import_root), trials)
        items.extend(BatchItem(s.name, s.resolve()) for s in found)
    seen: dict[str, Path] = {}
    for it in items:
        if it.name in seen:
            if seen[it.name] == it.session:
                raise ConfigError(f"session {it.session} is given twice")
            raise ConfigError(f"two sessions named {it.name!r} ({seen[it.name]} and {it.session}): "
                              "their outputs would share OUT_ROOT/" + it.name)
        seen[it.name] = it.session
    if not items:
        raise SessionError("no sessions to track")
    return items


def frame_count(session: Path, frames=None) -> int:
    """Frames a run of ``session`` will track (from session.toml only; 0 when unreadable).

    ``frames`` is the ``(start, stop)`` range of ``pfmocap track --frames`` (either may be None).
    """
    import tomllib

    try:
        with open(Path(session) / "session.toml", "rb") as fh:
            d = tomllib.load(fh)
        first, count = int(d.get("first", 0)), int(d["count"])
    except (OSError, KeyError, ValueError, TypeError, tomllib.TOMLDecodeError):
        return 0
    a, b = first, first + count
    if frames is not None:
        a = a if frames[0] is None else max(a, int(frames[0]))
        b = b if frames[1] is None else min(b, int(frames[1]))
    return max(0, b - a)
