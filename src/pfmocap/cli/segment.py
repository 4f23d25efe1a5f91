"""``pfmocap segment SESSION``: foreground masks of every camera and frame, cached as PNGs."""

from __future__ import annotations

from pathlib import Path

import click

from pfmocap.errors import PfmocapError


def parse_range(text: str | None, option: str = "--frames"):
    """``"A:B"`` (either side may be empty) -> (A or None, B or None); ``None`` -> None.

    Refuses a malformed range, a negative bound and an empty range (``B <= A``) with a
    :class:`click.BadParameter` naming ``option``.
    """
    if not text:
        return None
    if ":" not in text:
        raise click.BadParameter(f"expected A:B, got {text!r}", param_hint=option)
    a, b = text.split(":", 1)
    try:
        lo, hi = (int(a) if a.strip() else None, int(b) if b.strip() else None)
    except ValueError:
        raise click.BadParameter(f"expected integers in A:B, got {text!r}", param_hint=option) from None
    if (lo is not None and lo < 0) or (hi is not None and hi < 0):
        raise click.BadParameter(f"frame numbers are >= 0, got {text!r}", param_hint=option)
    if lo is not None and hi is not None and hi <= lo:
        raise click.BadParameter(f"empty range {text!r}: B must be greater than A (B is exclusive)",
                                 param_hint=option)
    return (lo, hi)


def select_frames(indices, rng, option: str = "--frames") -> list[int]:
    """The frames of ``indices`` inside ``rng = (A, B)``; refuses a range outside the session."""
    idx = [int(f) for f in indices]
    if rng is None:
        return idx
    a = idx[0] if rng[0] is None else rng[0]
    b = idx[-1] + 1 if rng[1] is None else rng[1]
    if not (idx[0] <= a < b <= idx[-1] + 1):
        raise click.BadParameter(f"{a}:{b} is not inside the session's frames {idx[0]}:{idx[-1] + 1}",
                                 param_hint=option)
    return [f for f in idx if a <= f < b]


@click.command()
@click.argument("path", metavar="SESSION", type=click.Path(exists=True, file_okay=False))
@click.option("--force", is_flag=True, help="Recompute masks even when cached.")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None,
              help="TOML file overriding SegmentConfig fields.")
@click.option("--frames", default=None, callback=lambda _c, _p, v: parse_range(v),
              help="Frame range FIRST:STOP (absolute, stop exclusive).")
@click.option("--cache", "cache_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Folder of the caches (default SESSION/cache): for a read-only session.")
@click.option("--progress/--no-progress", default=True,
              help="Show a progress bar per camera (only on a terminal).")
@click.option("--method", type=click.Choice(["auto", "background", "person", "both"]), default=None,
              help="Mask source (SegmentConfig.method) [default: auto: background subtraction where a "
                   "camera has plates, the person model where it has none].")
def segment(path: str, force: bool, config_path: str | None, frames, cache_dir, progress: bool,
            method: str | None) -> None:
    """Compute (or reuse cached) foreground masks of SESSION; print per-camera foreground
    fractions, the method, the seconds per computed mask and, when groundtruth/masks exist,
    the IoU per camera.

    Cached masks computed from other frames, plates or settings are recomputed (a warning
    says why): the cache folder's manifest.json records what they were computed from.
    """
    from pfmocap._config import load_config, write_toml
    from pfmocap.io.session import load_session
    from pfmocap.observe.segment import SegmentConfig, segment_session

    try:
        config = load_config(SegmentConfig, config_path)
        if method is not None:
            from dataclasses import replace

            config = replace(config, method=method)
        with load_session(path, cache_dir=cache_dir) as s:
            idx = select_frames(s.frame_indices, frames)
            stats = segment_session(s, config, force=force, frames=idx, progress=progress)
            write_toml(s.mask_cache_dir / "segment_config.toml", config,
                       header="resolved SegmentConfig of the cached masks (manifest.json: every input)")
            click.echo(f"masks in {s.mask_cache_dir}")
    except PfmocapError as exc:
        raise click.ClickException(str(exc)) from None
    click.echo(f"{'camera':<12} {'frames':>6} {'foreground':>10} {'IoU':>6} {'method':>10} {'s/frame':>8}")
    for st in stats:
        iou = "-" if st.iou is None else f"{st.iou:.3f}"
        sec = "cached" if st.seconds is None else f"{st.seconds:.3f}"
        click.echo(f"{st.camera:<12} {st.frames:>6} {st.foreground_fraction:>10.4f} {iou:>6} {st.method:>10} {sec:>8}")
    ious = [st.iou for st in stats if st.iou is not None]
    if ious:
        click.echo(f"mean IoU {sum(ious) / len(ious):.3f}")
