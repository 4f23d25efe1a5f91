"""``pfmocap session``: validate a session folder and summarize what it holds."""

from __future__ import annotations

from pathlib import Path

import click

from pfmocap._gates import GATES
from pfmocap.cli.segment import parse_range
from pfmocap.errors import SessionError


@click.group()
def session() -> None:
    """Validate, summarize or create a session folder (layout: docs/session-format.md)."""


def _load(path: str, cache_dir=None):
    from pfmocap.io.session import load_session

    try:
        return load_session(path, cache_dir=cache_dir)
    except SessionError as exc:
        raise click.ClickException(str(exc)) from None  # the same line as track


def _summary(s) -> list[str]:
    lines = [
        f"session  {s.root}",
        f"fps      {s.fps:g}",
        f"up       {s.up}",
        f"frames   {s.count} ({s.first}..{s.first + s.count - 1}) from {s.source}/",
        f"cameras  {len(s.camera_names)}",
    ]
    for n in s.camera_names:
        w, h = s.image_size(n)
        nb = len(s.background_paths.get(n, ()))
        no = len(s.occluders_for(n))
        lines.append(f"  {n:<12} {w}x{h}  backgrounds: {nb}  occluder regions: {no}"
                     + (f" ({', '.join(r.label for r in s.occluders_for(n))})" if no else ""))
    gt = "no" if s.groundtruth is None else f"{len(s.groundtruth)} frames"
    init = "no" if s.init_joints is None else f"{len(s.init_joints)} row(s)"
    masks = ", ".join(s.gt_mask_cameras) if s.gt_mask_cameras else "no"
    subj = ", ".join(f"{k}={v}" for k, v in s.subject.items()) if s.subject else "no"
    lines += [
        f"backgrounds       {'yes' if s.has_backgrounds else 'partial' if s.background_paths and any(s.background_paths.values()) else 'no'}",
        f"occluders.toml    {len(s.occluders)} region(s)" if s.occluders else "occluders.toml    no",
        f"init_joints.csv   {init}",
        f"subject.toml      {subj}",
        f"groundtruth       joints: {gt}; masks: {masks}",
    ]
    return lines


@session.command()
@click.argument("path", metavar="SESSION", type=click.Path())
@click.option("--deep", is_flag=True, help="Also decode every frame of every camera (slow on long videos).")
@click.option("--config", "config_file", type=click.Path(exists=True, dir_okay=False), default=None,
              help="The tracking config (TOML) to check against, as for `pfmocap track --config`.")
@click.option("--frames", default=None, callback=lambda _c, _p, v: parse_range(v),
              help="Frame range A:B to check, as for `pfmocap track --frames`.")
@click.option("--accept", "accept", multiple=True, type=click.Choice(GATES),
              help="Override one plausibility gate (repeatable), as for `pfmocap track --accept`.")
@click.option("--cache", "cache_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Folder of the session's caches (default SESSION/cache), as for `pfmocap track "
                   "--cache`: for a read-only session.")
def check(path: str, deep: bool, config_file, frames, accept, cache_dir) -> None:
    """Validate SESSION and print a summary; exit status 1 with the problems if it is invalid.

    Runs the same checks as `pfmocap track` before it writes anything (folder contract,
    init_joints.csv, image size, colour, first-frame foreground, initial body fit): a
    session that passes here starts tracking with the same config and --accept options.
    """
    from pfmocap.cli.track import build_config
    from pfmocap.tracking.preflight import preflight

    s = _load(path, cache_dir)
    with s:
        if deep:
            bad = []
            for f in s.frame_indices:
                for n in s.camera_names:
                    try:
                        s.read_frame(n, int(f))
                    except SessionError as exc:
                        bad.append(str(exc))
            if bad:
                more = f"\n  ... ({len(bad)} in all)" if len(bad) > 10 else ""
                raise click.ClickException(
                    "invalid session: unreadable frames:\n" + "\n".join(f"  - {b}" for b in bad[:10]) + more
                )
        for line in _summary(s):
            click.echo(line)
        report = preflight(s, build_config(config_file), frames=frames, accept=accept)
        for line in report.notes + report.accepted:
            click.echo(f"track    {line}")
        click.echo("OK" + (" (every frame decoded)" if deep else ""))


@session.command()
@click.argument("path", metavar="SESSION", type=click.Path())
def info(path: str) -> None:
    """Print the summary of SESSION and each camera's intrinsics and position."""
    import numpy as np

    s = _load(path)
    for line in _summary(s):
        click.echo(line)
    click.echo("camera       fx        fy        cx        cy        centre (world, m)")
    for cam in s.rig.cameras:
        K = np.asarray(cam.K)
        c = -np.asarray(cam.R).T @ np.asarray(cam.t)
        click.echo(f"  {cam.name:<10} {K[0, 0]:<9.2f} {K[1, 1]:<9.2f} {K[0, 2]:<9.2f} {K[1, 2]:<9.2f} "
                   f"({c[0]:+.3f}, {c[1]:+.3f}, {c[2]:+.3f})")


@session.command()
@click.argument("out", metavar="OUT", type=click.Path(file_okay=False))
@click.option("--videos", "videos", required=True, type=click.Path(exists=True, file_okay=False),
              help="Folder with one video per camera (<cam>.mp4, ...) or one image folder per camera.")
@click.option("--calibration", "calibration", required=True, type=click.Path(exists=True),
              help="Calibration in any format pfmocap reads (toml, qca.txt, .cal folder, intri/extri.yml).")
@click.option("--size", nargs=2, type=int, default=None, metavar="W H",
              help="Image size for calibration formats that do not store it (default: the video size).")
@click.option("--fps", type=float, default=None, help="Frame rate (default: from the videos).")
@click.option("--up", type=click.Choice(["x", "y", "z", "-x", "-y", "-z"]), default="z", show_default=True,
              help="World up axis of the calibration.")
@click.option("--copy", "copy", is_flag=True, help="Copy the videos / images (default: symbolic links).")
@click.option("--force", is_flag=True, help="Replace a session that already exists at OUT.")
def new(out, videos, calibration, size, fps, up, copy, force) -> None:
    """Create the session OUT from a folder of videos and a calibration file.

    Videos are matched to calibration cameras by name (cam01 = cam_01), else in sorted order.

    \b
    Example:
      pfmocap session new my_session --videos rec/videos --calibration rec/Calib.qca.txt
    """
    from pfmocap.cameras.calibration import read_calibration
    from pfmocap.io.create import create_session, find_sources

    try:
        sources = find_sources(videos)
        if size is None:  # formats without a size (HumanEva .cal, some yml): the first video's
            size = sources[0].size
        rig = read_calibration(calibration, size=size)
        root = create_session(out, sources, rig, fps=fps, up=up, mode="copy" if copy else "link",
                              overwrite=force, provenance={"calibration": str(calibration)})
    except SessionError as exc:
        raise click.ClickException(str(exc)) from None
    from pfmocap.cli.importer import _report

    _report([root], copy)


__all__ = ["session"]
