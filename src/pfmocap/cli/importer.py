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
def pose2sim(project, out, copy, calibration, fps, up, force) -> None:
    """Import a Pose2Sim PROJECT (or one trial folder) into OUT_SESSION.

    A trial folder holds videos/ (one video or image folder per camera); the calibration
    (calibration/Calib*.toml, Calib*.toml or *.qca.txt) is searched from the trial upwards.
    A project with several trials gives one session per trial: OUT_SESSION/<trial>/.
    Calibration sizes that differ from the video sizes by codec padding (e.g. 1088 vs 1080)
    take the video size with unchanged intrinsics (see pfmocap.io.create).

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


def _report(written, copy: bool) -> None:
    from pfmocap.io.session import load_session

    for root in written:
        with load_session(root) as s:
            click.echo(f"{root}: {len(s.camera_names)} cameras ({', '.join(s.camera_names)}), {s.count} frames "
                       f"at {s.fps:g} fps from {s.source}/ ({'copied' if copy else 'linked'})")


__all__ = ["import_"]
