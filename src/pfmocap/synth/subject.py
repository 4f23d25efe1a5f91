"""The synthetic subject: its own skeleton, proportions drawn per seed, and a smooth surface.

Independent of the tracker's body model on purpose (never ``pfmocap.body.surface``): the
subject is a tree of 24 internal joints (:data:`JOINTS`) posed by forward kinematics from
joint angles (procedural motions) or taken from a BVH file, and dressed with capsules and
ellipsoids (:func:`dress`) that the ray caster renders.

Rest pose: z up, facing +x, the subject's left towards +y, arms hanging.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pfmocap.errors import check_array
from pfmocap.synth import raycast as rc

JOINTS = (
    "pelvis", "l_hip", "l_knee", "l_ankle", "l_toe", "l_heel", "r_hip", "r_knee", "r_ankle", "r_toe",
    "r_heel", "spine", "chest", "neck", "head", "head_top", "l_shoulder", "l_elbow", "l_wrist",
    "l_hand", "r_shoulder", "r_elbow", "r_wrist", "r_hand",
)
JI = {n: i for i, n in enumerate(JOINTS)}
PARENTS = np.array([JI[p] if p else -1 for p in (
    None, "pelvis", "l_hip", "l_knee", "l_ankle", "l_ankle", "pelvis", "r_hip", "r_knee", "r_ankle",
    "r_ankle", "pelvis", "spine", "chest", "neck", "head", "chest", "l_shoulder", "l_elbow",
    "l_wrist", "chest", "r_shoulder", "r_elbow", "r_wrist",
)])

# The 15 evaluation joints (session format order) as internal joints; pelvis is the hip midpoint.
EVAL_FROM_INTERNAL = ("pelvis", "neck", "head_top", "l_shoulder", "l_elbow", "l_wrist", "r_shoulder",
                      "r_elbow", "r_wrist", "l_hip", "l_knee", "l_ankle", "r_hip", "r_knee", "r_ankle")

# material slots of the subject (indices into the per-session material table)
SKIN, HAIR, SHIRT, TROUSERS, SHOES = 0, 1, 2, 3, 4
N_SUBJECT_MATERIALS = 5


@dataclass(frozen=True)
class Subject:
    """Proportions and clothing of one synthetic person (drawn per seed by :func:`draw_subject`).

    Lengths in metres. ``offsets (24, 3)`` are the rest-pose offsets of every joint from its
    parent; ``colors (5, 3)`` BGR in [0, 1] for skin, hair, shirt, trousers, shoes.
    """

    height: float
    sex: str
    offsets: np.ndarray
    radii: dict
    colors: np.ndarray
    stripes: float          # shirt stripe period (m), 0 = plain
    ankle_height: float

    @property
    def leg_length(self) -> float:
        """Hip joint to floor in the rest pose."""
        return float(-(self.offsets[JI["l_knee"], 2] + self.offsets[JI["l_ankle"], 2]) + self.ankle_height)


def draw_subject(rng: np.random.Generator, height: float | None = None, sex: str | None = None) -> Subject:
    """Draw a person: height 1.55-1.95 m, segment ratios and girths jittered, clothing colours."""
    sex = sex or ("m" if rng.random() < 0.5 else "f")
    if height is None:
        height = float(np.clip(rng.normal(1.78 if sex == "m" else 1.66, 0.08), 1.55, 1.95))
    H = height

    def j(x, s=0.03):  # jitter a ratio
        return x * (1.0 + s * rng.standard_normal())

    ankle_h = j(0.039) * H
    shank, thigh = j(0.246) * H, j(0.245) * H
    hip_z = ankle_h + shank + thigh
    hip_half = j(0.052 if sex == "m" else 0.058) * H
    shoulder_half = j(0.105 if sex == "m" else 0.095) * H
    top = H
    neck_z = j(0.830, 0.01) * H
    head_z = neck_z + j(0.045) * H
    spine_z = hip_z + (neck_z - hip_z) * 0.35
    chest_z = hip_z + (neck_z - hip_z) * 0.72
    sh_z = neck_z - j(0.020, 0.1) * H
    upper, fore, hand = j(0.186) * H, j(0.146) * H, j(0.055) * H
    foot_r = 0.022 * H
    off = np.zeros((len(JOINTS), 3))
    off[JI["pelvis"]] = (0, 0, hip_z)
    for s, y in (("l", 1.0), ("r", -1.0)):
        off[JI[f"{s}_hip"]] = (0, y * hip_half, 0)
        off[JI[f"{s}_knee"]] = (0, 0, -thigh)
        off[JI[f"{s}_ankle"]] = (0, 0, -shank)
        off[JI[f"{s}_toe"]] = (j(0.115) * H, 0, -ankle_h + foot_r)
        off[JI[f"{s}_heel"]] = (-0.025 * H, 0, -ankle_h + foot_r)
        off[JI[f"{s}_shoulder"]] = (0, y * shoulder_half, sh_z - chest_z)
        off[JI[f"{s}_elbow"]] = (0, 0, -upper)
        off[JI[f"{s}_wrist"]] = (0, 0, -fore)
        off[JI[f"{s}_hand"]] = (0, 0, -hand)
    off[JI["spine"]] = (0, 0, spine_z - hip_z)
    off[JI["chest"]] = (0, 0, chest_z - spine_z)
    off[JI["neck"]] = (0, 0, neck_z - chest_z)
    off[JI["head"]] = (0, 0, head_z - neck_z)
    off[JI["head_top"]] = (0.01 * H, 0, top - head_z)
    g = float(np.clip(rng.normal(1.0, 0.08), 0.8, 1.25))  # girth factor
    s = H / 1.75
    radii = {
        "thigh": 0.075 * s * g, "shank": 0.052 * s * g, "foot": foot_r, "upper": 0.046 * s * g,
        "fore": 0.036 * s * g, "neck": 0.05 * s * g, "hand": 0.04 * s,
        "pelvis": np.array([0.12, hip_half + 0.085 * s * g, 0.13]) * np.array([g, 1.0, 1.0]),
        "belly": np.array([0.12 * g, 0.16 * s * g, 0.17 * s]),
        "chest": np.array([0.13 * g, shoulder_half * 0.95, 0.19 * s]),
        "head": np.array([0.10, 0.085, 0.0]) * s,
    }
    # clothing: distinct from the room, but not trivially (muted colours, textures)
    skin = np.array(rng.choice([[0.55, 0.65, 0.85], [0.40, 0.52, 0.72], [0.25, 0.33, 0.48]])) * rng.uniform(0.9, 1.05)
    hair = np.array(rng.choice([[0.08, 0.08, 0.10], [0.12, 0.25, 0.40], [0.30, 0.50, 0.65]]))
    shirt = rng.uniform(0.1, 0.85, 3)
    trousers = np.array(rng.choice([[0.45, 0.25, 0.15], [0.20, 0.20, 0.22], [0.55, 0.58, 0.60],
                                    [0.30, 0.45, 0.55]])) * rng.uniform(0.85, 1.1)
    shoes = np.array(rng.choice([[0.1, 0.1, 0.1], [0.85, 0.85, 0.85], [0.2, 0.25, 0.45]]))
    colors = np.clip(np.stack([skin, hair, shirt, trousers, shoes]), 0.0, 1.0)
    stripes = float(rng.choice([0.0, 0.05, 0.08]))
    return Subject(height=H, sex=sex, offsets=off, radii=radii, colors=colors, stripes=stripes,
                   ankle_height=ankle_h)


# ------------------------------------------------------------------ rotations and kinematics
def rot(axis: str, angle) -> np.ndarray:
    """Rotation matrices ``(F, 3, 3)`` about a world axis by ``angle (F,)`` radians."""
    a = np.atleast_1d(np.asarray(angle, dtype=np.float64))
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((len(a), 3, 3))
    i, k = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    m = 3 - i - k
    R[:, m, m] = 1.0
    R[:, i, i] = c
    R[:, k, k] = c
    R[:, i, k] = -s
    R[:, k, i] = s
    return R


def forward_kinematics(subject: Subject, local, root) -> np.ndarray:
    """Joint positions of the posed subject.

    Parameters
    ----------
    local : (F, 24, 3, 3) local rotation of every joint (rotates its children's offsets).
    root : (F, 3) world position of the pelvis (hip midpoint).

    Returns
    -------
    (F, 24, 3) world joint positions.
    """
    local = check_array("local", local, (None, len(JOINTS), 3, 3), "f")
    F = local.shape[0]
    root = check_array("root", root, (F, 3), "f")
    G = np.zeros_like(local)
    X = np.zeros((F, len(JOINTS), 3))
    for j, p in enumerate(PARENTS):
        if p < 0:
            G[:, j] = local[:, j]
            X[:, j] = root
        else:
            G[:, j] = G[:, p] @ local[:, j]
            X[:, j] = X[:, p] + np.einsum("fab,b->fa", G[:, p], subject.offsets[j])
    return X


def eval_joints(X) -> np.ndarray:
    """The 15 session-format joints ``(F, 15, 3)`` from internal joints ``X (F, 24, 3)``."""
    X = check_array("X", X, (None, len(JOINTS), 3), "f")
    out = X[:, [JI[n] for n in EVAL_FROM_INTERNAL]].copy()
    out[:, 0] = 0.5 * (X[:, JI["l_hip"]] + X[:, JI["r_hip"]])
    return out


def lowest_point(subject: Subject, X) -> np.ndarray:
    """Lowest z of the body's feet per frame ``(F,)`` (the soles are capsules heel - toe)."""
    X = check_array("X", X, (None, len(JOINTS), 3), "f")
    feet = X[:, [JI["l_toe"], JI["l_heel"], JI["r_toe"], JI["r_heel"]], 2]
    return feet.min(axis=1) - subject.radii["foot"]


def _frame(lateral, up):
    """Orthonormal frames ``(F, 3, 3)`` (columns forward, left, up) from two rough axes ``(F, 3)``."""
    z = up / np.linalg.norm(up, axis=-1, keepdims=True)
    y = lateral - np.sum(lateral * z, axis=-1, keepdims=True) * z
    y /= np.maximum(np.linalg.norm(y, axis=-1, keepdims=True), 1e-9)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=-1)


def dress(subject: Subject, X, material_base: int = 0) -> np.ndarray:
    """The subject's surface primitives for every frame.

    Parameters
    ----------
    X : (F, 24, 3) joint positions.
    material_base : material id of ``SKIN`` (the other subject materials follow).

    Returns
    -------
    (F, Np, NCOL) primitive rows (capsules and ellipsoids), the same count and order every frame.
    """
    X = check_array("X", X, (None, len(JOINTS), 3), "f")
    r = subject.radii
    m = {k: material_base + v for k, v in (("skin", SKIN), ("hair", HAIR), ("shirt", SHIRT),
                                            ("trousers", TROUSERS), ("shoes", SHOES))}
    P = lambda n: X[:, JI[n]]
    lat_hip = P("l_hip") - P("r_hip")
    lat_sh = P("l_shoulder") - P("r_shoulder")
    pelvis_R = _frame(lat_hip, P("spine") - P("pelvis"))
    chest_R = _frame(lat_sh, P("neck") - P("spine"))
    head_R = _frame(lat_sh, P("head_top") - P("head"))
    rows = []
    for f in range(X.shape[0]):
        x = {n: X[f, i] for i, n in enumerate(JOINTS)}
        pr = []
        for s in ("l", "r"):
            pr.append(rc.capsule(x[f"{s}_hip"], x[f"{s}_knee"], r["thigh"], m["trousers"]))
            pr.append(rc.capsule(x[f"{s}_knee"], x[f"{s}_ankle"], r["shank"], m["trousers"]))
            pr.append(rc.capsule(x[f"{s}_heel"], x[f"{s}_toe"], r["foot"], m["shoes"]))
            pr.append(rc.capsule(x[f"{s}_ankle"], 0.5 * (x[f"{s}_heel"] + x[f"{s}_toe"]), r["foot"] * 1.1, m["shoes"]))
            mid = x[f"{s}_shoulder"] + 0.45 * (x[f"{s}_elbow"] - x[f"{s}_shoulder"])
            pr.append(rc.capsule(x[f"{s}_shoulder"], mid, r["upper"] * 1.08, m["shirt"]))
            pr.append(rc.capsule(mid, x[f"{s}_elbow"], r["upper"], m["skin"]))
            pr.append(rc.capsule(x[f"{s}_elbow"], x[f"{s}_wrist"], r["fore"], m["skin"]))
            pr.append(rc.capsule(x[f"{s}_wrist"], x[f"{s}_hand"], r["hand"] * 0.75, m["skin"]))
        # torso: pelvis, belly, chest ellipsoids; neck capsule; head + hair ellipsoids
        pc = x["pelvis"] + pelvis_R[f] @ np.array([0.0, 0.0, 0.35 * r["pelvis"][2]])
        pr.append(rc.ellipsoid(pc, pelvis_R[f], r["pelvis"], m["trousers"]))
        bc = 0.5 * (x["spine"] + x["chest"])
        pr.append(rc.ellipsoid(bc, chest_R[f], r["belly"], m["shirt"]))
        cc = x["chest"] + chest_R[f] @ np.array([0.0, 0.0, 0.35 * r["chest"][2]])
        pr.append(rc.ellipsoid(cc, chest_R[f], r["chest"], m["shirt"]))
        pr.append(rc.capsule(x["neck"], x["head"], r["neck"], m["skin"]))
        hv = x["head_top"] - x["head"]
        hlen = np.linalg.norm(hv)
        hrad = np.array([r["head"][0], r["head"][1], 0.5 * hlen + 0.01])
        hcen = x["head"] + 0.5 * hv - 0.01 * hv / hlen   # top of the skull == head_top
        pr.append(rc.ellipsoid(hcen, head_R[f], hrad, m["skin"]))
        hair_c = hcen + head_R[f] @ np.array([-0.015, 0.0, 0.0]) + 0.006 * hv / hlen
        pr.append(rc.ellipsoid(hair_c, head_R[f], hrad + np.array([0.006, 0.006, -0.006]), m["hair"]))
        rows.append(np.stack(pr))
    return np.stack(rows)
