"""``pfmocap import``: turn other tools' recordings into session folders."""

from __future__ import annotations

import click

from pfmocap.errors import SessionError

_UP = click.Choice(["x", "y", "z", "-x", "-y", "-z"])


@click.group(name="import")
def import_() -> None:
    """Import recordings of other tools as pfmocap sessions (docs/session-format.md)."""


@import_.command()
@click.argument("project", type=click.Path(exists=True, file_okay=False))
@click.argument("out", metavar="OUT_SESSION", type=click.Path(file_okay=False))
@click.option("--copy", "copy", is_flag=True,
              help="Copy the videos / images into the session (default: symbolic links to them).")
@click.option("--calibration", type=click.Path(exists=True, dir_okay=False), default=None,
              help="Use this calibration file (default: searched from the trial folder upwards).")
@click.option("--fps", type=float, default=None, help="Frame rate (default: from the videos / Config.toml).")
@click.option("--up", type=_UP, default="z", show_default=True, help="World up axis of the calibration.")
@click.option("--force", is_flag=True, help="Replace sessions that already exist at OUT_SESSION.")
@click.option("--check-pose2d/--no-check-pose2d", "check_pose2d", default=True, show_default=True,
              help="When a trial has Pose2Sim's 2D keypoints (pose2d/), check their frame numbers against "
                   "the videos (the person masks of a few frames, ~0.3 s per camera and frame) and record "
                   "the shift found in import.toml ([pose2d] frame_shift).")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
def pose2sim(project, out, copy, calibration, fps, up, force, check_pose2d, no_progress) -> None:
    """Import a Pose2Sim PROJECT (or one trial folder) into OUT_SESSION.

    A trial folder holds videos/ (one video or image folder per camera); the calibration
    (calibration/Calib*.toml, Calib*.toml or *.qca.txt) is searched from the trial upwards.
    A project with several trials gives one session per trial: OUT_SESSION/<trial>/.
    Calibration sizes that differ from the video sizes by codec padding (e.g. 1088 vs 1080)
    take the video size with unchanged intrinsics (see pfmocap.io.create).
    A trial's pose2d/ keypoints (Pose2Sim's input of its own triangulation) are checked against
    the videos: json N vs the person masks of video frame N-2..N+2; a shift found means Pose2Sim's
    outputs of that trial are numbered that many frames off the videos (compare with
    `pfmocap eval ... --frame-offset K`).

    \b
    Example:
      pfmocap import pose2sim ../shared/data/pose2sim_demo sessions/
      -> sessions/balancing, sessions/static
    """
    from pfmocap.io.pose2sim import import_pose2sim

    try:
        written = import_pose2sim(project, out, mode="copy" if copy else "link", fps=fps, up=up,
                                  calibration=calibration, overwrite=force)
    except SessionError as exc:
        raise click.ClickException(str(exc)) from None
    _report(written, copy)
    if check_pose2d:
        for root in written:
            _check_pose2d(root, not no_progress)


def _check_pose2d(root, progress: bool) -> None:
    """The pose2d/ frame-shift check of one imported session (pfmocap.observe.keypoint_sync)."""
    import logging
    import tomllib
    from pathlib import Path

    from pfmocap.io.create import record_import
    from pfmocap.io.session import load_session
    from pfmocap.observe.keypoint_sync import check_pose2d

    trial = tomllib.loads((Path(root) / "import.toml").read_text(encoding="utf-8")).get("trial")
    pose2d = Path(trial) / "pose2d" if trial else None
    if pose2d is None or not pose2d.is_dir():
        return
    try:
        with load_session(root) as s:
            res = check_pose2d(s, pose2d, progress=progress)
    except SessionError as exc:
        raise click.ClickException(str(exc)) from None
    if res is None:
        return
    record_import(root, "pose2d", dict(folder=str(pose2d.resolve()), **res.to_dict()))
    level = logging.INFO if res.shift == 0 else logging.WARNING
    logging.getLogger("pfmocap.cli.importer").log(level, "%s: Pose2Sim's 2D keypoints %s: %s", root, pose2d,
                                                  res.describe())


def _report(written, copy: bool) -> None:
    from pfmocap.io.session import load_session

    for root in written:
        with load_session(root) as s:
            click.echo(f"{root}: {len(s.camera_names)} cameras ({', '.join(s.camera_names)}), {s.count} frames "
                       f"at {s.fps:g} fps from {s.source}/ ({'copied' if copy else 'linked'})")


__all__ = ["import_"]
