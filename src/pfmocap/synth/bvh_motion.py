"""BVH motions (CMU, iClone / Character Creator rigs) mapped onto the synthetic subject's joints.

The file's joints are mapped by name onto the internal joint set, converted to the z-up
world in metres (up axis and length unit guessed from the skeleton unless given), resampled
to the session rate, placed on the stage and put on the floor. The subject keeps its drawn
girths and clothes, scaled to the BVH person's height.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pfmocap.body.bvh import read_bvh
from pfmocap.errors import SessionError
from pfmocap.synth.motions import Motion, Stage
from pfmocap.synth.subject import JI, JOINTS, Subject, lowest_point

log = logging.getLogger(__name__)

# internal joint -> candidate BVH joint names (first present wins)
NAME_MAP: dict[str, tuple[str, ...]] = {
    "spine": ("Chest", "Spine", "CC_Base_Waist", "Spine1"),
    "chest": ("Chest2", "Spine1", "CC_Base_Spine02", "Spine2"),
    "neck": ("lowerneck", "CC_Base_NeckTwist01", "Neck"),
    "head": ("Head", "CC_Base_Head"),
}
for _s, _c, _cc in (("l", "Left", "L"), ("r", "Right", "R")):
    NAME_MAP.update({
        f"{_s}_hip": (f"{_c}Hip", f"{_c}UpLeg", f"CC_Base_{_cc}_Thigh"),
        f"{_s}_knee": (f"{_c}Knee", f"{_c}Leg", f"CC_Base_{_cc}_Calf"),
        f"{_s}_ankle": (f"{_c}Ankle", f"{_c}Foot", f"CC_Base_{_cc}_Foot"),
        f"{_s}_toe": (f"{_c}Toe", f"{_c}ToeBase", f"CC_Base_{_cc}_ToeBase"),
        f"{_s}_shoulder": (f"{_c}Shoulder" if _c else "", f"{_c}Arm", f"CC_Base_{_cc}_Upperarm"),
        f"{_s}_elbow": (f"{_c}Elbow", f"{_c}ForeArm", f"CC_Base_{_cc}_Forearm"),
        f"{_s}_wrist": (f"{_c}Wrist", f"{_c}Hand", f"CC_Base_{_cc}_Hand"),
        f"{_s}_hand": (f"{_s.upper()}Fingers", f"{_s}hand", f"{_c}HandIndex1", f"CC_Base_{_cc}_Mid1"),
    })
# CMU's "LeftShoulder" is the shoulder joint but its "LeftArm" (other exports) too: both listed.
UNIT_CANDIDATES = (1.0, 0.01, 0.0254, 0.0254 / 0.45, 0.001)


@dataclass(frozen=True)
class BvhResult:
    """The subject resized to the BVH person and its motion."""

    subject: Subject
    motion: Motion


def _up_rotation(v) -> np.ndarray:
    """Rotation taking the file's dominant up axis ``v (3,)`` to world +z (a signed axis permutation)."""
    ax = int(np.argmax(np.abs(v)))
    sign = np.sign(v[ax])
    up = np.zeros(3)
    up[ax] = sign
    if ax == 2:
        return np.diag([1.0, sign, sign])
    if ax == 1:  # y-up: (x, y, z) -> (x, -z, y) (sign -: flipped)
        return np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float) * np.array([[1], [sign], [sign]])
    return np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0]], float) * np.array([[sign], [1], [sign]])


def bvh_motion(path, subject: Subject, fps: float, frames: int, stage: Stage, scale: float = 0.0,
               skip: int = 0) -> BvhResult:
    """Read ``path`` and map it onto ``subject``'s joints at ``fps`` for ``frames`` frames."""
    path = Path(path)
    b = read_bvh(path)
    names = list(b.joint_names)
    P = np.asarray(b.global_positions(), float)
    idx = {}
    for j, cands in NAME_MAP.items():
        hit = next((names.index(c) for c in cands if c in names), None)
        if hit is None:
            raise SessionError(f"BVH joint for {j!r} not found (looked for {list(cands)}); "
                               f"joints in the file: {names[:12]}...", path)
        idx[j] = hit
    if skip >= len(P):
        raise SessionError(f"bvh_skip={skip} drops all {len(P)} frames", path)
    P = P[skip:]
    # up axis and unit
    mid_ankle = 0.5 * (P[:, idx["l_ankle"]] + P[:, idx["r_ankle"]])
    R = _up_rotation(np.median(P[:, idx["neck"]] - mid_ankle, axis=0))
    P = P @ R.T
    # skull base at ~0.87 of the body height (standing frames: the upper half of the heights)
    feet = np.minimum(P[:, idx["l_toe"], 2], P[:, idx["r_toe"], 2])
    hz = P[:, idx["head"], 2] - feet
    tall = float(np.median(hz[hz >= np.median(hz)]))
    if scale <= 0:  # people are ~1.72 m
        scale = min(UNIT_CANDIDATES, key=lambda u: abs(np.log(max(tall * u / 0.87, 1e-9) / 1.72)))
    P = P * scale
    height = float(np.clip(tall * scale / 0.87, 1.2, 2.2))
    if not 1.45 < height < 2.05:
        log.warning("synth: %s: the BVH person is %.2f m tall (unit %.4g m), check bvh_scale", path, height, scale)
    # resample to the session rate
    t_file = np.arange(len(P)) * b.frame_time
    t = np.arange(frames) / fps
    if t[-1] > t_file[-1] + 1e-9:
        log.warning("synth: %s has %.2f s after skipping, %d frames at %g Hz need %.2f s: holding the last pose",
                    path, t_file[-1], frames, fps, t[-1])
    Pf = np.stack([np.stack([np.interp(t, t_file, P[:, j, k]) for k in range(3)], -1) for j in range(P.shape[1])], 1)
    X = np.zeros((frames, len(JOINTS), 3))
    for j in JOINTS:
        if j in idx:
            X[:, JI[j]] = Pf[:, idx[j]]
    X[:, JI["pelvis"]] = 0.5 * (X[:, JI["l_hip"]] + X[:, JI["r_hip"]])
    s = height / subject.height
    radii = {k: v * s for k, v in subject.radii.items()}
    sub = dataclasses.replace(subject, height=height, radii=radii)
    hv = X[:, JI["head"]] - X[:, JI["neck"]]
    hv /= np.maximum(np.linalg.norm(hv, axis=1, keepdims=True), 1e-9)
    X[:, JI["head_top"]] = X[:, JI["head"]] + hv * (height - 0.87 * height)
    for side in ("l", "r"):
        a, toe = X[:, JI[f"{side}_ankle"]], X[:, JI[f"{side}_toe"]]
        fwd = toe - a
        fwd[:, 2] = 0
        fwd /= np.maximum(np.linalg.norm(fwd, axis=1, keepdims=True), 1e-9)
        heel = a - 0.035 * height * fwd
        heel[:, 2] = np.minimum(toe[:, 2], a[:, 2])
        X[:, JI[f"{side}_heel"]] = heel
    # floor and stage: never below the floor, the path centred on the stage
    X[:, :, 2] -= lowest_point(sub, X).min()
    pel = X[:, JI["pelvis"], :2]
    centre = 0.5 * (pel.min(axis=0) + pel.max(axis=0))
    X[:, :, :2] += np.asarray(stage.centre) - centre
    span = np.ptp(pel, axis=0)
    if np.any(span > 3.5):
        log.warning("synth: %s travels %.1f x %.1f m, more than the capture area", path, span[0], span[1])
    return BvhResult(sub, Motion(X))
