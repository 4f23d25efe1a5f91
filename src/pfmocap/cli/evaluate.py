"""``pfmocap eval PRED GT``: HumanEva error of tracked joints against ground truth."""

from __future__ import annotations

import json

import click

from pfmocap.errors import PfmocapError


def check_writable_file(path, option: str, suffixes: tuple[str, ...] = ()) -> None:
    """Refuse (click.BadParameter naming ``option``) a file path that cannot be written."""
    import os
    from pathlib import Path

    p = Path(path)
    if suffixes and p.suffix.lower() not in suffixes:
        raise click.BadParameter(f"{p}: unsupported file type {p.suffix or '(none)'!r}; use one of "
                                 f"{', '.join(suffixes)}", param_hint=option)
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise click.BadParameter(f"{p}: the folder {parent} does not exist", param_hint=option)
    if p.is_dir() or not os.access(parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise click.BadParameter(f"{p}: cannot write here", param_hint=option)


@click.command("eval")
@click.argument("pred", type=click.Path(exists=True))
@click.argument("gt", type=click.Path(exists=True))
@click.option("--json", "as_json", is_flag=True, help="Print one machine-readable JSON object.")
@click.option("--plot", type=click.Path(dir_okay=False), default=None,
              help="Write an error-per-frame PNG to this file.")
@click.option("--lost-mm", type=float, default=100.0, show_default=True,
              help="A frame above this error counts as lost.")
@click.option("--neck", type=click.Choice(["top", "thorax"]), default="top", show_default=True,
              help="Against a Pose2Sim .trc: compare its Neck (the upper neck) with the tracked "
                   "model's neck top (PRED an OUT folder), or with the thorax joint (the neck base) "
                   "as joints.csv holds it.")
@click.option("--filter", "filter_hz", type=float, default=None, metavar="HZ",
              help="Low-pass PRED first (zero-phase Butterworth at HZ, as `pfmocap filter`; "
                   "GT untouched).")
@click.option("--fps", type=float, default=None,
              help="Frame rate for --filter (default: PRED's joints.trc).")
@click.option("--frame-offset", type=int, default=0, show_default=True, metavar="K",
              help="Compare GT's frame f with PRED's frame f + K (a reference whose frame numbers are "
                   "off from the videos'); only frames both have are scored.")
def evaluate(pred: str, gt: str, as_json: bool, plot: str | None, lost_mm: float, neck: str,
             filter_hz: float | None, fps: float | None, frame_offset: int) -> None:
    """HumanEva error of PRED against GT.

    PRED and GT are joints.csv files, TRC files (pfmocap's joints.trc or a Pose2Sim
    keypoints .trc, e.g. its triangulation of the same trial), or folders: OUT (OUT/joints.csv)
    or SESSION (SESSION/groundtruth/joints.csv). Frames are matched by frame index (TRC:
    Frame# - 1; --frame-offset shifts GT). Against Pose2Sim's keypoints, a tracked OUT's neck top is compared with its
    Neck (see --neck).
    """
    from pfmocap.evaluate import evaluate_files, format_table

    if plot:
        check_writable_file(plot, "--plot", suffixes=(".png", ".pdf", ".svg", ".jpg"))
    try:
        res = evaluate_files(pred, gt, lost_mm=lost_mm, neck=neck, filter_hz=filter_hz, fps=fps,
                             frame_offset=frame_offset)
    except PfmocapError as exc:
        raise click.ClickException(str(exc)) from exc
    if plot:
        from pfmocap.viz.plots import plot_error_per_frame

        plot_error_per_frame(plot, {"error": (res.frames, res.per_frame),
                                    "offset-corrected": (res.frames, res.per_frame_corrected)},
                             lost_mm=lost_mm)
    shift = _recorded_shift(pred, gt) if frame_offset == 0 else None
    if as_json:
        d = res.as_dict()
        if plot:
            d["plot"] = str(plot)
        if shift:
            d["recorded_pose2d_frame_shift"] = shift
        click.echo(json.dumps(d))
    else:
        click.echo(format_table(res))
        if shift:
            click.echo(f"note               the tracked session's import.toml records that this trial's Pose2Sim "
                       f"2D keypoints are numbered {shift:+d} frame(s) off the videos ([pose2d] frame_shift); "
                       f"a Pose2Sim reference of it compares in step with --frame-offset {shift}")
        if plot:
            click.echo(f"plot written to {plot}")


def _recorded_shift(pred: str, gt: str) -> int | None:
    """A non-zero ``[pose2d] frame_shift`` of PRED's session (PRED an OUT folder, GT a .trc), else None."""
    import tomllib
    from pathlib import Path

    from pfmocap.io.pose2sim import recorded_frame_shift

    run = Path(pred) / "run.toml"
    if not str(gt).lower().endswith(".trc") or not run.is_file():
        return None
    try:
        session = tomllib.loads(run.read_text(encoding="utf-8")).get("pfmocap", {}).get("session")
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return None
    shift = recorded_frame_shift(session) if isinstance(session, str) else None
    return shift or None


__all__ = ["evaluate"]
