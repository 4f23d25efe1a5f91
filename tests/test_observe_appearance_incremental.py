"""Incremental appearance errors (static parts' silhouette and consistent-colour bits once per
group, moving parts per pose) == the full span kernel == the dense reference, ties included."""

import numpy as np
import pytest

from pfmocap.errors import ShapeError
from pfmocap.observe.appearance import (
    AppearanceFrame,
    appearance_errors,
    appearance_errors_incremental,
    appearance_errors_reference,
)
from pfmocap.observe.blocking import BlockingLayer
from pfmocap.observe.silhouette import group_representatives
from pfmocap.render import CameraArrays, reference_masks
from pfmocap.render.synthetic import (
    assemble,
    convex_solid,
    grouped_poses,
    standin_scene,
)

SIZE = (161, 121)


def _frame(rng, fg, block, Q, scale=1):
    """Random part-colour bits (about a quarter of the parts match a pixel), use all cameras."""
    sh = fg.shape
    pb = rng.integers(0, 2**Q, sh).astype(np.uint64) & rng.integers(0, 2**Q, sh).astype(np.uint64)
    return AppearanceFrame.build(fg, block, pb, Q, scale)


@pytest.fixture(scope="module")
def setup():
    return standin_scene(SIZE)


@pytest.mark.parametrize("moving", [[3, 5, 7], [0], [], list(range(14)), [13, 2]])
def test_incremental_equals_full_and_reference(setup, moving):
    v, pr, tri, cams, fg, topo = setup
    Q = len(pr)
    rng = np.random.default_rng(len(moving))
    wv, groups = grouped_poses(rng, v, pr, 3, 3, moving)
    block = BlockingLayer.from_cameras(cams, [(0, np.array([[60.0, 40.0], [120.0, 45.0], [110.0, 110.0]]))]).mask
    for frame in (_frame(rng, fg, np.ones_like(fg), Q), _frame(rng, fg, block, Q), _frame(rng, fg, block, Q, 2)):
        full = appearance_errors(wv, pr, cams, frame, topology=topo)
        inc = appearance_errors_incremental(wv, pr, cams, frame, moving, groups, topology=topo, check=True)
        np.testing.assert_array_equal(inc, full)
        np.testing.assert_array_equal(inc[:4], appearance_errors_reference(wv[:4], pr, tri, cams, frame))
        assert np.all(inc[..., 1] <= frame.count_a) and inc[..., 1].any()


def test_incremental_many_groups_and_chunks(setup):
    """Large groups split into several work items; singleton groups; every chunk count."""
    import numba

    v, pr, tri, cams, fg, topo = setup
    rng = np.random.default_rng(3)
    wv, groups = grouped_poses(rng, v, pr, 2, 15, [9, 11])
    groups[:5] = 10 + np.arange(5)
    frame = _frame(rng, fg, np.ones_like(fg), len(pr))
    full = appearance_errors(wv, pr, cams, frame, topology=topo)
    for n in sorted({1, numba.config.NUMBA_NUM_THREADS}):
        numba.set_num_threads(n)
        try:
            inc = appearance_errors_incremental(wv, pr, cams, frame, [9, 11], groups, triangles=tri)
        finally:
            numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        np.testing.assert_array_equal(inc, full)


def test_incremental_ties_integer_lattice():
    """Every vertex on an integer pixel (centres on edges and vertices, shared edges between
    overlapping parts, horizontal edges on rows): incremental == dense reference."""
    rng = np.random.default_rng(12)
    cams = CameraArrays(np.array([[[1.0, 0, 20.0], [0, 1.0, 15.0], [0, 0, 1]]]), np.zeros((1, 5)),
                        np.eye(3)[None], np.zeros((1, 3)), np.array([[40, 30]]))
    solids = []
    for _ in range(6):
        pts = []
        for z in (2.0, 4.0):
            k = rng.integers(3, 7)
            pts.append(np.c_[z * rng.integers(-12, 12, (k, 2)), np.full(k, z)])
        try:
            solids.append(convex_solid(np.concatenate(pts)))
        except Exception:  # noqa: BLE001, S112  (degenerate draw: flat point set)
            continue
    v, pr, tri = assemble(solids)
    Q = len(pr)
    moving = [0, Q - 1]
    n_groups, per = 3, 4
    base = np.stack([v] * n_groups)
    for g in range(n_groups):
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
    frame = _frame(rng, fg, np.ones_like(fg), Q)
    ref = appearance_errors_reference(wv, pr, tri, cams, frame)
    inc = appearance_errors_incremental(wv, pr, cams, frame, moving, groups, triangles=tri, check=True)
    np.testing.assert_array_equal(inc, ref)
    assert ref[..., 1].any()


def test_only_the_representatives_static_rows_are_read(setup):
    v, pr, _tri, cams, fg, topo = setup
    rng = np.random.default_rng(4)
    wv, groups = grouped_poses(rng, v, pr, 3, 5, [3])
    frame = _frame(rng, fg, np.ones_like(fg), len(pr))
    want = appearance_errors(wv, pr, cams, frame, topology=topo)
    static = np.concatenate([np.arange(*pr[q]) for q in range(len(pr)) if q != 3])
    others = np.setdiff1d(np.arange(len(wv)), group_representatives(groups))
    holes = wv.copy()
    holes[np.ix_(others, static)] = np.nan
    np.testing.assert_array_equal(appearance_errors_incremental(holes, pr, cams, frame, [3], groups,
                                                                topology=topo), want)


def test_incremental_checks(setup):
    v, pr, _tri, cams, fg, topo = setup
    rng = np.random.default_rng(1)
    wv, groups = grouped_poses(rng, v, pr, 2, 2, [3])
    frame = _frame(rng, fg, np.ones_like(fg), len(pr))
    with pytest.raises(ShapeError, match="static part"):
        appearance_errors_incremental(wv, pr, cams, frame, [4], groups, topology=topo, check=True)
    with pytest.raises(ShapeError, match="moving_parts"):
        appearance_errors_incremental(wv, pr, cams, frame, [99], groups, topology=topo)
    with pytest.raises(ShapeError, match="topology"):
        appearance_errors_incremental(wv, pr, cams, frame, [3], groups)
    small = _frame(rng, fg, np.ones_like(fg), len(pr) - 1)
    with pytest.raises(ShapeError, match="parts"):
        appearance_errors_incremental(wv, pr, cams, small, [3], groups, topology=topo)
    assert appearance_errors_incremental(wv[:0], pr, cams, frame, [3], groups[:0], topology=topo).shape == (0, 3, 2)


def _based_poses(rng, v, pr, bases, n_groups, per_group, base, moving):
    """Poses in groups over a few bases: the ``base`` parts come from one of the ``bases`` (B, V, 3),
    the other static parts from one pose per group, the ``moving`` parts per pose."""
    which = rng.integers(0, len(bases), n_groups)
    wv, groups = grouped_poses(rng, v, pr, n_groups, per_group, moving)
    for q in base:
        s, e = pr[q]
        wv[:, s:e] = bases[which[groups], s:e]
    return wv, groups, [np.int64(b).tobytes() for b in which]


@pytest.mark.parametrize("base, moving", [([0, 1, 2, 4], [3, 5]), ([0], [13]), (list(range(1, 13)), [0]),
                                          ([2, 6], [])])
def test_based_equals_full_across_calls(setup, base, moving):
    """The base parts' silhouette and consistent bits from the cache's slots (filled in one call,
    hit in the next, the pool grown past its capacity) give exactly the full render's [e_S, c_A]
    and the dense reference's; a new signature renders again."""
    from pfmocap.observe.appearance import appearance_errors_based
    from pfmocap.observe.silhouette import BaseCache
    from pfmocap.render.synthetic import random_poses

    v, pr, tri, cams, fg, topo = setup
    Q = len(pr)
    rng = np.random.default_rng(len(base) + 17)
    bases = random_poses(rng, v, pr, 3, sigma_root=0.3)
    block = BlockingLayer.from_cameras(cams, [(1, np.array([[30.0, 20.0], [100.0, 25.0], [90.0, 100.0]]))]).mask
    frame = _frame(rng, fg, block, Q)
    cache = BaseCache(capacity=1, planes=2)
    for call in range(3):
        wv, groups, keys = _based_poses(rng, v, pr, bases, 5, 3, base, moving)
        got = appearance_errors_based(wv, pr, cams, frame, base, moving, groups, keys, cache, "sig",
                                      topology=topo, check=True)
        np.testing.assert_array_equal(got, appearance_errors(wv, pr, cams, frame, topology=topo))
        if call == 0:
            np.testing.assert_array_equal(got[:3], appearance_errors_reference(wv[:3], pr, tri, cams, frame))
        assert got[..., 1].any()
    assert cache.misses == len(cache.slots) <= 3 and cache.hits == 15 - cache.misses
    assert cache.pool_abits.shape == cache.pool_bits.shape and cache.pool_count.shape[2] == 3
    frame2 = _frame(rng, fg, block, Q, 2)
    wv, groups, keys = _based_poses(rng, v, pr, bases[:2], 4, 2, base, moving)
    got = appearance_errors_based(wv, pr, cams, frame2, base, moving, groups, keys, cache, "sig2", topology=topo)
    np.testing.assert_array_equal(got, appearance_errors(wv, pr, cams, frame2, topology=topo))
    assert len(cache.slots) <= 2


def _poison_outside(cache):
    """Set every pool word outside its slot's valid rows (pool_range) and touched words (pool_w)
    to all ones: stale data the kernel must never read."""
    full = np.uint64(2**64 - 1)
    for s in range(len(cache.slots)):
        for c in range(cache.pool_bits.shape[1]):
            r0, r1 = cache.pool_range[s, c]
            for r in range(cache.pool_bits.shape[2]):
                lo, hi = cache.pool_w[s, c, r] if r0 <= r <= r1 else (cache.pool_bits.shape[3], -1)
                out = np.ones(cache.pool_bits.shape[3], bool)
                out[max(lo, 0):hi + 1] = False
                cache.pool_bits[s, c, r, out] = full
                cache.pool_abits[s, c, r, out] = full


@pytest.mark.parametrize("base, moving", [([0, 1, 2, 4], [3, 5]), (list(range(1, 13)), [0])])
def test_based_reads_slots_only_within_their_rows_and_words(setup, base, moving):
    """The work items read the slots in place: with every pool word outside a slot's valid rows
    and touched words set to all ones, a call that only hits the cache still gives exactly the
    full render's [e_S, c_A]."""
    from pfmocap.observe.appearance import appearance_errors_based
    from pfmocap.observe.silhouette import BaseCache
    from pfmocap.render.synthetic import random_poses

    v, pr, _tri, cams, fg, topo = setup
    rng = np.random.default_rng(len(base) + 5)
    bases = random_poses(rng, v, pr, 2, sigma_root=0.3)
    frame = _frame(rng, fg, np.ones_like(fg), len(pr))
    cache = BaseCache(planes=2)
    for call in range(3):
        wv, groups, keys = _based_poses(rng, v, pr, bases, 6, 3, base, moving)
        if call:
            _poison_outside(cache)
        n = cache.misses
        got = appearance_errors_based(wv, pr, cams, frame, base, moving, groups, keys, cache, "sig", topology=topo)
        np.testing.assert_array_equal(got, appearance_errors(wv, pr, cams, frame, topology=topo))
        assert got[..., 1].any()
        if call == 2:
            assert cache.misses == n  # hits only: every base came from a poisoned slot
    assert len(cache.slots) == 2


def test_based_ties_integer_lattice():
    """Every vertex on an integer pixel, base parts, the group's static parts and the moving parts
    overlapping: based == dense reference (ties included), over two calls (fill, then hits)."""
    from pfmocap.observe.appearance import appearance_errors_based
    from pfmocap.observe.silhouette import BaseCache

    rng = np.random.default_rng(21)
    cams = CameraArrays(np.array([[[1.0, 0, 20.0], [0, 1.0, 15.0], [0, 0, 1]]]), np.zeros((1, 5)),
                        np.eye(3)[None], np.zeros((1, 3)), np.array([[40, 30]]))
    solids = []
    while len(solids) < 6:
        pts = []
        for z in (2.0, 4.0):
            k = rng.integers(3, 7)
            pts.append(np.c_[z * rng.integers(-12, 12, (k, 2)), np.full(k, z)])
        try:
            solids.append(convex_solid(np.concatenate(pts)))
        except Exception:  # noqa: BLE001, S112  (degenerate draw: flat point set)
            continue
    v, pr, tri = assemble(solids)
    Q = len(pr)
    base, moving, own = [1, 2], [0, Q - 1], [3, 4]  # own: the group's static parts

    def shift(wv, q, d):
        s, e = pr[q]
        wv[s:e, :2] += 4.0 * d  # z in {2, 4}: a whole pixel step

    cache = BaseCache(planes=2)
    lattice = rng.integers(-2, 3, (2, 2))
    for call in range(2):
        which = rng.integers(0, 2, 3)
        groups = np.repeat(np.arange(3), 4)
        wv = np.stack([v] * len(groups))
        for g in range(3):
            d_own = rng.integers(-2, 3, 2)
            for p in np.flatnonzero(groups == g):
                for q in base:
                    shift(wv[p], q, lattice[which[g]])
                for q in own:
                    shift(wv[p], q, d_own)
                for q in moving:
                    shift(wv[p], q, rng.integers(-2, 3, 2))
        uv = wv[..., :2] / wv[..., 2:3]
        assert np.all(uv == np.round(uv))
        fg = reference_masks(wv[:1], pr, tri, cams)[0]
        fg[:, ::3, ::2] ^= True
        frame = _frame(rng, fg, np.ones_like(fg), Q)
        keys = [np.int64(w).tobytes() for w in which]
        ref = appearance_errors_reference(wv, pr, tri, cams, frame)
        got = appearance_errors_based(wv, pr, cams, frame, base, moving, groups, keys, cache, call,
                                      triangles=tri, check=True)
        np.testing.assert_array_equal(got, ref)
        assert ref[..., 1].any()


def test_based_cache_bounded_and_checks(setup):
    """A cache of two slots: a call with three bases falls back to the incremental kernel (nothing
    assigned), calls with other bases drop the old slots; exact throughout. A silhouette cache
    (planes=1) is refused."""
    from pfmocap.observe.appearance import appearance_errors_based
    from pfmocap.observe.silhouette import BaseCache
    from pfmocap.render.synthetic import random_poses

    v, pr, _tri, cams, fg, topo = setup
    rng = np.random.default_rng(6)
    frame = _frame(rng, fg, np.ones_like(fg), len(pr))
    shape = frame.obs.bits.shape[:3]
    cache = BaseCache(capacity=1, planes=2)
    cache = BaseCache(capacity=1, max_bytes=2 * cache.slot_bytes(shape), planes=2)
    bases = random_poses(rng, v, pr, 4, sigma_root=0.3)
    for sel in ([0, 1, 2], [0, 1], [2, 3], [3]):
        wv, groups, keys = _based_poses(rng, v, pr, bases[sel], 6, 2, [0, 1, 2], [5])
        keys = [np.int64(sel[int(np.frombuffer(k, np.int64)[0])]).tobytes() for k in keys]
        got = appearance_errors_based(wv, pr, cams, frame, [0, 1, 2], [5], groups, keys, cache, 0, topology=topo)
        np.testing.assert_array_equal(got, appearance_errors(wv, pr, cams, frame, topology=topo))
        assert len(cache.slots) <= 2 and (cache.pool_bits is None or cache.pool_bits.shape[0] <= 2)
        assert (len(set(keys)) > 2) == (not cache.slots)
    with pytest.raises(ShapeError, match="planes=2"):
        appearance_errors_based(wv, pr, cams, frame, [0, 1, 2], [5], groups, keys, BaseCache(), 0, topology=topo)
    with pytest.raises(ShapeError, match="base_parts"):
        appearance_errors_based(wv, pr, cams, frame, [0, 5], [5], groups, keys, cache, 0, topology=topo)
    wv, groups, keys = _based_poses(rng, v, pr, bases[:2], 6, 2, [0, 1, 2], [5])
    assert len(set(keys)) == 2
    with pytest.raises(ShapeError, match="groups with one key differ"):
        appearance_errors_based(wv, pr, cams, frame, [0, 1, 2], [5], groups, [b"k"] * len(keys), cache, 1,
                                topology=topo, check=True)
    with pytest.raises(ShapeError, match="planes"):
        BaseCache(planes=3)
