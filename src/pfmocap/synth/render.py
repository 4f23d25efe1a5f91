"""Shading of ray-cast views: textures, Lambert light, soft person shadows, sensor noise.

Distortion is exact: every *distorted* pixel gets its own viewing ray (``Camera.rays``, the
inverse of the lens model), so the image is rendered directly in the distorted camera and the
ground-truth masks agree with ``Camera.project`` of the true geometry.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np

from pfmocap.cameras import Camera
from pfmocap.errors import check_array
from pfmocap.synth import raycast as rc

log = logging.getLogger(__name__)
AMBIENT, DIFFUSE, SHADOW = 0.38, 0.62, 0.55


@dataclass(frozen=True)
class View:
    """One camera prepared for ray casting: centre ``origin (3,)``, ``dirs (H, W, 3)`` per pixel."""

    camera: Camera
    origin: np.ndarray
    dirs: np.ndarray


def make_view(camera: Camera) -> View:
    """Viewing rays of every pixel centre of ``camera`` (through the lens distortion)."""
    w, h = camera.size
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    origin, dirs = camera.rays(np.stack([u.ravel(), v.ravel()], axis=1))
    bad = ~np.all(np.isfinite(dirs), axis=1)
    if bad.any():  # beyond the fold of the distortion model: these pixels see nothing (black)
        log.warning("synth: camera %s: %d pixels lie beyond the lens model's fold, left black", camera.name,
                    int(bad.sum()))
    return View(camera, np.asarray(origin, float), np.ascontiguousarray(dirs.reshape(h, w, 3)))


def _hash(*a):
    s = np.zeros(a[0].shape)
    for k, x in zip((12.9898, 78.233, 37.719), a):
        s = s + k * x
    return np.modf(np.abs(np.sin(s) * 43758.5453))[0]


def texture(kind: str, local, scale: float, amp: float, prim_type) -> np.ndarray:
    """Brightness factor ``(N,)`` of a texture at texture coordinates ``local (N, 3)``.

    ``prim_type (N,)`` tells capsules (coordinate along the axis) from the others.
    """
    local = check_array("local", local, (None, 3), "f")
    if kind == "plain" or amp == 0.0 or len(local) == 0:
        return np.ones(len(local))
    u, v, w = local[:, 0], local[:, 1], local[:, 2]
    if kind == "tiles":
        iu, iv = np.floor(u / scale), np.floor(v / scale)
        fu, fv = u / scale - iu, v / scale - iv
        grout = (np.minimum(fu, 1 - fu) < 0.03) | (np.minimum(fv, 1 - fv) < 0.03)
        f = 1.0 + amp * 0.5 * (_hash(iu, iv) - 0.5) + 0.04 * (_hash(np.floor(u / 0.02), np.floor(v / 0.02)) - 0.5)
        return np.where(grout, 1.0 - amp, f)
    if kind == "noise":
        coarse = _hash(np.floor(u / scale), np.floor(v / scale), np.floor(w / scale))
        fine = _hash(np.floor(u / (0.3 * scale)), np.floor(v / (0.3 * scale)), np.floor(w / (0.3 * scale)))
        return 1.0 + amp * (0.6 * coarse + 0.4 * fine - 0.5)
    if kind == "stripes":
        c = np.where(prim_type == rc.CAPSULE, u, w * 0.2)
        return 1.0 + amp * np.sign(np.sin(2 * np.pi * c / scale))
    if kind == "wood":
        return 1.0 + amp * (np.sin(2 * np.pi * (u + 0.3 * np.sin(7.0 * v + 3.0 * w)) / scale) * 0.5
                            + 0.3 * (_hash(np.floor(u / 0.01), np.floor(v / 0.2)) - 0.5))
    if kind == "fabric":
        c = np.where(prim_type == rc.CAPSULE, u, w * 0.2)
        return 1.0 + amp * (0.5 * np.sign(np.sin(2 * np.pi * c / scale))
                            + (_hash(np.floor(c / 0.004), np.floor(v * 40)) - 0.5))
    raise ValueError(f"unknown texture {kind!r}")


def _shade(points, normals, local, ident, prims, materials, light):
    """Shaded colour ``(N, 3)`` (BGR in [0, 1]) and Lambert term ``(N,)`` of hit pixels."""
    mat = prims[ident, 1].astype(np.int64)
    ptype = prims[ident, 0]
    color = np.empty((len(ident), 3))
    order = np.argsort(mat, kind="stable")
    ms = mat[order]
    cuts = np.flatnonzero(np.diff(ms)) + 1
    for sel in np.split(order, cuts):
        if len(sel) == 0:
            continue
        M = materials[mat[sel[0]]]
        f = texture(M.texture, local[sel], M.scale, M.amp, ptype[sel])
        color[sel] = np.asarray(M.color)[None, :] * f[:, None]
    lam = np.clip(normals @ light, 0.0, 1.0)
    return color * (AMBIENT + DIFFUSE * lam)[:, None], lam


def _blur_pad(shadow_px: float) -> int:
    return int(np.ceil(4.0 * shadow_px)) + 2


def _finish(color, lam, shadow, rng, noise_sigma):
    """Darken by the soft shadow (only the direct light), add sensor noise, quantize."""
    img = color * (1.0 - SHADOW * (shadow * DIFFUSE * lam / (AMBIENT + DIFFUSE * lam)))[..., None]
    img = img * 255.0
    if noise_sigma > 0:
        img = img + noise_sigma * rng.standard_normal(img.shape, dtype=np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _soft(hard, shadow_px):
    if shadow_px <= 0:
        return hard
    return cv2.GaussianBlur(hard, (0, 0), shadow_px, borderType=cv2.BORDER_CONSTANT)


def render_view(view: View, prims, materials, light, n_person: int, casters,
                rng: np.random.Generator, noise_sigma: float, shadow_px: float = 2.5):
    """Render one camera from scratch (the reference of :class:`ViewRenderer`).

    Parameters
    ----------
    prims : (N, NCOL) every primitive of the frame, the subject's first.
    materials : sequence of :class:`~pfmocap.synth.scenes.Material` by material id.
    light : (3,) unit direction towards the light.
    n_person : the first ``n_person`` rows of ``prims`` are the subject (its mask is returned).
    casters : (Nc, NCOL) primitives casting soft shadows (subject, handled object).
    noise_sigma : standard deviation of the Gaussian sensor noise (grey levels), drawn from ``rng``.
    shadow_px : blur (pixels, sigma) that softens the cast shadows.

    Returns
    -------
    image : (H, W, 3) uint8 BGR.
    mask : (H, W) bool, the subject's visible pixels.
    shadow : (H, W) float32 in [0, 1], how much of a cast shadow darkens each pixel.
    """
    prims = check_array("prims", prims, (None, rc.NCOL), "f")
    casters = check_array("casters", casters, (None, rc.NCOL), "f")
    light = check_array("light", light, (3,), "f")
    depth, ident = rc.cast(view.origin, view.dirs, prims)
    points, normals, local = rc.surface(view.origin, view.dirs, depth, ident, prims)
    H, W = depth.shape
    hit = ident >= 0
    color = np.zeros((H, W, 3))
    lam = np.zeros((H, W))
    color[hit], lam[hit] = _shade(points[hit], normals[hit], local[hit], ident[hit], prims, materials, light)
    mask = hit & (ident < n_person)
    receive = hit & ~mask
    shadow = np.zeros((H, W), np.float32)
    if len(casters):
        hard = rc.shadow(points + 2e-3 * normals, receive, light, casters)
        shadow = np.where(receive, _soft(hard, shadow_px), 0.0).astype(np.float32)
    return _finish(color, lam, shadow, rng, noise_sigma), mask, shadow


class ViewRenderer:
    """Fast renderer of one camera: the static scene is cast and shaded once, each frame only
    casts the dynamic primitives (subject, door, handled object) inside their image bounds.

    Gives the same images as :func:`render_view` of the static and dynamic primitives together.
    """

    def __init__(self, view: View, static, materials, light, shadow_px: float = 2.5):
        self.view = view
        self.static = np.ascontiguousarray(check_array("static", static, (None, rc.NCOL), "f"), np.float64)
        self.materials = tuple(materials)
        self.light = np.asarray(check_array("light", light, (3,), "f"), np.float64)
        self.shadow_px = float(shadow_px)
        d, i = rc.cast(view.origin, view.dirs, self.static)
        pts, nrm, loc = rc.surface(view.origin, view.dirs, d, i, self.static)
        hit = i >= 0
        H, W = d.shape
        self.depth, self.hit = d, hit
        self.points, self.normals = pts, nrm
        self.color = np.zeros((H, W, 3))
        self.lam = np.zeros((H, W))
        self.color[hit], self.lam[hit] = _shade(pts[hit], nrm[hit], loc[hit], i[hit], self.static,
                                                self.materials, self.light)

    def _rect(self, prims, floor_shadow: bool, margin: int):
        """Pixel rows / columns [i0, i1) x [j0, j1) that can see ``prims (N, NCOL)`` (or their shadow)."""
        cam = self.view.camera
        W, H = cam.size
        if len(prims) == 0:
            return None
        cube = np.array([[x, y, z] for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1)], float)
        pts = []
        for p in prims:
            if int(p[0]) == rc.CAPSULE:
                c = 0.5 * (p[2:5] + p[5:8])
                r = 0.5 * np.linalg.norm(p[5:8] - p[2:5]) + p[8]
            else:
                c, r = p[2:5], p[8]
            pts.append(c + r * cube)
        X = np.concatenate(pts)
        if floor_shadow:
            L = self.light
            X = np.concatenate([X, X - L * (np.maximum(X[:, 2], 0.0) / max(L[2], 1e-3))[:, None]])
        uv, z = cam.project_with_depth(X)
        if np.any(z <= 1e-3) or not np.all(np.isfinite(uv)):
            return 0, H, 0, W
        j0, i0 = np.floor(uv.min(axis=0)).astype(int) - margin
        j1, i1 = np.ceil(uv.max(axis=0)).astype(int) + margin + 1
        i0, i1, j0, j1 = max(i0, 0), min(i1, H), max(j0, 0), min(j1, W)
        if i0 >= i1 or j0 >= j1:
            return None
        return i0, i1, j0, j1

    def render(self, dynamic, n_person: int, casters, rng: np.random.Generator, noise_sigma: float):
        """Render a frame: ``dynamic (N, NCOL)`` with the subject's ``n_person`` rows first,
        ``casters (Nc, NCOL)`` the shadow casters; returns (image, mask, shadow) as :func:`render_view`."""
        dynamic = np.ascontiguousarray(check_array("dynamic", dynamic, (None, rc.NCOL), "f"), np.float64)
        casters = check_array("casters", casters, (None, rc.NCOL), "f")
        v = self.view
        H, W = self.depth.shape
        color = self.color.copy()
        lam = self.lam.copy()
        mask = np.zeros((H, W), bool)
        shadow = np.zeros((H, W), np.float32)
        recv = self.hit.copy()
        points, normals = self.points, self.normals
        rect = self._rect(dynamic, False, 3)
        if rect is not None:
            i0, i1, j0, j1 = rect
            d, ident = rc.cast(v.origin, v.dirs[i0:i1, j0:j1], dynamic)
            front = d < self.depth[i0:i1, j0:j1]
            if front.any():
                points, normals = points.copy(), normals.copy()
                dirs = v.dirs[i0:i1, j0:j1][front]
                pts, nrm, loc = rc.surface(v.origin, dirs, d[front], ident[front], dynamic)
                c, lm = _shade(pts, nrm, loc, ident[front], dynamic, self.materials, self.light)
                sub = (slice(i0, i1), slice(j0, j1))
                color[sub][front], lam[sub][front] = c, lm
                points[sub][front], normals[sub][front] = pts, nrm
                m = np.zeros_like(front)
                m[front] = ident[front] < n_person
                mask[sub] = m
                recv[sub] |= front
                recv[sub] &= ~m
        srect = self._rect(casters, True, 2) if len(casters) else None
        if srect is not None:
            pad = _blur_pad(self.shadow_px)
            i0, i1, j0, j1 = srect
            hard = rc.shadow(points[i0:i1, j0:j1] + 2e-3 * normals[i0:i1, j0:j1], recv[i0:i1, j0:j1],
                             self.light, casters)
            b0, b1, c0, c1 = max(i0 - pad, 0), min(i1 + pad, H), max(j0 - pad, 0), min(j1 + pad, W)
            big = np.zeros((b1 - b0, c1 - c0), np.float32)
            big[i0 - b0:i1 - b0, j0 - c0:j1 - c0] = hard
            shadow[b0:b1, c0:c1] = np.where(recv[b0:b1, c0:c1], _soft(big, self.shadow_px), 0.0)
        return _finish(color, lam, shadow, rng, noise_sigma), mask, shadow
