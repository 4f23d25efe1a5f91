"""Scalar geometry shared verbatim by the numpy reference and the numba kernels.

Both paths must produce bit-identical pixel coordinates and row intersections, so the
formulas live here once, as plain Python functions over scalars or numpy arrays; the
kernels compile the same functions with numba (no fastmath: IEEE operations in the same
order give the same bits).
"""

from __future__ import annotations

import math

from pfmocap.cameras._lens import camera_point, distort_to_pixel  # the lens model, once (cameras/)

__all__ = ["camera_point", "canonical", "distort_to_pixel", "edge_slope", "edge_x", "pixel_span", "row_range"]


def edge_slope(ax, ay, bx, by):
    """dx/dy of a non-horizontal edge in canonical order (computed once per edge)."""
    return (bx - ax) / (by - ay)


def edge_x(ax, ay, bx, by, k, y):
    """x where row ``y`` meets the edge a-b (canonical (y, x) order, ay <= y <= by, slope k).

    An endpoint on the row returns its own x exactly, so every edge through a vertex
    agrees there; otherwise one fixed formula ``ax + (y - ay) * k``.
    """
    if y == ay:
        return ax
    if y == by:
        return bx
    return ax + (y - ay) * k


def canonical(ax, ay, bx, by):
    """Order an edge's endpoints by (y, x) so a shared edge is interpolated identically."""
    if ay < by or (ay == by and ax <= bx):
        return ax, ay, bx, by
    return bx, by, ax, ay


def pixel_span(xl, xr, width):
    """Integer pixel columns ``ceil(xl)..floor(xr)`` clipped to ``[0, width-1]`` (a > b: empty)."""
    a = math.ceil(max(xl, -1.0))
    b = math.floor(min(xr, float(width)))
    a = max(a, 0)
    b = min(b, width - 1)
    return a, b


def row_range(ymin, ymax, height):
    """Integer rows ``ceil(ymin)..floor(ymax)`` clipped to ``[0, height-1]``."""
    a = math.ceil(max(ymin, -1.0))
    b = math.floor(min(ymax, float(height)))
    a = max(a, 0)
    b = min(b, height - 1)
    return a, b


def triangle_area2(u0, v0, u1, v1, u2, v2):
    """Twice the signed area of a projected triangle (the barycentric denominator)."""
    return (u1 - u0) * (v2 - v0) - (u2 - u0) * (v1 - v0)


def inverse_depth(u0, v0, iz0, u1, v1, iz1, u2, v2, iz2, area2, x, y):
    """Perspective-correct 1 / depth at pixel centre (x, y) of a projected triangle.

    ``iz*`` are the vertices' 1 / camera depth, ``area2`` is :func:`triangle_area2` (not 0).
    Screen-space barycentrics interpolate 1/z linearly; the result is clamped to the
    vertices' range (pixels on an edge can sit a rounding error outside). Elementwise on
    scalars or arrays; the operation order is the contract of the z-buffer kernel.
    """
    w0 = ((u1 - x) * (v2 - y) - (u2 - x) * (v1 - y)) / area2
    w1 = ((u2 - x) * (v0 - y) - (u0 - x) * (v2 - y)) / area2
    w2 = 1.0 - w0 - w1
    iz = w0 * iz0 + w1 * iz1 + w2 * iz2
    lo = min(iz0, min(iz1, iz2))
    hi = max(iz0, max(iz1, iz2))
    return min(max(iz, lo), hi)
