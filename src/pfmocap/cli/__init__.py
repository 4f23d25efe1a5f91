"""The ``pfmocap`` command line: one subcommand per pipeline stage, imported lazily.

Each subcommand lives in its own module under ``pfmocap.cli`` and is only imported when
it runs, so ``pfmocap --help`` is instant and a heavy stage (numba kernels) costs nothing
to the others.
"""

from __future__ import annotations

import importlib
import logging
import os
import sys

import click

#: Exit status of a run stopped by Ctrl-C (SIGINT), like a shell's 128 + 2.
EXIT_INTERRUPTED = 130
#: Exit status of an unexpected internal error (a bug: rerun with --debug and report it).
EXIT_INTERNAL = 70


def describe_error(exc: BaseException) -> str | None:
    """One line naming the file and the problem of an input / environment error, or None.

    ``PfmocapError`` messages already name their file; ``OSError`` names its filename;
    decoding and parse errors that escaped a reader are named by their kind. None for
    anything else (a bug).
    """
    import tomllib

    from pfmocap.errors import PfmocapError

    if isinstance(exc, PfmocapError):
        return str(exc)
    if isinstance(exc, OSError):
        what = exc.strerror or str(exc) or type(exc).__name__
        if exc.filename is not None:
            where = f"{exc.filename}" + (f" -> {exc.filename2}" if exc.filename2 is not None else "")
            return f"{where}: {what}"
        return what
    if isinstance(exc, UnicodeDecodeError):
        return f"not UTF-8 text ({exc.reason} at byte {exc.start}); save the file as UTF-8"
    if isinstance(exc, tomllib.TOMLDecodeError):
        return f"invalid TOML: {exc}"
    if isinstance(exc, MemoryError):
        return "out of memory (try fewer particles, a smaller --frames range or likelihood.scale)"
    cv2 = sys.modules.get("cv2")
    if cv2 is not None and isinstance(exc, cv2.error):
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
        detail = next((ln for ln in reversed(lines) if "error:" in ln), lines[-1] if lines else "")
        return f"OpenCV could not process an image: {detail}"
    return None

# name -> (module:attribute, one-line help shown by `pfmocap --help` without importing)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "calib": ("pfmocap.cli.calib:calib", "Read, convert and inspect camera calibrations."),
    "session": ("pfmocap.cli.session:session", "Validate, summarize or create a session folder."),
    "import": ("pfmocap.cli.importer:import_", "Import a Pose2Sim project / trial as session(s)."),
    "synth": ("pfmocap.cli.synth:synth", "Render a synthetic multi-camera session with ground truth."),
    "segment": ("pfmocap.cli.segment:segment", "Compute foreground masks of a session."),
    "track": ("pfmocap.cli.track:track", "Track the person of a session frame by frame."),
    "viz": ("pfmocap.cli.viz:viz", "Pictures of a tracked output (overlay videos per camera)."),
    "filter": ("pfmocap.cli.filtering:filter_", "Low-pass a tracked output's joints (raw files kept)."),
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

    def invoke(self, ctx):
        """Run the command; every input / environment error ends in one line and a non-zero exit.

        ``--debug`` (or ``PFMOCAP_DEBUG=1``) re-raises instead, with the full traceback.
        """
        if ctx.parent is not None:  # nested groups: the top-level one is the boundary
            return super().invoke(ctx)
        debug = bool(ctx.params.get("debug")) or os.environ.get("PFMOCAP_DEBUG", "") not in ("", "0")
        try:
            return super().invoke(ctx)
        except (click.exceptions.ClickException, click.exceptions.Exit, click.exceptions.Abort):
            raise
        except KeyboardInterrupt:
            if debug:
                import traceback

                traceback.print_exc()
            click.echo("pfmocap: interrupted (what was written so far is kept; rerun to resume)", err=True)
            raise click.exceptions.Exit(EXIT_INTERRUPTED) from None
        except Exception as exc:
            if debug:
                raise
            msg = describe_error(exc)
            if msg is not None:
                raise click.ClickException(msg) from None
            click.echo(f"Error: internal error {type(exc).__name__}: {exc} "
                       "(a bug: rerun with --debug for the traceback and report it)", err=True)
            raise click.exceptions.Exit(EXIT_INTERNAL) from None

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
@click.option("--debug", is_flag=True,
              help="Show the full traceback of an error (default: one line naming the file and the problem).")
@click.version_option(package_name="pfmocap")
def main(verbose: int, threads: int | None, debug: bool) -> None:
    """pfmocap: markerless motion capture from a few calibrated static cameras.

    Your own recording:  pfmocap import pose2sim PROJECT SESSION  (or pfmocap session new)  ->
    pfmocap segment SESSION  ->  pfmocap track SESSION -o OUT.

    A typical synthetic run:  pfmocap synth OUT_SESSION  ->  pfmocap segment SESSION  ->
    pfmocap track SESSION -o OUT  ->  pfmocap eval OUT/joints.csv SESSION/groundtruth/joints.csv
    """
    level = logging.WARNING if verbose == 0 else logging.INFO if verbose == 1 else logging.DEBUG
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    for h in logging.getLogger().handlers:  # the terminal shows -v's level even when a command
        h.setLevel(level)                   # logs more to a file (track.log records INFO)
    if threads is not None:  # configured once, here, for whichever subcommand runs
        from pfmocap._threads import configure_threads

        os.environ["PFMOCAP_THREADS"] = str(threads)  # worker processes inherit it
        configure_threads(threads)


if __name__ == "__main__":  # pragma: no cover
    main()
