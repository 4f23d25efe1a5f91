"""The lens model, written once: world -> camera coordinates and OpenCV's 5-term distortion.

Plain Python over scalars or numpy arrays; :class:`pfmocap.cameras.Camera` calls them on
arrays and the render kernels compile the very same functions with numba (no fastmath: IEEE
operations in the same order give the same bits on both paths). The operation order is the
contract.
"""

from __future__ import annotations


def distort_to_pixel(xn, yn, fx, fy, cx, cy, k1, k2, p1, p2, k3):
    """OpenCV distortion (k1 k2 p1 p2 k3) of normalized coordinates, then the pinhole K (no skew).

    With ``fx = fy = 1, cx = cy = 0`` it returns the distorted normalized coordinates exactly.
    """
    r2 = xn * xn + yn * yn
    r4 = r2 * r2
    r6 = r4 * r2
    radial = 1.0 + k1 * r2 + k2 * r4 + k3 * r6
    xy2 = 2.0 * xn * yn
    xd = xn * radial + p1 * xy2 + p2 * (r2 + 2.0 * xn * xn)
    yd = yn * radial + p1 * (r2 + 2.0 * yn * yn) + p2 * xy2
    return fx * xd + cx, fy * yd + cy


def camera_point(X, Y, Z, R, t):
    """World -> camera coordinates ``R X + t`` written out term by term (no BLAS reordering)."""
    xc = R[0, 0] * X + R[0, 1] * Y + R[0, 2] * Z + t[0]
    yc = R[1, 0] * X + R[1, 1] * Y + R[1, 2] * Z + t[1]
    zc = R[2, 0] * X + R[2, 1] * Y + R[2, 2] * Z + t[2]
    return xc, yc, zc


def scaled_intrinsics(K, factor: float):
    """``K (..., 3, 3)`` of an image resized by ``1 / factor``: pixel centres map as
    ``x' = (x + 0.5) / factor - 0.5`` (focal lengths and skew divided by ``factor``)."""
    K = K.copy()
    f = factor
    K[..., 0, 0] /= f
    K[..., 0, 1] /= f
    K[..., 1, 1] /= f
    K[..., 0, 2] = (K[..., 0, 2] + 0.5) / f - 0.5
    K[..., 1, 2] = (K[..., 1, 2] + 0.5) / f - 0.5
    return K


def look_at(center, target, up=(0.0, 0.0, 1.0)):
    """World -> camera ``R (3, 3)``, ``t (3,)`` of a camera at ``center`` looking at ``target``
    (OpenCV axes: z forward, x right, y down; ``up`` is the world's up direction)."""
    import numpy as np

    c = np.asarray(center, float)
    z = np.asarray(target, float) - c
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ c
