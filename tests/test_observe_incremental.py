"""Incremental silhouette errors (static parts once per group, moving parts per pose) ==
the full fast render == the dense reference, exactly, ties included."""

import numpy as np
import pytest

from pfmocap.errors import ShapeError
from pfmocap.observe import ObservationFrame, silhouette_errors, silhouette_errors_reference
from pfmocap.observe.blocking import BlockingLayer
from pfmocap.observe.silhouette import (
    group_representatives,
    silhouette_errors_incremental,
    work_items,
)
from pfmocap.render import CameraArrays, reference_masks
from pfmocap.render.synthetic import (
    assemble,
    convex_solid,
    grouped_poses,
    standin_scene,
)

SIZE = (161, 121)


@pytest.fixture(scope="module")
def setup():
    return standin_scene(SIZE)


@pytest.mark.parametrize("moving", [[3, 5, 7], [0], [], list(range(14)), [13, 2]])
def test_incremental_equals_full_and_reference(setup, moving):
    v, pr, tri, cams, fg, topo = setup
    rng = np.random.default_rng(len(moving))
    wv, groups = grouped_poses(rng, v, pr, 3, 3, moving)
    block = BlockingLayer.from_cameras(cams, [(0, np.array([[60.0, 40.0], [120.0, 45.0], [110.0, 110.0]]))]).mask
    for obs in (ObservationFrame.build(fg), ObservationFrame.build(fg, block), ObservationFrame.build(fg, scale=2)):
        full = silhouette_errors(wv, pr, cams, obs, topology=topo)
        inc = silhouette_errors_incremental(wv, pr, cams, obs, moving, groups, topology=topo, check=True)
        np.testing.assert_array_equal(inc, full)
        np.testing.assert_array_equal(inc[:4], silhouette_errors_reference(wv[:4], pr, tri, cams, obs))


def test_incremental_many_groups_and_chunks(setup):
    """Large groups split into several work items; singleton groups; every chunk count."""
    import numba

    v, pr, tri, cams, fg, topo = setup
    rng = np.random.default_rng(3)
    wv, groups = grouped_poses(rng, v, pr, 2, 15, [9, 11])
    groups[:5] = 10 + np.arange(5)  # singletons (their static parts are their own)
    obs = ObservationFrame.build(fg)
    full = silhouette_errors(wv, pr, cams, obs, topology=topo)
    for n in sorted({1, numba.config.NUMBA_NUM_THREADS}):
        numba.set_num_threads(n)
        try:
            inc = silhouette_errors_incremental(wv, pr, cams, obs, [9, 11], groups, triangles=tri)
        finally:
            numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        np.testing.assert_array_equal(inc, full)


def test_incremental_ties_integer_lattice():
    """Every vertex projects onto an integer pixel: centres on edges, vertices and shared edges
    between overlapping parts, horizontal edges on rows (the tie cases of the coverage rule)."""
    rng = np.random.default_rng(12)
    # camera at the origin looking down +z, focal 1: pixel = (X / Z + 20, Y / Z + 15), exact
    # for X, Y multiples of Z (Z in {2, 4})
    cams = CameraArrays(np.array([[[1.0, 0, 20.0], [0, 1.0, 15.0], [0, 0, 1]]]), np.zeros((1, 5)),
                        np.eye(3)[None], np.zeros((1, 3)), np.array([[40, 30]]))
    solids = []
    for _ in range(6):
        pts = []
        for z in (2.0, 4.0):
            k = rng.integers(3, 7)
            pts.append(np.c_[z * rng.integers(-12, 12, (k, 2)), np.full(k, z)])
        pts = np.concatenate(pts)
        try:
            solids.append(convex_solid(pts))
        except Exception:  # noqa: BLE001, S112  (degenerate draw: flat point set)
            continue
    v, pr, tri = assemble(solids)
    Q = len(pr)
    moving = [0, Q - 1]
    n_groups, per = 3, 4
    base = np.stack([v] * n_groups)
    for g in range(n_groups):  # integer-pixel shifts keep the lattice: X multiple of 4
        base[g, :, :2] += 4.0 * rng.integers(-2, 3, 2)
    groups = np.repeat(np.arange(n_groups), per)
    wv = base[groups].copy()
    for p in range(len(wv)):
        for q in moving:
            s, e = pr[q]
            wv[p, s:e, :2] += 4.0 * rng.integers(-2, 3, 2)
    uv = wv[..., :2] / wv[..., 2:3]
    assert np.all(uv == np.round(uv))
    fg = reference_masks(wv[:1], pr, tri, cams)[0]
    fg[:, ::3, ::2] ^= True
    obs = ObservationFrame.build(fg)
    ref = silhouette_errors_reference(wv, pr, tri, cams, obs)
    inc = silhouette_errors_incremental(wv, pr, cams, obs, moving, groups, triangles=tri, check=True)
    np.testing.assert_array_equal(inc, ref)
    np.testing.assert_array_equal(silhouette_errors(wv, pr, cams, obs, triangles=tri), ref)


def test_work_items_cover_every_pose_once():
    rng = np.random.default_rng(0)
    g = rng.integers(0, 7, 53)
    order, work = work_items(g, 4)
    assert sorted(order.tolist()) == list(range(53))
    covered = np.concatenate([order[a:b] for a, b, _ in work])
    assert sorted(covered.tolist()) == list(range(53))
    reps = group_representatives(g)
    assert reps.tolist() == sorted(int(np.flatnonzero(g == k)[0]) for k in np.unique(g))
    for a, b, rep in work:
        assert len(set(g[order[a:b]].tolist())) == 1 and b - a <= -(-53 // 4)
        assert rep == np.flatnonzero(g == g[order[a]])[0] and rep in reps  # the group's first pose
    assert work_items(np.zeros(0, int), 4)[1].shape == (0, 3)


def test_only_the_representatives_static_rows_are_read(setup):
    """Static rows of the other poses of a group may hold anything (the score poses only the
    moving parts of those): NaN there leaves the errors unchanged."""
    v, pr, _tri, cams, fg, topo = setup
    rng = np.random.default_rng(4)
    wv, groups = grouped_poses(rng, v, pr, 3, 5, [3])
    obs = ObservationFrame.build(fg)
    want = silhouette_errors(wv, pr, cams, obs, topology=topo)
    static = np.concatenate([np.arange(*pr[q]) for q in range(len(pr)) if q != 3])
    others = np.setdiff1d(np.arange(len(wv)), group_representatives(groups))
    assert others.size
    holes = wv.copy()
    holes[np.ix_(others, static)] = np.nan
    got = silhouette_errors_incremental(holes, pr, cams, obs, [3], groups, topology=topo)
    np.testing.assert_array_equal(got, want)


def test_incremental_checks(setup):
    v, pr, _tri, cams, fg, topo = setup
    rng = np.random.default_rng(1)
    wv, groups = grouped_poses(rng, v, pr, 2, 2, [3])
    obs = ObservationFrame.build(fg)
    with pytest.raises(ShapeError, match="static part"):
        silhouette_errors_incremental(wv, pr, cams, obs, [4], groups, topology=topo, check=True)
    with pytest.raises(ShapeError, match="moving_parts"):
        silhouette_errors_incremental(wv, pr, cams, obs, [99], groups, topology=topo)
    with pytest.raises(ShapeError, match="topology"):
        silhouette_errors_incremental(wv, pr, cams, obs, [3], groups)
