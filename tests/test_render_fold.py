"""Fold-edge span path: PartTopology vs brute force, each kernel vs a numpy reference."""

import numpy as np
import pytest

from pfmocap.errors import ShapeError
from pfmocap.render import project_points, rasterize_spans, reference_masks
from pfmocap.render._geometry import canonical, edge_slope, edge_x, row_range
from pfmocap.render.spans import PartTopology, topology_for
from pfmocap.render.synthetic import assemble, convex_solid, random_poses, ring_rig, standin_body

SIZE = (160, 120)


@pytest.fixture(scope="module")
def body():
    return standin_body(n_ring=8)


@pytest.fixture(scope="module")
def cams():
    return ring_rig(3, size=SIZE, focal=190.0, rng=np.random.default_rng(21))


def test_topology_vs_brute_force(body):
    _v, pr, tri = body
    topo = PartTopology.build(tri, pr)
    T = len(tri)
    # triangles grouped by part, same multiset
    assert sorted(map(tuple, topo.triangles)) == sorted(map(tuple, tri))
    for q, (ts, te) in enumerate(topo.part_tris):
        t = topo.triangles[ts:te]
        assert np.all((t >= pr[q, 0]) & (t < pr[q, 1]))
    # unique edges: each undirected triangle edge once, with its two triangles
    want = {}
    for i, t in enumerate(topo.triangles):
        for a, b in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0])):
            want.setdefault((min(a, b), max(a, b)), []).append((i, a < b))
    assert len(topo.edges) == len(want)
    for q, (es, ee) in enumerate(topo.part_edges):
        for a, b, t0, t1, flip, dir0 in topo.edges[es:ee]:
            adj = want[(a, b)]
            assert a < b and pr[q, 0] <= a and b < pr[q, 1]
            assert len(adj) == 2 and {t0, t1} == {adj[0][0], adj[1][0]}  # closed solids
            assert flip == 1  # outward winding is consistent
            assert dir0 == (1 if dict(adj)[t0] else -1)
    np.testing.assert_array_equal(topo.edge_t1, topo.edges[:, 3])
    assert topo.edge_t0.flags.c_contiguous and T == topo.triangles.shape[0]
    assert topology_for(tri, pr) is topology_for(tri.copy(), pr.copy())  # memoized on content


def test_topology_open_and_inconsistent_meshes():
    tri = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]])  # tetrahedron, consistent
    bad = tri.copy()
    bad[3] = bad[3, ::-1]  # one face wound the other way
    topo = PartTopology.build(bad, [[0, 4]])
    flips = {(a, b): f for a, b, _t0, _t1, f, _d in topo.edges}
    assert sorted(flips.values()) == [-1, -1, -1, 1, 1, 1]
    opened = PartTopology.build(tri[:3], [[0, 4]])  # one face missing: its edges have one triangle
    assert int((opened.edges[:, 3] < 0).sum()) == 3
    assert np.all(opened.edge_t1[opened.edges[:, 3] < 0] == 3)  # the sentinel T
    with pytest.raises(ShapeError):
        PartTopology.build([[0, 1, 5]], [[0, 3], [3, 6]])  # a triangle across two parts
    with pytest.raises(ShapeError):
        PartTopology.build([[0, 1, 7]], [[0, 4]], n_vertices=4)


def _uv(body, cams, seed, c=0):
    v, pr, _tri = body
    wv = random_poses(np.random.default_rng(seed), v, pr, 1, sigma_rot=0.8, sigma_root=0.3)
    uv, _ = project_points(wv, cams)
    return wv, uv[0, c, :, 0].copy(), uv[0, c, :, 1].copy()


def test_triangle_signs_vs_numpy(body, cams):
    from pfmocap.render._kernels import triangle_signs

    _v, _pr, tri = body
    _, ux, uy = _uv(body, cams, 22)
    ux[5] = ux[4]  # a few exactly degenerate triangles: a repeated vertex
    uy[5] = uy[4]
    sign = np.full(len(tri), 7.0)
    triangle_signs(ux, uy, tri, 0, len(tri), sign)
    a, b, c = (np.stack([ux[tri[:, k]], uy[tri[:, k]]], 1) for k in range(3))
    cr = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]
    tol = 1e-9 * np.abs(b - a).sum(1) * np.abs(c - a).sum(1)
    want = np.where(cr > tol, 1.0, np.where(cr < -tol, -1.0, 0.0))
    np.testing.assert_array_equal(sign, want)
    assert (want == 0).any() and (want == 1).any() and (want == -1).any()


def _all_edge_extents(ux, uy, tri, H):
    """numpy/python reference: per row, min / max over EVERY triangle edge (the reference rule)."""
    xl = np.full(H, np.inf)
    xr = np.full(H, -np.inf)
    for t in tri:
        for i in range(3):
            a, b = t[i], t[(i + 1) % 3]
            ax, ay, bx, by = canonical(ux[a], uy[a], ux[b], uy[b])
            r0, r1 = row_range(ay, by, H)
            k = edge_slope(ax, ay, bx, by) if ay != by else 0.0
            for r in range(r0, r1 + 1):
                if ay == by:
                    xs = (ax, bx)
                else:
                    xs = (edge_x(ax, ay, bx, by, k, float(r)),)
                for x in xs:
                    xl[r] = min(xl[r], x)
                    xr[r] = max(xr[r], x)
    return xl, xr


def test_fold_edge_extents_equal_all_edges(body, cams):
    """The fold edges alone give exactly the per-row min / max over all edges of a part."""
    from pfmocap.render._kernels import fold_edge_extents

    _v, pr, tri = body
    topo = PartTopology.build(tri, pr)
    H = SIZE[1]
    sign = np.zeros(len(tri) + 1)
    prod = np.empty(len(topo.edges))
    n_fold = 0
    for seed in (23, 24):
        for c in range(cams.n):
            _, ux, uy = _uv(body, cams, seed, c)
            for q, (s, e) in enumerate(pr):
                ts, te = topo.part_tris[q]
                es, ee = topo.part_edges[q]
                ext = np.full((2, H), 5.0)
                ymin, ymax = uy[s:e].min(), uy[s:e].max()
                r0, r1 = fold_edge_extents(ux, uy, topo.triangles, ts, te, topo.edges, topo.edge_t0, topo.edge_t1,
                                           topo.edge_flip, topo.edge_dir, es, ee, ymin, ymax, H, sign, prod, ext)
                xl, xr = -ext[0], ext[1]
                wl, wr = _all_edge_extents(ux, uy, topo.triangles[ts:te], H)
                assert (r0, r1) == row_range(ymin, ymax, H)
                np.testing.assert_array_equal(xl[r0:r1 + 1], wl[r0:r1 + 1])
                np.testing.assert_array_equal(xr[r0:r1 + 1], wr[r0:r1 + 1])
                # the candidates: edges whose two triangles' orientations (``sign`` as the kernel
                # left it; sign[-1] = sign[T] = 0 for a missing second triangle) do not agree
                agree = sign[topo.edge_t0[es:ee]] * sign[topo.edge_t1[es:ee]] * topo.edge_flip[es:ee]
                n_fold += int((agree <= 0).sum())
    assert 0 < n_fold < 0.5 * 2 * 3 * len(topo.edges)  # the fold edges are a small subset


def test_extents_to_spans_vs_numpy():
    from pfmocap.render._geometry import pixel_span
    from pfmocap.render._kernels import extents_to_spans

    rng = np.random.default_rng(25)
    xl = rng.uniform(-20, 60, 50)
    xr = xl + rng.uniform(-3, 30, 50)
    xl[::7] = np.round(xl[::7])  # integer ends: closed spans
    xl[3], xr[3] = np.inf, -np.inf  # no edge on this row
    sa = np.zeros(50, np.int64)
    sb = np.zeros(50, np.int64)
    extents_to_spans(2, 47, np.stack([-xl, xr]), 40, sa, sb)
    for r in range(2, 48):
        want = pixel_span(xl[r], xr[r], 40) if xl[r] <= xr[r] else (1, 0)
        if want[0] > want[1]:
            assert sa[r] > sb[r]
        else:
            assert (sa[r], sb[r]) == want


def test_fold_path_random_solids_many_poses():
    rng = np.random.default_rng(26)
    solids = [convex_solid(rng.normal([0, 0, 1], [0.3, 0.3, 0.4], 3) + rng.normal(0, 0.12, (rng.integers(4, 40), 3)))
              for _ in range(8)]
    v, pr, tri = assemble(solids)
    cams = ring_rig(2, size=(96, 80), focal=110.0, radius=2.0)
    wv = random_poses(rng, v, pr, 10, sigma_rot=1.0, sigma_pos=0.1, sigma_root=0.4)
    topo = PartTopology.build(tri, pr)
    sr = rasterize_spans(wv, pr, cams, topology=topo)
    np.testing.assert_array_equal(sr.masks(), reference_masks(wv, pr, tri, cams))
    with pytest.raises(ShapeError):
        rasterize_spans(wv, pr[:4], cams, topology=topo)
