"""``pfmocap bench layers``: the layered observation model, layer by layer (paper secs. 3.3-3.4).

On the kitchen-reach preset (a table hides the legs in two views, a door swings, the handled
object moves with the hand) and the kitchen-busy preset (+ a second person who walks through
the views, between a camera and the subject), every observation model

* ``shape``: silhouettes only; ``static``: + the static blocking layer (tables);
* ``appearance``: + the colour term of eq. 2; ``full``: + the dynamic blocking of eqs. 5-7

is tracked with several seeds at the same budget. Reported (mean +- std over seeds): HumanEva
mean, median and offset-corrected error, lost frames (> 100 mm), the head-top joint's error
(the paper found colour helps the head), median seconds per frame. Writes ``results.md``,
``results.json``, ``error_per_frame.png``. Runs go in worker processes (one thread each).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import click
import numpy as np

MODES = ("shape", "static", "appearance", "full")
PRESETS = ("kitchen-reach", "kitchen-busy")
HEAD = 2  # head top, in pfmocap.io.joints.JOINT_NAMES order


def _worker(args):
    session_dir, out_dir, preset, mode, seed, budget, threads = args
    os.environ["PFMOCAP_THREADS"] = str(threads)
    from pfmocap._threads import configure_threads
    from pfmocap.evaluate import humaneva_error
    from pfmocap.io.session import load_session
    from pfmocap.tracking.config import OutputConfig, TrackConfig
    from pfmocap.tracking.tracker import track

    configure_threads(threads)
    session = load_session(session_dir)
    cfg = TrackConfig(budget=budget, seed=seed, observation=mode,
                      output=OutputConfig(overlays=False))
    t0 = time.perf_counter()
    res = track(session, out_dir, cfg, progress=False, restart=True)
    wall = time.perf_counter() - t0
    gt = session.groundtruth
    ev = humaneva_error(res.joints, gt.positions, pred_frames=res.frames, gt_frames=gt.frames)
    return {"preset": preset, "mode": mode, "seed": seed, "frames": res.frames.tolist(),
            "per_frame_mm": np.asarray(ev.per_frame).tolist(), "mean_mm": ev.mean, "median_mm": ev.median,
            "offset_corrected_mm": ev.offset_corrected, "lost_fraction": ev.lost_fraction,
            "head_mm": float(ev.per_joint[HEAD]), "seconds_per_frame": res.seconds_per_frame, "wall_s": wall,
            "budget": cfg.budget}


def summarize(results: list[dict]) -> tuple[str, dict]:
    """Markdown table (mean +- std over seeds) and a JSON-friendly summary."""
    lines = [("| preset | observation | mean [mm] | median [mm] | offset-corr. [mm] | lost [%] | head [mm] "
              "| s/frame | seeds |"), "|---|---|---|---|---|---|---|---|---|"]
    summary: dict = {}
    for preset in PRESETS:
        for mode in MODES:
            rs = [r for r in results if r["preset"] == preset and r["mode"] == mode]
            if not rs:
                continue

            def ms(key, scale=1.0, rs=rs):
                v = np.array([r[key] for r in rs], float) * scale
                return float(v.mean()), float(v.std())

            s = {k: ms(k) for k in ("mean_mm", "median_mm", "offset_corrected_mm", "head_mm")}
            s["lost_pct"] = ms("lost_fraction", 100.0)
            s["seconds_per_frame"] = float(np.median([r["seconds_per_frame"] for r in rs]))
            s["seeds"] = len(rs)
            s["budget"] = rs[0]["budget"]
            summary.setdefault(preset, {})[mode] = s
            lines.append(
                f"| {preset} | {mode} | {s['mean_mm'][0]:.1f} ± {s['mean_mm'][1]:.1f} "
                f"| {s['median_mm'][0]:.1f} ± {s['median_mm'][1]:.1f} "
                f"| {s['offset_corrected_mm'][0]:.1f} ± {s['offset_corrected_mm'][1]:.1f} "
                f"| {s['lost_pct'][0]:.1f} ± {s['lost_pct'][1]:.1f} | {s['head_mm'][0]:.1f} ± {s['head_mm'][1]:.1f} "
                f"| {s['seconds_per_frame']:.2f} | {s['seeds']} |")
    for preset, modes in summary.items():
        if "shape" in modes and "full" in modes:
            a, b = modes["shape"], modes["full"]
            drop = 100 * (1 - b['mean_mm'][0] / a['mean_mm'][0])
            lines.append(f"\n{preset}: full vs shape: mean error {abs(drop):.0f} % {'lower' if drop >= 0 else 'higher'}, "
                         f"lost {a['lost_pct'][0]:.1f} -> {b['lost_pct'][0]:.1f} %, "
                         f"s/frame x{b['seconds_per_frame'] / a['seconds_per_frame']:.2f}")
    return "\n".join(lines), summary


def plot(results: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    presets = [p for p in PRESETS if any(r["preset"] == p for r in results)] or list(PRESETS[:1])
    fig, axes = plt.subplots(1, len(presets), figsize=(6 * len(presets), 3.8), squeeze=False)
    for ax, preset in zip(axes[0], presets):
        for mode in MODES:
            rs = [r for r in results if r["preset"] == preset and r["mode"] == mode]
            if not rs:
                continue
            e = np.array([r["per_frame_mm"] for r in rs], float)
            f = np.array(rs[0]["frames"])
            m = np.nanmean(e, axis=0)
            ax.plot(f, m, label=f"{mode} ({np.nanmean(m):.0f} mm)")
            if len(rs) > 1:
                ax.fill_between(f, np.nanmin(e, axis=0), np.nanmax(e, axis=0), alpha=0.15)
        ax.axhline(100, color="k", lw=0.6, ls=":")
        ax.set_title(preset)
        ax.set_xlabel("frame")
        ax.set_ylabel("HumanEva error [mm]")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _mask_picture(image, mask, colour, label=None):
    """The camera image dimmed, ``mask`` tinted in ``colour`` (BGR)."""
    out = (0.35 * image).astype(np.uint8)
    tint = np.zeros_like(image)
    tint[:] = colour
    out[mask] = (0.45 * image[mask] + 0.55 * tint[mask]).astype(np.uint8)
    return out


def figures(run_dir: Path, session_dir: Path, compare_dir: Path, out_dir: Path, frame: int | None = None,
            camera: int | None = None) -> dict:
    """Pictures like the paper's Fig. 7 and 8 for one frame of a ``full`` run.

    ``run_dir``: a finished ``full`` run (its state.npz holds the appearance model at its end);
    ``compare_dir``: a run without the colour layers (e.g. ``shape``) of the same session.
    Frame and camera default to where the foreground holds the most that is not the subject
    (the second person, the door, the object). Writes ``layers_masks.png`` (I_F, I'_F, I_B,
    I''_B) and ``layers_tracking.png`` (the model outline of the compared run and of the full
    run) into ``out_dir``; returns the chosen frame and camera.
    """
    import cv2

    from pfmocap.io.pose_csv import read_pose_csv
    from pfmocap.io.session import load_session
    from pfmocap.render.pictures import overlay_silhouette, tile_images
    from pfmocap.tracking.config import TrackConfig
    from pfmocap.tracking.output import OutputFolder
    from pfmocap.tracking.tracker import Tracker

    session = load_session(session_dir)
    cfg = TrackConfig(observation="full")
    tr = Tracker(session, run_dir, cfg)
    saved = OutputFolder(run_dir, cfg, {}).read_state()
    tr._attach_body(saved.size())
    if not tr.source.appearance.restore(saved.extra):
        raise click.ClickException(f"{run_dir}: state.npz holds no appearance model (not a full run?)")
    full = read_pose_csv(Path(run_dir) / "pose.csv")
    other = read_pose_csv(Path(compare_dir) / "pose.csv")
    seen = {int(g) for g in other.frames}
    frames = [int(f) for f in full.frames if int(f) in seen]
    if frame is None or camera is None:
        best = (-1, frames[0], 0)
        for f in frames:
            fg = tr.source.foreground(f)
            for c, cam in enumerate(session.camera_names):
                gt = session.read_gt_mask(cam, f)
                extra = int((fg[c, :gt.shape[0], :gt.shape[1]] & ~gt).sum())
                if extra > best[0]:
                    best = (extra, f, c)
        frame = best[1] if frame is None else frame
        camera = best[2] if camera is None else camera
    obs = tr.observation(frame)
    lay = obs.layered
    c = camera
    w, h = session.rig.arrays().size[c]
    img = np.asarray(session.read_frame(session.camera_names[c], frame))
    crop = (slice(0, h), slice(0, w))
    pics = [img.copy(),
            _mask_picture(img, obs.foreground[c][crop], (255, 160, 0)),
            _mask_picture(img, lay.human[c][crop], (0, 200, 255)),
            _mask_picture(img, lay.fg[c][crop], (0, 220, 0)),
            _mask_picture(img, ~obs.blocking[c][crop], (0, 0, 255)),
            _mask_picture(img, ~lay.block[c][crop], (0, 0, 255))]
    labels = ["image", "I_F foreground", "I_H human colours", "I'_F = I_F AND I_H",
              "NOT I_B (static, blocked)", "NOT I''_B (blocked)"]
    out_dir.mkdir(parents=True, exist_ok=True)

    def up(im):
        return cv2.resize(im, (2 * w, 2 * h), interpolation=cv2.INTER_NEAREST)

    cv2.imwrite(str(out_dir / "layers_masks.png"), tile_images([up(p) for p in pics], columns=3, labels=labels))
    track_pics = []
    for table, name in ((other, Path(compare_dir).name), (full, Path(run_dir).name)):
        i = int(np.flatnonzero(table.frames == frame)[0])
        m = tr.body.masks(table.poses[i], tr.cams)[c][crop]
        track_pics.append(overlay_silhouette(img, m, foreground=obs.foreground[c][crop], color=(0, 255, 0)))
    cv2.imwrite(str(out_dir / "layers_tracking.png"),
                tile_images([up(p) for p in track_pics], columns=2,
                            labels=[f"{Path(compare_dir).name.split('_')[1]}, frame {frame}",
                                    f"full model, frame {frame}"]))
    return {"frame": int(frame), "camera": session.camera_names[c]}


@click.command("layers")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=Path("bench_layers"),
              show_default=True, help="Output folder (sessions are synthesized into OUT/sessions/).")
@click.option("--frames", type=int, default=40, show_default=True,
              help="Frames per synthesized session (40 at 10 Hz: one reach cycle of the 240-frame presets).")
@click.option("--fps", type=float, default=10.0, show_default=True)
@click.option("--scale", type=float, default=2.0, show_default=True, help="Image downscale of the sessions.")
@click.option("--seeds", type=int, default=3, show_default=True, help="Tracker seeds per configuration.")
@click.option("--budget", type=click.IntRange(min=1), default=1000, show_default=True,
              help="Score evaluations per frame (pfmocap track --budget).")
@click.option("--presets", "presets", multiple=True, type=click.Choice(PRESETS), help="Default: both.")
@click.option("--modes", "modes", multiple=True, type=click.Choice(MODES), help="Default: all four.")
@click.option("--jobs", type=int, default=2, show_default=True, help="Worker processes (one thread each).")
def command(out_dir, frames, fps, scale, seeds, budget, presets, modes, jobs):
    """Ablation of the observation layers at equal budget; writes results.md, results.json, a PNG."""
    from pfmocap.bench._runs import preset_sessions, run_and_write

    presets = presets or PRESETS
    modes = modes or MODES
    out_dir.mkdir(parents=True, exist_ok=True)
    sessions = preset_sessions(out_dir, presets, frames, fps, scale)
    tasks = [(sessions[p], out_dir / "runs" / f"{p}_{m}_s{s}", p, m, s, budget, 1)
             for s in range(seeds) for p in presets for m in modes]
    def header(wall_s: float, partial: str | None) -> str:
        return (f"# Observation layers at equal budget\n\nsessions: {', '.join(presets)} ({frames} frames at "
                f"{fps:g} Hz, image scale 1/{scale:g}); budget {budget} evaluations per frame; "
                f"{seeds} seeds; wall {wall_s:.0f} s; {jobs} worker(s) x 1 thread"
                f"{'' if partial is None else f'; PARTIAL: {partial}'}\n\n")

    click.echo(run_and_write(out_dir, _worker, tasks, jobs, "bench layers", header, summarize, plot))
    if "kitchen-busy" in presets and "full" in modes:
        other = "shape" if "shape" in modes else modes[0]
        where = figures(out_dir / "runs" / "kitchen-busy_full_s0", sessions["kitchen-busy"],
                        out_dir / "runs" / f"kitchen-busy_{other}_s0", out_dir / "figures")
        click.echo(f"figures of frame {where['frame']}, camera {where['camera']} in {out_dir / 'figures'}")
    click.echo(f"\nwrote {out_dir / 'results.md'}, {out_dir / 'results.json'}, {out_dir / 'error_per_frame.png'}")
