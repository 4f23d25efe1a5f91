"""Pictures a lab can look at: silhouette overlays, skeleton drawings, error plots."""

from pfmocap.viz.overlay import draw_joints, overlay_silhouette, tile_images
from pfmocap.viz.plots import plot_error_per_frame

__all__ = ["draw_joints", "overlay_silhouette", "plot_error_per_frame", "tile_images"]
