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


def test_work_items_equal_the_plain_loop():
    """The vectorized work items == the per-group loop they replaced (pieces of ceil(P / chunks))."""
    rng = np.random.default_rng(1)
    for P, G, chunks in [(53, 7, 4), (143, 52, 8), (571, 3, 8), (10, 1, 4), (9, 9, 2), (1, 1, 8), (40, 2, 1)]:
        g = rng.integers(0, G, P)
        order, work = work_items(g, chunks)
        gs = g[order]
        starts = [i for i in range(P) if i == 0 or gs[i] != gs[i - 1]]
        stops = starts[1:] + [P]
        piece = max(1, -(-P // chunks))
        ref = [(a, min(a + piece, b), order[s]) for s, b in zip(starts, stops) for a in range(s, b, piece)]
        assert work.dtype == np.int64
        assert work.tolist() == [list(map(int, r)) for r in ref]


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


def _based_poses(rng, v, pr, bases, n_groups, per_group, base, moving):
    """Poses in groups over a few bases: the ``base`` parts come from one of the ``bases`` (B, V, 3),
    the other static parts from one pose per group, the ``moving`` parts per pose (shuffled)."""
    which = rng.integers(0, len(bases), n_groups)
    wv, groups = grouped_poses(rng, v, pr, n_groups, per_group, moving)
    for q in base:
        s, e = pr[q]
        wv[:, s:e] = bases[which[groups], s:e]
    keys = [np.int64(b).tobytes() for b in which]
    return wv, groups, keys


@pytest.mark.parametrize("base, moving", [([0, 1, 2, 4], [3, 5]), ([0], [13]), (list(range(1, 13)), [0]),
                                          ([2, 6], [])])
def test_based_equals_full_across_calls(setup, base, moving):
    """The base parts from the cache's slots (filled in one call, hit in the next, the pool grown
    past its capacity) give exactly the full render's errors, and the dense reference's."""
    from pfmocap.observe.silhouette import BaseCache, silhouette_errors_based
    from pfmocap.render.synthetic import random_poses

    v, pr, tri, cams, fg, topo = setup
    rng = np.random.default_rng(len(base) + 7)
    bases = random_poses(rng, v, pr, 3, sigma_root=0.3)
    obs = ObservationFrame.build(fg)
    cache = BaseCache(capacity=1)
    for call in range(3):
        wv, groups, keys = _based_poses(rng, v, pr, bases, 5, 3, base, moving)
        got = silhouette_errors_based(wv, pr, cams, obs, base, moving, groups, keys, cache, "sig",
                                      topology=topo, check=True)
        np.testing.assert_array_equal(got, silhouette_errors(wv, pr, cams, obs, topology=topo))
        if call == 0:
            np.testing.assert_array_equal(got[:3], silhouette_errors_reference(wv[:3], pr, tri, cams, obs))
    assert cache.misses == len(cache.slots) <= 3 and cache.hits == 15 - cache.misses
    assert cache.pool_bits.shape[0] >= len(cache.slots)
    # a new signature (other base parts or observation) renders its keys again
    obs2 = ObservationFrame.build(fg, scale=2)
    wv, groups, keys = _based_poses(rng, v, pr, bases[:2], 4, 2, base, moving)
    got = silhouette_errors_based(wv, pr, cams, obs2, base, moving, groups, keys, cache, "sig2", topology=topo)
    np.testing.assert_array_equal(got, silhouette_errors(wv, pr, cams, obs2, topology=topo))
    assert len(cache.slots) <= 2


@pytest.mark.parametrize("base, moving", [([0, 1, 2, 4], [3, 5]), (list(range(1, 13)), [0])])
def test_based_reads_slots_only_within_their_rows_and_words(setup, base, moving):
    """The work items read the slots in place: with every pool word outside a slot's valid rows
    and touched words set to all ones (stale data), a call that only hits the cache still gives
    exactly the full render's errors."""
    from pfmocap.observe.silhouette import BaseCache, silhouette_errors_based
    from pfmocap.render.synthetic import random_poses

    v, pr, _tri, cams, fg, topo = setup
    rng = np.random.default_rng(len(base) + 3)
    bases = random_poses(rng, v, pr, 2, sigma_root=0.3)
    obs = ObservationFrame.build(fg)
    cache = BaseCache()
    full = np.uint64(2**64 - 1)
    for call in range(3):
        wv, groups, keys = _based_poses(rng, v, pr, bases, 6, 3, base, moving)
        if call:  # poison every word no slot holds
            NW = cache.pool_bits.shape[3]
            for sl in range(len(cache.slots)):
                for c in range(cache.pool_bits.shape[1]):
                    r0, r1 = cache.pool_range[sl, c]
                    for r in range(cache.pool_bits.shape[2]):
                        lo, hi = cache.pool_w[sl, c, r] if r0 <= r <= r1 else (NW, -1)
                        out = np.ones(NW, bool)
                        out[max(lo, 0):hi + 1] = False
                        cache.pool_bits[sl, c, r, out] = full
        n = cache.misses
        got = silhouette_errors_based(wv, pr, cams, obs, base, moving, groups, keys, cache, "sig", topology=topo)
        np.testing.assert_array_equal(got, silhouette_errors(wv, pr, cams, obs, topology=topo))
        if call == 2:
            assert cache.misses == n  # hits only: every base came from a poisoned slot
    assert len(cache.slots) == 2


def test_based_checks(setup):
    from pfmocap.observe.silhouette import BaseCache, silhouette_errors_based
    from pfmocap.render.synthetic import random_poses

    v, pr, _tri, cams, fg, topo = setup
    rng = np.random.default_rng(2)
    obs = ObservationFrame.build(fg)
    wv, groups, keys = _based_poses(rng, v, pr, random_poses(rng, v, pr, 2), 3, 2, [0, 1], [3])
    cache = BaseCache()
    with pytest.raises(ShapeError, match="base_keys: groups with one key differ"):
        silhouette_errors_based(wv, pr, cams, obs, [0, 1], [3], groups, [b"k"] * 3, cache, 0, topology=topo,
                                check=True)
    assert not cache.slots  # nothing assigned by a refused call
    with pytest.raises(ShapeError, match="base_parts"):
        silhouette_errors_based(wv, pr, cams, obs, [0, 3], [3], groups, keys, cache, 0, topology=topo)
    for outside in ([0, len(pr)], [-1, 0]):  # not a part index
        with pytest.raises(ShapeError, match="base_parts"):
            silhouette_errors_based(wv, pr, cams, obs, outside, [3], groups, keys, cache, 0, topology=topo)
    with pytest.raises(ShapeError, match="expected 3 keys"):
        silhouette_errors_based(wv, pr, cams, obs, [0, 1], [3], groups, keys[:2], cache, 0, topology=topo)


def test_based_cache_bounded(setup):
    """A cache of two slots: a call with three bases falls back to the incremental kernel, calls
    with other bases drop the old slots; the errors stay exact."""
    from pfmocap.observe.silhouette import BaseCache, silhouette_errors_based
    from pfmocap.render.synthetic import random_poses

    v, pr, _tri, cams, fg, topo = setup
    rng = np.random.default_rng(5)
    obs = ObservationFrame.build(fg)
    C, Hm, NW = obs.bits.shape[:3]
    cache = BaseCache(capacity=1, max_bytes=2 * (8 * C * Hm * (NW + 2) + 32 * C))
    bases = random_poses(rng, v, pr, 4, sigma_root=0.3)
    for sel in ([0, 1, 2], [0, 1], [2, 3], [3]):
        wv, groups, keys = _based_poses(rng, v, pr, bases[sel], 6, 2, [0, 1, 2], [5])
        keys = [np.int64(sel[int(np.frombuffer(k, np.int64)[0])]).tobytes() for k in keys]
        got = silhouette_errors_based(wv, pr, cams, obs, [0, 1, 2], [5], groups, keys, cache, 0, topology=topo)
        np.testing.assert_array_equal(got, silhouette_errors(wv, pr, cams, obs, topology=topo))
        assert len(cache.slots) <= 2 and (cache.pool_bits is None or cache.pool_bits.shape[0] <= 2)
        assert (len(set(keys)) > 2) == (not cache.slots)  # the fallback assigns nothing
