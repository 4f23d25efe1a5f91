"""``pfmocap synth OUT``: render a synthetic multi-camera session with exact ground truth."""

from __future__ import annotations

import dataclasses
import time

import click

from pfmocap.synth.config import PRESETS

_PRESET_HELP = "\n".join(f"  {k:<14} {v[0]}" for k, v in PRESETS.items())


@click.command(epilog="\b\nPresets (--preset NAME, other options override them):\n" + _PRESET_HELP)
@click.argument("out", type=click.Path(file_okay=False))
@click.option("--preset", "preset_name", type=click.Choice(sorted(PRESETS)), help="Start from a preset (below).")
@click.option("--config", "config_file", type=click.Path(exists=True, dir_okay=False),
              help="A TOML file overriding SynthConfig fields (e.g. a session's synth.toml).")
@click.option("--scene", type=click.Choice(["lab", "kitchen"]), help="Room: empty lab, or kitchen with table/door.")
@click.option("--rig", type=click.Choice(["humaneva", "ring6"]), help="Built-in camera rig.")
@click.option("--calibration", type=click.Path(exists=True, dir_okay=False),
              help="Use this calibration file (toml, HumanEva .cal, Qualisys, OpenCV yml) instead of --rig.")
@click.option("--motion", type=click.Choice(["walk", "reach", "pickup", "turn"]), help="Built-in motion.")
@click.option("--bvh", type=click.Path(exists=True, dir_okay=False), help="Render this BVH motion instead.")
@click.option("--bvh-skip", type=click.IntRange(min=0),
              help="Leading BVH frames to drop (e.g. 1 for the iClone files' prepended T-pose).")
@click.option("--bvh-scale", type=click.FloatRange(min=0),
              help="The BVH length unit in metres (0: guess from the skeleton's height).")
@click.option("--frames", type=click.IntRange(min=1), help="Number of frames.")
@click.option("--fps", type=click.FloatRange(min=0, min_open=True), help="Frame rate (Hz).")
@click.option("--seed", type=click.IntRange(min=0), help="Seed >= 0 of the subject, scene details, rig jitter and noise.")
@click.option("--scale", type=click.FloatRange(min=0, min_open=True), help="Image downscale factor (2 = half size).")
@click.option("--overwrite", is_flag=True,
              help="Replace the session already in OUT (deleting its frames, plates, ground truth and caches).")
@click.option("--no-progress", is_flag=True, help="No progress bar (none is drawn when stderr is not a terminal).")
def synth(out, preset_name, config_file, scene, rig, calibration, motion, bvh, bvh_skip, bvh_scale, frames,
          fps, seed, scale, overwrite, no_progress):
    """Render a synthetic session into the folder OUT (frames, backgrounds, calibration, ground truth).

    Defaults: lab, humaneva rig, walk, 100 frames at 60 Hz, seed 0 (see SynthConfig).
    """
    from pfmocap import _config
    from pfmocap.errors import PfmocapError
    from pfmocap.synth import SynthConfig, generate, preset

    try:
        cfg = preset(preset_name) if preset_name else SynthConfig()
        if config_file:
            cfg = _config.load_config(cfg, config_file)
        given = {"scene": scene, "rig": rig, "calibration": calibration, "motion": motion, "bvh": bvh, "frames": frames,
                 "bvh_skip": bvh_skip, "bvh_scale": bvh_scale, "fps": fps, "seed": seed, "scale": scale}
        cfg = dataclasses.replace(cfg, **{k: v for k, v in given.items() if v is not None})
        t0 = time.perf_counter()
        path = generate(out, cfg, progress=not no_progress, overwrite=overwrite)
        dt = time.perf_counter() - t0
    except PfmocapError as exc:
        raise click.ClickException(str(exc)) from exc
    from pfmocap.cameras import read_calibration

    n_cam = len(read_calibration(path / "calibration.toml"))
    what = f"bvh {cfg.bvh}" if cfg.bvh else f"motion {cfg.motion}"
    click.echo(f"wrote {path}: {cfg.scene}, {what}, {cfg.frames} frames x {n_cam} cameras at {cfg.fps:g} Hz")
    click.echo(f"{dt:.1f} s in all, {dt / (cfg.frames * n_cam):.3f} s per camera-frame "
               f"(including {cfg.backgrounds} background plates per camera and PNG writing)")


__all__ = ["synth"]
