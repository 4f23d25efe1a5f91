"""``pfmocap bench memory``: resident memory of a long tracking run, sampled along the way.

Runs ``pfmocap track`` on a long session (default: a 2,500-frame synthetic humaneva-walk at
quarter resolution, synthesized on first use) in a child process and samples that process's
resident set size (psutil) every ``--every`` seconds together with the frames written so far.
Prints RSS at milestones, the growth from frame ``--from-frame`` (100) to the loop's last frame, the
slope of a line fitted over those frames (MB per 1,000 frames), and writes ``memory.csv``
(seconds, frames, rss_mb) and ``memory.png``. The target of issue 13: growth <= 50 MB from
frame 100 to frame 2,500, i.e. nothing is held per frame: frames are read from disk, masks
computed (or read from the cache) and dropped, each frame's result appended to OUT.
"""

from __future__ import annotations

import csv
import os
import subprocess
import sys
import time
from pathlib import Path

import click
import numpy as np

TARGET_MB = 50.0


def pingpong_index(frames: int, unique: int) -> np.ndarray:
    """(F,) source frame of each frame when ``unique`` frames are played forward, back, forward, ..."""
    if unique < 2:
        return np.zeros(frames, int)
    m = np.arange(frames) % (2 * (unique - 1))
    return np.where(m < unique, m, 2 * (unique - 1) - m)


def extend_pingpong(session_dir: Path, frames: int) -> Path:
    """Lengthen a synthetic session in place to ``frames`` frames by playing it forward and back.

    Every new frame is a hard link (a copy where links fail) to a rendered frame, its ground-truth
    mask likewise, and the ground-truth joints follow, so the motion stays continuous (the walk
    reverses at each end) and the session reads like any other: one PNG per camera and frame.
    """
    import shutil

    from pfmocap.io.joints import read_joints_csv, write_joints_csv
    from pfmocap.io.session import load_session, write_session_toml

    s = load_session(session_dir)
    unique = len(s.frame_indices)
    src = pingpong_index(frames, unique)
    for sub in ("frames", "groundtruth/masks"):
        for cam in s.camera_names:
            d = Path(session_dir) / sub / cam
            if not d.is_dir():
                continue
            for k in range(unique, frames):
                a, b = d / f"{src[k]:06d}.png", d / f"{k:06d}.png"
                if not b.exists():
                    try:
                        os.link(a, b)
                    except OSError:
                        shutil.copyfile(a, b)
    gt = read_joints_csv(Path(session_dir) / "groundtruth" / "joints.csv")
    write_joints_csv(Path(session_dir) / "groundtruth" / "joints.csv", np.arange(frames), gt.positions[src])
    write_session_toml(session_dir, s.fps, s.up, 0, frames)
    return Path(session_dir)


def sample_process(proc: subprocess.Popen, out_dir: Path, every: float) -> np.ndarray:
    """(N, 3) samples (seconds, frames written, RSS MB) of ``proc`` until it exits."""
    import psutil

    from pfmocap.batch import frames_written

    ps = psutil.Process(proc.pid)
    t0 = time.perf_counter()
    rows = []
    while proc.poll() is None:
        try:
            rss = ps.memory_info().rss / 2**20
        except psutil.Error:
            break
        rows.append((time.perf_counter() - t0, frames_written(out_dir), rss))
        time.sleep(every)
    return np.array(rows, float).reshape(-1, 3)


def growth(samples: np.ndarray, from_frame: int) -> dict:
    """RSS growth over the frame loop: from the first sample at >= ``from_frame`` frames to the
    last sample before the last frame's row (once it is written the loop is over and the end,
    writing motion.bvh, joints.trc and the overlays, begins: its peak is reported apart).

    Returns frames_from, rss_from, frames_last, rss_last, growth_mb, slope_mb_per_1000 (a
    least-squares line over the loop's samples from ``from_frame`` on), loop_peak_mb (the
    largest RSS in those samples), peak_mb (the whole run's, the end included) and end_mb (the
    last sample, after the end).
    """
    frames, rss = samples[:, 1], samples[:, 2]
    sel = frames >= from_frame
    if not sel.any():
        raise click.ClickException(f"the run never reached frame {from_frame}")
    i0 = int(np.flatnonzero(sel)[0])
    before = np.flatnonzero(frames < frames.max())
    i1 = int(before[-1]) if len(before) and before[-1] >= i0 else int(np.flatnonzero(frames == frames.max())[0])
    fsel, rsel = frames[i0:i1 + 1], rss[i0:i1 + 1]
    slope = float(np.polyfit(fsel, rsel, 1)[0] * 1000) if np.ptp(fsel) > 0 else float("nan")
    return {"frames_from": int(frames[i0]), "rss_from": float(rss[i0]), "frames_last": int(frames[i1]),
            "rss_last": float(rss[i1]), "growth_mb": float(rss[i1] - rss[i0]),
            "slope_mb_per_1000": slope, "loop_peak_mb": float(rsel.max()), "peak_mb": float(rss.max()),
            "end_mb": float(rss[-1])}


def plot(path: Path, samples: np.ndarray, g: dict, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4), dpi=110)
    ax.plot(samples[:, 1], samples[:, 2], lw=1.2, label="resident memory of `pfmocap track`")
    ax.axhline(g["rss_from"] + TARGET_MB, color="r", ls=":", lw=0.9,
               label=f"target: RSS at frame {g['frames_from']} + {TARGET_MB:.0f} MB")
    ax.set_xlabel("frames tracked")
    ax.set_ylabel("RSS [MB]")
    ax.set_title(title, fontsize=9)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def read_samples(path: Path) -> np.ndarray:
    """(N, 3) samples of a ``memory.csv`` written by :func:`write_samples`."""
    with open(path, newline="") as fh:
        rows = [(float(r["seconds"]), float(r["frames"]), float(r["rss_mb"])) for r in csv.DictReader(fh)]
    return np.array(rows, float).reshape(-1, 3)


def write_samples(path: Path, samples: np.ndarray) -> Path:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["seconds", "frames", "rss_mb"])
        w.writerows([f"{t:.2f}", int(f), f"{r:.2f}"] for t, f, r in samples)
    return path


def report(samples: np.ndarray, from_frame: int) -> tuple[dict, list[str]]:
    """The growth (:func:`growth`) and the lines printed: RSS at milestones, growth, slope, peaks."""
    g = growth(samples, from_frame)
    lines = ["| frames | seconds | RSS MB |", "|---|---|---|"]
    loop = samples[:int(np.flatnonzero(samples[:, 1] == g["frames_last"])[-1]) + 1]
    for m in sorted({from_frame, *range(0, int(loop[-1, 1]) + 1, 500), int(loop[-1, 1])}):
        k = int(np.searchsorted(loop[:, 1], m))
        if k < len(loop):
            lines.append(f"| {int(loop[k, 1])} | {loop[k, 0]:.0f} | {loop[k, 2]:.1f} |")
    ok = g["growth_mb"] <= TARGET_MB
    lines += ["", (f"RSS {g['rss_from']:.1f} MB at frame {g['frames_from']} -> {g['rss_last']:.1f} MB at frame "
              f"{g['frames_last']} (end of the frame loop): growth {g['growth_mb']:+.1f} MB (target <= "
              f"{TARGET_MB:.0f} MB: {'met' if ok else 'NOT met'}), fitted slope {g['slope_mb_per_1000']:+.2f} MB "
              f"per 1,000 frames, loop peak {g['loop_peak_mb']:.1f} MB; writing the outputs at the end: peak "
              f"{g['peak_mb']:.1f} MB; {len(samples)} samples")]
    return g, lines


@click.command("memory")
@click.option("--session", "session_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Session to track [default: OUT/session, a synthetic humaneva-walk made on first use].")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=Path("bench_out/memory"),
              show_default=True)
@click.option("--frames", type=int, default=2500, show_default=True, help="Frames of the synthesized session.")
@click.option("--scale", type=float, default=4.0, show_default=True, help="Image downscale of the synthesized session.")
@click.option("--unique", type=int, default=0, show_default=True,
              help="Render only this many frames and play them forward and back up to --frames "
                   "(hard links; 0: render every frame).")
@click.option("--budget", type=click.IntRange(min=1), default=400, show_default=True,
              help="Score evaluations per frame (pfmocap track --budget).")
@click.option("--masks", type=click.Choice(["segment", "groundtruth"]), default="segment", show_default=True)
@click.option("--every", type=float, default=1.0, show_default=True, help="Seconds between samples.")
@click.option("--from-frame", type=int, default=100, show_default=True, help="Growth is measured from this frame.")
@click.option("--analyze", "analyze_csv", type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="Only analyze (and plot next to it) the memory.csv of an earlier run.")
def command(session_dir, out_dir, frames, scale, unique, budget, masks, every, from_frame, analyze_csv):
    """Resident memory of `pfmocap track` over a long session: CSV, plot, growth and slope."""
    if analyze_csv is not None:
        samples = read_samples(analyze_csv)
        g, lines = report(samples, from_frame)
        click.echo("\n".join(lines))
        png = plot(analyze_csv.with_suffix(".png"), samples, g, f"pfmocap track: {analyze_csv}")
        click.echo(f"wrote {png}")
        return
    out_dir.mkdir(parents=True, exist_ok=True)
    if session_dir is None:
        session_dir = out_dir / "session"
        if not (session_dir / "session.toml").is_file():
            from pfmocap.synth import generate, preset

            n = unique if 0 < unique < frames else frames
            click.echo(f"synthesizing humaneva-walk: {n} frames at 1/{scale:g} resolution -> {session_dir}")
            generate(session_dir, preset("humaneva-walk", frames=n, scale=scale), progress=True)
            if n < frames:
                click.echo(f"played forward and back to {frames} frames (hard links)")
                extend_pingpong(session_dir, frames)
    track_out = out_dir / "track"
    threads = os.environ.get("PFMOCAP_THREADS", "1")
    env = {**os.environ, "PFMOCAP_THREADS": threads, "OPENBLAS_NUM_THREADS": "1"}
    cmd = [sys.executable, "-c", "from pfmocap.cli import main; main()", "track", str(session_dir), "-o", str(track_out),
           "--budget", str(budget), "--masks", masks, "--restart", "--no-progress"]
    click.echo("running: PFMOCAP_THREADS=" + threads + " pfmocap " + " ".join(cmd[3:]))
    with open(out_dir / "track_stdout.txt", "w") as log:
        proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
        try:
            samples = sample_process(proc, track_out, every)
        finally:
            if proc.poll() is None:
                proc.terminate()
            proc.wait()
    if proc.returncode != 0:
        raise click.ClickException(f"pfmocap track failed (exit {proc.returncode}); see {out_dir / 'track_stdout.txt'}")
    write_samples(out_dir / "memory.csv", samples)
    g, lines = report(samples, from_frame)
    click.echo("\n" + "\n".join(lines))
    title = (f"pfmocap track {session_dir.name}: budget {budget} evaluations per frame, masks {masks}, "
             f"PFMOCAP_THREADS={threads}")
    plot(out_dir / "memory.png", samples, g, title)
    click.echo(f"wrote {out_dir / 'memory.csv'}, {out_dir / 'memory.png'}")
