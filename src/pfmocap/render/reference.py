"""Reference rasterizer: every mesh triangle into a dense mask (plain numpy/python, slow).

Coverage rule (shared with the fast path): pixel (x, y), integer centre coordinates, is
covered iff it lies in the closed triangle; per row y the triangle's x-interval [xl, xr]
(from its edges, interpolated in canonical (y, x) order) gives pixels ceil(xl)..floor(xr).
"""

from __future__ import annotations

import numpy as np

from pfmocap.errors import ShapeError, check_array
from pfmocap.render._geometry import canonical, edge_slope, edge_x, pixel_span, row_range
from pfmocap.render.project import DEFAULT_NEAR, as_camera_arrays, check_part_ranges, project_mesh


def polygon_row_spans(pts: np.ndarray, H: int, W: int):
    """Yield ``(row, first, last)`` pixel spans (first <= last) of the closed convex polygon /
    triangle with vertices ``pts (n, 2)`` in an ``H x W`` image, by the coverage rule above."""
    n = len(pts)
    ys = pts[:, 1]
    r0, r1 = row_range(float(ys.min()), float(ys.max()), H)
    if r0 > r1:
        return
    edges = [canonical(float(pts[i, 0]), float(pts[i, 1]), float(pts[(i + 1) % n, 0]), float(pts[(i + 1) % n, 1]))
             for i in range(n)]
    slopes = [edge_slope(ax, ay, bx, by) if ay != by else 0.0 for ax, ay, bx, by in edges]
    for r in range(r0, r1 + 1):
        y = float(r)
        xl, xr = np.inf, -np.inf
        for (ax, ay, bx, by), k in zip(edges, slopes):
            if ay <= y <= by:
                if y == ay:
                    xl, xr = min(xl, ax), max(xr, ax)
                if y == by:
                    xl, xr = min(xl, bx), max(xr, bx)
                if y != ay and y != by:
                    x = edge_x(ax, ay, bx, by, k, y)
                    xl, xr = min(xl, x), max(xr, x)
        if xl <= xr:
            a, b = pixel_span(xl, xr, W)
            if a <= b:
                yield r, a, b


def _fill_polygon_edges(mask: np.ndarray, pts: np.ndarray) -> None:
    """OR into ``mask (H, W)`` the closed convex polygon / triangle with vertices ``pts (n, 2)``."""
    H, W = mask.shape
    for r, a, b in polygon_row_spans(pts, H, W):
        mask[r, a:b + 1] = True


def rasterize_triangles(uv, triangles, size) -> np.ndarray:
    """Dense mask of the union of closed 2D triangles.

    Parameters
    ----------
    uv : (V, 2) float pixel coordinates.
    triangles : (T, 3) int vertex indices.
    size : (width, height).

    Returns
    -------
    (H, W) bool mask.
    """
    uv = check_array("uv", uv, (None, 2), "fiu").astype(np.float64)
    tri = check_array("triangles", triangles, (None, 3), "iu")
    W, H = int(size[0]), int(size[1])
    mask = np.zeros((H, W), dtype=bool)
    for t in tri:
        _fill_polygon_edges(mask, uv[t])
    return mask


def triangle_parts(triangles, part_ranges) -> np.ndarray:
    """Part index of every triangle ``(T,)`` (a triangle must lie inside one part)."""
    tri = np.asarray(triangles)
    pr = np.asarray(part_ranges)
    part = np.searchsorted(pr[:, 1], tri[:, 0], side="right")
    bad = (part >= len(pr))
    part = np.minimum(part, len(pr) - 1)
    bad |= ~np.all((tri >= pr[part, 0:1]) & (tri < pr[part, 1:2]), axis=1)
    if np.any(bad):
        raise ShapeError(f"triangles: {int(bad.sum())} triangle(s) are not inside a single part")
    return part


def reference_masks(world_vertices, part_ranges, triangles, cams, near: float = DEFAULT_NEAR) -> np.ndarray:
    """Silhouettes by per-triangle rasterization (the exact reference of the fast path).

    Parameters
    ----------
    world_vertices : (P, V, 3) float array.
    part_ranges : (Q, 2) int [start, stop) vertex rows per convex part.
    triangles : (T, 3) int global vertex indices, each triangle inside one part.
    cams : CameraArrays or CameraRig (C cameras).
    near : parts with any vertex at depth <= near are not drawn.

    Returns
    -------
    (P, C, Hmax, Wmax) bool; camera c uses the top-left ``size[c]`` block.
    """
    cams = as_camera_arrays(cams)
    uv, drawable = project_mesh(cams, world_vertices, part_ranges, near)
    pr = check_part_ranges(part_ranges, uv.shape[2])
    tri = check_array("triangles", triangles, (None, 3), "iu")
    tpart = triangle_parts(tri, pr)
    P, C = uv.shape[:2]
    Wm, Hm = cams.size.max(axis=0)
    out = np.zeros((P, C, Hm, Wm), dtype=bool)
    for p in range(P):
        for c in range(C):
            w, h = cams.size[c]
            keep = drawable[p, c, tpart]
            out[p, c, :h, :w] = rasterize_triangles(uv[p, c], tri[keep], (w, h))
    return out
