"""``pfmocap segment SESSION``: foreground masks of every camera and frame, cached as PNGs."""

from __future__ import annotations

import click

from pfmocap.errors import PfmocapError


@click.command()
@click.argument("path", metavar="SESSION", type=click.Path(exists=True, file_okay=False))
@click.option("--force", is_flag=True, help="Recompute masks even when cached.")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None,
              help="TOML file overriding SegmentConfig fields.")
@click.option("--frames", default=None, help="Frame range FIRST:STOP (absolute, stop exclusive).")
@click.option("--progress/--no-progress", default=True, help="Show a progress bar per camera.")
def segment(path: str, force: bool, config_path: str | None, frames: str | None, progress: bool) -> None:
    """Compute (or reuse cached) foreground masks of SESSION; print per-camera foreground
    fractions and, when groundtruth/masks exist, the IoU per camera."""
    from pfmocap._config import load_config, write_toml
    from pfmocap.io.session import load_session
    from pfmocap.observe.segment import SegmentConfig, segment_session

    try:
        config = load_config(SegmentConfig, config_path)
        with load_session(path) as s:
            idx = None
            if frames:
                try:
                    a, b = (int(v) for v in frames.split(":"))
                except ValueError:
                    raise click.BadParameter(f"expected FIRST:STOP, got {frames!r}", param_hint="--frames") from None
                idx = [f for f in s.frame_indices if a <= f < b]
            stats = segment_session(s, config, force=force, frames=idx, progress=progress)
            s.mask_cache_dir.mkdir(parents=True, exist_ok=True)
            write_toml(s.mask_cache_dir / "segment_config.toml", config, header="resolved SegmentConfig of the cached masks")
            click.echo(f"masks in {s.mask_cache_dir}")
    except PfmocapError as exc:
        raise click.ClickException(str(exc)) from None
    click.echo(f"{'camera':<12} {'frames':>6} {'foreground':>10} {'IoU':>6}")
    for st in stats:
        iou = "-" if st.iou is None else f"{st.iou:.3f}"
        click.echo(f"{st.camera:<12} {st.frames:>6} {st.foreground_fraction:>10.4f} {iou:>6}")
    ious = [st.iou for st in stats if st.iou is not None]
    if ious:
        click.echo(f"mean IoU {sum(ious) / len(ious):.3f}")
