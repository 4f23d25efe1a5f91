"""Rooms, furniture and camera rigs of the synthetic sessions.

A :class:`Scene` is the static primitives (room, furniture, wall clutter), the dynamic
non-human objects (a cupboard door that swings open and closed, the handled object), their
materials, the light, the table boxes (for ``occluders.toml``) and the :class:`Stage` on which
the subject moves (placed so that the subject never intersects the furniture).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pfmocap.cameras import Camera, CameraRig, look_at
from pfmocap.errors import ConfigError
from pfmocap.synth import raycast as rc
from pfmocap.synth.motions import Stage, smoothstep
from pfmocap.synth.subject import N_SUBJECT_MATERIALS, rot

SCENES = ("lab", "kitchen")
RIGS = ("humaneva", "ring6")
ROOM = (3.6, 3.1, 2.9)  # half x, half y, height of the room (m)


@dataclass(frozen=True)
class Material:
    """Surface colour and texture.

    color : (3,) BGR in [0, 1]; texture : "plain", "tiles", "noise", "stripes", "wood", "fabric";
    scale : texture period (m); amp : texture contrast (0..1).
    """

    color: tuple
    texture: str = "plain"
    scale: float = 0.1
    amp: float = 0.0


@dataclass(frozen=True)
class Box:
    """An axis-aligned (about z rotated) box: centre (3,), half sizes (3,), yaw (rad)."""

    center: tuple
    half: tuple
    yaw: float = 0.0

    def corners(self) -> np.ndarray:
        """The 8 corners ``(8, 3)``."""
        s = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
        R = rot("z", self.yaw)[0]
        return np.asarray(self.center) + (s * np.asarray(self.half)) @ R.T

    def prim(self, material: int) -> np.ndarray:
        return rc.box(self.center, rot("z", self.yaw)[0], self.half, material)

    def distance(self, x) -> np.ndarray:
        """Distance of points ``x (N, 3)`` to the box (0 inside)."""
        R = rot("z", self.yaw)[0]
        loc = (np.asarray(x, float) - np.asarray(self.center)) @ R
        q = np.maximum(np.abs(loc) - np.asarray(self.half), 0.0)
        return np.linalg.norm(q, axis=-1)


@dataclass(frozen=True)
class Door:
    """A cupboard door hinged on a vertical axis at ``hinge (3,)`` (bottom of the hinge edge).

    Closed it spans ``width`` along ``closed_dir`` (rad, heading from the hinge); it opens by up to
    ``max_angle`` (rad, counter-clockwise) with period ``period`` seconds.
    """

    hinge: tuple
    width: float
    height: float
    closed_dir: float
    max_angle: float = 1.6
    period: float = 5.0
    thickness: float = 0.02

    def angle(self, t) -> np.ndarray:
        """Opening angle (rad) at times ``t (F,)``: closed, opens, stays, closes, stays."""
        u = np.mod(np.asarray(t, float), self.period) / self.period
        return self.max_angle * (smoothstep((u - 0.1) / 0.25) - smoothstep((u - 0.6) / 0.25))

    def box(self, angle: float) -> Box:
        d = self.closed_dir + angle
        c = np.asarray(self.hinge, float) + np.array([0.5 * self.width * np.cos(d), 0.5 * self.width * np.sin(d),
                                                      0.5 * self.height])
        return Box(tuple(c), (0.5 * self.width, 0.5 * self.thickness, 0.5 * self.height), d)


@dataclass(frozen=True)
class Scene:
    """Everything but the subject. Material ids 0..4 are the subject's (see ``subject``)."""

    name: str
    static: np.ndarray                   # (Ns, NCOL)
    materials: tuple                     # Material per id (subject slots first, filled later)
    light: np.ndarray                    # (3,) unit direction towards the light
    tables: tuple = ()                   # Box: occluders written to occluders.toml
    furniture: tuple = ()                # Box: everything the subject must not enter
    door: Door | None = None
    door_material: int = -1
    object_material: int = -1
    stage: Stage = field(default_factory=Stage)

    def door_prims(self, t) -> np.ndarray:
        """Door rows ``(F, 1, NCOL)`` at times ``t (F,)`` (``(F, 0, NCOL)`` without a door)."""
        t = np.atleast_1d(t)
        if self.door is None:
            return np.zeros((len(t), 0, rc.NCOL))
        return np.stack([[self.door.box(a).prim(self.door_material)] for a in self.door.angle(t)])


def _rand_color(rng, base, spread=0.08):
    return tuple(np.clip(np.asarray(base) + rng.uniform(-spread, spread, 3), 0, 1))


def _room(rng, mats: list, room=ROOM) -> list:
    X, Y, Z = room

    def m(mat):
        mats.append(mat)
        return len(mats) - 1

    floor = m(Material(_rand_color(rng, (0.55, 0.6, 0.62)), "tiles", 0.5, 0.25))
    wall = m(Material(_rand_color(rng, (0.72, 0.75, 0.74), 0.05), "noise", 0.05, 0.08))
    wall2 = m(Material(_rand_color(rng, (0.6, 0.68, 0.72), 0.05), "noise", 0.08, 0.06))
    ceil = m(Material((0.85, 0.85, 0.85), "noise", 0.2, 0.03))
    ex, ey, ez = np.eye(3)
    rows = [rc.plane((0, 0, 0), ez, ex, ey, floor), rc.plane((0, 0, Z), -ez, ex, ey, ceil),
            rc.plane((-X, 0, 0), ex, ey, ez, wall), rc.plane((X, 0, 0), -ex, ey, ez, wall),
            rc.plane((0, -Y, 0), ey, ex, ez, wall2), rc.plane((0, Y, 0), -ey, ex, ez, wall2)]
    # a skirting board along every wall
    skirt = m(Material((0.35, 0.33, 0.3), "plain"))
    for c, h in (((0, -Y + 0.01, 0.05), (X, 0.01, 0.05)), ((0, Y - 0.01, 0.05), (X, 0.01, 0.05)),
                 ((-X + 0.01, 0, 0.05), (0.01, Y, 0.05)), ((X - 0.01, 0, 0.05), (0.01, Y, 0.05))):
        rows.append(rc.box(c, np.eye(3), h, skirt))
    return rows


def _clutter(rng, mats: list, n: int, room=ROOM) -> list:
    """Pictures and shelves with boxes on the walls."""
    X, Y, _ = room
    rows = []
    for i in range(n):
        wall = i % 4
        along = rng.uniform(-0.75, 0.75) * (X if wall < 2 else Y)
        z = rng.uniform(1.1, 2.0)
        w, h = rng.uniform(0.3, 0.9), rng.uniform(0.25, 0.7)
        mats.append(Material(tuple(rng.uniform(0.1, 0.9, 3)), str(rng.choice(["noise", "stripes", "plain"])),
                             float(rng.uniform(0.03, 0.12)), float(rng.uniform(0.1, 0.4))))
        mid = len(mats) - 1
        shelf = rng.random() < 0.35
        depth = 0.12 if shelf else 0.012
        hh = 0.015 if shelf else 0.5 * h
        if wall == 0:
            c, half = (along, -Y + depth, z), (0.5 * w, depth, hh)
        elif wall == 1:
            c, half = (along, Y - depth, z), (0.5 * w, depth, hh)
        elif wall == 2:
            c, half = (-X + depth, along, z), (depth, 0.5 * w, hh)
        else:
            c, half = (X - depth, along, z), (depth, 0.5 * w, hh)
        rows.append(rc.box(c, np.eye(3), half, mid))
        if shelf:  # a few things on the shelf
            for _ in range(int(rng.integers(2, 5))):
                mats.append(Material(tuple(rng.uniform(0.1, 0.9, 3)), "plain"))
                s = rng.uniform(0.03, 0.08, 3)
                off = rng.uniform(-0.4, 0.4) * w
                cc = np.array(c, float) + (np.array([off, 0, 0]) if wall < 2 else np.array([0, off, 0]))
                cc[2] += hh + s[2]
                if wall < 2:
                    cc[1] = c[1]
                rows.append(rc.box(cc, np.eye(3), s, len(mats) - 1))
    return rows


def make_scene(name: str, rng: np.random.Generator, motion: str = "walk", camera_centers=None) -> Scene:
    """The scene ``name`` ("lab" or "kitchen") with its stage for ``motion``.

    ``camera_centers (C, 3)``: the room is made large enough to hold every camera.
    """
    if name not in SCENES:
        raise ConfigError(f"synth: unknown scene {name!r}; known: {list(SCENES)}")
    room = ROOM
    if camera_centers is not None:
        c = np.abs(np.asarray(camera_centers, float).reshape(-1, 3))
        room = (max(ROOM[0], float(c[:, 0].max()) + 0.4), max(ROOM[1], float(c[:, 1].max()) + 0.4),
                max(ROOM[2], float(c[:, 2].max()) + 0.4))
    mats: list = [Material((0, 0, 0))] * N_SUBJECT_MATERIALS
    static = _room(rng, mats, room)
    sun = np.array([0.45, 0.3, 0.84])
    light = sun / np.linalg.norm(sun)
    mats.append(Material((0.2, 0.25, 0.75), "noise", 0.02, 0.1))   # the handled object (a red box)
    obj_mat = len(mats) - 1
    if name == "lab":
        static += _clutter(rng, mats, 3, room)
        stage = {"walk": Stage((0.0, 0.0), 0.8, 0.0, 0.0),
                 "reach": Stage((0.0, 0.0), 0.8, float(rng.uniform(-np.pi, np.pi)), 0.0),
                 "pickup": Stage((0.0, 0.0), 0.8, float(rng.uniform(-np.pi, np.pi)), 0.0),
                 "turn": Stage((0.0, 0.0), 0.8, float(rng.uniform(-np.pi, np.pi)), 0.0)}.get(motion, Stage())
        return Scene("lab", np.array(static), tuple(mats), light, object_material=obj_mat, stage=stage)
    # kitchen: an island table between the subject and the two low cameras on the -y side,
    # a cupboard with a swinging door on the +x side, clutter on the walls
    static += _clutter(rng, mats, 8, room)
    mats.append(Material(_rand_color(rng, (0.62, 0.7, 0.78), 0.05), "wood", 0.06, 0.12))
    body_m = len(mats) - 1
    mats.append(Material(_rand_color(rng, (0.25, 0.35, 0.45), 0.05), "wood", 0.04, 0.15))
    top_m = len(mats) - 1
    island = Box((0.0, -1.0, 0.43), (0.9, 0.33, 0.43))
    top = Box((0.0, -1.0, 0.88), (0.95, 0.38, 0.025))
    static += [island.prim(body_m), top.prim(top_m)]
    cup = Box((1.72, 0.5, 0.5), (0.27, 0.3, 0.5))
    mats.append(Material(_rand_color(rng, (0.8, 0.8, 0.75), 0.05), "noise", 0.05, 0.05))
    cup_m = len(mats) - 1
    static.append(cup.prim(cup_m))
    door = Door(hinge=(1.44, 0.21, 0.02), width=0.58, height=0.96, closed_dir=np.pi / 2, max_angle=1.5,
                period=float(rng.uniform(4.5, 6.0)))
    mats.append(Material(_rand_color(rng, (0.3, 0.5, 0.35), 0.05), "wood", 0.05, 0.12))
    door_m = len(mats) - 1
    surface_z = top.center[2] + top.half[2]
    stage = {"walk": Stage((0.0, 0.45), 0.7, 0.0, 0.0),
             "reach": Stage((0.0, -0.2), 0.7, -np.pi / 2, surface_z),
             "pickup": Stage((-0.2, 0.1), 0.7, -np.pi / 2, 0.0),
             "turn": Stage((-0.2, -0.15), 0.7, -np.pi / 2, 0.0)}.get(motion, Stage())
    sweep = Box((door.hinge[0] - 0.3, door.hinge[1] + 0.3, 0.5), (0.3, 0.3, 0.5))
    return Scene("kitchen", np.array(static), tuple(mats), light, tables=(island, top),
                 furniture=(island, top, cup, sweep), door=door, door_material=door_m,
                 object_material=obj_mat, stage=stage)


# ------------------------------------------------------------------ camera rigs
def make_rig(name: str, rng: np.random.Generator) -> CameraRig:
    """Camera rig ``humaneva`` (4 colour cameras, 656x490, around a ~3x2 m area) or ``ring6``."""
    if name not in RIGS:
        raise ConfigError(f"synth: unknown rig {name!r}; known: {list(RIGS)} (or give a calibration file)")
    W, H = 656, 490
    if name == "humaneva":
        # two high cameras on the +y side, two lower ones behind the kitchen table (-y side)
        spots = [(2.75, 2.05, 2.35), (-2.8, 1.95, 2.1), (-1.45, -2.75, 1.55), (1.5, -2.7, 1.62)]
        f0, k1 = 560.0, -0.25
    else:
        spots = [(3.0 * np.cos(a), 2.7 * np.sin(a), 1.7 if i % 2 else 2.4)
                 for i, a in enumerate(np.deg2rad(np.arange(6) * 60.0 + 15.0))]
        f0, k1 = 540.0, -0.2
    cams = []
    for i, c in enumerate(spots):
        c = np.asarray(c) + rng.uniform(-0.05, 0.05, 3)
        target = np.array([0.0, 0.0, 0.95]) + rng.uniform(-0.1, 0.1, 3)
        R, t = look_at(c, target)
        f = f0 * rng.uniform(0.97, 1.03)
        K = np.array([[f, 0.0, (W - 1) / 2 + rng.uniform(-6, 6)], [0.0, f * rng.uniform(0.998, 1.002),
                      (H - 1) / 2 + rng.uniform(-6, 6)], [0.0, 0.0, 1.0]])
        dist = np.array([k1 * rng.uniform(0.85, 1.15), rng.uniform(0.05, 0.12), rng.uniform(-1e-3, 1e-3),
                         rng.uniform(-1e-3, 1e-3), 0.0])
        cams.append(Camera(f"C{i + 1}", (W, H), K, dist, R, t))
    return CameraRig(tuple(cams))
