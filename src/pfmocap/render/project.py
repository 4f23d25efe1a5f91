"""Projection of posed vertices into stacked cameras (numpy reference).

The cameras come as :class:`pfmocap.cameras.arrays.CameraArrays` (re-exported here), the
lens model from :mod:`pfmocap.cameras._lens` (one copy, shared with the kernels).
"""

from __future__ import annotations

import numpy as np

from pfmocap.cameras.arrays import CameraArrays, as_camera_arrays
from pfmocap.errors import ShapeError, check_array
from pfmocap.render._geometry import camera_point, distort_to_pixel

__all__ = ["DEFAULT_NEAR", "CameraArrays", "as_camera_arrays", "check_part_ranges", "project_mesh",
           "project_points"]

DEFAULT_NEAR = 0.05


def project_points(world_vertices, cams) -> tuple[np.ndarray, np.ndarray]:
    """Project world points into every camera, with distortion, in distorted pixel space.

    Parameters
    ----------
    world_vertices : (P, V, 3) float array, metres.
    cams : CameraArrays or CameraRig with C cameras.

    Returns
    -------
    uv : (P, C, V, 2) float64 pixels (garbage where ``z <= 0``).
    z : (P, C, V) float64 camera-frame depth.
    """
    cams = as_camera_arrays(cams)
    wv = check_array("world_vertices", world_vertices, (None, None, 3), "fiu").astype(np.float64)
    P, V, _ = wv.shape
    C = cams.n
    uv = np.empty((P, C, V, 2))
    z = np.empty((P, C, V))
    X, Y, Z = wv[..., 0], wv[..., 1], wv[..., 2]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for c in range(C):
            xc, yc, zc = camera_point(X, Y, Z, cams.R[c], cams.t[c])
            K, d = cams.K[c], cams.dist[c]
            u, v = distort_to_pixel(xc / zc, yc / zc, K[0, 0], K[1, 1], K[0, 2], K[1, 2], *d)
            uv[:, c, :, 0] = u
            uv[:, c, :, 1] = v
            z[:, c] = zc
    return uv, z


def check_part_ranges(part_ranges, n_vertices: int) -> np.ndarray:
    """Validate ``part_ranges (Q, 2)`` [start, stop) rows of the vertex array; returns int64."""
    pr = check_array("part_ranges", part_ranges, (None, 2), "iu").astype(np.int64)
    if np.any(pr[:, 0] < 0) or np.any(pr[:, 1] > n_vertices) or np.any(pr[:, 1] < pr[:, 0]):
        raise ShapeError(f"part_ranges: each [start, stop) must satisfy 0 <= start <= stop <= V={n_vertices}")
    return np.ascontiguousarray(pr)


def project_mesh(cams, world_vertices, part_ranges, near: float = DEFAULT_NEAR):
    """Project posed vertices and flag the drawable parts.

    Parameters
    ----------
    cams : CameraArrays or CameraRig with C cameras.
    world_vertices : (P, V, 3) float array.
    part_ranges : (Q, 2) int array, [start, stop) vertex rows of each convex part.
    near : a part with any vertex at depth <= near is not drawn (on every path).

    Returns
    -------
    uv : (P, C, V, 2) float64 pixels; drawable : (P, C, Q) bool.
    """
    uv, z = project_points(world_vertices, cams)
    pr = check_part_ranges(part_ranges, uv.shape[2])
    P, C = uv.shape[:2]
    drawable = np.zeros((P, C, pr.shape[0]), dtype=bool)
    for q, (s, e) in enumerate(pr):
        if e > s:
            drawable[:, :, q] = np.all(z[:, :, s:e] > near, axis=2)
    return uv, drawable
