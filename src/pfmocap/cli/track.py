"""``pfmocap track SESSION -o OUT``: track the person frame by frame."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Self

import click

from pfmocap._gates import GATES
from pfmocap.errors import PfmocapError


def parse_frames(text: str | None):
    """``"A:B"`` (either side may be empty) -> (A or None, B or None); ``None`` -> None."""
    from pfmocap.cli.segment import parse_range

    return parse_range(text, "--frames")


def prepare_out(out_dir: Path) -> Path:
    """Create OUT (and its parents) and check that it is a writable folder; OutputError if not."""
    import os

    from pfmocap.errors import OutputError

    for parent in [out_dir, *out_dir.parents]:
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(f"{out_dir}: cannot create the output folder: {parent} is a file")
            break
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out_dir}: cannot create the output folder: {exc.strerror or exc}") from None
    if not os.access(out_dir, os.W_OK | os.X_OK):
        raise OutputError(f"{out_dir}: the output folder is not writable")
    return out_dir


#: ``--budget``, shared by track, batch and demo
BUDGET_HELP = ("Score evaluations per frame, the one number strategies are compared by: the strategy "
               "plans its particles per layer and its layers from it and its [strategy] table "
               "(see --print-plan) [default: 8000].")


def budget_option(f):
    return click.option("--budget", type=click.IntRange(min=1), default=None, help=BUDGET_HELP)(f)


def plan_of(cfg, fps: float = 60.0):
    """The chosen strategy's :class:`~pfmocap.sampling.Plan` at ``cfg``'s budget and DOF
    (ConfigError when the budget is too small for its layers)."""
    from pfmocap.body.skeleton import make_skeleton
    from pfmocap.tracking.tracker import search_space

    return cfg.plan(search_space(make_skeleton(cfg.dof), fps))


def plan_lines(cfg, fps: float = 60.0) -> list[str]:
    """Every strategy's plan at ``cfg``'s budget and DOF (the chosen one marked)."""
    import dataclasses

    lines = []
    for name in ("hierarchical", "ps", "apf", "sir"):
        try:
            text = str(plan_of(dataclasses.replace(cfg, strategy=name), fps))
        except PfmocapError as exc:
            text = str(exc)  # names the strategy
        lines.append(("* " if name == cfg.strategy else "  ") + text)
    return lines


class _RunLog:
    """OUT/track.log of this run: records are held in memory until the output folder is this
    run's (``open``), then written there; a run refused by the folder (locked by another run,
    other inputs) writes nothing into the other run's log."""

    def __init__(self, path: Path):
        import logging.handlers

        self.path = Path(path)
        self.logger = logging.getLogger("pfmocap")
        self.logger.setLevel(min(self.logger.level or logging.INFO, logging.INFO))
        self.buffer = logging.handlers.MemoryHandler(capacity=1 << 20, flushLevel=logging.CRITICAL + 1)
        self.file: logging.Handler | None = None
        self.logger.addHandler(self.buffer)

    def open(self) -> None:
        self.file = logging.FileHandler(self.path)
        self.file.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
        self.buffer.setTarget(self.file)
        self.buffer.flush()
        self.logger.removeHandler(self.buffer)
        self.logger.addHandler(self.file)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.logger.removeHandler(self.buffer)
        self.buffer.close()
        if self.file is not None:
            self.logger.removeHandler(self.file)
            self.file.close()


def build_config(config_file, **overrides):
    """Defaults <- TOML file <- command-line options (those given)."""
    from pfmocap._config import load_config, override
    from pfmocap.tracking.config import TrackConfig

    cfg = load_config(TrackConfig, config_file)
    given = {k: v for k, v in overrides.items() if v is not None}
    return override(cfg, given, where="command line") if given else cfg


def _print_config(ctx, _param, value):
    if not value or ctx.resilient_parsing:
        return
    import tomli_w

    from pfmocap._config import to_dict
    from pfmocap.tracking.config import TrackConfig

    click.echo("# pfmocap track: every default (copy, edit, pass with --config FILE.toml)")
    click.echo("# budget: score evaluations per frame; the chosen strategy plans its particles and layers")
    click.echo("# from it and its table (see `pfmocap track SESSION -o OUT --print-plan`)")
    click.echo(tomli_w.dumps(to_dict(TrackConfig())))
    ctx.exit()


@click.command()
@click.option("--print-config", is_flag=True, expose_value=False, is_eager=True, callback=_print_config,
              help="Print the default configuration as TOML and exit.")
@click.argument("session_dir", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("-o", "--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Output folder (joints.csv, pose.csv, motion.bvh, run.toml, overlays). "
                   "A compatible earlier run there is resumed.")
@click.option("--strategy", type=click.Choice(["sir", "apf", "ps", "hierarchical"]), default=None,
              help="Sampling strategy [default: hierarchical].")
@budget_option
@click.option("--dof", type=click.Choice(["full", "reduced"]), default=None,
              help="Body model: reduced (38 DOF) or full (51 DOF) [default: reduced].")
@click.option("--frames", "frames", default=None, callback=lambda _c, _p, v: parse_frames(v),
              help="Frame range A:B (B exclusive), e.g. 0:50.")
@click.option("--seed", type=click.IntRange(min=0), default=None,
              help="Random seed >= 0 (runs are reproducible) [default: 0].")
@click.option("--masks", type=click.Choice(["segment", "groundtruth"]), default=None,
              help="Foreground masks: background subtraction, or the session's ground truth (ablation).")
@click.option("--observation", type=click.Choice(["shape", "static", "appearance", "full"]), default=None,
              help="Observation layers: silhouettes / + static blocking / + colour appearance / + blocking of "
                   "non-human foreground [default: full].")
@click.option("--config", "config_file", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              default=None, help="TOML file overriding the defaults (see docs/configuration.md).")
@click.option("--size-from", "size_from", type=click.Path(exists=True, file_okay=False, path_type=Path),
              default=None, help="A static trial of the same subject (a session, e.g. a T-pose) to measure "
                                 "the body size on (the person detector's joints over its frames).")
@click.option("--restart", is_flag=True, help="Discard an earlier run in OUT instead of resuming it.")
@click.option("--cache", "cache_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Folder of the caches (default SESSION/cache): for a read-only session; one DIR may serve "
                   "several sessions (each input source has its own folder in it).")
@click.option("--accept", "accept", multiple=True, type=click.Choice(GATES),
              help="Override one plausibility gate (repeatable): " + ", ".join(GATES) + ".")
@click.option("--no-progress", is_flag=True, help="No progress bar (none is drawn when stderr is not a terminal).")
@click.option("--overlay-video", is_flag=True,
              help="Also write OUT/overlay_<cam>.mp4: the tracked model on every frame of every camera "
                   "(or later: pfmocap viz video OUT).")
@click.option("--device", type=click.Choice(["cpu", "cuda"]), default=None,
              help="Likelihood engine: numba on the CPU, or CUDA kernels on a GPU (the same errors) "
                   "[default: cpu; engine.device].")
@click.option("--print-plan", is_flag=True,
              help="Print the particles x layers every strategy plans from this budget and exit.")
def track(session_dir, out_dir, strategy, budget, dof, frames, seed, masks, observation, config_file,
          size_from, restart, cache_dir, accept, no_progress, overlay_video, device, print_plan):
    """Track the person of SESSION_DIR and write OUT.

    Initializes body size and pose from init_joints.csv when the session has one, else
    automatically: the person detector's 2D landmarks of every camera, triangulated with outlier
    rejection, body size over several frames (or the static trial of --size-from). Then
    estimates every frame with the chosen sampling strategy against the silhouette likelihood
    (occluder regions of occluders.toml are ignored), checks each frame's health
    (diagnostics.csv) and re-initializes a lost frame from its landmarks. Frames are appended
    as they are estimated: an interrupted run keeps them and a rerun with the same OUT resumes.
    At the end, OUT/joints_filtered.csv, .trc and .c3d hold the joints low-passed at [output]
    filter_hz (6 Hz by default, 0: off; as `pfmocap filter`); joints.csv / .trc / .c3d stay raw.
    """
    from pfmocap.io.session import load_session
    from pfmocap.tracking.preflight import preflight
    from pfmocap.tracking.tracker import track as run_track

    try:
        cfg = build_config(config_file, strategy=strategy, budget=budget, dof=dof,
                           seed=seed, masks=masks, observation=observation,
                           engine=None if device is None else {"device": device})
        if cfg.engine.device == "cuda":
            from pfmocap.tracking.gpu import require_cuda

            require_cuda()
        session = load_session(session_dir, cache_dir=cache_dir)
        static = load_session(size_from) if size_from is not None else None
        if print_plan:
            click.echo(f"budget {cfg.budget} evaluations per frame, {cfg.dof} DOF (* = --strategy):")
            click.echo("\n".join(plan_lines(cfg, session.fps)))
            return
        plan = plan_of(cfg, session.fps)  # a budget too small for the strategy's layers: refused now
        preflight(session, cfg, frames=frames, accept=accept)
        prepare_out(out_dir)
        click.echo(str(plan))
        with _RunLog(out_dir / "track.log") as run_log:
            result = run_track(session, out_dir, cfg, frames=frames, progress=not no_progress,
                               restart=restart, size_session=static, on_open=run_log.open)
            from pfmocap.export.filtering import filter_track_output

            filtered = filter_track_output(out_dir, cfg)  # [output] filter_hz (0: off)
            if overlay_video:
                from pfmocap.tracking.overlays import write_overlay_videos

                videos = write_overlay_videos(session, out_dir, progress=not no_progress)
    except PfmocapError as exc:
        raise click.ClickException(str(exc)) from exc
    if result.frames.size == 0:
        click.echo(f"nothing tracked -> {out_dir}")
    elif result.seconds_per_frame != result.seconds_per_frame:  # NaN: no frame was left to track
        click.echo(f"nothing left to track: {out_dir} already holds frames {int(result.frames[0])}.."
                   f"{int(result.frames[-1])}")
    else:
        new = "" if result.resumed_from is None else f", resumed at frame {result.resumed_from}"
        click.echo(f"tracked {len(result.frames)} frames ({result.seconds_per_frame:.2f} s/frame median{new}) "
                   f"-> {out_dir}")
    if result.stage_seconds and len(result.frames):
        click.echo("seconds per stage (all frames of this call): "
                   + ", ".join(f"{k} {v:.2f}" for k, v in result.stage_seconds.items()))
    if filtered:
        click.echo(f"low-passed at {cfg.output.filter_hz:g} Hz ([output] filter_hz; raw joints kept): "
                   f"{', '.join(p.name for p in filtered)}")
    if overlay_video:
        click.echo(f"overlay videos: {', '.join(str(p) for p in videos)}")
    if session.groundtruth is not None:
        from pfmocap.evaluate import humaneva_error

        gt = session.groundtruth
        ev = humaneva_error(result.joints, gt.positions, pred_frames=result.frames, gt_frames=gt.frames)
        click.echo(f"HumanEva error: mean {ev.mean:.1f} mm, median {ev.median:.1f} mm, "
                   f"offset-corrected {ev.offset_corrected:.1f} mm, lost {100 * ev.lost_fraction:.1f} %")
