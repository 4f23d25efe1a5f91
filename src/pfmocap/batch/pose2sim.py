"""Pose2Sim projects as batch input: each trial imported into a session folder first.

A Pose2Sim project (a trial folder with ``videos/``, or a folder of trials, Pose2Sim's batch
layout) is converted by the importer of ``pfmocap import pose2sim``
(:func:`pfmocap.io.pose2sim.import_pose2sim`, videos linked, not copied) into
``OUT_ROOT/_sessions/<project>/<trial>/`` and each session is then tracked like any other.
Sessions imported by an earlier batch are reused as they are (so files added to them, e.g. an
``init_joints.csv``, stay); delete ``OUT_ROOT/_sessions/<project>`` to import again.
"""

from __future__ import annotations

import logging
from pathlib import Path

from pfmocap.errors import SessionError

log = logging.getLogger(__name__)


def pose2sim_trials(path: Path) -> list | None:
    """The trials of ``path`` when it is a Pose2Sim project or trial, else None."""
    from pfmocap.io.pose2sim import find_trials

    try:
        return find_trials(path)
    except SessionError:
        return None


def import_project(project: Path, dest_root: Path, trials=None) -> list[Path]:
    """Sessions of every trial of ``project`` under ``dest_root/<project name>/`` (imported if needed)."""
    from pfmocap.io.pose2sim import import_pose2sim

    project = Path(project)
    trials = pose2sim_trials(project) if trials is None else trials
    if not trials:
        raise SessionError("not a Pose2Sim project (no trial folder with videos/)", project)
    dest = Path(dest_root) / project.resolve().name
    single = len(trials) == 1 and trials[0].root.resolve() == project.resolve()
    want = [dest] if single else [dest / t.name for t in trials]
    have = [(p / "session.toml").is_file() for p in want]
    if all(have):
        log.info("batch: reusing the sessions imported from %s in %s", project, dest)
        return want
    log.info("batch: importing the Pose2Sim project %s (%d trials) into %s", project, len(trials), dest)
    return [Path(p) for p in import_pose2sim(project, dest, overwrite=any(have))]
