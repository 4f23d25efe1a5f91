"""``pfmocap filter OUT``: zero-phase low-pass of a tracked output's joints (raw files kept)."""

from __future__ import annotations

import click

from pfmocap.errors import PfmocapError
from pfmocap.export.filtering import DEFAULT_CUTOFF_HZ, FILTER_ORDER


@click.command("filter")
@click.argument("out_dir", metavar="OUT", type=click.Path(exists=True, file_okay=False))
@click.option("--cutoff", "cutoff_hz", type=float, default=DEFAULT_CUTOFF_HZ, show_default=True,
              help="Cut-off frequency (Hz).")
@click.option("--order", type=int, default=FILTER_ORDER, show_default=True,
              help="Butterworth design order (applied forward and backward).")
def filter_(out_dir: str, cutoff_hz: float, order: int) -> None:
    """Low-pass the joints of the tracked output OUT (zero-phase Butterworth, as Pose2Sim).

    Writes OUT/joints_filtered.csv, .trc and .c3d next to the raw joints.csv, .trc and .c3d,
    which stay as tracked. `pfmocap eval OUT GT --filter HZ` scores the same
    filter without writing. A cut-off at or above half the frame rate leaves the joints as
    they are; so does a run too short for the filter's padding.
    """
    from pfmocap.export.filtering import output_fps, write_filtered

    if not cutoff_hz > 0:
        raise click.BadParameter(f"must be > 0, got {cutoff_hz:g}", param_hint="--cutoff")
    if order < 1:
        raise click.BadParameter(f"must be >= 1, got {order}", param_hint="--order")
    try:
        fps = output_fps(out_dir)
        paths = write_filtered(out_dir, cutoff_hz, order)
    except PfmocapError as exc:
        raise click.ClickException(str(exc)) from None
    if cutoff_hz >= 0.5 * fps:
        click.echo(f"note: {cutoff_hz:g} Hz is at or above half the frame rate ({fps:g} fps): nothing filtered")
    click.echo(f"low-passed at {cutoff_hz:g} Hz ({fps:g} fps): {', '.join(str(p) for p in paths)}")


__all__ = ["filter_"]
