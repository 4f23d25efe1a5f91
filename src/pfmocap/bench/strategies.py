"""``pfmocap bench strategies``: sampling strategies at equal evaluation budgets (paper Fig. 3).

On a synthetic HumanEva-like session (humaneva rig, lab scene, a CMU walk when the shared
mocap data is present, else the built-in walk; >= 100 frames at 60 Hz), every configuration
below is tracked with several seeds at the same per-frame budget of score evaluations (each
strategy plans its particles per layer and layers from it; the table shows them):

* reduced DOF: ``sir``, ``apf`` (constant / variance / covariance diffusion), ``ps``, ``hierarchical``
* full DOF: ``apf`` (covariance), ``ps``, ``hierarchical``
* reduced DOF: ``hierarchical`` with the body size from the joints alone (``[size] frames = 0``:
  no silhouette size search, :mod:`pfmocap.tracking.sizing`)
* reduced DOF: ``hierarchical`` at a quarter of the budget
* reduced DOF: ``hierarchical`` with the likelihood engine varied (results must equal the
  default's where only speed changes): every layer rendered in full (``engine.incremental =
  false``, today's naive-by-parts baseline), the torso stage on 1/2 and 1/4 masks
  (``engine.torso_scale``) and with the low-detail mesh (``engine.torso_mesh``, alone and on
  1/2 masks)

(``--preset kitchen-reach --fps 12``: the kitchen reach instead, e.g. with ``--only hierarchical
--only ps``) and the HumanEva error (mean over joints per frame; mean, median, offset-corrected, lost
fraction over frames) is reported as mean +- std over seeds, with the median seconds per
frame, the same in renders of the naive cv2 path (one camera, one pose, on the session's first
frame: timed in each worker right after its run, under the same load), the seconds per frame of
each stage (io, prepare, fk, render, sampling; :attr:`pfmocap.tracking.tracker.TrackResult.stage_seconds`),
and per body part (torso, each arm, each leg: mean error and mean offset) with each seed's
mean. Writes ``results.md`` (tables), ``results.json`` (with each run's per-joint mean errors,
``per_joint_mm``, and per-joint mean offsets, ``per_joint_offset_mm``) and ``error_per_frame.png``.
Runs go in parallel worker processes with ``--jobs``, each with ``PFMOCAP_THREADS`` numba
threads (``pfmocap --threads N``; default one).
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import click
import numpy as np

#: CMU subject 2 walk (02_01) on the iClone rig, 60 fps, T-pose first (the shared mocap data).
CMU_WALK = Path(__file__).resolve().parents[3] / ".." / "shared" / "data" / "mocap" / "cmu" / "iclone_002_01.bvh"


@dataclass(frozen=True)
class BenchRun:
    """One tracked configuration."""

    name: str
    strategy: str
    dof: str
    budget_factor: float = 1.0
    overrides: tuple = ()
    engine: tuple = ()  # (key, value) pairs of tracking.config.EngineConfig
    size: tuple = ()  # (key, value) pairs of tracking.config.SizeConfig


def default_runs() -> list[BenchRun]:
    """The paper's comparison, most informative first (partial results stay meaningful)."""
    return [
        BenchRun("hierarchical", "hierarchical", "reduced"),
        BenchRun("ps", "ps", "reduced"),
        BenchRun("hierarchical joints size", "hierarchical", "reduced", size=(("frames", 0),)),
        BenchRun("apf-covariance", "apf", "reduced", overrides=(("variant", "covariance"),)),
        BenchRun("apf-constant", "apf", "reduced", overrides=(("variant", "constant"),)),
        BenchRun("apf-variance", "apf", "reduced", overrides=(("variant", "variance"),)),
        BenchRun("sir", "sir", "reduced"),
        BenchRun("hierarchical full", "hierarchical", "full"),
        BenchRun("ps full", "ps", "full"),
        BenchRun("apf-covariance full", "apf", "full", overrides=(("variant", "covariance"),)),
        BenchRun("hierarchical 1/4 budget", "hierarchical", "reduced", budget_factor=0.25),
        BenchRun("hierarchical full render", "hierarchical", "reduced", engine=(("incremental", False),)),
        BenchRun("hierarchical torso 1/2", "hierarchical", "reduced", engine=(("torso_scale", 2),)),
        BenchRun("hierarchical torso 1/4", "hierarchical", "reduced", engine=(("torso_scale", 4),)),
        BenchRun("hierarchical torso low mesh", "hierarchical", "reduced", engine=(("torso_mesh", "low"),)),
        BenchRun("hierarchical torso low mesh 1/2", "hierarchical", "reduced",
                 engine=(("torso_mesh", "low"), ("torso_scale", 2))),
    ]


def _slug(name: str) -> str:
    return name.replace(" ", "_").replace("/", "-")


def run_config(run: BenchRun, seed: int, budget: int):
    """TrackConfig of one benchmark run."""
    from pfmocap._config import override
    from pfmocap.tracking.config import OutputConfig, TrackConfig

    cfg = TrackConfig(strategy=run.strategy, dof=run.dof, budget=max(100, round(budget * run.budget_factor)),
                      seed=seed, output=OutputConfig(overlays=False))
    if run.overrides:
        cfg = override(cfg, {run.strategy: dict(run.overrides)}, where=run.name)
    if run.engine:
        cfg = override(cfg, {"engine": dict(run.engine)}, where=run.name)
    if run.size:
        cfg = override(cfg, {"size": dict(run.size)}, where=run.name)
    return cfg


def joint_errors(pred, gt) -> dict:
    """Per joint (mm, lists in :data:`pfmocap.io.joints.JOINT_NAMES` order): ``mean`` error,
    ``corrected`` (after removing the joint's mean offset over the frames) and ``systematic``
    (their difference: what a body of other proportions, or another joint definition, costs).

    Parameters
    ----------
    pred, gt : (F, 15, 3) float, metres, the same frames (NaN = unknown)
    """
    d = (np.asarray(pred, float) - np.asarray(gt, float)) * 1000.0
    ok = np.all(np.isfinite(d), axis=2)
    dz = np.where(ok[..., None], d, 0.0)
    n = np.maximum(ok.sum(axis=0), 1)
    off = dz.sum(axis=0) / n[:, None]
    mean = np.where(ok, np.linalg.norm(dz, axis=2), 0.0).sum(axis=0) / n
    corr = np.where(ok, np.linalg.norm(dz - off, axis=2), 0.0).sum(axis=0) / n
    return {"mean": mean.tolist(), "corrected": corr.tolist(), "systematic": (mean - corr).tolist()}


def _worker(args):
    """Track one (run, seed) in a worker process; returns per-frame errors and timing."""
    session_dir, out_dir, run, seed, budget, threads = args
    os.environ["PFMOCAP_THREADS"] = str(threads)
    from pfmocap._threads import configure_threads
    from pfmocap.evaluate import humaneva_error
    from pfmocap.io.session import load_session
    from pfmocap.tracking.tracker import Tracker

    configure_threads(threads)
    session = load_session(session_dir)
    cfg = run_config(run, seed, budget)
    t0 = time.perf_counter()
    tracker = Tracker(session, out_dir, cfg)
    res = tracker.run(progress=False, restart=True)
    wall = time.perf_counter() - t0
    naive_s = naive_render_seconds(session)  # in this worker, right after its run: the same load
    gt = session.groundtruth
    ev = humaneva_error(res.joints, gt.positions, pred_frames=res.frames, gt_frames=gt.frames)
    rows = np.searchsorted(gt.frames, res.frames)
    per_joint = {n: float(v) for n, v in zip(ev.joint_names, ev.per_joint)}
    offset = {n: float(np.linalg.norm(o)) for n, o in zip(ev.joint_names, ev.joint_offset)}
    return {"name": run.name, "seed": seed, "frames": res.frames.tolist(),
            "per_frame_mm": np.asarray(ev.per_frame).tolist(), "mean_mm": ev.mean,
            "median_mm": ev.median, "offset_corrected_mm": ev.offset_corrected,
            "lost_fraction": ev.lost_fraction, "seconds_per_frame": res.seconds_per_frame,
            "systematic_mm": ev.mean - ev.offset_corrected, "joints_mm": joint_errors(res.joints, gt.positions[rows]),
            "wall_s": wall, "budget": cfg.budget, "particles": tracker.plan.particles,
            "layers": tracker.plan.layers, "dof": run.dof, "strategy": run.strategy,
            "naive_s_per_render": naive_s,
            "stage_s_per_frame": {k: v / max(1, len(res.frames)) for k, v in res.stage_seconds.items()},
            "per_joint_mm": per_joint, "per_joint_offset_mm": offset}


#: body parts of the per-part table (HumanEva joint names)
PARTS = {"torso": ("pelvis", "thorax", "head"), "left arm": ("l_shoulder", "l_elbow", "l_wrist"),
         "right arm": ("r_shoulder", "r_elbow", "r_wrist"), "left leg": ("l_hip", "l_knee", "l_ankle"),
         "right leg": ("r_hip", "r_knee", "r_ankle")}


def part_table(results: list[dict], runs: list[BenchRun]) -> str:
    """Markdown: per configuration the mean error of each body part (mean over its joints and the
    seeds; in brackets the mean offset, the systematic part) and each seed's mean error."""
    lines = ["| configuration | " + " | ".join(PARTS) + " | mean per seed [mm] |",
             "|---|" + "---|" * len(PARTS) + "---|"]
    for run in runs:
        rs = [r for r in results if r["name"] == run.name]
        if not rs:
            continue
        cells = []
        for joints in PARTS.values():
            err = np.mean([[r["per_joint_mm"][j] for j in joints] for r in rs])
            off = np.mean([[r["per_joint_offset_mm"][j] for j in joints] for r in rs])
            cells.append(f"{err:.1f} ({off:.1f})")
        seeds = " / ".join(f"{r['mean_mm']:.1f}" for r in sorted(rs, key=lambda r: r["seed"]))
        lines.append(f"| {run.name} | " + " | ".join(cells) + f" | {seeds} |")
    return "\n".join(lines)


def naive_render_seconds(session, poses: int = 4, repeats: int = 3) -> float:
    """Seconds per render (one pose, one camera) of the naive cv2 path (a filled polygon per
    triangle + XOR) on the session's first frame, with the default body: the unit in which
    the tracker's seconds per frame are also quoted (robust to a shared, loaded machine)."""
    from pfmocap.body import BodySize, make_skeleton
    from pfmocap.observe.silhouette import ObservationFrame, silhouette_errors_naive
    from pfmocap.tracking.frames import ObservationSource, model_cameras, world_to_model
    from pfmocap.tracking.scoring import BodyModel

    sk = make_skeleton("reduced")
    body = BodyModel.build(sk, BodySize.from_height(1.75))
    cams = model_cameras(session.rig, world_to_model(session.up))
    src = ObservationSource(session, "segment")
    obs = ObservationFrame.build(src.foreground(int(session.frame_indices[0])), src.blocking.mask)
    rng = np.random.default_rng(0)
    q = np.clip(np.array(sk.default, float) + rng.normal(0, 0.05, (poses, sk.n_dofs)), sk.lower, sk.upper)
    wv = body.vertices(q)
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        silhouette_errors_naive(wv, body.mesh.triangles, cams, obs)
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)) / (poses * cams.n)


STAGES = ("io", "prepare", "fk", "render", "sampling")


def summarize(results: list[dict], runs: list[BenchRun], naive_s: float | None = None) -> tuple[str, dict]:
    """Markdown table (mean +- std over seeds) and a JSON-friendly summary. s/frame in naive
    renders: each run's own ``naive_s_per_render`` (timed in its worker right after it, under
    the same load), else ``naive_s`` (seconds per naive render, :func:`naive_render_seconds`)."""
    lines = [("| configuration | DOF | budget | particles x layers | mean [mm] | median [mm] | offset-corr. [mm] "
              "| systematic [mm] | lost [%] "
              "| s/frame | naive renders/frame | s/frame io / prepare / fk / render / sampling | seeds |"),
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    summary = {}
    for run in runs:
        rs = [r for r in results if r["name"] == run.name]
        if not rs:
            continue

        def ms(key, scale=1.0, rs=rs):
            v = np.array([r[key] for r in rs], float) * scale
            return float(v.mean()), float(v.std())

        s = {k: ms(k) for k in ("mean_mm", "median_mm", "offset_corrected_mm")}
        s["systematic_mm"] = ms("systematic_mm") if all("systematic_mm" in r for r in rs) else (np.nan, np.nan)
        if all("joints_mm" in r for r in rs):  # per joint, mean over seeds
            s["joint_systematic_mm"] = np.mean([r["joints_mm"]["systematic"] for r in rs], axis=0).tolist()
        s["lost_pct"] = ms("lost_fraction", 100.0)
        s["seconds_per_frame"] = float(np.median([r["seconds_per_frame"] for r in rs]))
        own = [r["seconds_per_frame"] / r["naive_s_per_render"] for r in rs if r.get("naive_s_per_render")]
        s["naive_renders_per_frame"] = (float(np.median(own)) if own else
                                        s["seconds_per_frame"] / naive_s if naive_s else float("nan"))
        s["stage_s_per_frame"] = {k: float(np.median([r.get("stage_s_per_frame", {}).get(k, np.nan) for r in rs]))
                                  for k in STAGES}
        s["budget"] = rs[0]["budget"]
        s["particles_x_layers"] = f"{rs[0]['particles']} x {rs[0]['layers']}"
        s["dof"] = rs[0]["dof"]
        s["seeds"] = len(rs)
        summary[run.name] = s
        lines.append(
            f"| {run.name} | {s['dof']} | {s['budget']} | {s['particles_x_layers']} "
            f"| {s['mean_mm'][0]:.1f} ± {s['mean_mm'][1]:.1f} "
            f"| {s['median_mm'][0]:.1f} ± {s['median_mm'][1]:.1f} "
            f"| {s['offset_corrected_mm'][0]:.1f} ± {s['offset_corrected_mm'][1]:.1f} "
            f"| {s['systematic_mm'][0]:.1f} ± {s['systematic_mm'][1]:.1f} "
            f"| {s['lost_pct'][0]:.1f} ± {s['lost_pct'][1]:.1f} | {s['seconds_per_frame']:.2f} "
            f"| {s['naive_renders_per_frame']:.0f} "
            f"| {' / '.join(format(s['stage_s_per_frame'][k], '.3f') for k in STAGES)} | {s['seeds']} |")
    per_joint = [n for n in summary if "joint_systematic_mm" in summary[n]]
    if per_joint:
        from pfmocap.io.joints import JOINT_NAMES

        lines += ["", "Systematic part per joint (mean minus offset-corrected, mm, mean over seeds):", "",
                  "| configuration | " + " | ".join(JOINT_NAMES) + " |", "|---" * (len(JOINT_NAMES) + 1) + "|"]
        lines += [f"| {n} | " + " | ".join(f"{v:.0f}" for v in summary[n]["joint_systematic_mm"]) + " |"
                  for n in per_joint]
    return "\n".join(lines), summary


def plot(results: list[dict], runs: list[BenchRun], path: Path) -> None:
    from pfmocap.viz.plots import plot_error_per_frame

    series = {}
    for run in runs:
        rs = [r for r in results if r["name"] == run.name]
        if rs:
            errs = np.array([r["per_frame_mm"] for r in rs], float)
            series[run.name] = (np.array(rs[0]["frames"]), errs.mean(axis=0), errs.std(axis=0))
    plot_error_per_frame(path, series, title="HumanEva error per frame (mean ± std over seeds)")


@click.command("strategies")
@click.option("--session", "session_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Session to track (default: synthesize --preset into OUT/session).")
@click.option("--preset", "preset_name", type=click.Choice(["humaneva-walk", "kitchen-reach"]),
              default="humaneva-walk", show_default=True,
              help="Session to synthesize without --session (humaneva-walk: the CMU walk when the shared "
                   "mocap data is there).")
@click.option("--fps", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Frame rate of the synthesized session [default: the preset's, 60].")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=Path("bench_out"),
              show_default=True, help="Output folder.")
@click.option("--frames", type=click.IntRange(min=1), default=100, show_default=True,
              help="Frames of the synthesized session.")
@click.option("--seeds", type=int, default=3, show_default=True, help="Seeds per configuration.")
@click.option("--budget", type=click.IntRange(min=100), default=8000, show_default=True,
              help="Score evaluations per frame of every configuration (x its budget factor).")
@click.option("--only", multiple=True, help="Run only these configuration names (repeatable).")
@click.option("--jobs", type=int, default=2, show_default=True, help="Worker processes (PFMOCAP_THREADS threads each, default 1).")
def command(session_dir, preset_name, fps, out_dir, frames, seeds, budget, only, jobs):
    """Compare sampling strategies at equal budgets; write results.md, results.json, a PNG."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from pfmocap._progress import progress_bar
    from pfmocap.io.session import load_session
    from pfmocap.observe.segment import segment_session

    out_dir.mkdir(parents=True, exist_ok=True)
    if session_dir is None:
        from pfmocap.synth import generate, preset

        session_dir = out_dir / "session"
        if not (session_dir / "session.toml").exists():
            cfg = preset(preset_name, frames=frames)
            if fps is not None:
                cfg = dataclasses.replace(cfg, fps=fps)
            if preset_name == "humaneva-walk" and CMU_WALK.is_file():  # the real CMU walk (subject 2)
                cfg = dataclasses.replace(cfg, bvh=str(CMU_WALK), bvh_skip=1)
            click.echo(f"synthesizing the {preset_name} session ({frames} frames at {cfg.fps:g} fps, motion "
                       f"{cfg.bvh or cfg.motion}) -> {session_dir}")
            generate(session_dir, cfg, progress=True)
    session = load_session(session_dir)
    if session.groundtruth is None:
        raise click.ClickException(f"{session_dir}: needs groundtruth/joints.csv")
    segment_session(session, progress=True)  # masks cached once, shared by every worker
    naive_s = naive_render_seconds(session)
    runs = [r for r in default_runs() if not only or r.name in only]
    # seed-major order: every configuration has one seed before any has two
    threads = int(os.environ.get("PFMOCAP_THREADS") or 1)  # per worker (`pfmocap --threads N`)
    tasks = [(session_dir, out_dir / "runs" / f"{_slug(r.name)}_s{s}", r, s, budget, threads)
             for s in range(seeds) for r in runs]
    results = []
    t0 = time.perf_counter()

    def write(final: bool) -> str:
        table, summary = summarize(results, runs, naive_s)
        header = (f"# Sampling strategies at equal budgets\n\nsession: {session_dir} "
                  f"({len(session.frame_indices)} frames, {len(session.camera_names)} cameras, "
                  f"{session.fps:g} fps); budget {budget} evaluations per frame; "
                  f"{seeds} seeds; wall {time.perf_counter() - t0:.0f} s; {jobs} worker(s) x {threads} thread(s); "
                  f"naive cv2 render {naive_s * 1e3:.2f} ms in the main process before the runs (naive "
                  f"renders/frame: each run's own, timed in its worker after it)"
                  f"{'' if final else f'; PARTIAL: {len(results)} of {len(tasks)} runs'}\n\n")
        table += "\n\nPer body part: mean error [mm] over its joints and the seeds (mean offset, the " \
                 "systematic part)\n\n" + part_table(results, runs)
        (out_dir / "results.md").write_text(header + table + "\n")
        (out_dir / "results.json").write_text(json.dumps({"summary": summary, "runs": results,
                                                          "naive_s_per_render": naive_s}, indent=1))
        plot(results, runs, out_dir / "error_per_frame.png")
        return header + table

    with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as ex:
        futures = [ex.submit(_worker, t) for t in tasks]
        for fut in progress_bar(as_completed(futures), total=len(tasks), desc="bench strategies"):
            results.append(fut.result())
            write(final=False)  # an interrupted benchmark keeps what it measured
    click.echo(write(final=True))
    click.echo(f"\nwrote {out_dir / 'results.md'}, {out_dir / 'results.json'}, {out_dir / 'error_per_frame.png'}")
