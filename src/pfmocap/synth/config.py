"""``SynthConfig``: the single source of defaults of the synthetic session generator, and presets."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from pfmocap.errors import ConfigError


@dataclass(frozen=True)
class SynthConfig:
    """What :func:`pfmocap.synth.generate` renders.

    scene : "lab" (empty textured room) or "kitchen" (table, cupboard with a swinging door, clutter).
    rig : "humaneva" (4 cameras 656x490) or "ring6" (6 cameras in a ring); ignored when
        ``calibration`` names a calibration file (any format ``pfmocap.cameras`` reads).
    motion : built-in motion "walk", "reach", "pickup" or "turn"; ignored when ``bvh`` is given.
    bvh : a BVH file (CMU or iClone rig) to render instead; ``bvh_scale`` its length unit in
        metres (0 = guess from the skeleton's height), ``bvh_skip`` leading frames to drop
        (e.g. a prepended T-pose).
    frames, fps : length and rate of the session.
    seed : draws the subject, the scene details, the rig jitter, the noise.
    scale : image downscale factor (2 = half resolution, for fast tests).
    noise : sensor noise std (grey levels), independent per frame and plate.
    shadow_px : soft-shadow blur (pixels at full resolution).
    backgrounds : empty-scene plates per camera (1 = ``background/<cam>.png``, more = a folder).
    init_noise : std (m) of the noise on ``init_joints.csv``.
    height, sex : fix the subject's height (m) / sex ("m", "f") instead of drawing them (0 / "" = draw).
    bystander : a second person (own proportions, other clothes, own walk loop) walks through
        the views and passes between camera C2 and the subject; the ground-truth masks stay
        the subject's visible pixels.
    """

    scene: str = "lab"
    rig: str = "humaneva"
    calibration: str = ""
    motion: str = "walk"
    bvh: str = ""
    bvh_scale: float = 0.0
    bvh_skip: int = 0
    frames: int = 100
    fps: float = 60.0
    seed: int = 0
    scale: float = 1.0
    noise: float = 2.0
    shadow_px: float = 2.5
    backgrounds: int = 3
    init_noise: float = 0.03
    height: float = 0.0
    sex: str = ""
    bystander: bool = False

    def __post_init__(self):
        from pfmocap.synth.motions import MOTIONS
        from pfmocap.synth.scenes import RIGS, SCENES

        bad = []
        if self.scene not in SCENES:
            bad.append(f"scene {self.scene!r} is not one of {list(SCENES)}")
        if not self.calibration and self.rig not in RIGS:
            bad.append(f"rig {self.rig!r} is not one of {list(RIGS)}")
        if not self.bvh and self.motion not in MOTIONS:
            bad.append(f"motion {self.motion!r} is not one of {list(MOTIONS)}")
        if self.frames < 1:
            bad.append(f"frames must be >= 1, got {self.frames}")
        if not self.fps > 0:
            bad.append(f"fps must be > 0, got {self.fps}")
        if not self.scale > 0:
            bad.append(f"scale must be > 0, got {self.scale}")
        if self.seed < 0:
            bad.append(f"seed must be >= 0, got {self.seed}")
        if self.noise < 0 or self.init_noise < 0 or self.shadow_px < 0:
            bad.append("noise, init_noise and shadow_px must be >= 0")
        if self.backgrounds < 1:
            bad.append(f"backgrounds must be >= 1, got {self.backgrounds}")
        if self.height and not 1.0 < self.height < 2.3:
            bad.append(f"height must be in (1.0, 2.3) m, got {self.height}")
        if self.sex not in ("", "m", "f"):
            bad.append(f"sex must be 'm' or 'f', got {self.sex!r}")
        if self.bvh_skip < 0 or self.bvh_scale < 0:
            bad.append("bvh_skip and bvh_scale must be >= 0")
        if bad:
            raise ConfigError("synth: " + "; ".join(bad))


PRESETS: dict[str, tuple[str, dict]] = {
    "demo": ("kitchen, humaneva rig, reach, 60 frames at 30 Hz, half resolution (quick demo)",
             {"scene": "kitchen", "rig": "humaneva", "motion": "reach", "frames": 60, "fps": 30.0, "scale": 2.0}),
    "humaneva-walk": ("lab, humaneva rig, walk loop, 120 frames at 60 Hz, full 656x490",
                      {"scene": "lab", "rig": "humaneva", "motion": "walk", "frames": 120, "fps": 60.0}),
    "kitchen-reach": ("kitchen, humaneva rig, reach to the table, 240 frames at 60 Hz",
                      {"scene": "kitchen", "rig": "humaneva", "motion": "reach", "frames": 240, "fps": 60.0}),
    "kitchen-busy": ("kitchen-reach with a second person walking through the views, 240 frames at 60 Hz",
                     {"scene": "kitchen", "rig": "humaneva", "motion": "reach", "frames": 240, "fps": 60.0,
                      "bystander": True}),
    "ring6-pickup": ("lab, ring6 rig, pickup, 120 frames at 30 Hz",
                     {"scene": "lab", "rig": "ring6", "motion": "pickup", "frames": 120, "fps": 30.0}),
    "test": ("kitchen, humaneva rig, reach, 12 frames at 10 Hz, quarter resolution (unit tests)",
             {"scene": "kitchen", "rig": "humaneva", "motion": "reach", "frames": 12, "fps": 10.0, "scale": 4.0,
                  "backgrounds": 2}),
}


def preset(name: str, **overrides) -> SynthConfig:
    """The preset ``name`` (see :data:`PRESETS`) with some fields overridden."""
    if name not in PRESETS:
        raise ConfigError(f"synth: unknown preset {name!r}; known: {sorted(PRESETS)}")
    return dataclasses.replace(SynthConfig(**PRESETS[name][1]), **overrides)
