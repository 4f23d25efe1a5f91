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


def limb_layer(rng: np.random.Generator, cams, particles: int, ancestors: int, partition: str = "l_thigh"):
    """A partitioned layer of the tracker: ``particles`` poses resampled from ``ancestors`` poses
    and diffused on one limb partition's DOFs; with the body, the observation's masks and the DOFs.

    Returns (body (BodyModel), poses (P, D), truth pose (D,), moving dofs (k,)).
    """
    from pfmocap.body import BodySize, make_skeleton
    from pfmocap.tracking.scoring import BodyModel

    sk = make_skeleton("reduced")
    body = BodyModel.build(sk, BodySize.from_height(1.75))
    base = np.array(sk.default, dtype=float)
    z0 = body.vertices(base[None])[0, :, 2].min()
    base[list(sk.dof_names).index("root_tz")] -= z0
    std = np.asarray(sk.std_per_frame(25.0))
    truth = np.clip(base + rng.normal(0, 3 * std), sk.lower, sk.upper)
    anc = np.clip(truth + rng.normal(0, 2 * std, (ancestors, len(base))), sk.lower, sk.upper)
    poses = anc[rng.integers(0, ancestors, particles)]
    dofs = dict(sk.partitions)[partition]
    poses[:, dofs] += rng.normal(0, 2 * std[dofs], (particles, len(dofs)))
    return body, np.clip(poses, sk.lower, sk.upper), truth, dofs


def run_layers(particles: int = 800, layers: int = 10, repeats: int = 3, size=(656, 490), threads=(1, 2),
               seed: int = 0, ancestor_fraction: float = 0.25, partition: str = "l_thigh") -> dict:
    """The tracker's score on one moving-limb layer: full render vs incremental (static parts once per
    ancestor) vs the incremental render with the base parts (outside the limb's group) already cached
    (``base cached``: a later layer of the group, :class:`pfmocap.observe.silhouette.BaseCache`) vs
    coarse masks (1/2, 1/4); FK + posing timed apart. Microseconds per render."""
    import numba

    from pfmocap.observe.silhouette import ObservationFrame
    from pfmocap.render.synthetic import ring_rig
    from pfmocap.tracking.config import EngineConfig
    from pfmocap.tracking.scoring import SilhouetteScore

    rng = np.random.default_rng(seed)
    cams = ring_rig(4, radius=3.7, height=1.6, size=size, focal=760.0 * size[0] / 656, rng=rng)
    n_anc = max(1, round(ancestor_fraction * particles))
    body, poses, truth, dofs = limb_layer(rng, cams, particles, n_anc, partition)
    fg = body.masks(truth, cams)
    obs = {s: ObservationFrame.build(fg, scale=s) for s in (1, 2, 4)}
    full_eng = EngineConfig(incremental=False)
    inc_eng = EngineConfig(incremental=True, max_group_fraction=1.0)
    score = {"full": SilhouetteScore(body, cams, obs[1], engine=full_eng),
             "incremental": SilhouetteScore(body, cams, obs[1], engine=inc_eng),
             "coarse 1/2": SilhouetteScore(body, cams, obs[2], engine=full_eng),
             "coarse 1/4": SilhouetteScore(body, cams, obs[4], engine=full_eng),
             "incremental 1/2": SilhouetteScore(body, cams, obs[2], engine=inc_eng)}
    wv = body.vertices(poses)
    t0 = time.perf_counter()
    for sc in score.values():
        sc.per_camera(poses[:4], moving=dofs)  # compile / cache load
    compile_s = time.perf_counter() - t0
    C = cams.n
    renders = particles * layers * C
    out: dict = {"particles": particles, "layers": layers, "cameras": C, "size": list(size), "renders": renders,
                 "partition": partition, "moving_parts": int(body.dof_parts[dofs].any(axis=0).sum()),
                 "parts": int(body.dof_parts.shape[1]), "ancestors": n_anc, "compile_or_cache_load_s": compile_s}
    full = score["full"].per_camera(poses, moving=dofs)
    inc = score["incremental"].per_camera(poses, moving=dofs)
    out["incremental_equals_full"] = bool(np.array_equal(full, inc))
    out["incremental_2_equals_full_2"] = bool(np.array_equal(score["incremental 1/2"].per_camera(poses, moving=dofs),
                                                             score["coarse 1/2"].per_camera(poses, moving=dofs)))
    # FK + posed vertices per pose (the FK stage: not part of the per-render numbers below)
    out["fk_us_per_pose"] = _median_time(lambda: body.vertices(poses), repeats) / particles * 1e6
    max_threads = numba.config.NUMBA_NUM_THREADS
    from pfmocap.observe.silhouette import silhouette_errors, silhouette_errors_incremental

    pr = body.mesh.part_ranges
    from pfmocap.observe.silhouette import BaseCache, silhouette_errors_based
    from pfmocap.tracking.scoring import base_parts

    bp = base_parts(body, dofs)
    res = {}
    for n in sorted({min(t, max_threads) for t in threads}):
        numba.set_num_threads(n)
        row = {}
        for name, sc in score.items():
            if name.startswith("incremental"):
                def fn(sc=sc):  # grouping (np.unique) included, FK excluded
                    grp = sc._groups(poses, dofs)
                    return silhouette_errors_incremental(wv, pr, cams, sc.obs, grp[0], grp[1],
                                                         topology=body.topology)
            else:
                def fn(sc=sc):
                    return silhouette_errors(wv, pr, cams, sc.obs, topology=body.topology)
            fn()
            row[name] = _median_time(lambda fn=fn: [fn() for _ in range(layers)], repeats) / renders * 1e6
        if bp is not None:  # the base parts' bit rows already cached (a later layer of the group)
            cache = BaseCache()
            sc = score["incremental"]

            def based(sc=sc, cache=cache):
                grp = sc._groups(poses, dofs)
                first = np.unique(grp[1], return_index=True)[1]
                keys = [r.tobytes() for r in np.ascontiguousarray(poses[first][:, bp[1]])]
                return silhouette_errors_based(wv, pr, cams, sc.obs, bp[0], grp[0], grp[1], keys, cache, "bench",
                                               topology=body.topology)
            out["based_equals_full"] = bool(np.array_equal(based(), full) and np.array_equal(based(), full))
            row["base cached"] = _median_time(lambda: [based() for _ in range(layers)], repeats) / renders * 1e6
        res[str(n)] = row
    numba.set_num_threads(max_threads)
    out["us_per_render"] = res
    return out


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
@click.option("--ancestors", default=0.25, show_default=True,
              help="Moving-limb layer: distinct ancestors as a fraction of the particles.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def command(particles, layers, repeats, naive_poses, reference_poses, size, breakdown_poses, ancestors,
            as_json) -> None:
    """Time the silhouette error: reference (dense per-triangle), naive (cv2.fillConvexPoly per
    triangle + XOR), fast (numba, fold edges + bit rows) and the older hull path, 1 vs 2 threads."""
    try:
        w, h = (int(v) for v in size.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"expected WIDTHxHEIGHT, got {size!r}", param_hint="--size") from None
    r = run(particles, layers, repeats, naive_poses, reference_poses, (w, h), breakdown_poses=breakdown_poses)
    r["limb_layer"] = run_layers(particles, layers, repeats, (w, h), ancestor_fraction=ancestors)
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
    L = r["limb_layer"]
    click.echo(f"\nmoving-limb layer (the tracker's score, partition {L['partition']}: {L['moving_parts']} of "
               f"{L['parts']} parts move; {L['particles']} poses from {L['ancestors']} ancestors; FK excluded, "
               f"FK + posing {L['fk_us_per_pose']:.1f} us/pose):")
    names = list(next(iter(L["us_per_render"].values())))
    click.echo(f"  {'threads':<8}" + "".join(f"{n:>17}" for n in names))
    for n, row in L["us_per_render"].items():
        click.echo(f"  {n:<8}" + "".join(f"{row[k]:>14.2f} us" for k in names)
                   + f"   ({row['full'] / row['incremental']:.2f}x incremental vs full)")
    click.echo(f"  incremental == full render: {'yes' if L['incremental_equals_full'] else 'NO'}; "
               f"base cached == full: {'yes' if L.get('based_equals_full') else 'NO'} "
               f"(1/2 scale: {'yes' if L['incremental_2_equals_full_2'] else 'NO'}); naive cv2 per render "
               f"{r['naive_us_per_render']:.0f} us")


if __name__ == "__main__":  # pragma: no cover
    command()
