"""``pfmocap viz``: pictures of a tracked output (overlay videos)."""

from __future__ import annotations

from pathlib import Path

import click


@click.group()
def viz() -> None:
    """Pictures of a tracked output folder."""


@viz.command("video")
@click.argument("out_dir", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--session", "session_dir", type=click.Path(exists=True, file_okay=False, path_type=Path),
              default=None, help="The session OUT was tracked from [default: the one named in OUT/run.toml].")
@click.option("--fps", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Frame rate of the videos [default: the session's].")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
def video(out_dir: Path, session_dir: Path | None, fps: float | None, no_progress: bool) -> None:
    """Write OUT/overlay_<cam>.mp4 per camera: the tracked model (green outline, yellow joints)
    on the camera images, the foreground masks tinted blue, every frame in OUT.

    Example:  pfmocap viz video runs/balancing
    """
    from pfmocap._config import load_toml
    from pfmocap.errors import PfmocapError, SessionError
    from pfmocap.io.session import load_session
    from pfmocap.tracking.overlays import write_overlay_videos

    try:
        if session_dir is None:
            run = out_dir / "run.toml"
            if not run.is_file():
                raise SessionError("no run.toml: not a pfmocap track output (or pass --session)", out_dir)
            named = load_toml(run).get("pfmocap", {}).get("session")
            if not named:
                raise SessionError("run.toml names no session; pass --session", run)
            session_dir = Path(named)
        with load_session(session_dir) as s:
            paths = write_overlay_videos(s, out_dir, progress=not no_progress, fps=fps)
    except PfmocapError as exc:
        raise click.ClickException(str(exc)) from None
    for p in paths:
        click.echo(str(p))
