"""The ``pfmocap`` command line: one subcommand per pipeline stage, imported lazily.

Each subcommand lives in its own module under ``pfmocap.cli`` and is only imported when
it runs, so ``pfmocap --help`` is instant and a heavy stage (numba kernels) costs nothing
to the others.
"""

from __future__ import annotations

import importlib
import logging

import click

# name -> (module:attribute, one-line help shown by `pfmocap --help` without importing)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "calib": ("pfmocap.cli.calib:calib", "Read, convert and inspect camera calibrations."),
    "session": ("pfmocap.cli.session:session", "Validate, summarize or create a session folder."),
    "import": ("pfmocap.cli.importer:import_", "Import a Pose2Sim project / trial as session(s)."),
    "synth": ("pfmocap.cli.synth:synth", "Render a synthetic multi-camera session with ground truth."),
    "segment": ("pfmocap.cli.segment:segment", "Compute foreground masks of a session."),
    "track": ("pfmocap.cli.track:track", "Track the person of a session frame by frame."),
    "eval": ("pfmocap.cli.evaluate:evaluate", "HumanEva error of tracked joints against ground truth."),
    "batch": ("pfmocap.cli.batch:batch", "Track many sessions, one Ray task each (local or a cluster)."),
    "bench": ("pfmocap.cli.bench:bench", "Benchmarks: likelihood engine, sampling strategies."),
    "demo": ("pfmocap.cli.demo:demo", "Synthesize, track and evaluate the embedded default scene."),
}


class LazyGroup(click.Group):
    """A click group whose subcommands are imported on first use."""

    def __init__(self, *args, lazy: dict[str, tuple[str, str]], **kwargs):
        super().__init__(*args, **kwargs)
        self._lazy = lazy

    def list_commands(self, ctx):
        return sorted(set(super().list_commands(ctx)) | set(self._lazy))

    def get_command(self, ctx, name):
        if name in self._lazy:
            target, _ = self._lazy[name]
            module, attr = target.split(":")
            return getattr(importlib.import_module(module), attr)
        return super().get_command(ctx, name)

    def format_commands(self, ctx, formatter):
        rows = [(name, self._lazy[name][1]) for name in self.list_commands(ctx) if name in self._lazy]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


@click.group(cls=LazyGroup, lazy=SUBCOMMANDS, context_settings={"help_option_names": ["-h", "--help"]})
@click.option("-v", "--verbose", count=True, help="More log output (-v info, -vv debug).")
@click.option("--threads", type=click.IntRange(min=1), envvar="PFMOCAP_THREADS", default=None,
              help="Threads of the parallel kernels, for every command [env PFMOCAP_THREADS; "
                   "default: every core].")
@click.version_option(package_name="pfmocap")
def main(verbose: int, threads: int | None) -> None:
    """pfmocap: markerless motion capture from a few calibrated static cameras.

    Your own recording:  pfmocap import pose2sim PROJECT SESSION  (or pfmocap session new)  ->
    pfmocap segment SESSION  ->  pfmocap track SESSION -o OUT.

    A typical synthetic run:  pfmocap synth OUT_SESSION  ->  pfmocap segment SESSION  ->
    pfmocap track SESSION -o OUT  ->  pfmocap eval OUT/joints.csv SESSION/groundtruth/joints.csv
    """
    level = logging.WARNING if verbose == 0 else logging.INFO if verbose == 1 else logging.DEBUG
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    if threads is not None:  # configured once, here, for whichever subcommand runs
        import os

        from pfmocap._threads import configure_threads

        os.environ["PFMOCAP_THREADS"] = str(threads)  # worker processes inherit it
        configure_threads(threads)


if __name__ == "__main__":  # pragma: no cover
    main()
