"""``pfmocap bench peers``: pfmocap against a 2D-keypoint + triangulation pipeline.

The peer is the method of Pose2Sim with MediaPipe, built from pfmocap's own parts so both see
the same frames and calibration: MediaPipe Pose landmarks in every camera
(:func:`pfmocap.observe.person.detect_session`), one robust multi-view triangulation per frame
(:func:`pfmocap.body.landmarks.triangulate_joints`: camera subsets, a reprojection threshold,
left/right exchanges repaired), the landmarks mapped to the 15 joints, gaps of at most
``max_gap`` frames interpolated and Pose2Sim's zero-phase Butterworth low-pass
(:func:`pose2sim_butterworth`: its defaults, "order 4" and 6 Hz, which is ``butter(2)`` run
forward and backward) -- no body model, no silhouettes, no temporal prior beyond the filter.

On synthetic sessions (their subject surface is not the tracker's mesh) the table reports, per
preset and method (mean +- std over seeds for pfmocap): HumanEva mean, median and
offset-corrected error (the peer's joint definitions are not the ground truth's: the corrected
error compares like with like), lost frames (> 100 mm), the share of ground-truth joints the
method estimated at all (the peer has none where fewer than 2 views see a joint), and seconds
per frame (the peer: the detector over 4 cameras + the triangulation; a rerun on cached
detections times only what was left to detect). Writes ``results.md``, ``results.json`` and
``error_per_frame.png``.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import click
import numpy as np

from pfmocap.errors import check_array
from pfmocap.export.filtering import lowpass

PRESETS = ("humaneva-walk", "kitchen-reach", "kitchen-busy")
METHODS = ("pfmocap", "pfmocap+keypoints", "keypoints")


def fill_gaps(x: np.ndarray, max_gap: int) -> np.ndarray:
    """Linear interpolation over runs of at most ``max_gap`` unknown frames (as Pose2Sim does).

    Parameters
    ----------
    x : (F, J, 3) float joints, NaN = unknown; each coordinate is a separate series
    max_gap : longest run of NaN frames that is filled (longer runs, and the ends, stay NaN)

    Returns
    -------
    (F, J, 3) float, a new array
    """
    x = check_array("x", x, (None, None, 3), "f").astype(np.float64)
    out = x.reshape(x.shape[0], -1).copy()
    t = np.arange(x.shape[0])
    for k in range(out.shape[1]):
        v = out[:, k]
        ok = np.isfinite(v)
        if ok.sum() < 2 or ok.all():
            continue
        filled = np.interp(t, t[ok], v[ok])
        bad = ~ok
        # runs of NaN between two known frames, filled when short enough
        starts = np.flatnonzero(bad & ~np.r_[False, bad[:-1]])
        ends = np.flatnonzero(bad & ~np.r_[bad[1:], False])
        for a, b in zip(starts, ends):
            if a > 0 and b < len(v) - 1 and b - a + 1 <= max_gap:
                v[a:b + 1] = filled[a:b + 1]
    return out.reshape(x.shape)


#: Pose2Sim's Butterworth "order" (its Config.toml ``[filtering.butterworth] order``, default 4).
#: Pose2Sim's ``butterworth_filter_1d`` designs ``scipy.signal.butter(order / 2, cutoff / (fps / 2))``
#: and runs it with ``filtfilt``: forward and backward make the order 4 again. pfmocap's own
#: filter (``pfmocap filter``, ``[output] filter_hz``) designs
#: :data:`pfmocap.export.filtering.FILTER_ORDER` = 4 and runs it the same way (an effective 8th order).
POSE2SIM_ORDER = 4


def pose2sim_butterworth(x: np.ndarray, fps: float, cutoff_hz: float = 6.0) -> np.ndarray:
    """Pose2Sim's Butterworth filter: ``butter(POSE2SIM_ORDER / 2, cutoff_hz / (fps / 2))`` with
    ``filtfilt`` over each known run longer than ``3 * max(len(a), len(b))`` frames (shorter runs
    and NaN left as they are), as Pose2Sim's ``filtering.butterworth_filter_1d`` does. Pose2Sim also
    treats exact zeros as missing (its TRC files write 0 for a missing marker); here only NaN is.

    Parameters
    ----------
    x : (F, J, 3) float joints, NaN = unknown
    fps, cutoff_hz : frame rate and cut-off (Hz)

    Returns
    -------
    (F, J, 3) float, a new array
    """
    return lowpass(x, fps, cutoff_hz, order=POSE2SIM_ORDER // 2)


def keypoint_peer(session, frames=None, *, cutoff_hz: float = 6.0, max_gap: int = 10,
                  threshold_px: float = 20.0, detect=None, layout=None) -> tuple[np.ndarray, np.ndarray, float]:
    """The 2D-keypoint + triangulation pipeline on ``session``.

    Parameters
    ----------
    session : pfmocap.io.session.Session
    frames : absolute frame indices (default: every frame)
    cutoff_hz, max_gap : the filter's cut-off and the longest gap interpolated
    threshold_px : the triangulation's inlier reprojection threshold
    detect, layout : replace the MediaPipe detector and its landmark layout, as for
        :class:`pfmocap.tracking.initialize.DetectedJoints` (tests)

    Returns
    -------
    frames : (F,) int
    joints : (F, 15, 3) float, world frame, metres, NaN = not estimated
    seconds_per_frame : the detector's and triangulation's wall time per frame
    """
    from pfmocap.errors import SessionError
    from pfmocap.tracking.initialize import DetectedJoints

    frames = np.asarray(session.frame_indices if frames is None else frames, np.int64)
    t0 = time.perf_counter()
    det = DetectedJoints(session, np.eye(3), frames=frames, threshold_px=threshold_px, detect=detect,
                         **({} if layout is None else {"layout": layout}))
    joints = np.full((len(frames), 15, 3), np.nan)
    for k, f in enumerate(frames):
        try:
            joints[k] = det.triangulated(int(f)).joints
        except SessionError:  # fewer than 2 views see the subject: unknown, filled if short
            pass
    seconds = (time.perf_counter() - t0) / max(len(frames), 1)
    joints = pose2sim_butterworth(fill_gaps(joints, max_gap), session.fps, cutoff_hz)
    return frames, joints, seconds


def _scores(session, frames, joints) -> dict:
    from pfmocap.evaluate import humaneva_error
    from pfmocap.evaluate.humaneva import EvalError

    gt = session.groundtruth
    try:
        ev = humaneva_error(joints, gt.positions, pred_frames=frames, gt_frames=gt.frames)
    except EvalError:  # not one joint estimated (the peer saw no one in >= 2 views)
        nan = float("nan")
        return {"frames": [int(f) for f in frames], "per_frame_mm": [nan] * len(frames), "mean_mm": nan,
                "median_mm": nan, "offset_corrected_mm": nan, "lost_fraction": nan, "coverage": 0.0}
    rows = np.searchsorted(gt.frames, ev.frames)
    known = np.isfinite(gt.positions[rows]).all(axis=2)
    have = np.isfinite(joints[np.searchsorted(frames, ev.frames)]).all(axis=2)
    return {"frames": ev.frames.tolist(), "per_frame_mm": [float(v) for v in ev.per_frame],
            "mean_mm": ev.mean, "median_mm": ev.median, "offset_corrected_mm": ev.offset_corrected,
            "lost_fraction": ev.lost_fraction,
            "coverage": float((have & known).sum() / max(known.sum(), 1))}


def _worker(args):
    session_dir, out_dir, preset, method, seed, budget, keypoint_weight, threads = args
    os.environ["PFMOCAP_THREADS"] = str(threads)
    from pfmocap._threads import configure_threads
    from pfmocap.io.session import load_session

    configure_threads(threads)
    session = load_session(session_dir)
    row = {"preset": preset, "method": method, "seed": seed}
    if method == "keypoints":
        frames, joints, spf = keypoint_peer(session)
        return {**row, **_scores(session, frames, joints), "seconds_per_frame": spf, "budget": 0}
    from pfmocap.tracking.config import HealthConfig, KeypointConfig, OutputConfig, TrackConfig
    from pfmocap.tracking.tracker import track

    extra = {}
    if method == "pfmocap+keypoints":
        extra = {"keypoints": KeypointConfig(weight=keypoint_weight), "health": HealthConfig(landmarks="on")}
    cfg = TrackConfig(seed=seed, output=OutputConfig(overlays=False), **({"budget": budget} if budget else {}),
                      **extra)
    res = track(session, out_dir, cfg, progress=False, restart=True)
    return {**row, **_scores(session, res.frames, res.joints), "seconds_per_frame": res.seconds_per_frame,
            "budget": cfg.budget}


def summarize(results: list[dict]) -> tuple[str, dict]:
    """Markdown table (mean +- std over seeds) and a JSON-friendly summary."""
    lines = [("| preset | method | mean [mm] | median [mm] | offset-corr. [mm] | lost [%] | joints estimated [%] "
              "| s/frame | seeds |"), "|---|---|---|---|---|---|---|---|---|"]
    summary: dict = {}
    presets = [p for p in PRESETS if any(r["preset"] == p for r in results)]
    for preset in presets:
        for method in METHODS:
            rs = [r for r in results if r["preset"] == preset and r["method"] == method]
            if not rs:
                continue

            def ms(key, scale=1.0, rs=rs):
                v = np.array([r[key] for r in rs], float) * scale
                return float(np.nanmean(v)), float(np.nanstd(v))

            s = {k: ms(k) for k in ("mean_mm", "median_mm", "offset_corrected_mm")}
            s["lost_pct"] = ms("lost_fraction", 100.0)
            s["coverage_pct"] = ms("coverage", 100.0)
            s["seconds_per_frame"] = float(np.median([r["seconds_per_frame"] for r in rs]))
            s["seeds"] = len(rs)
            summary.setdefault(preset, {})[method] = s
            lines.append(
                f"| {preset} | {method} | {s['mean_mm'][0]:.1f} ± {s['mean_mm'][1]:.1f} "
                f"| {s['median_mm'][0]:.1f} ± {s['median_mm'][1]:.1f} "
                f"| {s['offset_corrected_mm'][0]:.1f} ± {s['offset_corrected_mm'][1]:.1f} "
                f"| {s['lost_pct'][0]:.1f} | {s['coverage_pct'][0]:.1f} | {s['seconds_per_frame']:.2f} "
                f"| {s['seeds']} |")
    for preset, methods in summary.items():
        peer = methods.get("keypoints")
        for m in ("pfmocap", "pfmocap+keypoints"):
            if peer and m in methods:
                d = methods[m]["offset_corrected_mm"][0] - peer["offset_corrected_mm"][0]
                e = methods[m]["mean_mm"][0] - peer["mean_mm"][0]
                lines.append(f"\n{preset}: {m} - keypoints: offset-corrected {d:+.1f} mm, mean {e:+.1f} mm "
                             f"({'pfmocap better' if d < 0 else 'the peer better'} offset-corrected)")
    return "\n".join(lines), summary


def plot(results: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    presets = [p for p in PRESETS if any(r["preset"] == p for r in results)]
    fig, axes = plt.subplots(1, max(len(presets), 1), figsize=(6 * max(len(presets), 1), 3.8), squeeze=False)
    for ax, preset in zip(axes[0], presets):
        for method in METHODS:
            rs = [r for r in results if r["preset"] == preset and r["method"] == method]
            if not rs:
                continue
            e = np.array([r["per_frame_mm"] for r in rs], float)
            m = np.nanmean(e, axis=0)
            ax.plot(rs[0]["frames"], m, label=f"{method} ({np.nanmean(m):.0f} mm)")
        ax.axhline(100, color="k", lw=0.6, ls=":")
        ax.set_title(preset)
        ax.set_xlabel("frame")
        ax.set_ylabel("HumanEva error [mm]")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


@click.command("peers")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=Path("bench_peers"),
              show_default=True, help="Output folder (sessions are synthesized into OUT/sessions/).")
@click.option("--frames", type=int, default=60, show_default=True, help="Frames per synthesized session.")
@click.option("--fps", type=float, default=20.0, show_default=True,
              help="Frame rate of the sessions (the peer's 6 Hz filter needs more than 12 Hz).")
@click.option("--scale", type=float, default=1.0, show_default=True, help="Image downscale of the sessions.")
@click.option("--seeds", type=int, default=1, show_default=True, help="Tracker seeds per preset (the peer has none).")
@click.option("--budget", type=click.IntRange(min=1), default=None,
              help="pfmocap's evaluations per frame (default: pfmocap track's).")
@click.option("--keypoint-weight", type=float, default=10.0, show_default=True,
              help="[keypoints] weight of the pfmocap+keypoints method.")
@click.option("--presets", "presets", multiple=True, type=click.Choice(PRESETS), help="Default: all three.")
@click.option("--methods", "methods", multiple=True, type=click.Choice(METHODS), help="Default: all three.")
@click.option("--jobs", type=int, default=2, show_default=True, help="Worker processes (one thread each).")
def command(out_dir, frames, fps, scale, seeds, budget, keypoint_weight, presets, methods, jobs):
    """pfmocap vs a MediaPipe + triangulation pipeline (Pose2Sim's method) on synthetic sessions."""
    from pfmocap.bench._runs import preset_sessions, run_and_write
    from pfmocap.io.session import load_session
    from pfmocap.observe.person import PersonConfig, detect_session

    presets = presets or PRESETS
    methods = methods or METHODS
    out_dir.mkdir(parents=True, exist_ok=True)
    sessions = preset_sessions(out_dir, presets, frames, fps, scale)
    detector_s = {}
    if any(m != "pfmocap" for m in methods):  # the detections once, cached for every worker
        for p, sd in sessions.items():
            s = load_session(sd)
            t = time.perf_counter()
            detect_session(s, PersonConfig(), progress=False)
            detector_s[p] = (time.perf_counter() - t) / s.count
    tasks = [(sessions[p], out_dir / "runs" / f"{p}_{m}_s{s}", p, m, s, budget, keypoint_weight, 1)
             for p in presets for m in methods for s in (range(seeds) if m != "keypoints" else (0,))]
    def header(wall_s: float, partial: str | None) -> str:
        return (f"# pfmocap vs 2D keypoints + triangulation\n\nsessions: {', '.join(presets)} ({frames} frames "
                f"at {fps:g} Hz, image scale 1/{scale:g}); pfmocap budget "
                f"{budget or 'default'}; {seeds} seed(s); wall {wall_s:.0f} s; {jobs} "
                f"worker(s) x 1 thread{'' if partial is None else f'; PARTIAL: {partial}'}\n\n")

    def add_detector_time(r: dict) -> None:
        if r["method"] == "keypoints":  # the detector ran here (cached for the workers): add its time
            r["seconds_per_frame"] += detector_s.get(r["preset"], 0.0)

    click.echo(run_and_write(out_dir, _worker, tasks, jobs, "bench peers", header, summarize, plot,
                             adjust=add_detector_time))
    click.echo(f"\nwrote {out_dir / 'results.md'}, {out_dir / 'results.json'}, {out_dir / 'error_per_frame.png'}")
