"""Fast span rasterizer: per convex part, the convex hull of its projected vertices -> one
pixel span per image row (the rasterizer stage; ``render_masks`` is the shader for pictures)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pfmocap.errors import check_array
from pfmocap.render import _kernels
from pfmocap.render.project import DEFAULT_NEAR, as_camera_arrays, check_part_ranges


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


def rasterize_spans(world_vertices, part_ranges, cams, near: float = DEFAULT_NEAR) -> SpanRaster:
    """Project and rasterize convex parts into per-row spans (numba, parallel over poses).

    Parameters
    ----------
    world_vertices : (P, V, 3) float array, metres.
    part_ranges : (Q, 2) int [start, stop) vertex rows per convex part.
    cams : CameraArrays or CameraRig with C cameras.
    near : parts with any vertex at depth <= near are not drawn.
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
    if P and Q:
        _kernels.span_raster_kernel(wv, pr, cams.K, cams.dist, cams.R, cams.t, cams.size,
                                    float(near), y0, y1, xa, xb)
    for a in (y0, y1, xa, xb):
        a.setflags(write=False)
    return SpanRaster(y0, y1, xa, xb, cams.size)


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


def render_masks(world_vertices, part_ranges, cams, near: float = DEFAULT_NEAR) -> np.ndarray:
    """Silhouettes for pictures: (P, C, Hmax, Wmax) bool via the fast span path.

    Parameters
    ----------
    world_vertices : (P, V, 3) float array.
    part_ranges : (Q, 2) int [start, stop) vertex rows per convex part.
    cams : CameraArrays or CameraRig with C cameras.
    """
    return rasterize_spans(world_vertices, part_ranges, cams, near).masks()
