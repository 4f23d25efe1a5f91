"""Camera parameters as stacked arrays, and projection of posed vertices (numpy reference)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pfmocap.errors import ShapeError, check_array
from pfmocap.render._geometry import camera_point, distort_to_pixel

DEFAULT_NEAR = 0.05


@dataclass(frozen=True)
class CameraArrays:
    """C cameras stacked as arrays, so the engine does not depend on the camera classes.

    Attributes
    ----------
    K : (C, 3, 3) float64 intrinsics (skew ignored, as in cv2.projectPoints).
    dist : (C, 5) float64 OpenCV distortion k1 k2 p1 p2 k3.
    R : (C, 3, 3) float64 world -> camera rotation, ``X_c = R X_w + t``.
    t : (C, 3) float64 translation.
    size : (C, 2) int64 image (width, height).
    names : camera names (for error messages).
    """

    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    size: np.ndarray
    names: tuple[str, ...] = ()

    def __post_init__(self):
        K = check_array("K", self.K, (None, 3, 3), "fiu").astype(np.float64)
        C = K.shape[0]
        dist = np.asarray(self.dist, dtype=np.float64)
        if dist.ndim == 2 and dist.shape[1] < 5:  # k1 k2 p1 p2 only: k3 = 0
            dist = np.concatenate([dist, np.zeros((C, 5 - dist.shape[1]))], axis=1)
        dist = check_array("dist", dist, (C, 5), "f")
        R = check_array("R", self.R, (C, 3, 3), "fiu").astype(np.float64)
        t = check_array("t", np.reshape(self.t, (C, 3)) if np.size(self.t) == 3 * C else self.t,
                        (C, 3), "fiu").astype(np.float64)
        size = check_array("size", self.size, (C, 2), "iuf").astype(np.int64)
        if np.any(size <= 0):
            raise ShapeError(f"size: image sizes must be positive, got {size.tolist()}")
        names = tuple(self.names) if self.names else tuple(f"cam{i}" for i in range(C))
        if len(names) != C:
            raise ShapeError(f"names: expected {C} camera names, got {len(names)}")
        for k, v in (("K", K), ("dist", dist), ("R", R), ("t", t), ("size", size), ("names", names)):
            if isinstance(v, np.ndarray):
                v = np.ascontiguousarray(v)
                v.setflags(write=False)
            object.__setattr__(self, k, v)

    @property
    def n(self) -> int:
        """Number of cameras C."""
        return self.K.shape[0]

    @classmethod
    def from_rig(cls, rig) -> CameraArrays:
        """Stack a ``CameraRig`` (duck-typed: ``.cameras[i].K/.dist/.R/.t/.size``, optional ``.name``)."""
        cams = list(rig.cameras if hasattr(rig, "cameras") else rig)
        if not cams:
            raise ShapeError("rig: no cameras")
        return cls(
            K=np.stack([np.asarray(c.K, float) for c in cams]),
            dist=np.stack([np.pad(np.ravel(np.asarray(c.dist, float)), (0, max(0, 5 - np.size(c.dist))))[:5]
                           for c in cams]),
            R=np.stack([np.asarray(c.R, float) for c in cams]),
            t=np.stack([np.ravel(np.asarray(c.t, float)) for c in cams]),
            size=np.array([tuple(int(s) for s in c.size) for c in cams], dtype=np.int64),
            names=tuple(str(getattr(c, "name", f"cam{i}")) for i, c in enumerate(cams)),
        )

    def scaled(self, s: int) -> CameraArrays:
        """Cameras for images downsampled by ``s``: pixel centres map as x' = (x + 0.5)/s - 0.5.

        The image size becomes ``ceil(size / s)`` (the downsampled masks pad the last block).
        """
        s = int(s)
        if s < 1:
            raise ShapeError(f"scale must be >= 1, got {s}")
        if s == 1:
            return self
        K = self.K.copy()
        K[:, 0, 0] /= s
        K[:, 0, 1] /= s
        K[:, 1, 1] /= s
        K[:, 0, 2] = (K[:, 0, 2] + 0.5) / s - 0.5
        K[:, 1, 2] = (K[:, 1, 2] + 0.5) / s - 0.5
        size = -(-self.size // s)
        return CameraArrays(K, self.dist, self.R, self.t, size, self.names)


def as_camera_arrays(cams) -> CameraArrays:
    """Accept a :class:`CameraArrays` or a duck-typed ``CameraRig``."""
    return cams if isinstance(cams, CameraArrays) else CameraArrays.from_rig(cams)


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
