"""Calibrated pinhole cameras and ordered camera rigs.

Conventions (written down once, used by every stage):

* Model: OpenCV pinhole with five distortion terms ``dist = (k1, k2, p1, p2, k3)``.
  A world point ``X_w`` maps to camera coordinates ``X_c = R X_w + t`` (``R`` world->camera,
  ``t`` in metres, camera looks along +z, x right, y down). With ``x = X_c / z`` and
  ``r2 = x^2 + y^2``::

      radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3
      x'' = x radial + 2 p1 x y + p2 (r2 + 2 x^2)
      y'' = y radial + p1 (r2 + 2 y^2) + 2 p2 x y
      u = fx x'' + s y'' + cx,   v = fy y'' + cy      (K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]])

  which is exactly ``cv2.projectPoints`` (that ignores the skew ``s``; every calibration we read
  has ``s = 0`` except HumanEva's optional ``alpha_c``, which we honour).
* Pixels: (0, 0) is the *centre* of the top-left pixel; ``u`` grows to the right, ``v`` down.
* ``size = (width, height)`` in pixels (numpy images are ``(H, W)``).
* Units: metres and radians.

Points behind the camera (z <= 0) are projected by the same formula (mirrored); use
:meth:`Camera.project_with_depth` to know which ones are in front.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from pfmocap._arrays import readonly
from pfmocap.cameras._lens import distort_to_pixel, look_at, scaled_intrinsics
from pfmocap.errors import CalibrationError, ShapeError, check_array

__all__ = ["Camera", "CameraRig", "look_at", "rodrigues", "rodrigues_to_matrix"]

_ORTHO_TOL = 1e-4  # max |R R^T - I| accepted (calibration files print R with ~6 digits)


def rodrigues_to_matrix(rvec) -> np.ndarray:
    """Rotation matrix of a Rodrigues vector (axis * angle), as ``cv2.Rodrigues``.

    Parameters
    ----------
    rvec : array (3,)
    """
    r = np.asarray(rvec, dtype=np.float64).reshape(3)
    theta = float(np.linalg.norm(r))
    if theta < 1e-300:
        return np.eye(3)
    k = r / theta
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    c, s = math.cos(theta), math.sin(theta)
    return c * np.eye(3) + (1.0 - c) * np.outer(k, k) + s * kx


def rodrigues(R) -> np.ndarray:
    """Rodrigues vector (3,) of a rotation matrix ``R (3, 3)`` (via ``cv2.Rodrigues``)."""
    import cv2

    r, _ = cv2.Rodrigues(np.asarray(R, dtype=np.float64).reshape(3, 3))
    return r.reshape(3)


def _distort_normalized(x: np.ndarray, y: np.ndarray, dist: np.ndarray):
    """Apply OpenCV's 5-term distortion to normalized coordinates (any equal shapes): the one
    lens polynomial of :mod:`pfmocap.cameras._lens` with a unit pinhole."""
    return distort_to_pixel(x, y, 1.0, 1.0, 0.0, 0.0, *dist)


def _undistort_normalized(xd: np.ndarray, yd: np.ndarray, dist: np.ndarray, iterations: int = 50):
    """Invert :func:`_distort_normalized` by Newton's method (analytic 2x2 Jacobian)."""
    k1, k2, p1, p2, k3 = dist
    x, y = xd.copy(), yd.copy()
    if not np.any(dist):
        return x, y
    for _ in range(iterations):
        x2, y2 = x * x, y * y
        r2 = x2 + y2
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        drad = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d radial / d r2
        fx, fy = _distort_normalized(x, y, dist)
        fx = fx - xd
        fy = fy - yd
        j11 = radial + 2.0 * x2 * drad + 2.0 * p1 * y + 6.0 * p2 * x
        j12 = j21 = 2.0 * x * y * drad + 2.0 * p1 * x + 2.0 * p2 * y  # the Jacobian is symmetric
        j22 = radial + 2.0 * y2 * drad + 6.0 * p1 * y + 2.0 * p2 * x
        det = j11 * j22 - j12 * j21
        with np.errstate(divide="ignore", invalid="ignore"):
            dx = (j22 * fx - j12 * fy) / det
            dy = (-j21 * fx + j11 * fy) / det
        x = x - dx
        y = y - dy
        if np.nanmax(np.abs(np.concatenate([dx.ravel(), dy.ravel(), [0.0]]))) < 1e-15:
            break
    # points without a preimage (beyond a fold of the distortion) come back as NaN
    rx, ry = _distort_normalized(x, y, dist)
    bad = ~(np.hypot(rx - xd, ry - yd) <= 1e-9 * (1.0 + np.hypot(xd, yd)))
    if np.any(bad):
        x = np.where(bad, np.nan, x)
        y = np.where(bad, np.nan, y)
    return x, y


_PARAMS = ("K", "dist", "R", "t")  # the array parameters of a Camera


@dataclass(frozen=True, eq=False)
class Camera:
    """One calibrated camera (OpenCV model, see the module docstring for conventions).

    Parameters
    ----------
    name : str
    size : (int, int)
        Image ``(width, height)`` in pixels.
    K : array (3, 3)
        Intrinsic matrix, positive focal lengths, last row (0, 0, 1).
    dist : array (5,)
        ``k1 k2 p1 p2 k3``; 4 values are accepted and padded with ``k3 = 0``.
    R : array (3, 3)
        World -> camera rotation (orthonormal, det +1).
    t : array (3,)
        World -> camera translation in metres (``X_c = R X_w + t``).

    Invalid values raise :class:`~pfmocap.errors.CalibrationError` naming the camera.
    """

    name: str
    size: tuple[int, int]
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self):
        name = str(self.name)
        object.__setattr__(self, "name", name)

        def bad(msg: str):
            raise CalibrationError(f"camera {name!r}: {msg}")

        try:
            size = tuple(self.size)
            if len(size) != 2:
                raise ValueError
            w, h = (float(s) for s in size)
        except (TypeError, ValueError):
            bad(f"size must be (width, height), got {self.size!r}")
        if not (w.is_integer() and h.is_integer() and w > 0 and h > 0):
            bad(f"size must be two positive integers (width, height), got {self.size!r}")
        object.__setattr__(self, "size", (int(w), int(h)))

        def arr(label, value, shape):
            try:
                a = np.asarray(value, dtype=np.float64)
            except (TypeError, ValueError):
                bad(f"{label} is not numeric: {value!r}")
            if label == "dist" and a.shape == (4,):
                a = np.concatenate([a, [0.0]])
            if a.shape != shape:
                bad(f"{label} must have shape {shape}, got {a.shape}")
            if not np.all(np.isfinite(a)):
                bad(f"{label} has non-finite values (NaN/inf): {a.tolist()}")
            return readonly(a, np.float64)

        K = arr("K", self.K, (3, 3))
        dist = arr("dist", self.dist, (5,))
        R = arr("R", self.R, (3, 3))
        t = arr("t", self.t, (3,))
        if not (K[0, 0] > 0 and K[1, 1] > 0):
            bad(f"focal lengths must be positive, got fx={K[0, 0]}, fy={K[1, 1]}")
        if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
            bad(f"K must be upper triangular with K[2, 2] = 1, got {K.tolist()}")
        ortho = float(np.max(np.abs(R @ R.T - np.eye(3))))
        if ortho > _ORTHO_TOL:
            bad(f"R is not orthonormal (max |R R^T - I| = {ortho:.3g})")
        det = float(np.linalg.det(R))
        if det <= 0:
            bad(f"R must be a rotation (det +1), got det {det:.6g}")
        for k, v in zip(_PARAMS, (K, dist, R, t)):
            object.__setattr__(self, k, v)

    # ------------------------------------------------------------------ constructors / identity
    @classmethod
    def from_rvec(cls, name: str, size, K, dist, rvec, t) -> Camera:
        """Build a camera from a Rodrigues rotation vector ``rvec (3,)`` (world -> camera)."""
        try:
            r = np.asarray(rvec, dtype=np.float64)
        except (TypeError, ValueError):
            raise CalibrationError(f"camera {name!r}: rotation is not numeric: {rvec!r}") from None
        if r.size != 3:
            raise CalibrationError(f"camera {name!r}: rotation vector must have 3 values, got shape {r.shape}")
        if not np.all(np.isfinite(r)):
            raise CalibrationError(f"camera {name!r}: rotation has non-finite values: {r.ravel().tolist()}")
        return cls(name, size, K, dist, rodrigues_to_matrix(r), t)

    def replace(self, **changes) -> Camera:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def _same(self, other: Camera, equal) -> bool:
        """Same name and size, and ``equal(a, b)`` for every array parameter."""
        return (
            self.name == other.name
            and self.size == other.size
            and all(equal(getattr(self, k), getattr(other, k)) for k in _PARAMS)
        )

    def __eq__(self, other):
        if not isinstance(other, Camera):
            return NotImplemented
        return self._same(other, np.array_equal)

    def __getstate__(self):
        # the remap cache can be large (2 float32 images): never pickle it
        state = dict(self.__dict__)
        state["_cache"] = {}
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        for k in _PARAMS:
            self.__dict__[k] = readonly(self.__dict__[k], np.float64)

    def __hash__(self):
        return hash((self.name, self.size, *(getattr(self, k).tobytes() for k in _PARAMS)))

    def allclose(self, other: Camera, rtol: float = 1e-12, atol: float = 1e-12) -> bool:
        """Same name and size, and all parameters equal within tolerance."""
        return self._same(other, lambda a, b: np.allclose(a, b, rtol=rtol, atol=atol))

    # ------------------------------------------------------------------ derived quantities
    @property
    def width(self) -> int:
        return self.size[0]

    @property
    def height(self) -> int:
        return self.size[1]

    @property
    def rvec(self) -> np.ndarray:
        """Rodrigues vector (3,) of ``R``."""
        return rodrigues(self.R)

    @property
    def center(self) -> np.ndarray:
        """Camera centre in world coordinates (3,): ``-R^T t``."""
        return -self.R.T @ self.t

    @property
    def P(self) -> np.ndarray:
        """Projection matrix ``K [R | t]`` (3, 4) of the undistorted pinhole."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    # ------------------------------------------------------------------ projection
    def to_camera(self, X) -> np.ndarray:
        """World points to camera coordinates.

        Parameters
        ----------
        X : array (..., 3)

        Returns
        -------
        array (..., 3)
        """
        X = check_array("X", X, (..., 3), "fiu")
        return X @ self.R.T + self.t

    def _apply_K(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Image-plane coordinates (any equal shapes) -> pixels ``(..., 2)`` through ``K``."""
        K = self.K
        return np.stack([K[0, 0] * x + K[0, 1] * y + K[0, 2], K[1, 1] * y + K[1, 2]], axis=-1)

    def _normalized_to_pixels(self, xn: np.ndarray, yn: np.ndarray) -> np.ndarray:
        return self._apply_K(*_distort_normalized(xn, yn, self.dist))

    def project_with_depth(self, X) -> tuple[np.ndarray, np.ndarray]:
        """Project world points with distortion and also return their camera depth.

        Parameters
        ----------
        X : array (..., 3)

        Returns
        -------
        uv : array (..., 2)
            Pixels (distorted image).
        z : array (...)
            Depth along the optical axis (> 0 in front of the camera).
        """
        Xc = self.to_camera(X)
        z = Xc[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = Xc[..., 0] / z
            yn = Xc[..., 1] / z
        return self._normalized_to_pixels(xn, yn), z

    def project(self, X) -> np.ndarray:
        """Project world points to (distorted) pixels, exactly as ``cv2.projectPoints``.

        Parameters
        ----------
        X : array (..., 3)

        Returns
        -------
        array (..., 2)
        """
        return self.project_with_depth(X)[0]

    # ------------------------------------------------------------------ (un)distortion
    def _pixels_to_normalized_distorted(self, uv):
        """Checked pixels ``uv (N, 2)`` -> distorted normalized ``(x, y)``, the inverse of ``K``."""
        uv = check_array("uv", uv, (None, 2), "fiu").astype(np.float64)
        K = self.K
        yd = (uv[..., 1] - K[1, 2]) / K[1, 1]
        xd = (uv[..., 0] - K[0, 2] - K[0, 1] * yd) / K[0, 0]
        return xd, yd

    def normalize_points(self, uv) -> np.ndarray:
        """Distorted pixels -> undistorted normalized image coordinates ``(x/z, y/z)``.

        Parameters
        ----------
        uv : array (N, 2)

        Returns
        -------
        array (N, 2)
        """
        xd, yd = self._pixels_to_normalized_distorted(uv)
        x, y = _undistort_normalized(xd, yd, self.dist)
        return np.stack([x, y], axis=-1)

    def undistort_points(self, uv) -> np.ndarray:
        """Distorted pixels -> pixels of the ideal pinhole with the same ``K``.

        Same as ``cv2.undistortPoints(uv, K, dist, P=K)`` but solved by Newton's method to
        ~1e-9 px (OpenCV's default 5 fixed-point iterations can be off by pixels under
        strong distortion). Pixels with no undistorted preimage (outside the valid region
        of the distortion polynomial) give NaN.

        Parameters
        ----------
        uv : array (N, 2)

        Returns
        -------
        array (N, 2)
        """
        xy = self.normalize_points(uv)
        return self._apply_K(xy[:, 0], xy[:, 1])

    def distort_points(self, uv) -> np.ndarray:
        """Ideal pinhole pixels (same ``K``) -> distorted pixels; inverse of :meth:`undistort_points`.

        Parameters
        ----------
        uv : array (N, 2)

        Returns
        -------
        array (N, 2)
        """
        x, y = self._pixels_to_normalized_distorted(uv)
        return self._normalized_to_pixels(x, y)

    def undistort_maps(self) -> tuple[np.ndarray, np.ndarray]:
        """``cv2.remap`` maps (H, W) float32 x and y of the undistorted image (cached)."""
        maps = self._cache.get("undistort_maps")
        if maps is None:
            import cv2

            mx, my = cv2.initUndistortRectifyMap(self.K, self.dist, None, self.K, self.size, cv2.CV_32FC1)
            maps = (readonly(mx, copy=False), readonly(my, copy=False))
            self._cache["undistort_maps"] = maps
        return maps

    def undistort_image(self, img, interpolation: int | None = None) -> np.ndarray:
        """Resample an image of this camera to the ideal pinhole with the same ``K``.

        Parameters
        ----------
        img : array (H, W) or (H, W, ch)
            With ``(W, H) == size``.
        interpolation : cv2 interpolation flag, default ``cv2.INTER_LINEAR``.

        Returns
        -------
        array like ``img``
        """
        import cv2

        img = np.asarray(img)
        if img.ndim not in (2, 3) or (img.shape[1], img.shape[0]) != self.size:
            raise ShapeError(
                f"camera {self.name!r}: image must be (H, W[, ch]) = ({self.size[1]}, {self.size[0]}, ...), got {img.shape}"
            )
        mx, my = self.undistort_maps()
        flag = cv2.INTER_LINEAR if interpolation is None else interpolation
        return cv2.remap(img, mx, my, flag, borderMode=cv2.BORDER_CONSTANT)

    # ------------------------------------------------------------------ rays / scaling
    def rays(self, uv) -> tuple[np.ndarray, np.ndarray]:
        """World-space viewing rays through (distorted) pixels.

        Parameters
        ----------
        uv : array (N, 2)

        Returns
        -------
        origin : array (3,)
            The camera centre.
        dirs : array (N, 3)
            Unit directions in world coordinates (pointing in front of the camera).
        """
        xy = self.normalize_points(uv)
        d = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1) @ self.R  # R^T d per row
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return self.center, d

    def scaled(self, factor: float) -> Camera:
        """The camera of this image resized by ``1 / factor`` (``factor=2``: half resolution).

        Uses the pixel-centre convention ``x' = (x + 0.5) / factor - 0.5``; the image size
        becomes ``ceil(size / factor)`` (a block-downsampled image pads its last block, as
        ``pfmocap.render`` does). Distortion and pose are unchanged.
        """
        f = float(factor)
        if not (f > 0 and math.isfinite(f)):
            raise ValueError(f"camera {self.name!r}: scale factor must be positive, got {factor!r}")
        K = scaled_intrinsics(self.K, f)
        size = tuple(max(1, math.ceil(n / f - 1e-9)) for n in self.size)
        return Camera(self.name, size, K, self.dist, self.R, self.t)


@dataclass(frozen=True, eq=False)
class CameraRig:
    """An ordered set of cameras with unique names (axis ``C`` everywhere)."""

    cameras: tuple[Camera, ...]

    def __post_init__(self):
        cams = tuple(self.cameras)
        if not cams:
            raise CalibrationError("camera rig has no cameras")
        for c in cams:
            if not isinstance(c, Camera):
                raise TypeError(f"CameraRig takes Camera objects, got {type(c).__name__}")
        names = [c.name for c in cams]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise CalibrationError(f"camera rig has duplicate camera names: {dup}")
        object.__setattr__(self, "cameras", cams)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.cameras)

    def __len__(self) -> int:
        return len(self.cameras)

    def __iter__(self) -> Iterator[Camera]:
        return iter(self.cameras)

    def __getitem__(self, key: int | str) -> Camera:
        if isinstance(key, str):
            for c in self.cameras:
                if c.name == key:
                    return c
            raise KeyError(f"no camera named {key!r}; cameras are {list(self.names)}")
        return self.cameras[key]

    def __eq__(self, other):
        if not isinstance(other, CameraRig):
            return NotImplemented
        return self.cameras == other.cameras

    def __hash__(self):
        return hash(self.cameras)

    def allclose(self, other: CameraRig, rtol: float = 1e-12, atol: float = 1e-12) -> bool:
        """Same cameras in the same order, parameters equal within tolerance."""
        return len(self) == len(other) and all(a.allclose(b, rtol, atol) for a, b in zip(self, other))

    def subset(self, names: Sequence[str | int]) -> CameraRig:
        """A rig of some cameras (by name or index), in the given order."""
        return CameraRig(tuple(self[n] for n in names))

    def scaled(self, factor: float) -> CameraRig:
        """Every camera scaled for images resized by ``1 / factor`` (see :meth:`Camera.scaled`)."""
        return CameraRig(tuple(c.scaled(factor) for c in self.cameras))

    def arrays(self):
        """The cameras stacked as :class:`pfmocap.cameras.arrays.CameraArrays` (render / observe)."""
        from pfmocap.cameras.arrays import CameraArrays

        return CameraArrays.from_rig(self)

    @property
    def centers(self) -> np.ndarray:
        """Camera centres (C, 3)."""
        return np.stack([c.center for c in self.cameras])

    def view_centre(self) -> np.ndarray:
        """(3,) the world point nearest every camera's optical axis (least squares): where the
        cameras look together, the middle of the capture volume a rig is set up around.

        Axes that are all parallel have no such point: the mean of the camera centres is
        returned then (one camera included).
        """
        A = np.zeros((3, 3))
        b = np.zeros(3)
        for c in self.cameras:
            d = c.R[2]  # the optical axis in world coordinates (R^T e_z)
            M = np.eye(3) - np.outer(d, d)  # projects onto the plane normal to the axis
            A += M
            b += M @ c.center
        if np.linalg.cond(A) > 1e8:
            return self.centers.mean(axis=0)
        return np.linalg.solve(A, b)

    def project(self, X) -> np.ndarray:
        """Project world points into every camera.

        Parameters
        ----------
        X : array (..., 3)

        Returns
        -------
        array (C, ..., 2)
        """
        return self.project_with_depth(X)[0]

    def project_with_depth(self, X) -> tuple[np.ndarray, np.ndarray]:
        """Project into every camera: ``uv (C, ..., 2)`` and depth ``z (C, ...)``.

        Parameters
        ----------
        X : array (..., 3)
        """
        X = check_array("X", X, (..., 3), "fiu")
        out = [c.project_with_depth(X) for c in self.cameras]
        return np.stack([o[0] for o in out]), np.stack([o[1] for o in out])

    def _check_views(self, uv, valid):
        C = len(self)
        uv = check_array("uv", uv, (C, None, 2), "fiu").astype(np.float64)
        N = uv.shape[1]
        ok = np.all(np.isfinite(uv), axis=2)
        if valid is not None:
            ok &= check_array("valid", valid, (C, N), "b")
        return uv, ok

    def triangulate(self, uv, valid=None, refine: int = 0, weights=None) -> np.ndarray:
        """Triangulate points seen in several cameras (linear DLT on undistorted points).

        Parameters
        ----------
        uv : array (C, N, 2)
            Distorted pixel observations; NaN entries count as not seen.
        valid : bool array (C, N), optional
            Which observations to use (default: all finite ones).
        refine : int
            Gauss-Newton steps on the pixel reprojection error after the DLT (0 = none).
        weights : array (C, N), optional
            Per-observation weights >= 0 (e.g. detector confidences): each view's DLT rows and
            its squared reprojection residuals are scaled by them; weight 0 = not a view.

        Returns
        -------
        array (N, 3)
            World points, NaN where fewer than two views are valid.

        See :func:`pfmocap.cameras.triangulation.triangulate_robust` for outlier rejection.
        """
        uv, ok = self._check_views(uv, valid)
        C, N = ok.shape
        w = self._check_weights(weights, ok)
        ok &= w > 0
        A = np.zeros((N, 2 * C, 4))
        for i, cam in enumerate(self.cameras):
            xy = cam.normalize_points(np.where(ok[i][:, None], uv[i], 0.0))
            ok[i] &= np.all(np.isfinite(xy), axis=1)  # no undistorted preimage -> not a view
            xy = np.where(ok[i][:, None], xy, 0.0)
            Rt = np.hstack([cam.R, cam.t[:, None]])
            rows_x = xy[:, 0:1] * Rt[2] - Rt[0]
            rows_y = xy[:, 1:2] * Rt[2] - Rt[1]
            m = ok[i][:, None]
            A[:, 2 * i] = np.where(m, rows_x * w[i][:, None], 0.0)
            A[:, 2 * i + 1] = np.where(m, rows_y * w[i][:, None], 0.0)
        X = np.full((N, 3), np.nan)
        enough = ok.sum(axis=0) >= 2
        if np.any(enough):
            _, _, vt = np.linalg.svd(A[enough])
            h = vt[:, -1, :]
            X[enough] = h[:, :3] / h[:, 3:4]
        for _ in range(int(refine)):
            X = self._gauss_newton_step(X, uv, ok, w)
        return X

    def _check_weights(self, weights, ok: np.ndarray) -> np.ndarray:
        """(C, N) float weights (ones when None); NaN / negative weights are errors."""
        if weights is None:
            return np.ones(ok.shape)
        w = check_array("weights", weights, ok.shape, "fiu").astype(np.float64)
        if np.any(~np.isfinite(w) & ok) or np.any(w < 0):
            raise ShapeError("weights: must be finite and >= 0 for every valid observation")
        return np.where(ok, w, 0.0)

    def _gauss_newton_step(self, X: np.ndarray, uv: np.ndarray, ok: np.ndarray,
                           w: np.ndarray | None = None) -> np.ndarray:
        good = np.all(np.isfinite(X), axis=1) & (ok.sum(axis=0) >= 2)
        if not np.any(good):
            return X
        Xg = X[good]
        okg = ok[:, good]
        sw = np.ones(okg.shape) if w is None else np.sqrt(w[:, good])
        eps = 1e-6
        base = self.project(Xg)  # (C, n, 2)
        r = np.where(okg[..., None], (uv[:, good] - base) * sw[..., None], 0.0)
        J = np.empty(base.shape + (3,))
        for k in range(3):
            d = np.zeros(3)
            d[k] = eps
            J[..., k] = (self.project(Xg + d) - self.project(Xg - d)) / (2 * eps)
        J = np.where(okg[..., None, None], J * sw[..., None, None], 0.0)
        JtJ = np.einsum("cnik,cnil->nkl", J, J)
        Jtr = np.einsum("cnik,cni->nk", J, r)
        try:
            dx = np.linalg.solve(JtJ, Jtr[..., None])[..., 0]
        except np.linalg.LinAlgError:
            return X
        out = X.copy()
        out[good] = Xg + np.where(np.isfinite(dx), dx, 0.0)
        return out

    def triangulate_robust(self, uv, weights=None, valid=None, **options):
        """Triangulation with outlier rejection over views; see
        :func:`pfmocap.cameras.triangulation.triangulate_robust` (same arguments and result)."""
        from pfmocap.cameras.triangulation import triangulate_robust

        return triangulate_robust(self, uv, weights=weights, valid=valid, **options)

    def reprojection_error(self, X, uv, valid=None) -> np.ndarray:
        """Pixel distance between projected points and observations.

        Parameters
        ----------
        X : array (N, 3)
        uv : array (C, N, 2)
        valid : bool array (C, N), optional

        Returns
        -------
        array (C, N)
            NaN where the observation is not valid.
        """
        X = check_array("X", X, (None, 3), "fiu")
        uv, ok = self._check_views(uv, valid)
        if uv.shape[1] != X.shape[0]:
            raise ShapeError(f"uv: expected {X.shape[0]} points to match X, got {uv.shape[1]}")
        err = np.linalg.norm(self.project(X) - uv, axis=-1)
        return np.where(ok, err, np.nan)
