"""Fast span rasterizer: one pixel span per image row and convex part (the rasterizer stage;
``render_masks`` is the shader for pictures).

Two fast paths: with a :class:`PartTopology` (built once from the mesh triangles) the spans
come from the part's fold (silhouette) edges only and equal the dense reference exactly (the
tracker's path); without one, from the convex hull of the part's projected vertices (the older,
slower path: at near-collinear hull vertices it can differ from the reference by a pixel, seen
in 6 of 3,200 body renders of ``pfmocap bench likelihood``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pfmocap.errors import ShapeError, check_array
from pfmocap.render import _kernels
from pfmocap.render.project import DEFAULT_NEAR, as_camera_arrays, check_part_ranges
from pfmocap.render.reference import triangle_parts


@dataclass(frozen=True, eq=False)
class PartTopology:
    """Triangles and unique edges of the convex parts, grouped by part (built once per mesh).

    Attributes
    ----------
    part_ranges : (Q, 2) int64 [start, stop) vertex rows of each part.
    triangles : (T, 3) int64 global vertex indices, sorted by part (stable).
    part_tris : (Q, 2) int64 [start, stop) rows of ``triangles`` per part.
    edges : (E, 6) int64 unique edges ``(a, b, t0, t1, flip, dir0)``: vertices a < b,
        adjacent triangles t0, t1 (rows of ``triangles``; t1 = -1 where the edge does not have
        exactly two triangles: always kept), flip = +1 when the two triangles run the edge in
        opposite directions (consistent winding), -1 otherwise; dir0 = +1 when t0 runs it
        a -> b, -1 when b -> a.
    part_edges : (Q, 2) int64 [start, stop) rows of ``edges`` per part.
    n_vertices : V, the vertex count the topology was built for.

    ``edge_t0``, ``edge_t1`` (E,) int64 (t1 = T where missing), ``edge_flip``, ``edge_dir``
    (E,) float64: the same columns, contiguous, for the kernels.
    """

    part_ranges: np.ndarray
    triangles: np.ndarray
    part_tris: np.ndarray
    edges: np.ndarray
    part_edges: np.ndarray
    n_vertices: int

    @classmethod
    def build(cls, triangles, part_ranges, n_vertices: int | None = None) -> PartTopology:
        """Group ``triangles (T, 3)`` by part and find every part's unique edges.

        Parameters
        ----------
        triangles : (T, 3) int global vertex indices, each triangle inside one part.
        part_ranges : (Q, 2) int [start, stop) vertex rows of each part.
        n_vertices : V (default: the largest part stop).
        """
        pr0 = check_array("part_ranges", part_ranges, (None, 2), "iu")
        V = int(pr0[:, 1].max(initial=0)) if n_vertices is None else int(n_vertices)
        pr = check_part_ranges(pr0, V)
        tri = check_array("triangles", triangles, (None, 3), "iu").astype(np.int64)
        Q = pr.shape[0]
        if len(tri) and (tri.min() < 0 or tri.max() >= V):
            raise ShapeError(f"triangles: vertex indices must lie in [0, {V})")
        tpart = triangle_parts(tri, pr) if len(tri) else np.zeros(0, np.int64)
        order = np.argsort(tpart, kind="stable")
        tri = np.ascontiguousarray(tri[order])
        tpart = tpart[order]
        part_tris = np.stack([np.searchsorted(tpart, np.arange(Q), "left"),
                              np.searchsorted(tpart, np.arange(Q), "right")], axis=1).astype(np.int64)
        # directed half-edges i -> j of every triangle
        a = tri.reshape(-1)
        b = tri[:, [1, 2, 0]].reshape(-1)
        tid = np.repeat(np.arange(len(tri), dtype=np.int64), 3)
        lo = np.minimum(a, b)
        hi = np.maximum(a, b)
        fwd = a < b
        key = lo * max(V, 1) + hi
        srt = np.argsort(key, kind="stable")
        key, lo, hi, fwd, tid = key[srt], lo[srt], hi[srt], fwd[srt], tid[srt]
        first = np.flatnonzero(np.r_[True, key[1:] != key[:-1]]) if len(key) else np.zeros(0, np.int64)
        count = np.diff(np.r_[first, len(key)])
        E = len(first)
        edges = np.empty((E, 6), np.int64)
        edges[:, 0] = lo[first]
        edges[:, 1] = hi[first]
        edges[:, 2] = tid[first]
        two = count == 2
        second = np.minimum(first + 1, max(len(key) - 1, 0))
        edges[:, 3] = np.where(two, tid[second] if E else 0, -1)
        edges[:, 4] = np.where(two & (fwd[first] == (fwd[second] if E else False)), -1, 1)
        edges[:, 5] = np.where(fwd[first], 1, -1) if E else 0
        epart = tpart[edges[:, 2]] if E else np.zeros(0, np.int64)
        eo = np.argsort(epart, kind="stable")
        edges = np.ascontiguousarray(edges[eo])
        epart = epart[eo]
        part_edges = np.stack([np.searchsorted(epart, np.arange(Q), "left"),
                               np.searchsorted(epart, np.arange(Q), "right")], axis=1).astype(np.int64)
        for x in (pr, tri, part_tris, edges, part_edges):
            x.setflags(write=False)
        return cls(pr, tri, part_tris, edges, part_edges, V)

    @property
    def n_parts(self) -> int:
        return self.part_ranges.shape[0]

    def __post_init__(self):
        T = self.triangles.shape[0]
        e = self.edges
        cols = {"edge_t0": e[:, 2].copy(), "edge_t1": np.where(e[:, 3] >= 0, e[:, 3], T),
                "edge_flip": e[:, 4].astype(np.float64), "edge_dir": e[:, 5].astype(np.float64)}
        for k, v in cols.items():
            v = np.ascontiguousarray(v)
            v.setflags(write=False)
            object.__setattr__(self, k, v)

    def kernel_args(self) -> tuple:
        """(triangles, part_tris, edges, edge_t0, edge_t1, edge_flip, edge_dir, part_edges)."""
        return (self.triangles, self.part_tris, self.edges, self.edge_t0, self.edge_t1, self.edge_flip,
                self.edge_dir, self.part_edges)

    def check(self, part_ranges, n_vertices: int) -> None:
        """Raise ShapeError unless built for these ``part_ranges (Q, 2)`` and ``n_vertices``."""
        pr = np.asarray(part_ranges)
        if n_vertices < self.n_vertices or pr.shape != self.part_ranges.shape or not np.array_equal(pr, self.part_ranges):
            raise ShapeError(f"topology: built for part_ranges of {self.n_parts} parts over V={self.n_vertices}, "
                             f"called with {pr.shape[0]} parts over V={n_vertices}")


_TOPOLOGY_CACHE: dict = {}


def topology_for(triangles, part_ranges, n_vertices: int | None = None) -> PartTopology:
    """:meth:`PartTopology.build`, memoized on the arrays' contents (a few entries)."""
    t = np.ascontiguousarray(triangles)
    p = np.ascontiguousarray(part_ranges)
    key = (t.dtype.str, t.shape, t.tobytes(), p.dtype.str, p.shape, p.tobytes(), n_vertices)
    topo = _TOPOLOGY_CACHE.get(key)
    if topo is None:
        topo = PartTopology.build(t, p, n_vertices)
        if len(_TOPOLOGY_CACHE) >= 8:
            _TOPOLOGY_CACHE.clear()
        _TOPOLOGY_CACHE[key] = topo
    return topo


@dataclass(frozen=True)
class SpanRaster:
    """Per-part row spans of P poses in C cameras (frozen; arrays read-only).

    Attributes
    ----------
    y0, y1 : (P, C, Q) int32 first / last covered row of each part (y0 > y1: not drawn or
        outside the image).
    xa, xb : (P, C, Q, Hmax) int32 first / last covered column of row r, valid for
        y0 <= r <= y1 (xa > xb: the row holds no pixel inside the image).
    size : (C, 2) int64 image (width, height) of each camera.
    """

    y0: np.ndarray
    y1: np.ndarray
    xa: np.ndarray
    xb: np.ndarray
    size: np.ndarray

    def masks(self) -> np.ndarray:
        """Union of the parts' spans: (P, C, Hmax, Wmax) bool silhouettes."""
        P, C, Q = self.y0.shape
        Wm, Hm = self.size.max(axis=0)
        out = np.zeros((P, C, Hm, Wm), dtype=bool)
        cols = np.arange(Wm)
        for p in range(P):
            for c in range(C):
                for q in range(Q):
                    r0, r1 = int(self.y0[p, c, q]), int(self.y1[p, c, q])
                    if r0 > r1:
                        continue
                    a = self.xa[p, c, q, r0:r1 + 1, None]
                    b = self.xb[p, c, q, r0:r1 + 1, None]
                    out[p, c, r0:r1 + 1] |= (cols >= a) & (cols <= b)
        return out

    def part_masks(self, p: int, c: int) -> np.ndarray:
        """(Q, H, W) bool mask of every part of pose ``p`` in camera ``c`` (for overlays)."""
        W, H = self.size[c]
        Q = self.y0.shape[2]
        out = np.zeros((Q, H, W), dtype=bool)
        cols = np.arange(W)
        for q in range(Q):
            r0, r1 = int(self.y0[p, c, q]), int(self.y1[p, c, q])
            if r0 <= r1:
                out[q, r0:r1 + 1] = ((cols >= self.xa[p, c, q, r0:r1 + 1, None])
                                     & (cols <= self.xb[p, c, q, r0:r1 + 1, None]))
        return out


def rasterize_spans(world_vertices, part_ranges, cams, near: float = DEFAULT_NEAR, *,
                    topology: PartTopology | None = None, triangles=None) -> SpanRaster:
    """Project and rasterize convex parts into per-row spans (numba, parallel over poses).

    Parameters
    ----------
    world_vertices : (P, V, 3) float array, metres.
    part_ranges : (Q, 2) int [start, stop) vertex rows per convex part.
    cams : CameraArrays or CameraRig with C cameras.
    near : parts with any vertex at depth <= near are not drawn.
    topology : PartTopology of the mesh: fold-edge path (fast). Or ``triangles (T, 3)``
        (a topology is built and memoized). Neither: convex-hull path.
    """
    cams = as_camera_arrays(cams)
    wv = np.ascontiguousarray(check_array("world_vertices", world_vertices, (None, None, 3), "fiu"),
                              dtype=np.float64)
    pr = check_part_ranges(part_ranges, wv.shape[1])
    P, C, Q = wv.shape[0], cams.n, pr.shape[0]
    Hm = int(cams.size[:, 1].max())
    y0 = np.zeros((P, C, Q), np.int32)
    y1 = np.full((P, C, Q), -1, np.int32)
    xa = np.ones((P, C, Q, Hm), np.int32)
    xb = np.zeros((P, C, Q, Hm), np.int32)
    topo = resolve_topology(topology, triangles, pr, wv.shape[1])
    if P and Q and topo is not None:
        _kernels.fold_span_raster_kernel(wv, pr, *topo.kernel_args(), cams.K, cams.dist, cams.R, cams.t, cams.size, float(near),
                                         y0, y1, xa, xb)
    elif P and Q:
        _kernels.span_raster_kernel(wv, pr, cams.K, cams.dist, cams.R, cams.t, cams.size,
                                    float(near), y0, y1, xa, xb)
    for a in (y0, y1, xa, xb):
        a.setflags(write=False)
    return SpanRaster(y0, y1, xa, xb, cams.size)


def resolve_topology(topology, triangles, part_ranges, n_vertices: int) -> PartTopology | None:
    """The topology to use (checked against ``part_ranges (Q, 2)`` / V), or None (hull path)."""
    if topology is None and triangles is not None:
        topology = topology_for(triangles, part_ranges, n_vertices)
    if topology is not None:
        if not isinstance(topology, PartTopology):
            raise ShapeError(f"topology: expected a PartTopology, got {type(topology).__name__}")
        topology.check(part_ranges, n_vertices)
    return topology


def rasterize_hulls_2d(uv, part_ranges, size) -> np.ndarray:
    """Fast-path coverage of 2D point sets: union of the parts' convex hulls as a dense mask.

    Parameters
    ----------
    uv : (V, 2) float pixel coordinates.
    part_ranges : (Q, 2) int [start, stop) rows of ``uv`` per part.
    size : (width, height).

    Returns
    -------
    (H, W) bool, equal to ``rasterize_triangles`` of any triangulation of each hull.
    """
    uv = np.ascontiguousarray(check_array("uv", uv, (None, 2), "fiu"), dtype=np.float64)
    pr = check_part_ranges(part_ranges, uv.shape[0])
    mask = np.zeros((int(size[1]), int(size[0])), bool)
    _kernels.hull_mask_2d_kernel(uv[:, 0].copy(), uv[:, 1].copy(), pr, mask)
    return mask


def render_masks(world_vertices, part_ranges, cams, near: float = DEFAULT_NEAR, *,
                 topology: PartTopology | None = None, triangles=None) -> np.ndarray:
    """Silhouettes for pictures: (P, C, Hmax, Wmax) bool via the fast span path.

    Parameters
    ----------
    world_vertices : (P, V, 3) float array.
    part_ranges : (Q, 2) int [start, stop) vertex rows per convex part.
    cams : CameraArrays or CameraRig with C cameras.
    topology, triangles : see :func:`rasterize_spans` (same masks, fold-edge path).
    """
    return rasterize_spans(world_vertices, part_ranges, cams, near, topology=topology,
                           triangles=triangles).masks()
