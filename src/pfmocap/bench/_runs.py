"""What the accuracy benchmarks share: synthetic preset sessions made once, runs in workers,
the results rewritten after every run."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

import click


def preset_sessions(out_dir: Path, presets: Iterable[str], frames: int, fps: float, scale: float) -> dict[str, Path]:
    """Each synth preset in ``out_dir/sessions/<preset>`` (synthesized when absent, kept for a
    rerun) with its foreground masks computed (cached in the session)."""
    from pfmocap.io.session import load_session
    from pfmocap.observe.segment import segment_session
    from pfmocap.synth import generate
    from pfmocap.synth import preset as synth_preset

    sessions = {}
    for p in presets:
        sd = Path(out_dir) / "sessions" / p
        if not (sd / "session.toml").exists():
            click.echo(f"synthesizing {p} ({frames} frames at {fps:g} Hz, scale {scale:g}) -> {sd}")
            generate(sd, synth_preset(p, frames=frames, fps=fps, scale=scale), progress=False)
        segment_session(load_session(sd), progress=False)
        sessions[p] = sd
    return sessions


def run_in_workers(worker: Callable, tasks: list, jobs: int, desc: str) -> Iterator:
    """``worker(task)`` for every task in ``jobs`` spawned processes (each a fresh interpreter,
    so its thread settings hold); yields the results as they finish, with a progress bar."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from pfmocap._progress import progress_bar

    with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as ex:
        futures = [ex.submit(worker, t) for t in tasks]
        for fut in progress_bar(as_completed(futures), total=len(tasks), desc=desc):
            yield fut.result()


def write_results(out_dir: Path, header: str, results: list[dict], summarize: Callable, plot: Callable) -> str:
    """``results.md`` (``header`` + the markdown table of ``summarize(results)``), ``results.json``
    (the summary and every run) and ``error_per_frame.png`` (``plot``) in ``out_dir``; returns
    the markdown."""
    table, summary = summarize(results)
    out_dir = Path(out_dir)
    (out_dir / "results.md").write_text(header + table + "\n")
    (out_dir / "results.json").write_text(json.dumps({"summary": summary, "runs": results}, indent=1))
    plot(results, out_dir / "error_per_frame.png")
    return header + table


def run_and_write(out_dir: Path, worker: Callable, tasks: list, jobs: int, desc: str, header: Callable,
                  summarize: Callable, plot: Callable, adjust: Callable | None = None) -> str:
    """Run ``tasks`` in workers (:func:`run_in_workers`) and rewrite the results after each run
    (:func:`write_results`: a long benchmark leaves a PARTIAL table behind if it is stopped).

    ``header(wall_s, partial)`` gives the markdown above the table (``partial``: None when all
    ran, else "k of n runs"); ``adjust(result)`` may amend each result before it is kept.
    Returns the final markdown.
    """
    results: list[dict] = []
    t0 = time.perf_counter()

    def write(final: bool) -> str:
        partial = None if final else f"{len(results)} of {len(tasks)} runs"
        return write_results(out_dir, header(time.perf_counter() - t0, partial), results, summarize, plot)

    for r in run_in_workers(worker, tasks, jobs, desc):
        if adjust is not None:
            adjust(r)
        results.append(r)
        write(final=False)
    return write(final=True)
