"""Render stage: projected convex body parts -> silhouettes (body-agnostic).

One coverage rule on every path: pixel centre (x, y) inside the closed projected part, per
row ``ceil(xl)..floor(xr)`` from a canonical edge/row intersection. The reference rasterizes
every mesh triangle densely (numpy); the fast path (numba) takes per row the extremes of the
part's *fold edges* (edges between oppositely oriented projected triangles, from a
:class:`PartTopology` built once per mesh), or, without a topology, of its 2D convex hull.
"""

from pfmocap.render.project import (
    DEFAULT_NEAR,
    CameraArrays,
    as_camera_arrays,
    project_mesh,
    project_points,
)
from pfmocap.render.reference import rasterize_triangles, reference_masks
from pfmocap.render.spans import (
    PartTopology,
    SpanRaster,
    rasterize_hulls_2d,
    rasterize_spans,
    render_masks,
    topology_for,
)

__all__ = [
    "DEFAULT_NEAR",
    "CameraArrays",
    "PartTopology",
    "SpanRaster",
    "as_camera_arrays",
    "project_mesh",
    "project_points",
    "rasterize_hulls_2d",
    "rasterize_spans",
    "rasterize_triangles",
    "reference_masks",
    "render_masks",
    "topology_for",
]
