"""The articulated kinematic tree: bones, degrees of freedom, limits, partitions.

Model frame
-----------
Right-handed, **z up, x forward, y left**. With every DOF at zero the body stands upright,
facing +x, legs straight, arms hanging down beside the body (palms facing the thighs),
feet pointing forward. Every bone's local frame is aligned with its parent's at rest (no rest
rotations): a bone's pose is its rest offset (``BodySize.offsets``, the position of its
origin = its proximal joint centre in the parent's frame) followed by its DOF rotations.

Rotations
---------
A bone's local rotation is the product of its DOF rotations in DOF order,
``R = R(a_1, q_1) R(a_2, q_2) ...`` (intrinsic Euler sequence), each about a signed
coordinate axis ``a_k`` of the bone frame. Signs are chosen so that positive means the
anatomical name (flexion, abduction, elevation ...). The root (pelvis) sequence is
yaw about z (the up axis), then pitch about y, then roll about x, after its translation.

Full model: 21 bones, 51 DOF. Reduced model (38 DOF): lower spine, wrists, toes and the
ankle ab/adduction and rotation are frozen at their defaults (the pose vector only holds
the active DOFs; :meth:`Skeleton.expand` restores the full 51-vector).

Inter-frame standard deviation (25 Hz, per frame)
-------------------------------------------------
==========================================  =============  ============
DOFs                                        std at 25 Hz   unit
==========================================  =============  ============
root translation x, y                       0.04           m
root translation z                          0.02           m
root yaw / pitch / roll                     0.06/0.03/0.03 rad
lower spine, upper spine (each axis)        0.03           rad
neck                                        0.05           rad
head                                        0.05           rad
clavicle                                    0.03           rad
shoulder (flex/abd/rot)                     0.12           rad
elbow flexion / forearm twist               0.15 / 0.10    rad
wrist                                       0.12           rad
hip flexion / abduction / rotation          0.12/0.06/0.06 rad
knee                                        0.15           rad
ankle flexion / ab-adduction / rotation     0.10/0.05/0.05 rad
toes                                        0.10           rad
==========================================  =============  ============

``std_per_frame(fps) = std25 * sqrt(25 / fps)``: the pose is modelled as a random walk,
whose variance grows linearly with time, so the per-step std scales with the square root
of the step length. (Constant-velocity motion would scale linearly; the random walk is the
conservative, standard choice of the paper's diffusion model.)
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from pfmocap._arrays import readonly
from pfmocap._hierarchy import Hierarchy
from pfmocap.errors import ConfigError, check_array

__all__ = ["BONE_NAMES", "BONE_PARENTS", "N_FULL_DOF", "N_ROOT_DOF", "ROOT_ROTATION", "ROOT_TRANSLATION",
           "Hierarchy", "Skeleton", "make_skeleton"]

#: The root (pelvis) DOFs lead every pose vector, in both variants: translation x, y, z (m),
#: then yaw, pitch, roll (rad). ``pose[ROOT_TRANSLATION]``, ``pose[ROOT_ROTATION]``; every
#: other DOF is ``pose[N_ROOT_DOF:]`` (:attr:`Skeleton.non_root`).
ROOT_TRANSLATION = slice(0, 3)
ROOT_ROTATION = slice(3, 6)
N_ROOT_DOF = 6

_D = math.pi / 180.0

# (bone, parent) in topological order (parents before children).
_BONES: tuple[tuple[str, str | None], ...] = (
    ("pelvis", None),
    ("lower_spine", "pelvis"),
    ("upper_spine", "lower_spine"),
    ("neck", "upper_spine"),
    ("head", "neck"),
    ("l_clavicle", "upper_spine"),
    ("l_upper_arm", "l_clavicle"),
    ("l_forearm", "l_upper_arm"),
    ("l_hand", "l_forearm"),
    ("r_clavicle", "upper_spine"),
    ("r_upper_arm", "r_clavicle"),
    ("r_forearm", "r_upper_arm"),
    ("r_hand", "r_forearm"),
    ("l_thigh", "pelvis"),
    ("l_shank", "l_thigh"),
    ("l_foot", "l_shank"),
    ("l_toes", "l_foot"),
    ("r_thigh", "pelvis"),
    ("r_shank", "r_thigh"),
    ("r_foot", "r_shank"),
    ("r_toes", "r_foot"),
)
BONE_NAMES: tuple[str, ...] = tuple(b for b, _ in _BONES)
BONE_PARENTS: tuple[int, ...] = tuple(-1 if p is None else BONE_NAMES.index(p) for _, p in _BONES)

# kind: "t" translation along axis, "r" rotation about axis. axis: signed 'x','y','z'.
# (name, bone, kind, axis, lower_deg_or_m, upper, default, std25, frozen_in_reduced)
_X, _Y, _Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
_NX, _NY, _NZ = (-1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0)


def _dofs() -> list[tuple]:
    d: list[tuple] = [
        # root: translation (m) then yaw (about up), pitch, roll
        ("root_tx", "pelvis", "t", _X, -50.0, 50.0, 0.0, 0.04, False),
        ("root_ty", "pelvis", "t", _Y, -50.0, 50.0, 0.0, 0.04, False),
        ("root_tz", "pelvis", "t", _Z, -10.0, 10.0, 0.0, 0.02, False),
        ("root_yaw", "pelvis", "r", _Z, -360.0, 360.0, 0.0, 0.06 / _D, False),
        ("root_pitch", "pelvis", "r", _Y, -90.0, 90.0, 0.0, 0.03 / _D, False),  # + = lean forward
        ("root_roll", "pelvis", "r", _X, -180.0, 180.0, 0.0, 0.03 / _D, False),
        ("lower_spine_flex", "lower_spine", "r", _Y, -25.0, 50.0, 0.0, 0.03 / _D, True),
        ("lower_spine_bend", "lower_spine", "r", _NX, -25.0, 25.0, 0.0, 0.03 / _D, True),  # + = to the left
        ("lower_spine_twist", "lower_spine", "r", _Z, -30.0, 30.0, 0.0, 0.03 / _D, True),
        ("upper_spine_flex", "upper_spine", "r", _Y, -25.0, 45.0, 0.0, 0.03 / _D, False),
        ("upper_spine_bend", "upper_spine", "r", _NX, -25.0, 25.0, 0.0, 0.03 / _D, False),
        ("upper_spine_twist", "upper_spine", "r", _Z, -35.0, 35.0, 0.0, 0.03 / _D, False),
        ("neck_flex", "neck", "r", _Y, -40.0, 45.0, 0.0, 0.05 / _D, False),
        ("neck_bend", "neck", "r", _NX, -35.0, 35.0, 0.0, 0.05 / _D, False),
        ("neck_twist", "neck", "r", _Z, -70.0, 70.0, 0.0, 0.05 / _D, False),
        ("head_flex", "head", "r", _Y, -30.0, 30.0, 0.0, 0.05 / _D, False),
        ("head_bend", "head", "r", _NX, -20.0, 20.0, 0.0, 0.05 / _D, False),
    ]
    for s, sg in (("l", 1.0), ("r", -1.0)):
        ax_abd = _X if sg > 0 else _NX  # abduction moves a left limb towards +y
        d += [
            (f"{s}_clavicle_elev", f"{s}_clavicle", "r", ax_abd, -10.0, 30.0, 0.0, 0.03 / _D, False),
            (f"{s}_clavicle_prot", f"{s}_clavicle", "r", _NZ if sg > 0 else _Z, -20.0, 25.0, 0.0,
             0.03 / _D, False),
            (f"{s}_shoulder_flex", f"{s}_upper_arm", "r", _NY, -60.0, 180.0, 0.0, 0.12 / _D, False),
            (f"{s}_shoulder_abd", f"{s}_upper_arm", "r", ax_abd, -30.0, 180.0, 0.0, 0.12 / _D, False),
            (f"{s}_shoulder_rot", f"{s}_upper_arm", "r", _NZ if sg > 0 else _Z, -90.0, 90.0, 0.0,
             0.12 / _D, False),  # + = internal rotation
            (f"{s}_elbow_flex", f"{s}_forearm", "r", _NY, 0.0, 150.0, 0.0, 0.15 / _D, False),
            (f"{s}_forearm_twist", f"{s}_forearm", "r", _NZ if sg > 0 else _Z, -80.0, 90.0, 0.0,
             0.10 / _D, False),  # + = pronation
            (f"{s}_wrist_flex", f"{s}_hand", "r", _NX if sg > 0 else _X, -70.0, 80.0, 0.0, 0.12 / _D, True),
            (f"{s}_wrist_dev", f"{s}_hand", "r", _NY, -25.0, 35.0, 0.0, 0.12 / _D, True),
        ]
    for s, sg in (("l", 1.0), ("r", -1.0)):
        ax_abd = _X if sg > 0 else _NX
        d += [
            (f"{s}_hip_flex", f"{s}_thigh", "r", _NY, -30.0, 120.0, 0.0, 0.12 / _D, False),
            (f"{s}_hip_abd", f"{s}_thigh", "r", ax_abd, -30.0, 50.0, 0.0, 0.06 / _D, False),
            (f"{s}_hip_rot", f"{s}_thigh", "r", _NZ if sg > 0 else _Z, -45.0, 45.0, 0.0, 0.06 / _D, False),
            (f"{s}_knee_flex", f"{s}_shank", "r", _Y, 0.0, 150.0, 0.0, 0.15 / _D, False),
            (f"{s}_ankle_flex", f"{s}_foot", "r", _NY, -50.0, 30.0, 0.0, 0.10 / _D, False),  # + = dorsiflexion
            (f"{s}_ankle_abd", f"{s}_foot", "r", _Z if sg > 0 else _NZ, -30.0, 30.0, 0.0, 0.05 / _D, True),
            (f"{s}_ankle_inv", f"{s}_foot", "r", _NX if sg > 0 else _X, -20.0, 30.0, 0.0, 0.05 / _D, True),
            (f"{s}_toes_flex", f"{s}_toes", "r", _NY, -40.0, 60.0, 0.0, 0.10 / _D, True),  # + = toes up
        ]
    return d


_DOF_TABLE = _dofs()
N_FULL_DOF = len(_DOF_TABLE)


@dataclasses.dataclass(frozen=True, eq=False)
class Skeleton:
    """The kinematic tree and its active DOFs (built by :func:`make_skeleton`).

    Arrays (read-only): ``parents (B,)``, ``dof_bone (D,)``, ``lower/upper/default/std25 (D,)``
    over the ACTIVE DOFs; ``full_*`` over all 51 DOFs; ``active (D,)`` indices of the active
    DOFs in the full vector; ``dof_axis (51, 3)`` signed unit axes; ``dof_is_rot (51,)``.
    """

    variant: str
    bone_names: tuple[str, ...]
    parents: np.ndarray
    dof_names: tuple[str, ...]
    dof_bone: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    default: np.ndarray
    std25: np.ndarray
    partitions: tuple[tuple[str, np.ndarray], ...]
    hierarchy: Hierarchy
    full_dof_names: tuple[str, ...]
    full_dof_bone: np.ndarray
    full_default: np.ndarray
    full_lower: np.ndarray
    full_upper: np.ndarray
    dof_axis: np.ndarray
    dof_is_rot: np.ndarray
    active: np.ndarray

    @property
    def n_bones(self) -> int:
        return len(self.bone_names)

    @property
    def n_dofs(self) -> int:
        return len(self.dof_names)

    @property
    def non_root(self) -> np.ndarray:
        """Indices of every DOF but the root's six (``arange(N_ROOT_DOF, D)``)."""
        return np.arange(N_ROOT_DOF, self.n_dofs)

    def bone_index(self, name: str) -> int:
        """Index of a bone by name (``KeyError`` naming the bone if unknown)."""
        try:
            return self.bone_names.index(name)
        except ValueError:
            raise KeyError(f"unknown bone {name!r}; bones: {', '.join(self.bone_names)}") from None

    def dof_index(self, name: str) -> int:
        """Index of an active DOF by name."""
        try:
            return self.dof_names.index(name)
        except ValueError:
            raise KeyError(f"unknown or frozen DOF {name!r} in the {self.variant} skeleton") from None

    def std_per_frame(self, fps: float) -> np.ndarray:
        """Inter-frame std ``(D,)`` at ``fps``: ``std25 * sqrt(25 / fps)`` (random-walk scaling)."""
        if not fps > 0:
            raise ConfigError(f"fps must be > 0, got {fps!r}")
        return self.std25 * math.sqrt(25.0 / float(fps))

    def clip(self, poses: np.ndarray) -> np.ndarray:
        """Clip poses into the joint limits.

        Parameters
        ----------
        poses : (P, D) or (D,) float

        Returns
        -------
        (P, D) or (D,) float, a new array.
        """
        p = check_array("poses", poses, (..., self.n_dofs), "fiu")
        return np.clip(p.astype(np.float64), self.lower, self.upper)

    def expand(self, poses: np.ndarray) -> np.ndarray:
        """Active poses ``(P, D)`` -> full poses ``(P, 51)``, frozen DOFs at their defaults."""
        p = check_array("poses", poses, (..., self.n_dofs), "fiu")
        out = np.broadcast_to(self.full_default, p.shape[:-1] + (N_FULL_DOF,)).copy()
        out[..., self.active] = p
        return out

    def reduce(self, full_poses: np.ndarray) -> np.ndarray:
        """Full poses ``(P, 51)`` -> active poses ``(P, D)`` (frozen DOFs are dropped)."""
        p = check_array("full_poses", full_poses, (..., N_FULL_DOF), "fiu")
        return p[..., self.active].astype(np.float64)


_PARTITION_BONES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("root", ("pelvis", "lower_spine")),
    ("upper_torso", ("upper_spine",)),
    ("head", ("neck", "head")),
    ("l_thigh", ("l_thigh",)),
    ("l_shank", ("l_shank",)),
    ("l_foot", ("l_foot", "l_toes")),
    ("r_thigh", ("r_thigh",)),
    ("r_shank", ("r_shank",)),
    ("r_foot", ("r_foot", "r_toes")),
    ("l_upper_arm", ("l_clavicle", "l_upper_arm")),
    ("l_forearm", ("l_forearm", "l_hand")),
    ("r_upper_arm", ("r_clavicle", "r_upper_arm")),
    ("r_forearm", ("r_forearm", "r_hand")),
)


def make_skeleton(variant: str = "full") -> Skeleton:
    """Build the ``"full"`` (51 DOF) or ``"reduced"`` (38 DOF) skeleton."""
    if variant not in ("full", "reduced"):
        raise ConfigError(f"skeleton variant must be 'full' or 'reduced', got {variant!r}")
    names = tuple(r[0] for r in _DOF_TABLE)
    bone = np.array([BONE_NAMES.index(r[1]) for r in _DOF_TABLE], dtype=np.int64)
    is_rot = np.array([r[2] == "r" for r in _DOF_TABLE])
    axis = np.array([r[3] for r in _DOF_TABLE], dtype=np.float64)
    scale = np.where(is_rot, _D, 1.0)
    lo = np.array([r[4] for r in _DOF_TABLE]) * scale
    hi = np.array([r[5] for r in _DOF_TABLE]) * scale
    de = np.array([r[6] for r in _DOF_TABLE]) * scale
    sd = np.array([r[7] for r in _DOF_TABLE]) * scale
    frozen = np.array([r[8] for r in _DOF_TABLE]) if variant == "reduced" else np.zeros(len(names), bool)
    active = np.flatnonzero(~frozen)
    act_names = tuple(names[i] for i in active)
    act_bone = bone[active]
    parts = []
    for pname, bones in _PARTITION_BONES:
        bidx = [BONE_NAMES.index(b) for b in bones]
        idx = np.flatnonzero(np.isin(act_bone, bidx)).astype(np.int64)
        if idx.size:
            parts.append((pname, readonly(idx)))
    present = {p for p, _ in parts}
    legs = tuple(tuple(p for p in (f"{s}_thigh", f"{s}_shank", f"{s}_foot") if p in present) for s in "lr")
    arms = tuple((f"{s}_upper_arm", f"{s}_forearm") for s in "lr")
    hier = Hierarchy(torso=("root", "upper_torso", "head"), limb_groups=(legs, arms))
    return Skeleton(
        variant=variant,
        bone_names=BONE_NAMES,
        parents=readonly(BONE_PARENTS, np.int64),
        dof_names=act_names,
        dof_bone=readonly(act_bone),
        lower=readonly(lo[active]),
        upper=readonly(hi[active]),
        default=readonly(de[active]),
        std25=readonly(sd[active]),
        partitions=tuple(parts),
        hierarchy=hier,
        full_dof_names=names,
        full_dof_bone=readonly(bone),
        full_default=readonly(de),
        full_lower=readonly(lo),
        full_upper=readonly(hi),
        dof_axis=readonly(axis),
        dof_is_rot=readonly(is_rot),
        active=readonly(active, np.int64),
    )
