"""``pfmocap bench batch``: throughput of ``pfmocap batch`` against serial ``pfmocap track`` runs.

N synthetic sessions (default 2: humaneva-walk at quarter resolution, one seed each, made on
first use) are tracked in the same run (a) serially, one ``pfmocap track`` process after the
other, and (b) by one ``pfmocap batch --workers W`` (default W = N, one thread per task), both
as a user runs them: fresh processes, wall-clock time, Ray's start included. Both runs start
without cached masks, after one warm-up run (numba's compiled kernels cached on disk). Each
repeat runs both, alternating which goes first; the median of the ratios batch / serial is
reported (target of issue 13: <= 0.6 for 2 sessions on 2 cores), with the load average during
each run: on a machine other processes share, the wall-clock ratio says little; a CPU-time model
of the same runs on free cores is printed next to it. The outputs of the two runs are checked
to be identical (joints.csv, pose.csv, motion.bvh).
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

import click

TARGET_RATIO = 0.6
COMPARED = ("joints.csv", "pose.csv", "motion.bvh")
_CLI = [sys.executable, "-c", "from pfmocap.cli import main; main()"]


def _env(threads: int) -> dict:
    return {**os.environ, "PFMOCAP_THREADS": str(threads), "OPENBLAS_NUM_THREADS": "1",
            "RAY_USAGE_STATS_ENABLED": "0"}


def _clear_masks(sessions: list[Path]) -> None:
    for s in sessions:
        shutil.rmtree(s / "cache" / "masks", ignore_errors=True)


def _children_cpu() -> float:
    import resource

    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _timed(cmds: list[list[str]], env: dict, log: Path) -> tuple[float, float, float]:
    """(wall seconds, mean 1-minute load average while it ran, CPU seconds of the processes and
    the descendants they waited for) of running ``cmds`` one after the other."""
    loads = [os.getloadavg()[0]]
    c0 = _children_cpu()
    t0 = time.perf_counter()
    with open(log, "a") as fh:
        for cmd in cmds:
            fh.write("$ pfmocap " + " ".join(cmd[len(_CLI):]) + "\n")
            fh.flush()
            proc = subprocess.Popen(cmd, env=env, stdout=fh, stderr=subprocess.STDOUT)
            while proc.poll() is None:
                time.sleep(1.0)
                loads.append(os.getloadavg()[0])
            if proc.returncode != 0:
                raise click.ClickException(f"exit {proc.returncode}: pfmocap {' '.join(cmd[len(_CLI):])}; see {log}")
    return time.perf_counter() - t0, statistics.fmean(loads), _children_cpu() - c0


def _same(a: Path, b: Path) -> bool:
    return all((a / n).read_bytes() == (b / n).read_bytes() for n in COMPARED)


@click.command("batch")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=Path("bench_out/batch"),
              show_default=True)
@click.option("--sessions", "n_sessions", type=int, default=2, show_default=True)
@click.option("--frames", type=int, default=120, show_default=True, help="Frames per synthesized session.")
@click.option("--scale", type=float, default=4.0, show_default=True, help="Image downscale of the sessions.")
@click.option("--workers", type=int, default=None, help="Batch workers [default: --sessions].")
@click.option("--budget", type=click.IntRange(min=1), default=400, show_default=True,
              help="Score evaluations per frame (pfmocap track --budget).")
@click.option("--masks", type=click.Choice(["segment", "groundtruth"]), default="segment", show_default=True)
@click.option("--repeat", type=int, default=1, show_default=True, help="Serial + batch pairs (median ratio).")
def command(out_dir, n_sessions, frames, scale, workers, budget, masks, repeat):
    """`pfmocap batch` on W workers vs the same sessions tracked serially, same run: ratio of wall times."""
    from pfmocap.synth import generate, preset

    workers = workers or n_sessions
    out_dir.mkdir(parents=True, exist_ok=True)
    root = out_dir / "sessions"
    sessions = []
    for k in range(n_sessions):
        s = root / f"walk{k}"
        if not (s / "session.toml").is_file():
            click.echo(f"synthesizing {s} ({frames} frames at 1/{scale:g} resolution, seed {k})")
            generate(s, preset("humaneva-walk", frames=frames, scale=scale, seed=k))
        sessions.append(s)
    opts = ["--budget", str(budget), "--masks", masks]
    env = _env(1)
    log = out_dir / "log.txt"
    log.write_text("")
    click.echo("warm-up: 2 frames (numba kernels compiled and cached once)")
    _timed([_CLI + ["track", str(sessions[0]), "-o", str(out_dir / "warmup"), "--frames", "0:2", "--restart",
                    "--no-progress", *opts]], env, log)
    rows = []
    for r in range(repeat):
        serial_out, batch_out = out_dir / f"serial{r}", out_dir / f"batch{r}"
        for p in (serial_out, batch_out):
            shutil.rmtree(p, ignore_errors=True)
        serial = [_CLI + ["track", str(s), "-o", str(serial_out / s.name), "--no-progress", *opts] for s in sessions]
        batch = [_CLI + ["batch", *map(str, sessions), "-o", str(batch_out), "--workers", str(workers),
                         "--no-progress", *opts]]
        times = {}
        for name in (("serial", "batch") if r % 2 == 0 else ("batch", "serial")):
            _clear_masks(sessions)
            times[name] = _timed(serial if name == "serial" else batch, env, log)
            click.echo(f"repeat {r}: {name}: {times[name][0]:.1f} s (load average {times[name][1]:.1f})")
        same = all(_same(serial_out / s.name, batch_out / s.name) for s in sessions)
        # CPU-time model of a machine with W free cores (each process single-threaded: wall = CPU):
        # serial = every track process's CPU one after the other; batch = the CPU of `pfmocap batch`
        # and the Ray processes it waited for (not the workers: Ray does not reap them into it), one
        # after the other, + the longest worker (its start-up and its task, from the batch record)
        task_cpu = []
        for s in sessions:
            rec = json.loads((batch_out / ".batch" / f"{s.name}.json").read_text())
            task_cpu.append(rec.get("worker_cpu_before", 0.0) + rec["report"]["cpu_seconds"])
        batch_cpu = times["batch"][2]
        outside = batch_cpu
        rows.append({"serial_s": times["serial"][0], "batch_s": times["batch"][0],
                     "ratio": times["batch"][0] / times["serial"][0], "serial_load": times["serial"][1],
                     "batch_load": times["batch"][1], "identical": same, "serial_cpu_s": times["serial"][2],
                     "batch_cpu_s": batch_cpu, "task_cpu_s": task_cpu,
                     "model_ratio": (outside + max(task_cpu)) / times["serial"][2]})
    ratio = statistics.median(r["ratio"] for r in rows)
    cores = os.cpu_count() or 1
    lines = [(f"{n_sessions} sessions x {frames} frames (budget {budget} evaluations per frame, masks {masks}), "
             f"batch on {workers} worker(s) x 1 thread, machine with {cores} cores"), "",
             ("| repeat | serial s | batch s | batch / serial | load avg serial | load avg batch | serial CPU s | "
             "batch CPU s (workers) | CPU model ratio | identical |"),
             "|---|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| {i} | {r['serial_s']:.1f} | {r['batch_s']:.1f} | {r['ratio']:.2f} | {r['serial_load']:.1f} | "
              f"{r['batch_load']:.1f} | {r['serial_cpu_s']:.1f} | {r['batch_cpu_s']:.1f} "
              f"({' + '.join(f'{c:.1f}' for c in r['task_cpu_s'])}) | {r['model_ratio']:.2f} | "
              f"{'yes' if r['identical'] else 'NO'} |" for i, r in enumerate(rows)]
    lines += ["", (f"median batch / serial: {ratio:.2f} (target <= {TARGET_RATIO}: "
              f"{'met' if ratio <= TARGET_RATIO else 'NOT met'}); a load average above {cores} means other "
              "processes shared the cores and the ratio is not the batch's own"),
              ("CPU model ratio: (batch CPU + the longest worker's CPU) / serial CPU, about what the ratio "
               "would be on free cores with single-threaded processes; batch CPU: `pfmocap batch` and the Ray "
               "processes it waited for (the workers are not among them: their CPU, start-up and task, is "
               "from the batch records)")]
    (out_dir / "results.md").write_text("\n".join(lines) + "\n")
    (out_dir / "results.json").write_text(json.dumps({"rows": rows, "median_ratio": ratio}, indent=1))
    click.echo("\n" + "\n".join(lines))
    if not all(r["identical"] for r in rows):
        raise click.ClickException("batch outputs differ from the serial runs")
