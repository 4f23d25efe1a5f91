"""Overlays of the model on camera images (re-exported: the drawing lives in
:mod:`pfmocap.render.pictures`, below `tracking`, which writes overlays into OUT/)."""

from pfmocap.render.pictures import SKELETON_EDGES, draw_joints, overlay_silhouette, tile_images

__all__ = ["SKELETON_EDGES", "draw_joints", "overlay_silhouette", "tile_images"]
