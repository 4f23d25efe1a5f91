"""A synthetic body-like tracking problem for testing and benchmarking the samplers.

A 38-DOF kinematic tree shaped like the reduced body model (root + lower torso, upper torso,
head, two 2-partition legs, two 2-partition arms) maps a pose to 3-D points (the end and a side
point of every segment). The score of a pose is the L1 distance (mm) of its points to those of a
target pose, so distal DOFs only matter through their proximal ones, like silhouettes do.
No body model or camera is involved: this stays inside ``sampling``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pfmocap.errors import check_array
from pfmocap.sampling.state import Hierarchy, ParticleSet, SearchSpace

# name, parent, rotation axes, attach (in parent frame), bone (own frame), partition
_SEGMENTS = (
    ("pelvis", -1, "xyz", (0, 0, 0), (0, 0, 0.10), "root"),
    ("lower_torso", 0, "xyz", (0, 0, 0.10), (0, 0, 0.25), "root"),
    ("upper_torso", 1, "xyz", (0, 0, 0.25), (0, 0, 0.25), "upper_torso"),
    ("head", 2, "xy", (0, 0, 0.25), (0, 0, 0.22), "head"),
    ("l_thigh", 0, "xyz", (0.10, 0, 0), (0, 0, -0.45), "l_thigh"),
    ("l_shank", 4, "x", (0, 0, -0.45), (0, 0, -0.43), "l_shank"),
    ("l_foot", 5, "x", (0, 0, -0.43), (0, 0.15, 0), "l_shank"),
    ("r_thigh", 0, "xyz", (-0.10, 0, 0), (0, 0, -0.45), "r_thigh"),
    ("r_shank", 7, "x", (0, 0, -0.45), (0, 0, -0.43), "r_shank"),
    ("r_foot", 8, "x", (0, 0, -0.43), (0, 0.15, 0), "r_shank"),
    ("l_clavicle", 2, "y", (0.05, 0, 0.22), (0.15, 0, 0), "l_upper_arm"),
    ("l_upper_arm", 10, "xyz", (0.15, 0, 0), (0.28, 0, 0), "l_upper_arm"),
    ("l_forearm", 11, "z", (0.28, 0, 0), (0.26, 0, 0), "l_forearm"),
    ("l_hand", 12, "yz", (0.26, 0, 0), (0.08, 0, 0), "l_forearm"),
    ("r_clavicle", 2, "y", (-0.05, 0, 0.22), (-0.15, 0, 0), "r_upper_arm"),
    ("r_upper_arm", 14, "xyz", (-0.15, 0, 0), (-0.28, 0, 0), "r_upper_arm"),
    ("r_forearm", 15, "z", (-0.28, 0, 0), (-0.26, 0, 0), "r_forearm"),
    ("r_hand", 16, "yz", (-0.26, 0, 0), (-0.08, 0, 0), "r_forearm"),
)
PARTITION_ORDER = ("root", "upper_torso", "head", "l_thigh", "l_shank", "r_thigh", "r_shank",
                   "l_upper_arm", "l_forearm", "r_upper_arm", "r_forearm")


def _side(bone) -> np.ndarray:
    bone = np.asarray(bone, float)
    side = np.cross(bone, (1.0, 0.3, 0.2))
    return 0.5 * bone + 0.08 * side / max(np.linalg.norm(side), 1e-9)


# per segment: attach, bone, side point (own frame), precomputed once
_VECTORS = tuple((np.asarray(seg[3], float), np.asarray(seg[4], float), _side(seg[4]))
                 for seg in _SEGMENTS)
HIERARCHY = Hierarchy(
    torso=("root", "upper_torso", "head"),
    limb_groups=((("l_thigh", "l_shank"), ("r_thigh", "r_shank")),
                 (("l_upper_arm", "l_forearm"), ("r_upper_arm", "r_forearm"))))


_AXIS_COLS = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}


def _rotate_right(cols: tuple, axis: str, a: np.ndarray) -> tuple:
    """``R @ R_axis(a)`` with R as its three columns (each (P, 3)): only two columns change."""
    i, j = _AXIS_COLS[axis]
    c, s = np.cos(a)[:, None], np.sin(a)[:, None]
    out = list(cols)
    out[i] = c * cols[i] + s * cols[j]
    out[j] = c * cols[j] - s * cols[i]
    return tuple(out)


def _apply(cols: tuple, v: np.ndarray) -> np.ndarray:
    """``R @ v`` (P, 3) for R given as columns and one vector v (3,)."""
    return cols[0] * v[0] + cols[1] * v[1] + cols[2] * v[2]


@dataclass(frozen=True, eq=False)
class ToyBody:
    """The toy kinematic tree: ``dim`` DOFs (3 root translations first), its search space."""

    space: SearchSpace
    dof_slices: tuple  # per segment: (start, stop) in the pose vector

    @property
    def dim(self) -> int:
        return self.space.dim

    def points(self, poses: np.ndarray) -> np.ndarray:
        """Segment end and side points (P, 2 * n_segments, 3) of poses (P, D)."""
        poses = check_array("poses", poses, (None, self.dim), "f")
        n = poses.shape[0]
        rots, joints, out = [], [], []
        for (_, parent, axes, *_), (attach, bone, side), (a, _b) in zip(_SEGMENTS, _VECTORS,
                                                                       self.dof_slices):
            if parent < 0:
                r_parent = tuple(np.broadcast_to(np.eye(3)[k], (n, 3)) for k in range(3))
                j = poses[:, 0:3]
            else:
                r_parent = rots[parent]
                j = joints[parent] + _apply(r_parent, attach)
            r = r_parent
            for t, ax in enumerate(axes):
                r = _rotate_right(r, ax, poses[:, a + t])
            rots.append(r)
            joints.append(j)
            out.append(j + _apply(r, bone))
            out.append(j + _apply(r, side))
        return np.stack(out, axis=1)

    def score_against(self, target: np.ndarray, cap: float | None = None):
        """``score_fn(poses (P, D)) -> (P,)``: L1 distance in mm to the points of ``target`` (D,).

        ``cap`` (metres) saturates each point's distance like a silhouette overlap does: a
        segment far from its target gives no more signal than one just off it.
        """
        ref = self.points(np.asarray(target, float)[None, :])[0]

        def score(poses: np.ndarray) -> np.ndarray:
            d = np.abs(self.points(poses) - ref).sum(axis=2)
            if cap is not None:
                np.minimum(d, cap, out=d)
            return 1000.0 * d.sum(axis=1)

        return score

    def point_error(self, pose: np.ndarray, target: np.ndarray) -> float:
        """Mean Euclidean point distance (mm) between a pose (D,) and a target (D,)."""
        p = self.points(np.stack([pose, target]).astype(float))
        return float(1000.0 * np.linalg.norm(p[0] - p[1], axis=1).mean())


def make_toy_body(sigma_angle: float = 0.08, sigma_trans: float = 0.03) -> ToyBody:
    """The 38-DOF toy body with limits +-1.5 rad (+-2 m for the root translation)."""
    slices, parts = [], {p: [] for p in PARTITION_ORDER}
    a = 3
    for seg in _SEGMENTS:
        k = len(seg[2])
        slices.append((a, a + k))
        parts[seg[5]].extend(range(a, a + k))
        a += k
    parts["root"] = [0, 1, 2] + parts["root"]
    d = a
    lower, upper = np.full(d, -1.5), np.full(d, 1.5)
    lower[:3], upper[:3] = -2.0, 2.0
    sigma = np.full(d, sigma_angle)
    sigma[:3] = sigma_trans
    partitions = tuple((p, np.array(parts[p])) for p in PARTITION_ORDER)
    return ToyBody(SearchSpace(lower, upper, sigma, partitions, HIERARCHY), tuple(slices))


def toy_sequence(body: ToyBody, frames: int, rng: np.random.Generator,
                 step_factor: float = 1.0) -> np.ndarray:
    """A random-walk target sequence (frames + 1, D) from the zero pose, steps ~ N(0, sigma)."""
    sp = body.space
    poses = [np.zeros(body.dim)]
    for _ in range(frames):
        x = poses[-1] + step_factor * sp.sigma * rng.standard_normal(body.dim)
        poses.append(np.clip(x, sp.lower + 0.2, sp.upper - 0.2))
    return np.stack(poses)


def track_toy(strategy, body: ToyBody, targets: np.ndarray, rng: np.random.Generator,
              n_init: int = 200, cap: float | None = None) -> np.ndarray:
    """Track ``targets`` (F + 1, D) from a posterior at ``targets[0]``; point errors (F,) in mm."""
    state = ParticleSet.from_pose(targets[0], n_init)
    errs = []
    for t in range(1, len(targets)):
        state, info = strategy.step(rng, state, body.score_against(targets[t], cap), body.space)
        errs.append(body.point_error(info.estimate, targets[t]))
    return np.array(errs)
