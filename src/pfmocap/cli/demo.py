"""``pfmocap demo``: the whole job on the embedded default scene (no downloads).

Synthesizes a short session (its subject surface is NOT the tracker's mesh), computes the
foreground masks, tracks it, evaluates against the ground truth, writes overlays and an
error-per-frame plot, and prints the error and where everything is.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import click

from pfmocap.cli.track import budget_option


@click.command()
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=Path("demo_out"),
              show_default=True, help="Where the session and the tracking output go.")
@click.option("--scene", type=click.Choice(["lab", "kitchen"]), default="kitchen", show_default=True,
              help="Synthetic scene (kitchen: a table hides the legs, a cupboard door swings).")
@click.option("--frames", type=int, default=40, show_default=True, help="Frames to synthesize and track.")
@budget_option
@click.option("--seed", type=int, default=0, show_default=True)
def demo(out_dir, scene, frames, budget, seed):
    """Synthesize -> segment -> track -> evaluate the embedded default scene."""
    from pfmocap.cli.track import build_config
    from pfmocap.evaluate import humaneva_error
    from pfmocap.io.session import load_session
    from pfmocap.observe.segment import segment_session
    from pfmocap.synth import generate, preset
    from pfmocap.synth.generate import holds_session
    from pfmocap.tracking.tracker import track
    from pfmocap.viz.plots import plot_error_per_frame

    session_dir = out_dir / "session"
    track_dir = out_dir / "track"
    t0 = time.perf_counter()
    synth_cfg = preset("demo", scene=scene, frames=frames, seed=seed)
    if not holds_session(session_dir, synth_cfg):  # another scene, length or seed: made again
        click.echo(f"[1/4] synthesizing the '{scene}' scene ({frames} frames) -> {session_dir}")
        generate(session_dir, synth_cfg, progress=True, overwrite=True)
    else:
        click.echo(f"[1/4] using the session already in {session_dir}")
    session = load_session(session_dir)
    click.echo("[2/4] foreground masks (background subtraction)")
    stats = segment_session(session, progress=True)
    for s in stats:
        iou = f", IoU vs ground truth {s.iou:.3f}" if s.iou is not None else ""
        click.echo(f"      {s.camera}: foreground {100 * s.foreground_fraction:.1f} %{iou}")
    click.echo("[3/4] tracking")
    cfg = build_config(None, budget=budget, seed=seed)
    res = track(session, track_dir, cfg, restart=True)
    click.echo("[4/4] evaluating")
    gt = session.groundtruth
    ev = humaneva_error(res.joints, gt.positions, pred_frames=res.frames, gt_frames=gt.frames)
    plot_path = plot_error_per_frame(track_dir / "error_per_frame.png",
                                     {cfg.strategy: (res.frames, ev.per_frame)},
                                     title=f"pfmocap demo ({scene}): HumanEva error per frame")
    (track_dir / "eval.json").write_text(json.dumps(ev.as_dict(), indent=1))
    overlay = sorted(track_dir.glob("overlay_*.png"))
    click.echo("")
    click.echo(f"HumanEva error over {len(res.frames)} frames: mean {ev.mean:.1f} mm, median "
               f"{ev.median:.1f} mm, offset-corrected {ev.offset_corrected:.1f} mm, "
               f"lost {100 * ev.lost_fraction:.1f} % of frames; {res.seconds_per_frame:.2f} s/frame")
    click.echo(f"session:   {session_dir}")
    click.echo(f"output:    {track_dir}  (joints.csv, pose.csv, motion.bvh, run.toml, eval.json)")
    click.echo(f"plot:      {plot_path}")
    if overlay:
        click.echo(f"overlay:   {overlay[-1]}  (per camera: {track_dir / 'overlays'})")
    click.echo(f"total:     {time.perf_counter() - t0:.0f} s")
