"""Synthetic multi-camera sessions with exact ground truth (``pfmocap synth``).

A calibrated camera rig watching a person whose surface is the generator's own (smooth
capsules and ellipsoids, never the tracker's mesh), moving by a built-in procedural motion
(``walk``, ``reach``, ``pickup``, ``turn``) or a BVH file, in a textured ``lab`` or a ``kitchen``
with a table that hides the legs, a swinging cupboard door and a handled object; rendered by
per-pixel ray casting through the real lens distortion, with Lambert shading, soft cast
shadows and sensor noise, written as a session folder (docs/session-format.md).

    from pfmocap.synth import SynthConfig, generate
    generate("sessions/kitchen", SynthConfig(scene="kitchen", motion="reach", frames=120))
"""

from pfmocap.synth.config import PRESETS, SynthConfig, preset
from pfmocap.synth.generate import Plan, generate, plan, table_polygons

__all__ = ["PRESETS", "Plan", "SynthConfig", "generate", "plan", "preset", "table_polygons"]
