"""Render stage: projected convex body parts -> silhouettes (body-agnostic).

Two paths with one coverage rule: pixel centre (x, y) inside the closed convex hull of a
part's projected vertices, per row ``ceil(xl)..floor(xr)``. The reference rasterizes every
mesh triangle densely (numpy); the fast path computes one span per row and part (numba).
"""

from pfmocap.render.project import (
                                    DEFAULT_NEAR,
                                    CameraArrays,
                                    as_camera_arrays,
                                    project_mesh,
                                    project_points,
)
from pfmocap.render.reference import rasterize_triangles, reference_masks
from pfmocap.render.spans import SpanRaster, rasterize_hulls_2d, rasterize_spans, render_masks

__all__ = [
                                    "DEFAULT_NEAR",
                                    "CameraArrays",
                                    "SpanRaster",
                                    "as_camera_arrays",
                                    "project_mesh",
                                    "project_points",
                                    "rasterize_hulls_2d",
                                    "rasterize_spans",
                                    "rasterize_triangles",
                                    "reference_masks",
                                    "render_masks",
]
