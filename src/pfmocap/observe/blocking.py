"""Blocking layer I_B: which pixels count in the likelihood (True = counts).

A stack of mask operations combined by AND: the static occluders (tables, doors: their
image polygons from occluders.toml are unset), then per-frame dynamic layers (e.g. a
human-appearance or moving-object mask) plugged in with :meth:`BlockingLayer.with_dynamic`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pfmocap.errors import ShapeError, check_array


def polygon_mask(size, polygons) -> np.ndarray:
    """(H, W) bool, True inside any of the polygons (cv2.fillPoly, pixel-centre convention).

    Parameters
    ----------
    size : (width, height).
    polygons : iterable of (N, 2) float pixel polygons.
    """
    import cv2

    W, H = int(size[0]), int(size[1])
    m = np.zeros((H, W), np.uint8)
    polys = []
    for i, poly in enumerate(polygons):
        p = check_array(f"polygon[{i}]", poly, (None, 2), "fiu")
        if len(p) < 3:
            raise ShapeError(f"polygon[{i}]: needs >= 3 vertices, got {len(p)}")
        polys.append(np.round(np.asarray(p, float) * 16).astype(np.int32))
    if polys:
        cv2.fillPoly(m, polys, 1, lineType=cv2.LINE_8, shift=4)
    return m.astype(bool)


@dataclass(frozen=True)
class BlockingLayer:
    """I_B for C cameras as an AND of layers.

    Attributes
    ----------
    layers : tuple of (name, (C, H, W) bool) masks, True = pixel counts.
    size : (C, 2) int64 camera (width, height); masks are padded to the largest.
    names : camera names.
    """

    layers: tuple
    size: np.ndarray
    names: tuple

    @classmethod
    def static(cls, names, sizes, occluders=()) -> BlockingLayer:
        """All-ones layer with the occluder polygons unset.

        Parameters
        ----------
        names : camera names (C,).
        sizes : (C, 2) int (width, height).
        occluders : iterable of (camera name or index, polygon (N, 2) pixels).
        """
        names = tuple(str(n) for n in names)
        size = check_array("sizes", sizes, (len(names), 2), "iuf").astype(np.int64)
        Wm, Hm = size.max(axis=0)
        per_cam: list[list] = [[] for _ in names]
        for cam, poly in occluders:
            if isinstance(cam, (int, np.integer)):
                if not 0 <= cam < len(names):
                    raise ShapeError(f"occluder camera index {cam} out of range (C={len(names)})")
                ci = int(cam)
            else:
                if str(cam) not in names:
                    raise ShapeError(f"occluder camera {cam!r} is not in the rig {list(names)}")
                ci = names.index(str(cam))
            per_cam[ci].append(poly)
        mask = np.zeros((len(names), Hm, Wm), bool)
        for c, polys in enumerate(per_cam):
            w, h = size[c]
            mask[c, :h, :w] = ~polygon_mask((w, h), polys)
        mask.setflags(write=False)
        return cls((("static", mask),), size, names)

    @classmethod
    def from_cameras(cls, cams, occluders=()) -> BlockingLayer:
        """Static layer for a CameraArrays / CameraRig (``.names`` or camera ``.name``, sizes)."""
        from pfmocap.render.project import as_camera_arrays

        ca = as_camera_arrays(cams)
        return cls.static(ca.names, ca.size, occluders)

    def with_dynamic(self, mask, name: str = "dynamic") -> BlockingLayer:
        """A new layer stack with ``mask (C, H, W)`` (True = counts) ANDed in."""
        base = self.layers[0][1]
        m = check_array(f"{name} mask", mask, base.shape, "bui").astype(bool)
        m.setflags(write=False)
        return BlockingLayer(self.layers + ((name, m),), self.size, self.names)

    def without(self, name: str) -> BlockingLayer:
        """The stack without the layers called ``name`` (e.g. drop last frame's dynamic mask)."""
        keep = tuple(l for l in self.layers if l[0] != name or l is self.layers[0])
        return BlockingLayer(keep, self.size, self.names)

    @property
    def mask(self) -> np.ndarray:
        """(C, H, W) bool combined I_B (AND of every layer)."""
        out = self.layers[0][1].copy()
        for _, m in self.layers[1:]:
            out &= m
        return out

    def with_human(self, fg, human) -> tuple[BlockingLayer, np.ndarray]:
        """The dynamic blocking equations of the implicit environment model (paper eqs. 5-7).

        I'_F = AND(I_F, I_H); I'_B = AND(I_B, NOT(DIFF(I_F, I'_F))); I''_B = OR(I'_B, I'_F):
        foreground that does not look human is blocked (not penalized), and human-looking
        foreground inside a static region (an arm above the table) counts again. In the stack,
        I'_F is ORed into the first (static) layer and NOT(DIFF(I_F, I'_F)) is ANDed in as the
        layer "nonhuman", so ``.mask`` is I''_B when the stack held only the static layer.

        Parameters
        ----------
        fg : (C, H, W) bool foreground I_F; human : (C, H, W) bool human appearance mask I_H.

        Returns
        -------
        (the new BlockingLayer, I'_F (C, H, W) bool).
        """
        base = self.layers[0][1]
        f = check_array("fg", fg, base.shape, "bui").astype(bool)
        h = check_array("human", human, base.shape, "bui").astype(bool)
        fgp = f & h
        nonhuman = f & ~fgp
        first = base | fgp
        first.setflags(write=False)
        keep = ~nonhuman
        keep.setflags(write=False)
        fgp.setflags(write=False)
        layers = ((self.layers[0][0], first),) + self.layers[1:] + (("nonhuman", keep),)
        return BlockingLayer(layers, self.size, self.names), fgp
