"""``pfmocap batch SESSION... -o OUT_ROOT``: track many sessions, one Ray task each."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from pfmocap._gates import GATES
from pfmocap.cli.track import budget_option, build_config, parse_frames


class _Bars:
    """Two progress bars (sessions; frames over every session, the running ones' frames so far
    included) on a terminal (``PFMOCAP_PROGRESS`` as for every bar); one line per finished
    session either way."""

    def __init__(self, enabled: bool):
        from pfmocap._progress import show_progress

        self.tty = show_progress(enabled)
        self.sessions = self.frames = None

    def __call__(self, p) -> None:
        from tqdm import tqdm

        if self.tty and self.sessions is None:
            self.sessions = tqdm(total=p.sessions_total, desc="sessions", unit="session", position=0,
                                 dynamic_ncols=True)
            self.frames = tqdm(total=p.frames_total, desc="frames", unit="frame", position=1,
                               dynamic_ncols=True)
        for r in p.finished:
            what = (f"{r.frames} frames, {r.seconds_per_frame:.2f} s/frame" if r.status == "done"
                    else "finished earlier" if r.status == "skipped" else r.error)
            line = f"{r.name}: {r.status} ({what})"
            if self.tty:
                tqdm.write(line, file=sys.stderr)
            else:
                click.echo(line, err=True)
        if self.tty:
            self.sessions.n = p.sessions_done
            self.sessions.set_postfix(running=len(p.running), failed=p.failed, refresh=False)
            self.sessions.refresh()
            self.frames.n = min(p.frames_total, p.frames_done + sum(p.running.values()))
            self.frames.refresh()

    def close(self) -> None:
        for b in (self.frames, self.sessions):
            if b is not None:
                b.close()


@click.command()
@click.argument("sessions", nargs=-1, required=True,
                type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("-o", "--out", "out_root", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Output root: OUT_ROOT/<session>/ per session (as `pfmocap track` writes it), "
                   "summary.csv, summary.md.")
@click.option("--address", default=None, envvar="RAY_ADDRESS", show_envvar=True,
              help="An existing Ray cluster (host:port or ray://...). Default: a private local Ray.")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Sessions at the same time [default: cores / threads].")
@click.option("--strategy", type=click.Choice(["sir", "apf", "ps", "hierarchical"]), default=None,
              help="Sampling strategy [default: hierarchical].")
@budget_option
@click.option("--dof", type=click.Choice(["full", "reduced"]), default=None, help="Body model [default: reduced].")
@click.option("--frames", "frames", default=None, callback=lambda _c, _p, v: parse_frames(v),
              help="Frame range A:B (B exclusive) of every session.")
@click.option("--seed", type=int, default=None, help="Random seed [default: 0].")
@click.option("--masks", type=click.Choice(["segment", "groundtruth"]), default=None,
              help="Foreground masks: background subtraction, or ground truth (ablation).")
@click.option("--config", "config_file", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              default=None, help="TOML file overriding the defaults (as for `pfmocap track`).")
@click.option("--accept", "accept", multiple=True, type=click.Choice(GATES),
              help="Override one plausibility gate for every session (repeatable), as `pfmocap track --accept`.")
@click.option("--cache", "cache_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Caches of every session in DIR/<session>/ (as `pfmocap track --cache`), for "
                   "read-only sessions [default: in each session folder].")
@click.option("--max-retries", type=click.IntRange(min=0), default=None,
              help="Retries of a session whose worker died [default: 3].")
@click.option("--no-progress", is_flag=True, help="No progress bars (one line per finished session).")
def batch(sessions, out_root, address, workers, strategy, budget, dof, frames, seed, masks,
          config_file, accept, cache_dir, max_retries, no_progress):
    """Track many sessions (folders, folders of sessions) into OUT_ROOT, one Ray task each.

    Each SESSION is a session folder or a folder whose subfolders are sessions. Every session is
    tracked exactly as `pfmocap track SESSION -o OUT_ROOT/<name>` would (same files, same numbers
    for the same seed). Threads per task: PFMOCAP_THREADS (default 1), which is also the CPUs
    each task requests. A session whose worker dies is retried and resumes from its last frame;
    a rerun skips finished sessions and resumes unfinished ones. Exit code 1 when any session
    failed (their errors: summary.md and OUT_ROOT/<session>/track.log).
    """
    from pfmocap.batch import BatchOptions, find_sessions, run_batch
    from pfmocap.errors import PfmocapError

    bars = _Bars(not no_progress)
    try:
        cfg = build_config(config_file, strategy=strategy, budget=budget, dof=dof, seed=seed, masks=masks)
        items = find_sessions(sessions, import_root=out_root / "_sessions")
        opts = {"workers": workers, "address": address}
        if max_retries is not None:
            opts["max_retries"] = max_retries
        result = run_batch(items, out_root, cfg, frames=frames, options=BatchOptions(**opts), on_progress=bars,
                           accept=accept, cache_root=cache_dir)
    except PfmocapError as exc:
        raise click.ClickException(str(exc)) from exc
    finally:
        bars.close()
    done = [r for r in result.reports if r.ok]
    click.echo(f"{len(done)} of {len(result.reports)} sessions tracked ({result.workers} worker(s) x "
               f"{result.threads} thread(s), {result.seconds:.1f} s) -> {out_root / 'summary.md'}")
    if result.failed:
        for r in result.failed:
            click.echo(f"failed: {r.name}: {r.error}", err=True)
        sys.exit(1)


__all__ = ["batch"]
