"""C cameras stacked as arrays: what the render and observe kernels take.

The batched twin of :class:`pfmocap.cameras.Camera` (``CameraRig.arrays()`` builds it), with
the same conventions and the same lens model (:mod:`pfmocap.cameras._lens`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pfmocap.cameras._lens import scaled_intrinsics
from pfmocap.errors import ShapeError, check_array

__all__ = ["CameraArrays", "as_camera_arrays"]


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
        """Cameras for images downsampled by ``s``: pixel centres map as x' = (x + 0.5)/s - 0.5
        (the same rule as :meth:`pfmocap.cameras.Camera.scaled`).

        The image size becomes ``ceil(size / s)`` (the downsampled masks pad the last block).
        """
        s = int(s)
        if s < 1:
            raise ShapeError(f"scale must be >= 1, got {s}")
        if s == 1:
            return self
        return CameraArrays(scaled_intrinsics(self.K, s), self.dist, self.R, self.t, -(-self.size // s),
                            self.names)

    def transformed(self, A: np.ndarray) -> CameraArrays:
        """The same cameras in a frame ``X' = A X`` (``A`` (3, 3) a rotation): ``R' = R A^T``."""
        A = check_array("A", A, (3, 3), "f")
        return CameraArrays(self.K, self.dist, self.R @ A.T, self.t, self.size, self.names)


def as_camera_arrays(cams) -> CameraArrays:
    """Accept a :class:`CameraArrays` or a duck-typed ``CameraRig``."""
    return cams if isinstance(cams, CameraArrays) else CameraArrays.from_rig(cams)
