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
