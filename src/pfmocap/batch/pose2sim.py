"""Pose2Sim batch projects as batch input: each trial imported into a session folder first.

A Pose2Sim project folder holds a ``Config.toml`` and one subfolder per trial (each with its
own ``videos/``); the calibration sits in the project. The conversion of one trial into a
pfmocap session folder is ``pfmocap import pose2sim`` (:mod:`pfmocap.io.pose2sim`); the batch
only calls it per trial, into ``OUT_ROOT/_sessions/<trial>/``.
"""

from __future__ import annotations

from pathlib import Path

from pfmocap.errors import SessionError


def is_pose2sim_project(path: Path) -> bool:
    """True when ``path`` looks like a Pose2Sim project (a Config.toml, no session.toml)."""
    p = Path(path)
    return (p / "Config.toml").is_file() and not (p / "session.toml").is_file()


def import_project(project: Path, dest_root: Path) -> list[Path]:
    """Import every trial of ``project`` into ``dest_root/<trial>/``; returns the session folders."""
    try:
        from pfmocap.io import pose2sim as importer  # pfmocap import pose2sim (issue 10)
    except ImportError:
        raise SessionError("a Pose2Sim project, but this pfmocap has no Pose2Sim import yet "
                           "(pfmocap import pose2sim); convert the trials to session folders first",
                           project) from None
    return importer.import_batch(project, dest_root)
