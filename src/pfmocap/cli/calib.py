"""``pfmocap calib``: convert camera calibrations between formats and inspect them."""

from __future__ import annotations

import click

from pfmocap.errors import CalibrationError

_FORMAT_HELP = (
    "toml = anipose/Pose2Sim calibration.toml; humaneva = HumanEva .cal file or a folder of them; "
    "qualisys = Calib.qca.txt (read only); opencv = intri.yml + extri.yml (a folder or the intri.yml path)."
)
_FMT = click.Choice(["toml", "humaneva", "qualisys", "opencv"])


@click.group(help="Read, convert and inspect camera calibrations.\n\nFormats: " + _FORMAT_HELP)
def calib() -> None:
    pass


@calib.command()
@click.argument("src", type=click.Path(exists=True))
@click.argument("dst", type=click.Path())
@click.option("--from", "src_format", type=_FMT, default=None,
              help="Format of SRC (default: detected from the suffix or content).")
@click.option("--to", "dst_format", type=_FMT, default=None,
              help="Format of DST (default: from its suffix: .toml, .cal, .yml; no suffix = opencv folder).")
@click.option("--size", nargs=2, type=int, default=None, metavar="W H",
              help="Image size for formats that do not store it (HumanEva .cal: default 656 490).")
@click.option("--qualisys-raw-dist", is_flag=True,
              help="Take Qualisys distortion terms as written (default divides them by 64 like Pose2Sim).")
def convert(src, dst, src_format, dst_format, size, qualisys_raw_dist) -> None:
    """Convert the calibration SRC into DST (a folder of HumanEva .cal files is one rig).

    \b
    Examples:
      pfmocap calib convert Calib.qca.txt calibration.toml
      pfmocap calib convert humaneva/S1/Calibration_Data calib.toml --size 656 490
      pfmocap calib convert calibration.toml easymocap_calib/ --to opencv
    """
    from pfmocap.cameras.calibration import read_calibration, write_calibration

    try:
        rig = read_calibration(src, format=src_format, size=size, qualisys_divide_dist=not qualisys_raw_dist)
        written = write_calibration(dst, rig, format=dst_format)
    except CalibrationError as exc:
        raise click.ClickException(str(exc)) from None
    click.echo(f"{len(rig)} cameras ({', '.join(rig.names)}) -> {', '.join(str(p) for p in written)}")


@calib.command()
@click.argument("calib_path", metavar="CALIB", type=click.Path(exists=True))
@click.option("--from", "src_format", type=_FMT, default=None, help="Format of CALIB (default: detected).")
@click.option("--size", nargs=2, type=int, default=None, metavar="W H",
              help="Image size for formats that do not store it.")
@click.option("--check", is_flag=True,
              help="Sanity check: triangulate random points in front of the cameras from their "
                   "projections and report the reprojection / 3D error.")
def show(calib_path, src_format, size, check) -> None:
    """Print a table of the cameras of CALIB.

    Columns: name, image size, fx fy cx cy (px), camera centre (m, world) and distance to the
    centroid of all camera centres (m).
    """
    import numpy as np

    from pfmocap.cameras.calibration import read_calibration

    try:
        rig = read_calibration(calib_path, format=src_format, size=size)
    except CalibrationError as exc:
        raise click.ClickException(str(exc)) from None
    centers = rig.centers
    centroid = centers.mean(axis=0)
    w = max(4, *(len(n) for n in rig.names))
    click.echo(f"{'name':<{w}}  {'size':>10}  {'fx':>9} {'fy':>9} {'cx':>8} {'cy':>8}  "
               f"{'centre x':>8} {'y':>7} {'z':>7}  {'dist':>6}")
    for cam, c in zip(rig, centers):
        K = cam.K
        sz = f"{cam.size[0]}x{cam.size[1]}"
        click.echo(f"{cam.name:<{w}}  {sz:>10}  {K[0, 0]:9.2f} {K[1, 1]:9.2f} {K[0, 2]:8.2f} {K[1, 2]:8.2f}  "
                   f"{c[0]:8.3f} {c[1]:7.3f} {c[2]:7.3f}  {np.linalg.norm(c - centroid):6.3f}")
    click.echo(f"centroid of camera centres: ({centroid[0]:.3f}, {centroid[1]:.3f}, {centroid[2]:.3f}) m")
    if check:
        _sanity(rig, centroid)


@calib.command()
@click.argument("session_dir", metavar="SESSION", type=click.Path(exists=True, file_okay=False))
@click.option("--cache", "cache_dir", type=click.Path(file_okay=False), default=None,
              help="Folder of the session's caches (default SESSION/cache), as for track.")
@click.option("--frames", "frames", default=None, metavar="A:B",
              help="Frames whose landmarks enter, A:B (B exclusive; default: every frame).")
@click.option("--cameras", default=None, metavar="A,B",
              help="Cameras to refine (default: chosen, see above; with --fixed: every other camera).")
@click.option("--fixed", default=None, metavar="A,B",
              help="Cameras kept as calibrated (default: every camera not refined).")
@click.option("--min-gain", type=float, default=0.15, show_default=True,
              help="Without --cameras: refine a camera only if it lowers the mean residual by this "
                   "fraction.")
@click.option("--roll", is_flag=True,
              help="Also turn cameras about their optical axes (default: pan and tilt only; one "
                   "person near the image centre hardly shows a roll).")
@click.option("--translation", is_flag=True,
              help="Also refine the camera centres (needs a subject moving through the volume).")
@click.option("--select-px", type=float, default=40.0, show_default=True,
              help="Observations farther than this from their triangulated landmark are left out.")
@click.option("--output", "output", type=click.Path(dir_okay=False), default=None,
              help="Write the refined calibration here instead of into the session.")
@click.option("--dry-run", is_flag=True, help="Only print the residuals; write nothing.")
def refine(session_dir, cache_dir, frames, cameras, fixed, min_gain, roll, translation, select_px, output,
           dry_run) -> None:
    """Refine the camera extrinsics of SESSION from the subject's detected landmarks.

    The person detector's 2D landmarks (cached, as track uses them) are triangulated robustly
    in every frame; the refined cameras' pan and tilt (with --roll also the roll, with
    --translation also their centres)
    and the landmarks' 3D positions are then adjusted together to minimize the pixel error (a
    small bundle adjustment; intrinsics and distortion kept; pfmocap.cameras.refine).

    \b
    Which cameras (without --cameras / --fixed): greedily the camera whose refinement, the
    others fixed, lowers the mean residual most, while it lowers it by --min-gain, keeping two
    cameras fixed (they fix the world frame: with every camera free the subject drifted 5 cm
    on the Pose2Sim demo). When no camera qualifies, nothing is written. Prints each step's
    candidates, then per camera the residual before and after and how far it turned.

    Unless --output or --dry-run: SESSION/calibration.toml is replaced by the refined one, and
    the one it replaces is kept as SESSION/calibration.unrefined.toml (the first time only: a
    second refinement starts from the refined file and still keeps the original). The refined
    file's [metadata] records the residuals. Caches stay valid (the person detections and masks
    do not depend on the calibration); track into a new OUT.
    """
    import shutil
    from pathlib import Path

    from pfmocap.cameras.calibration import write_calibration_toml
    from pfmocap.cameras.refine import choose_cameras, refine_extrinsics
    from pfmocap.cli.segment import parse_range, select_frames
    from pfmocap.errors import SessionError
    from pfmocap.io.session import load_session
    from pfmocap.observe.person import PersonConfig, detect_session

    def names(text):
        return None if text is None else [n.strip() for n in text.split(",") if n.strip()]

    try:
        session = load_session(session_dir, cache_dir=cache_dir)
    except (SessionError, CalibrationError) as exc:
        raise click.ClickException(str(exc)) from None
    rng = parse_range(frames, "--frames")
    idx = select_frames(session.frame_indices, rng)
    lm = detect_session(session, PersonConfig(), frames=idx, progress=True)
    rig, C = session.rig, len(session.rig)
    uv, vis = lm.landmarks.reshape(C, -1, 2), lm.visibility.reshape(C, -1)
    try:
        fixed_names, refine_names = names(fixed), names(cameras)
        if fixed_names is None and refine_names is None:
            choice = choose_cameras(rig, uv, vis, min_gain=min_gain, translation=translation, roll=roll,
                                    select_px=select_px)
            click.echo(f"mean residual with no camera refined: {choice.baseline_px:.2f} px")
            for k, step in enumerate(choice.steps):
                cand = ", ".join(f"{n} {v:.2f}" for n, v in step.items())
                click.echo(f"step {k + 1}: refining one more camera gives (px) {cand}")
            if not choice.cameras:
                click.echo(f"no camera lowers the mean residual by {100 * min_gain:g} %: the calibration "
                           "agrees with the detections; nothing written")
                return
            refine_names = list(choice.cameras)
            click.echo(f"refining {', '.join(refine_names)} (--cameras / --fixed to choose)")
        res = refine_extrinsics(rig, uv, vis, cameras=refine_names, fixed=fixed_names or (),
                                translation=translation, roll=roll, select_px=select_px)
    except CalibrationError as exc:
        raise click.ClickException(f"{session.root}: {exc}") from None
    w = max(6, *(len(n) for n in rig.names))
    click.echo(f"{len(idx)} frames, {res.points} landmarks seen by >= 2 cameras; gauge: {res.gauge}")
    click.echo(f"{'camera':<{w}}  {'obs':>6}  {'before px':>9}  {'after px':>8}  {'offset before (x, y)':>21}  "
               f"{'turned deg':>10}  {'moved m':>7}")
    for c, n in enumerate(rig.names):
        ob = res.offset_before_px[c]
        mark = "" if n in res.refined else "  (fixed)"
        click.echo(f"{n:<{w}}  {int(res.observations[c]):>6}  {res.before_px[c]:9.2f}  {res.after_px[c]:8.2f}  "
                   f"{f'({ob[0]:+.1f}, {ob[1]:+.1f})':>21}  {res.rotation_deg[c]:10.3f}  "
                   f"{res.center_shift_m[c]:7.3f}{mark}")
    if dry_run:
        click.echo("dry run: nothing written")
        return
    meta = {"adjusted": True, "error": float(max(res.after_px)), "refined_by": "pfmocap calib refine",
            "refined_frames": f"{int(idx[0])}..{int(idx[-1])} ({len(idx)})", **res.as_dict()}
    if output is not None:
        dst = write_calibration_toml(output, res.rig, metadata=meta)
    else:
        root = Path(session.root)
        keep = root / "calibration.unrefined.toml"
        if not keep.exists():
            shutil.copy2(root / "calibration.toml", keep)
        meta["unrefined"] = keep.name
        dst = write_calibration_toml(root / "calibration.toml", res.rig, metadata=meta)
        click.echo(f"the calibration it replaces: {keep}")
    click.echo(f"refined calibration: {dst}")


def _sanity(rig, centroid) -> None:
    """Triangulate points near the rig centroid seen by the cameras and report the errors."""
    import numpy as np

    rng = np.random.default_rng(0)
    spread = max(0.25, 0.25 * float(np.median(np.linalg.norm(rig.centers - centroid, axis=1))))
    X = centroid + rng.uniform(-spread, spread, size=(200, 3))
    uv, z = rig.project_with_depth(X)
    W = np.array([c.size[0] for c in rig])[:, None]
    H = np.array([c.size[1] for c in rig])[:, None]
    valid = (z > 0) & (uv[..., 0] >= -0.5) & (uv[..., 0] < W - 0.5) & (uv[..., 1] >= -0.5) & (uv[..., 1] < H - 0.5)
    Xt = rig.triangulate(uv, valid)
    seen = np.isfinite(Xt[:, 0])
    if not np.any(seen):
        click.echo("check: no random point near the centroid is seen by two cameras")
        return
    err3 = np.linalg.norm(Xt[seen] - X[seen], axis=1)
    rep = rig.reprojection_error(Xt[seen], uv[:, seen], valid[:, seen])
    click.echo(f"check: {int(seen.sum())}/{len(X)} points near the centroid seen by >= 2 cameras; "
               f"3D error max {err3.max():.2e} m, reprojection max {np.nanmax(rep):.2e} px")


__all__ = ["calib"]
