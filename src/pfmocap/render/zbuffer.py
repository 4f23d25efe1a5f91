"""Z-buffer rendering of a mesh with the triangle index as colour (which triangle each pixel sees).

Used to learn the appearance model (``pfmocap.observe.appearance``): every visible pixel goes
to its nearest triangle. Coverage is the renderer's one rule (pixel centre inside the closed
projected triangle, rows ``ceil(xl)..floor(xr)`` from canonical edge intersections, see
``pfmocap.render.reference``); depth is the perspective-correct interpolation of 1/z
(``_geometry.inverse_depth``); edge-on triangles (zero projected area) are not drawn; ties
keep the lower triangle index. ``render_triangle_ids`` (numba) equals
``render_triangle_ids_reference`` (plain Python) exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pfmocap.errors import ShapeError, check_array
from pfmocap.render import _geometry as g
from pfmocap.render.project import DEFAULT_NEAR, as_camera_arrays, check_part_ranges, project_mesh
from pfmocap.render.reference import polygon_row_spans, triangle_parts


@dataclass(frozen=True, eq=False)
class TriangleIdImage:
    """The z-buffer of one pose in C cameras.

    Attributes
    ----------
    ids : (C, Hmax, Wmax) int32 index of the nearest triangle at each pixel, -1 where none
        (camera c uses the top-left ``size[c]`` block).
    inv_depth : (C, Hmax, Wmax) float64 1 / camera depth of that triangle there (0 where none).
    """

    ids: np.ndarray
    inv_depth: np.ndarray

    @property
    def mask(self) -> np.ndarray:
        """(C, Hmax, Wmax) bool: pixels that see the mesh."""
        return self.ids >= 0


def _prepare(world_vertices, part_ranges, triangles, cams):
    cams = as_camera_arrays(cams)
    wv = np.ascontiguousarray(check_array("world_vertices", world_vertices, (None, 3), "fiu"),
                              dtype=np.float64)
    pr = check_part_ranges(part_ranges, wv.shape[0])
    tri = np.ascontiguousarray(check_array("triangles", triangles, (None, 3), "iu"), dtype=np.int64)
    if len(tri) and (tri.min() < 0 or tri.max() >= wv.shape[0]):
        raise ShapeError(f"triangles: vertex indices must lie in [0, {wv.shape[0]})")
    tpart = triangle_parts(tri, pr) if len(tri) else np.zeros(0, np.int64)
    return cams, wv, pr, tri, np.ascontiguousarray(tpart, dtype=np.int64)


def render_triangle_ids(world_vertices, part_ranges, triangles, cams,
                        near: float = DEFAULT_NEAR) -> TriangleIdImage:
    """Z-buffer render of one posed mesh, the triangle index as colour (numba).

    Parameters
    ----------
    world_vertices : (V, 3) float posed vertices, metres.
    part_ranges : (Q, 2) int [start, stop) vertex rows per convex part (a part with a vertex
        at depth <= near is not drawn, as on every render path).
    triangles : (T, 3) int global vertex indices, each inside one part.
    cams : CameraArrays or CameraRig with C cameras.
    near : near plane (m).

    Returns
    -------
    TriangleIdImage with ids (C, Hmax, Wmax) int32 (-1 = no triangle) and inv_depth.
    """
    from pfmocap.render import _kernels_zbuffer

    cams, wv, pr, tri, tpart = _prepare(world_vertices, part_ranges, triangles, cams)
    Wm, Hm = cams.size.max(axis=0)
    ids = np.full((cams.n, Hm, Wm), -1, np.int32)
    zbuf = np.zeros((cams.n, Hm, Wm), np.float64)
    if len(tri) and len(pr):
        _kernels_zbuffer.zbuffer_kernel(wv, pr, tri, tpart, cams.K, cams.dist, cams.R, cams.t, cams.size,
                                        float(near), ids, zbuf)
    ids.setflags(write=False)
    zbuf.setflags(write=False)
    return TriangleIdImage(ids, zbuf)


def render_triangle_ids_reference(world_vertices, part_ranges, triangles, cams,
                                  near: float = DEFAULT_NEAR) -> TriangleIdImage:
    """Plain-Python reference of :func:`render_triangle_ids` (same shapes, same values; slow)."""
    cams, wv, pr, tri, tpart = _prepare(world_vertices, part_ranges, triangles, cams)
    uv, drawable = project_mesh(cams, wv[None], pr, near)
    from pfmocap.render.project import project_points

    _, z = project_points(wv[None], cams)
    Wm, Hm = cams.size.max(axis=0)
    ids = np.full((cams.n, Hm, Wm), -1, np.int32)
    zbuf = np.zeros((cams.n, Hm, Wm), np.float64)
    for c in range(cams.n):
        W, H = (int(s) for s in cams.size[c])
        u = uv[0, c, :, 0]
        v = uv[0, c, :, 1]
        iz = 1.0 / z[0, c]
        for k, (a, b, cc) in enumerate(tri):
            if not drawable[0, c, tpart[k]]:
                continue
            pu = (float(u[a]), float(u[b]), float(u[cc]))
            pv = (float(v[a]), float(v[b]), float(v[cc]))
            area2 = g.triangle_area2(pu[0], pv[0], pu[1], pv[1], pu[2], pv[2])
            if not (area2 > 0.0 or area2 < 0.0):
                continue
            for r, pa, pb in polygon_row_spans(np.array([pu, pv]).T, H, W):
                y = float(r)
                for x in range(pa, pb + 1):
                    d = g.inverse_depth(pu[0], pv[0], float(iz[a]), pu[1], pv[1], float(iz[b]),
                                        pu[2], pv[2], float(iz[cc]), area2, float(x), y)
                    if d > zbuf[c, r, x]:
                        zbuf[c, r, x] = d
                        ids[c, r, x] = k
    return TriangleIdImage(ids, zbuf)


def facing_cameras(world_vertices, triangles, cams, min_cos: float = 0.0) -> np.ndarray:
    """Which triangles face which camera: (C, T) bool, cos(normal, direction to camera) > min_cos.

    Parameters
    ----------
    world_vertices : (V, 3) float; triangles : (T, 3) int with outward winding.
    cams : CameraArrays or CameraRig (C cameras); min_cos : threshold in [-1, 1).
    """
    cams = as_camera_arrays(cams)
    wv = check_array("world_vertices", world_vertices, (None, 3), "fiu").astype(np.float64)
    tri = check_array("triangles", triangles, (None, 3), "iu")
    a, b, c = wv[tri[:, 0]], wv[tri[:, 1]], wv[tri[:, 2]]
    n = np.cross(b - a, c - a)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    centre = (a + b + c) / 3.0
    cc = -np.einsum("cji,cj->ci", cams.R, cams.t)  # camera centres (C, 3)
    d = cc[:, None, :] - centre[None]
    d /= np.maximum(np.linalg.norm(d, axis=2, keepdims=True), 1e-300)
    return np.einsum("ctk,tk->ct", d, n) > float(min_cos)
