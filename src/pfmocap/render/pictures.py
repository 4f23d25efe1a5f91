"""Pictures of the model on camera images (OpenCV drawing, BGR uint8 images): silhouette outlines,
the 15-joint skeleton, tiles. Below `tracking` so the tracker can write its overlays (re-exported
by :mod:`pfmocap.viz`)."""

from __future__ import annotations

import cv2
import numpy as np

from pfmocap.errors import check_array

# 15-joint skeleton edges (indices into pfmocap.io.joints.JOINT_NAMES)
SKELETON_EDGES = ((0, 1), (1, 2), (1, 3), (3, 4), (4, 5), (1, 6), (6, 7), (7, 8),
                  (0, 9), (9, 10), (10, 11), (0, 12), (12, 13), (13, 14))


def _pt(xy) -> tuple[int, int]:
    """Nearest integer pixel of a (2,) point (OpenCV drawing wants ints)."""
    return int(np.rint(xy[0])), int(np.rint(xy[1]))


def overlay_silhouette(image, model_mask, foreground=None, blocked=None,
                       color=(0, 255, 0), thickness: int = 2):
    """Draw the model silhouette outline (and optionally the foreground and blocked regions).

    Parameters
    ----------
    image : (H, W, 3) uint8
        Camera image (BGR).
    model_mask : (H, W) bool
        Projected body model.
    foreground : (H, W) bool, optional
        Observed foreground mask, tinted blue.
    blocked : (H, W) bool, optional
        Pixels ignored by the blocking layer, tinted red.

    Returns
    -------
    (H, W, 3) uint8
    """
    image = check_array("image", image, (None, None, 3), "u")
    h, w = image.shape[:2]
    model_mask = check_array("model_mask", model_mask, (h, w), "b")
    out = image.copy()
    if foreground is not None:
        fg = check_array("foreground", foreground, (h, w), "b")
        out[fg] = (0.6 * out[fg] + 0.4 * np.array([255, 128, 0])).astype(np.uint8)
    if blocked is not None:
        bl = check_array("blocked", blocked, (h, w), "b")
        out[bl] = (0.7 * out[bl] + 0.3 * np.array([0, 0, 255])).astype(np.uint8)
    contours, _ = cv2.findContours(model_mask.astype(np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(out, contours, -1, color, thickness)
    return out


def draw_joints(image, uv, color=(0, 255, 255), radius: int = 3):
    """Draw the 15-joint skeleton.

    Parameters
    ----------
    image : (H, W, 3) uint8
    uv : (15, 2) float
        Pixel positions of the joints (NaN = unknown, skipped).
    """
    image = check_array("image", image, (None, None, 3), "u")
    uv = check_array("uv", uv, (15, 2), "f")
    out = image.copy()
    ok = np.isfinite(uv).all(axis=1)
    for a, b in SKELETON_EDGES:
        if ok[a] and ok[b]:
            cv2.line(out, _pt(uv[a]), _pt(uv[b]),
                     color, 1, cv2.LINE_AA)
    for j in np.flatnonzero(ok):
        cv2.circle(out, _pt(uv[j]), radius, color, -1, cv2.LINE_AA)
    return out


def tile_images(images, columns: int = 2, labels=None):
    """Tile same-sized BGR images into one grid image, optionally labelled."""
    images = [np.asarray(im) for im in images]
    h, w = images[0].shape[:2]
    rows = (len(images) + columns - 1) // columns
    grid = np.zeros((rows * h, columns * w, 3), np.uint8)
    for i, im in enumerate(images):
        if im.shape[:2] != (h, w):
            im = cv2.resize(im, (w, h))
        r, c = divmod(i, columns)
        grid[r * h:(r + 1) * h, c * w:(c + 1) * w] = im
        if labels is not None:
            cv2.putText(grid, str(labels[i]), (c * w + 8, r * h + 24), cv2.FONT_HERSHEY_SIMPLEX,
                        0.7, (255, 255, 255), 2, cv2.LINE_AA)
    return grid
