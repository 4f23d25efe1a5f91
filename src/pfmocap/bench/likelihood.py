"""``pfmocap bench likelihood``: silhouette likelihood, reference vs naive vs fast path.

One run on one machine: a 4-camera HumanEva-like rig (656x490, cameras ~3.7 m from the
person), the 38-DOF reduced body of ``pfmocap.body`` (stand-in convex parts if it is not
importable), P particles x L layers x C cameras renders against the silhouette of a
perturbed pose. The fast path (fold edges + bit rows, ``topology=``) and the older hull
path are timed in the same run, 1 and 2 threads; a serial breakdown of the fast path
(projection / triangle orientations / fold-edge extents / bit rows + popcount) follows.
The slow paths are timed on a subset and reported per render.
"""

from __future__ import annotations

import json
import time

import click
import numpy as np


def _body(rng: np.random.Generator, n_particles: int):
    """(world vertices of the particles (P, V, 3), of the observed pose (1, V, 3), part_ranges, triangles, label)."""
    try:
        from pfmocap.body import (
            BodySize,
            build_mesh,
            forward_kinematics,
            make_skeleton,
            posed_vertices,
        )
    except ImportError:
        from pfmocap.render.synthetic import random_poses, standin_body

        v, pr, tri = standin_body()
        wv = random_poses(rng, v, pr, n_particles + 1, sigma_root=0.05)
        return wv[1:], wv[:1], pr, tri, f"stand-in body ({len(pr)} parts, V={len(v)}, T={len(tri)})"
    sk = make_skeleton("reduced")
    size = BodySize.from_height(1.75)
    mesh = build_mesh(sk, size)
    base = np.array(sk.default, dtype=float)
    z0 = posed_vertices(mesh, forward_kinematics(sk, size, base[None]))[0, :, 2].min()
    base[list(sk.dof_names).index("root_tz")] -= z0  # feet on the floor z = 0
    std = np.asarray(sk.std_per_frame(25.0))
    truth = np.clip(base + rng.normal(0, 3 * std), sk.lower, sk.upper)
    poses = np.clip(truth + rng.normal(0, 2 * std, (n_particles, len(base))), sk.lower, sk.upper)
    t0 = time.perf_counter()
    wv = posed_vertices(mesh, forward_kinematics(sk, size, poses))
    fk_s = time.perf_counter() - t0
    wt = posed_vertices(mesh, forward_kinematics(sk, size, truth[None]))
    label = (f"pfmocap.body reduced ({len(sk.dof_names)} DOF, {mesh.n_parts} parts, V={mesh.n_vertices}, "
             f"T={len(mesh.triangles)}); FK+posed_vertices {fk_s * 1e3:.1f} ms for {n_particles} poses (not timed below)")
    return wv, wt, np.asarray(mesh.part_ranges), np.asarray(mesh.triangles), label


def _median_time(fn, repeats: int) -> float:
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def run(particles: int = 800, layers: int = 10, repeats: int = 3, naive_poses: int = 10,
        reference_poses: int = 1, size=(656, 490), threads=(1, 2), seed: int = 0,
        breakdown_poses: int = 200) -> dict:
    """Run the benchmark and return the measured numbers (microseconds per render)."""
    import numba

    from pfmocap.observe.silhouette import (
        ObservationFrame,
        silhouette_errors,
        silhouette_errors_naive,
        silhouette_errors_reference,
    )
    from pfmocap.render import render_masks
    from pfmocap.render.spans import PartTopology
    from pfmocap.render.synthetic import ring_rig

    rng = np.random.default_rng(seed)
    cams = ring_rig(4, radius=3.7, height=1.6, size=size, focal=760.0 * size[0] / 656, rng=rng)
    wv, wt, pr, tri, label = _body(rng, particles)
    t0 = time.perf_counter()
    topo = PartTopology.build(tri, pr, wv.shape[1])
    fg = render_masks(wt, pr, cams, topology=topo)[0]
    obs = ObservationFrame.build(fg)
    obs.bits  # noqa: B018  (bit rows, prepared once per frame)
    silhouette_errors(wv[:2], pr, cams, obs, topology=topo)
    silhouette_errors(wv[:2], pr, cams, obs)
    compile_s = time.perf_counter() - t0
    C = cams.n
    out: dict = {"body": label, "size": list(size), "cameras": C, "particles": particles, "layers": layers,
                 "renders": particles * layers * C, "compile_or_cache_load_s": compile_s,
                 "foreground_fraction": float(fg.mean())}

    # fast paths: P particles x L layers, every camera; projection included, FK excluded
    max_threads = numba.config.NUMBA_NUM_THREADS
    paths = {"fast": {"topology": topo}, "hull": {}}
    timed = {k: {} for k in paths}
    for n in sorted({min(t, max_threads) for t in threads}):
        numba.set_num_threads(n)
        for name, kw in paths.items():
            silhouette_errors(wv, pr, cams, obs, **kw)  # warm
            timed[name][n] = _median_time(
                lambda kw=kw: [silhouette_errors(wv, pr, cams, obs, **kw) for _ in range(layers)], repeats)
    numba.set_num_threads(max_threads)
    fast = timed["fast"]
    n_best = max(fast)
    out["fast_s_total"] = {str(k): v for k, v in fast.items()}
    out["fast_us_per_render_by_threads"] = {str(k): v / out["renders"] * 1e6 for k, v in fast.items()}
    out["fast_threads"] = n_best
    out["fast_us_per_render"] = fast[n_best] / out["renders"] * 1e6
    out["hull_s_total"] = {str(k): v for k, v in timed["hull"].items()}
    out["hull_us_per_render_by_threads"] = {str(k): v / out["renders"] * 1e6 for k, v in timed["hull"].items()}
    out["hull_us_per_render"] = timed["hull"][n_best] / out["renders"] * 1e6
    out["speedup_vs_hull"] = out["hull_us_per_render"] / out["fast_us_per_render"]
    e_fast = silhouette_errors(wv, pr, cams, obs, topology=topo)
    e_hull = silhouette_errors(wv, pr, cams, obs)
    out["hull_differs_from_fast_renders"] = int(np.count_nonzero(e_fast != e_hull))

    # serial breakdown of the fast path (cumulative stages, differences quoted)
    from pfmocap.observe import _kernels

    cs = cams.scaled(obs.scale)
    sub_b = wv[:breakdown_poses]
    stage_out = np.zeros((len(sub_b), C, 2), np.int64)
    args = (sub_b, pr, *topo.kernel_args(), cs.K, cs.dist, cs.R, cs.t, cs.size, 0.05, obs.bits, stage_out)
    names = ("projection", "triangle orientations", "fold-edge row extents", "bit rows + popcount")
    cum = []
    for st in range(4):
        _kernels.breakdown_kernel(st, *args)
        cum.append(_median_time(lambda st=st: _kernels.breakdown_kernel(st, *args), repeats)
                   / (len(sub_b) * C) * 1e6)
    out["breakdown_us_per_render"] = {nm: cum[i] - (cum[i - 1] if i else 0.0) for i, nm in enumerate(names)}
    out["breakdown_total_us_per_render"] = cum[-1]
    want = stage_out[:, :, 0] + obs.count_fb[None] - 2 * stage_out[:, :, 1]
    out["breakdown_equals_fast"] = bool(np.array_equal(want, e_fast[:breakdown_poses]))

    # slow paths on subsets, per render
    sub = wv[:naive_poses]
    naive_s = _median_time(lambda: silhouette_errors_naive(sub, tri, cams, obs), repeats)
    out["naive_subset_renders"] = len(sub) * C
    out["naive_us_per_render"] = naive_s / (len(sub) * C) * 1e6
    subr = wv[:reference_poses]
    t0 = time.perf_counter()
    ref = silhouette_errors_reference(subr, pr, tri, cams, obs)
    ref_s = time.perf_counter() - t0
    out["reference_subset_renders"] = len(subr) * C
    out["reference_us_per_render"] = ref_s / (len(subr) * C) * 1e6
    out["fast_equals_reference_on_subset"] = bool(np.array_equal(ref, e_fast[:reference_poses]))
    out["hull_equals_reference_on_subset"] = bool(np.array_equal(ref, e_hull[:reference_poses]))
    out["speedup_vs_naive"] = out["naive_us_per_render"] / out["fast_us_per_render"]
    out["speedup_vs_reference"] = out["reference_us_per_render"] / out["fast_us_per_render"]
    return out


@click.command("likelihood")
@click.option("--particles", default=800, show_default=True)
@click.option("--layers", default=10, show_default=True)
@click.option("--repeats", default=3, show_default=True, help="Timed repeats (median quoted).")
@click.option("--naive-poses", default=10, show_default=True, help="Poses of the naive subset.")
@click.option("--reference-poses", default=1, show_default=True, help="Poses of the reference subset.")
@click.option("--size", default="656x490", show_default=True, help="Image WIDTHxHEIGHT.")
@click.option("--breakdown-poses", default=200, show_default=True, help="Poses of the serial breakdown.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def command(particles, layers, repeats, naive_poses, reference_poses, size, breakdown_poses, as_json) -> None:
    """Time the silhouette error: reference (dense per-triangle), naive (cv2.fillConvexPoly per
    triangle + XOR), fast (numba, fold edges + bit rows) and the older hull path, 1 vs 2 threads."""
    try:
        w, h = (int(v) for v in size.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"expected WIDTHxHEIGHT, got {size!r}", param_hint="--size") from None
    r = run(particles, layers, repeats, naive_poses, reference_poses, (w, h), breakdown_poses=breakdown_poses)
    if as_json:
        click.echo(json.dumps(r))
        return
    click.echo(f"body: {r['body']}")
    click.echo(f"{r['cameras']} cameras {w}x{h}, {r['particles']} particles x {r['layers']} layers x "
               f"{r['cameras']} cameras = {r['renders']} renders; foreground {100 * r['foreground_fraction']:.1f}% of pixels")
    click.echo(f"numba compile / cache load: {r['compile_or_cache_load_s']:.2f} s (excluded)")
    click.echo(f"{'path':<28} {'us/render':>10} {'x fast':>8}")
    click.echo(f"{'reference (numpy, dense)':<28} {r['reference_us_per_render']:>10.1f} "
               f"{r['speedup_vs_reference']:>8.0f}   ({r['reference_subset_renders']} renders, extrapolated)")
    click.echo(f"{'naive (cv2 per triangle)':<28} {r['naive_us_per_render']:>10.1f} "
               f"{r['speedup_vs_naive']:>8.0f}   ({r['naive_subset_renders']} renders, median of {repeats}, extrapolated)")
    for n, us in r["hull_us_per_render_by_threads"].items():
        ratio = us / r["fast_us_per_render_by_threads"][n]
        click.echo(f"{'hull (old, ' + n + ' thread' + ('s' if n != '1' else '') + ')':<28} {us:>10.2f} "
                   f"{'':>8}   {r['hull_s_total'][n]:.3f} s; {ratio:.2f}x the fast path's time")
    for n, us in r["fast_us_per_render_by_threads"].items():
        click.echo(f"{'fast (numba, ' + n + ' thread' + ('s' if n != '1' else '') + ')':<28} {us:>10.2f} "
                   f"{'':>8}   {r['fast_s_total'][n]:.3f} s for {r['renders']} renders (median of {repeats})")
    click.echo("fast path breakdown (1 thread, serial helper, us/render):")
    for nm, us in r["breakdown_us_per_render"].items():
        click.echo(f"  {nm:<26} {us:>10.2f}")
    click.echo(f"  {'total':<26} {r['breakdown_total_us_per_render']:>10.2f}"
               f"   (== fast kernel: {'yes' if r['breakdown_equals_fast'] else 'NO'})")
    click.echo(f"fast == reference on the subset: {'yes' if r['fast_equals_reference_on_subset'] else 'NO'}; "
               f"hull == reference: {'yes' if r['hull_equals_reference_on_subset'] else 'NO'}; "
               f"hull != fast in {r['hull_differs_from_fast_renders']} of {r['renders'] // r['layers']} renders")
    click.echo(f"speedup vs hull path: {r['speedup_vs_hull']:.2f}x; speedup vs naive: {r['speedup_vs_naive']:.0f}x")


if __name__ == "__main__":  # pragma: no cover
    command()
