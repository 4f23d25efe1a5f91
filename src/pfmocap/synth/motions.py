"""Built-in procedural motions (``walk``, ``reach``, ``pickup``, ``turn``) as joint-angle curves.

Every motion is a set of smooth joint-angle curves on the subject's own skeleton
(:mod:`pfmocap.synth.subject`), posed by forward kinematics. The feet are then put on the
floor: per frame the lowest sole point is lifted / lowered to z = 0 (no foot below the floor)
and the horizontal root motion is integrated from the stance foot (the lower foot does not
slide). A handled object (``reach``, ``pickup``) follows the hand between grasp and release.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from pfmocap.errors import ConfigError
from pfmocap.synth.subject import JI, JOINTS, Subject, forward_kinematics, lowest_point, rot

MOTIONS = ("walk", "reach", "pickup", "turn")
_D = np.pi / 180.0


@dataclass(frozen=True)
class Stage:
    """Where a motion happens in the scene (set by the scene).

    centre : (2,) xy of the walk loop / standing spot; radius : walk loop radius (m);
    facing : heading (rad, 0 = +x) when standing; surface_z : height the hand puts the object
    on (table top, or 0 for the floor); reach : horizontal distance from the standing spot to
    the object.
    """

    centre: tuple[float, float] = (0.0, 0.0)
    radius: float = 0.8
    facing: float = 0.0
    surface_z: float = 0.0
    reach: float = 0.45


@dataclass(frozen=True)
class Motion:
    """A rendered-ready motion: joints ``(F, 24, 3)`` and, optionally, the handled object.

    obj_pos : (F, 3) centre of the bottom face of the handled object (None = no object);
    obj_size : (3,) its full size (m); obj_yaw : (F,) its heading (rad) about z (None = 0).
    """

    joints: np.ndarray
    obj_pos: np.ndarray | None = None
    obj_size: tuple[float, float, float] = (0.1, 0.08, 0.14)
    obj_yaw: np.ndarray | None = None


def smoothstep(x):
    """0 -> 1 with zero slope at both ends (clipped outside [0, 1])."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _envelope(t, points):
    """Piecewise smoothstep curve through ``points`` [(t, value), ...] (held outside)."""
    t = np.asarray(t, float)
    out = np.full(t.shape, float(points[0][1]))
    for (t0, v0), (t1, v1) in itertools.pairwise(points):
        out = np.where(t >= t0, v0 + (v1 - v0) * smoothstep((t - t0) / max(t1 - t0, 1e-9)), out)
    return out


class _Angles:
    """Named joint-angle curves (radians) of length F; zero = rest pose."""

    NAMES = ("yaw", "pitch", "roll", "spine_flex", "spine_twist", "spine_side", "chest_flex", "neck_flex",
             "head_flex", "l_hip_flex", "l_hip_abd", "l_hip_rot", "l_knee", "l_ankle", "r_hip_flex",
             "r_hip_abd", "r_hip_rot", "r_knee", "r_ankle", "l_sh_flex", "l_sh_abd", "l_sh_rot", "l_elbow",
             "r_sh_flex", "r_sh_abd", "r_sh_rot", "r_elbow")

    def __init__(self, F: int):
        self.F = F
        for n in self.NAMES:
            setattr(self, n, np.zeros(F))

    def local(self) -> np.ndarray:
        F = self.F
        L = np.broadcast_to(np.eye(3), (F, len(JOINTS), 3, 3)).copy()
        L[:, JI["pelvis"]] = rot("z", self.yaw) @ rot("y", self.pitch) @ rot("x", self.roll)
        for s, sg in (("l", 1.0), ("r", -1.0)):
            g = lambda n, s=s: getattr(self, f"{s}_{n}")
            L[:, JI[f"{s}_hip"]] = rot("y", -g("hip_flex")) @ rot("x", sg * g("hip_abd")) @ rot("z", sg * g("hip_rot"))
            L[:, JI[f"{s}_knee"]] = rot("y", g("knee"))
            L[:, JI[f"{s}_ankle"]] = rot("y", -g("ankle"))
            L[:, JI[f"{s}_shoulder"]] = (rot("y", -g("sh_flex")) @ rot("x", sg * (g("sh_abd") + 6 * _D))
                                         @ rot("z", sg * g("sh_rot")))
            L[:, JI[f"{s}_elbow"]] = rot("y", -g("elbow"))
        L[:, JI["spine"]] = rot("y", self.spine_flex) @ rot("z", self.spine_twist) @ rot("x", self.spine_side)
        L[:, JI["chest"]] = rot("y", self.chest_flex) @ rot("z", 0.5 * self.spine_twist)
        L[:, JI["neck"]] = rot("y", self.neck_flex)
        L[:, JI["head"]] = rot("y", self.head_flex)
        return L


def _idle(a: _Angles, t, rng):
    """Small breathing / sway so that a standing subject is never frozen."""
    ph = rng.uniform(0, 2 * np.pi, 6)
    a.spine_flex += 1.5 * _D * np.sin(2 * np.pi * 0.25 * t + ph[0])
    a.spine_side += 1.0 * _D * np.sin(2 * np.pi * 0.18 * t + ph[1])
    a.neck_flex += 2.0 * _D * np.sin(2 * np.pi * 0.3 * t + ph[2])
    a.l_sh_flex += 2.0 * _D * np.sin(2 * np.pi * 0.2 * t + ph[3])
    a.r_sh_flex += 2.0 * _D * np.sin(2 * np.pi * 0.22 * t + ph[4])
    a.l_elbow += 10 * _D
    a.r_elbow += 10 * _D


def _gait(a: _Angles, phase, amp):
    """Walking leg and arm curves; ``phase (F,)`` radians of the left leg, ``amp (F,)`` in [0, 1]."""
    for s, ph in (("l", phase), ("r", phase + np.pi)):
        setattr(a, f"{s}_hip_flex", getattr(a, f"{s}_hip_flex") + amp * (5 * _D + 18 * _D * np.sin(ph)))
        swing = np.maximum(0.0, np.cos(ph + 0.25)) ** 3
        load = np.maximum(0.0, np.cos(ph - 2.2)) ** 4
        setattr(a, f"{s}_knee", getattr(a, f"{s}_knee") + amp * (4 * _D + 58 * _D * swing + 12 * _D * load))
        push = np.maximum(0.0, np.cos(ph + 1.9)) ** 6
        setattr(a, f"{s}_ankle", getattr(a, f"{s}_ankle") + amp * (8 * _D * swing - 14 * _D * push))
        arm = getattr(a, "r_sh_flex" if s == "l" else "l_sh_flex")
        arm += amp * 16 * _D * np.sin(ph)
        el = getattr(a, "r_elbow" if s == "l" else "l_elbow")
        el += amp * (8 * _D + 8 * _D * np.sin(ph))
    a.yaw += amp * 4 * _D * np.sin(phase)
    a.spine_twist -= amp * 6 * _D * np.sin(phase)
    a.roll += amp * 2 * _D * np.sin(2 * phase)
    a.spine_flex += amp * 3 * _D


def _place_feet(subject: Subject, a: _Angles, start_xy, heading0):
    """Pose with foot contact: integrate the root from the stance foot, floor at z = 0."""
    F = a.F
    L = a.local()
    heading = rot("z", np.full(F, heading0))
    L[:, JI["pelvis"]] = heading @ L[:, JI["pelvis"]]
    X0 = forward_kinematics(subject, L, np.zeros((F, 3)))
    soles = X0[:, [JI["l_heel"], JI["l_toe"], JI["r_heel"], JI["r_toe"]]].copy()
    soles[:, :, 2] -= lowest_point(subject, X0)[:, None]   # heights above the floor
    root = np.zeros((F, 3))
    root[0, :2] = start_xy
    for f in range(1, F):
        # the sole point that was lowest over both frames carries the weight
        k = int(np.argmin(np.maximum(soles[f, :, 2], soles[f - 1, :, 2])))
        root[f, :2] = root[f - 1, :2] - (soles[f, k, :2] - soles[f - 1, k, :2])
    X = X0 + root[:, None, :]
    X[:, :, 2] -= lowest_point(subject, X)[:, None]
    return X


def _hand_point(X, side="r"):
    """Where the hand holds the object: between wrist and fingertips."""
    return 0.4 * X[:, JI[f"{side}_wrist"]] + 0.6 * X[:, JI[f"{side}_hand"]]


def walk(subject: Subject, t, stage: Stage, rng) -> Motion:
    """A walk loop on a circle of ``stage.radius`` around ``stage.centre`` (counter-clockwise)."""
    F = len(t)
    period = 1.05 * np.sqrt(subject.height / 1.75)
    a = _Angles(F)
    _idle(a, t, rng)
    amp = smoothstep(t / 0.6) if t[0] == 0 else np.ones(F)
    phase = 2 * np.pi * t / period + rng.uniform(0, 2 * np.pi)
    _gait(a, phase, amp)
    # estimate the walking speed on a straight line, then curve the path to the loop radius
    straight = _place_feet(subject, a, (0.0, 0.0), 0.0)
    n = max(2, min(F, round(2 * period / max(t[1] - t[0], 1e-9)) if F > 1 else 2))
    seg = straight[:, JI["pelvis"], :2]
    speed = np.linalg.norm(seg[min(n, F) - 1] - seg[0]) / max(t[min(n, F) - 1] - t[0], 1e-9) if F > 1 else 1.2
    speed = speed if speed > 0.2 else 1.2
    omega = speed / stage.radius
    psi0 = rng.uniform(0, 2 * np.pi)
    a.yaw += omega * (t - t[0])
    c = np.asarray(stage.centre, float)
    start = c + stage.radius * np.array([np.cos(psi0 - np.pi / 2), np.sin(psi0 - np.pi / 2)])
    return Motion(_place_feet(subject, a, start, psi0))


def turn(subject: Subject, t, stage: Stage, rng) -> Motion:
    """Stand, turn half around with small steps, stand; repeated every 3.2 s."""
    F = len(t)
    a = _Angles(F)
    _idle(a, t, rng)
    cyc = 3.2
    k = np.floor(t / cyc)
    u = t - k * cyc
    a.yaw += np.pi * (k + smoothstep((u - 0.4) / 1.8))
    env = np.sin(np.pi * np.clip((u - 0.3) / 2.0, 0, 1)) ** 2
    phase = 2 * np.pi * np.clip(u - 0.3, 0, None) / 0.8
    for s, ph in (("l", phase), ("r", phase + np.pi)):
        lift = np.maximum(0.0, np.sin(ph)) * env
        setattr(a, f"{s}_hip_flex", getattr(a, f"{s}_hip_flex") + 25 * _D * lift)
        setattr(a, f"{s}_knee", getattr(a, f"{s}_knee") + 45 * _D * lift)
        setattr(a, f"{s}_ankle", getattr(a, f"{s}_ankle") + 8 * _D * lift)
    a.l_sh_abd += 10 * _D * env
    a.r_sh_abd += 10 * _D * env
    a.spine_twist += 8 * _D * env
    start = np.asarray(stage.centre, float)
    return Motion(_place_feet(subject, a, start, stage.facing))


def _bend(u, kind):
    lift = 1.2 if kind == "reach" else 0.6   # carrying: arm up over the table / body up from the floor
    return _envelope(u, [(0.4, 0.0), (1.3, 1.0), (1.6, 1.0), (2.1, lift), (2.4, lift), (2.7, 1.0),
                         (2.9, 1.0), (3.7, 0.0)])


def _handle(subject, t, stage, rng, kind):
    """reach / pickup: bend to the surface, take the object, put it down elsewhere (4 s cycles)."""
    F = len(t)
    cyc = 4.0
    k = np.floor(t / cyc).astype(int)
    u = t - k * cyc

    def angles(depth, twist_grasp, twist_release, uu):
        a = _Angles(len(uu))
        _idle(a, t if len(uu) == F else uu, np.random.default_rng(int(rng.integers(1 << 30)) if len(uu) == F else 0))
        bend = _bend(uu, kind)
        tw = _envelope(uu, [(1.6, twist_grasp), (2.7, twist_release)])
        if kind == "reach":
            a.r_sh_flex += bend * depth
            a.r_elbow += bend * 15 * _D
            a.spine_flex += bend * 22 * _D
            a.r_sh_abd += bend * 5 * _D
            a.spine_twist += bend * tw
            a.neck_flex += bend * 15 * _D
        else:  # pickup: stoop-squat, both hands down
            alpha, beta, p = depth * 0.9, depth * 0.6, depth
            for s in ("l", "r"):
                setattr(a, f"{s}_hip_flex", getattr(a, f"{s}_hip_flex") + bend * (p + alpha))
                setattr(a, f"{s}_knee", getattr(a, f"{s}_knee") + bend * (alpha + beta))
                setattr(a, f"{s}_ankle", getattr(a, f"{s}_ankle") + bend * beta)
            a.pitch += bend * p
            a.spine_flex += bend * 0.5 * depth
            a.r_sh_flex += bend * (50 * _D)
            a.l_sh_flex += bend * (35 * _D)
            a.r_elbow += bend * 10 * _D
            a.spine_twist += bend * tw
            a.neck_flex += bend * 10 * _D
        return a

    start = np.asarray(stage.centre, float)
    # depth that brings the hand to the object top at the grasp time (bisection on one pose)
    obj_h = 0.14
    target = stage.surface_z + obj_h * 0.6

    def hand_z(depth):
        a = angles(depth, 0.0, 0.0, np.array([0.0, 1.5]))
        X = _place_feet(subject, a, start, stage.facing)
        return _hand_point(X)[1, 2]

    lo, hi = 0.0, (100 if kind == "reach" else 75) * _D
    rising = hand_z(hi) > hand_z(lo)
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if (hand_z(mid) < target) == rising else (lo, mid)
    depth = 0.5 * (lo + hi)
    twist = 25 * _D
    tg = np.where(k % 2 == 0, 0.0, twist)
    tr = np.where(k % 2 == 0, twist, 0.0)
    a = angles(depth, 0.0, 0.0, u)
    bend = _bend(u, kind)
    a.spine_twist += bend * (tg + (tr - tg) * smoothstep((u - 1.6) / 1.1))
    X = _place_feet(subject, a, start, stage.facing)
    hand = _hand_point(X)
    fore = X[:, JI["r_hand"], :2] - X[:, JI["r_elbow"], :2]
    hand_yaw = np.unwrap(np.arctan2(fore[:, 1], fore[:, 0]))
    # object: on the surface at the hand's grasp spot, carried from 1.5 s to 2.8 s of each cycle,
    # rigidly in the hand (its offset and heading turn with the forearm's heading), never below
    # the surface it stands on; put down where the hand leaves it
    obj = np.zeros((F, 3))
    yaw = np.zeros(F)
    fr = np.arange(F)
    rest = None
    rest_yaw = 0.0
    for f in fr:
        carried = 1.5 <= u[f] < 2.8
        if carried:
            if rest is None or (f > 0 and not (1.5 <= u[f - 1] < 2.8)):
                grab = hand[f] - (rest if rest is not None else np.r_[hand[f, :2], stage.surface_z])
                grab_yaw = hand_yaw[f]
                obj_yaw0 = rest_yaw
            turn_by = hand_yaw[f] - grab_yaw
            c, s_ = np.cos(turn_by), np.sin(turn_by)
            off = np.array([c * grab[0] - s_ * grab[1], s_ * grab[0] + c * grab[1], grab[2]])
            obj[f] = hand[f] - off
            obj[f, 2] = max(obj[f, 2], stage.surface_z)
            yaw[f] = obj_yaw0 + turn_by
        else:
            if rest is None:
                # the first grasp of the sequence decides where the object starts
                g = np.nonzero((u >= 1.5) & (u < 2.8))[0]
                if len(g):
                    rest = np.r_[hand[g[0], :2], stage.surface_z]
                else:
                    rest = np.r_[_grasp_spot(subject, angles, depth, start, stage), stage.surface_z]
            elif f > 0 and 1.5 <= u[f - 1] < 2.8:
                rest = np.r_[obj[f - 1, :2], stage.surface_z]
                rest_yaw = yaw[f - 1]
            obj[f] = rest
            yaw[f] = rest_yaw
    return Motion(X, obj, (0.09, 0.09, obj_h), yaw)


def _grasp_spot(subject, angles, depth, start, stage):
    a = angles(depth, 0.0, 0.0, np.array([0.0, 1.5]))
    return _hand_point(_place_feet(subject, a, start, stage.facing))[1, :2]


def reach(subject, t, stage, rng) -> Motion:
    """Reach to the table, take the object, put it down 25 deg further round, return."""
    return _handle(subject, t, stage, rng, "reach")


def pickup(subject, t, stage, rng) -> Motion:
    """Bend down, pick an object from the floor, stand, put it back down elsewhere."""
    return _handle(subject, t, stage, rng, "pickup")


def make_motion(name: str, subject: Subject, fps: float, frames: int, stage: Stage,
                rng: np.random.Generator) -> Motion:
    """The built-in motion ``name`` at ``fps`` for ``frames`` frames on ``stage``."""
    fn = {"walk": walk, "reach": reach, "pickup": pickup, "turn": turn}.get(name)
    if fn is None:
        raise ConfigError(f"synth: unknown motion {name!r}; known: {list(MOTIONS)}")
    t = np.arange(frames) / float(fps)
    return fn(subject, t, stage, rng)
