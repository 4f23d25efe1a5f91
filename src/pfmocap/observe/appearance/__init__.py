"""Colour appearance of the body model and the implicit environment model (paper secs. 3.3-3.4).

- ``colour``: HLS voxels, bitmask clusters (3 uint32 per cluster), the masking lookup tables.
- ``model``: :class:`AppearanceModel`, one cluster per mesh triangle, learned from a z-buffer
  render of the estimate (``pfmocap.render.zbuffer``) and refined while tracking; its
  32,768-entry lookup tables (per part, and I_H).
- ``likelihood``: :class:`AppearanceFrame` (I_H, the blocking equations, per-part match rows)
  and :func:`appearance_errors` (e_S and c_A per pose in one span pass), exact against
  :func:`appearance_errors_reference`; :func:`appearance_errors_incremental` (static parts once per
  group of poses, exactly the same), :func:`appearance_errors_based` (the base parts kept across
  calls in a ``BaseCache(planes=2)``, exactly the same).
"""

from pfmocap.observe.appearance.colour import (
    ClusterConfig,
    ColourConfig,
    cluster_from_samples,
    colour_masks,
    matches,
    to_hls,
    voxel_index,
)
from pfmocap.observe.appearance.likelihood import (
    AppearanceFrame,
    appearance_errors,
    appearance_errors_based,
    appearance_errors_incremental,
    appearance_errors_reference,
    components_touching,
    frame_problem,
    gate_by_components,
    human_and_part_bits,
    match_bits_reference,
    near_part_bits,
)
from pfmocap.observe.appearance.model import (
    AppearanceConfig,
    AppearanceModel,
    part_lut,
    part_lut_reference,
)

__all__ = [
    "AppearanceConfig",
    "AppearanceFrame",
    "AppearanceModel",
    "ClusterConfig",
    "ColourConfig",
    "appearance_errors",
    "appearance_errors_based",
    "appearance_errors_incremental",
    "appearance_errors_reference",
    "cluster_from_samples",
    "colour_masks",
    "components_touching",
    "frame_problem",
    "gate_by_components",
    "human_and_part_bits",
    "match_bits_reference",
    "matches",
    "near_part_bits",
    "part_lut",
    "part_lut_reference",
    "to_hls",
    "voxel_index",
]
