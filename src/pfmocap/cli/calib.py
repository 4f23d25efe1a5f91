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
