"""BVH motion files: read any rig (CMU, iClone, ...), write, and export the model's motion.

Conventions (those of the common readers, e.g. Blender's): a joint's local transform is
``T(offset + position channels) @ R_c1 @ R_c2 @ R_c3`` with the rotation channels in the
order listed (intrinsic), angles in degrees; ``End Site`` blocks become channel-less joints
named ``<parent>_end`` (flag ``is_end_site``). Lengths stay in the file's units; use
:meth:`BvhMotion.scaled` (CMU BVH: ``0.0254 / 0.45`` m per unit; iClone: 0.01).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from pfmocap.body.shape import BodySize
from pfmocap.body.skeleton import N_FULL_DOF, Skeleton
from pfmocap.errors import ConfigError, SessionError, check_array

__all__ = ["CHANNEL_NAMES", "BvhMotion", "motion_to_bvh", "read_bvh", "write_bvh"]

CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
_CANON = {c.lower(): c for c in CHANNEL_NAMES}


@dataclasses.dataclass(frozen=True, eq=False)
class BvhMotion:
    """A BVH skeleton and its motion.

    Attributes
    ----------
    joint_names : tuple of J str
        Joints in file order (parents first); end sites included as ``<parent>_end``.
    parents : (J,) int
        Parent index, -1 for the root.
    offsets : (J, 3) float
        Rest offset of each joint in its parent's frame (file units).
    channels : tuple of J tuples of str
        Channel names per joint (canonical capitalization; end sites have none).
    motion : (F, n_channels) float
        One row per frame, channels in joint order.
    frame_time : float
        Seconds per frame.
    is_end_site : (J,) bool
    """

    joint_names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    motion: np.ndarray
    frame_time: float
    is_end_site: np.ndarray

    @property
    def n_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    def channel_offsets(self) -> np.ndarray:
        """(J + 1,) start column of every joint's channels in ``motion``."""
        return np.concatenate([[0], np.cumsum([len(c) for c in self.channels])]).astype(np.int64)

    def scaled(self, factor: float) -> BvhMotion:
        """The same motion with every length (offsets, position channels) times ``factor``."""
        m = self.motion.copy()
        start = self.channel_offsets()
        for jn, ch in enumerate(self.channels):
            for k, c in enumerate(ch):
                if c.endswith("position"):
                    m[:, start[jn] + k] *= factor
        return dataclasses.replace(self, offsets=self.offsets * factor, motion=m)

    def global_transforms(self) -> np.ndarray:
        """Joint-to-world transforms ``(F, J, 4, 4)`` of every frame (vectorized over frames)."""
        F, J = self.n_frames, len(self.joint_names)
        start = self.channel_offsets()
        out = np.zeros((F, J, 4, 4))
        out[..., 3, 3] = 1.0
        for j in range(J):
            R = np.broadcast_to(np.eye(3), (F, 3, 3)).copy()
            t = np.broadcast_to(self.offsets[j], (F, 3)).copy()
            for k, c in enumerate(self.channels[j]):
                v = self.motion[:, start[j] + k]
                a = "XYZ".index(c[0])
                if c.endswith("position"):
                    t[:, a] += v
                    continue
                th = np.deg2rad(v)
                cs, sn = np.cos(th)[:, None], np.sin(th)[:, None]
                i, jj = (a + 1) % 3, (a + 2) % 3
                ci = R[:, :, i].copy()
                R[:, :, i] = cs * ci + sn * R[:, :, jj]
                R[:, :, jj] = cs * R[:, :, jj] - sn * ci
            p = self.parents[j]
            if p < 0:
                out[:, j, :3, :3] = R
                out[:, j, :3, 3] = t
            else:
                Rp = out[:, p, :3, :3]
                out[:, j, :3, :3] = Rp @ R
                out[:, j, :3, 3] = np.einsum("fij,fj->fi", Rp, t) + out[:, p, :3, 3]
        return out

    def global_positions(self) -> np.ndarray:
        """Joint positions ``(F, J, 3)`` in the file's world frame and units."""
        return self.global_transforms()[..., :3, 3]


class _Tokens:
    def __init__(self, text: str, path):
        self.path = path
        self.items: list[tuple[str, int]] = []
        self.motion_line = None
        for n, line in enumerate(text.splitlines(), 1):
            if line.strip().upper().startswith("MOTION"):
                self.motion_line = n
                break
            self.items.extend((tok, n) for tok in line.split())
        self.i = 0

    def error(self, msg, line=None):
        if line is None:
            line = self.items[min(self.i, len(self.items) - 1)][1] if self.items else 1
        return SessionError(f"line {line}: {msg}", self.path)

    def next(self, what: str) -> tuple[str, int]:
        if self.i >= len(self.items):
            raise self.error(f"unexpected end of the hierarchy, expected {what}")
        tok = self.items[self.i]
        self.i += 1
        return tok

    def expect(self, word: str):
        tok, n = self.next(word)
        if tok.upper() != word.upper():
            raise self.error(f"expected {word!r}, got {tok!r}", n)

    def number(self) -> float:
        tok, n = self.next("a number")
        try:
            return float(tok)
        except ValueError:
            raise self.error(f"expected a number, got {tok!r}", n) from None


def read_bvh(path) -> BvhMotion:
    """Read a BVH file (any rotation order, position channels on any joint, end sites).

    Raises :class:`SessionError` naming the file and line on malformed input.
    """
    path = Path(path)
    try:
        text = path.read_text(errors="replace")
    except OSError as exc:
        raise SessionError(f"cannot read BVH file: {exc}", path) from None
    tk = _Tokens(text, path)
    tk.expect("HIERARCHY")
    names: list[str] = []
    parents: list[int] = []
    offsets: list[tuple[float, float, float]] = []
    channels: list[tuple[str, ...]] = []
    end: list[bool] = []

    def parse_joint(parent: int, end_site: bool, name: str):
        idx = len(names)
        names.append(name)
        parents.append(parent)
        end.append(end_site)
        offsets.append((0.0, 0.0, 0.0))
        channels.append(())
        tk.expect("{")
        while True:
            tok, n = tk.next("'}'")
            key = tok.upper()
            if key == "}":
                return
            if key == "OFFSET":
                offsets[idx] = (tk.number(), tk.number(), tk.number())
            elif key == "CHANNELS":
                if end_site:
                    raise tk.error("an End Site has no channels", n)
                cnt_tok, cn = tk.next("channel count")
                if not cnt_tok.isdigit():
                    raise tk.error(f"bad channel count {cnt_tok!r}", cn)
                ch = []
                for _ in range(int(cnt_tok)):
                    c, m = tk.next("a channel name")
                    if c.lower() not in _CANON:
                        raise tk.error(f"unknown channel {c!r}", m)
                    ch.append(_CANON[c.lower()])
                channels[idx] = tuple(ch)
            elif key == "JOINT":
                if end_site:
                    raise tk.error("an End Site has no children", n)
                child, _ = tk.next("a joint name")
                parse_joint(idx, False, child)
            elif key == "END":
                tk.expect("Site")
                parse_joint(idx, True, f"{name}_end")
            else:
                raise tk.error(f"unexpected {tok!r} in joint {name!r}", n)

    tok, n = tk.next("ROOT")
    if tok.upper() != "ROOT":
        raise tk.error(f"expected ROOT, got {tok!r}", n)
    root, _ = tk.next("the root name")
    parse_joint(-1, False, root)
    if tk.i < len(tk.items):
        tok, n = tk.items[tk.i]
        raise tk.error(f"unexpected {tok!r} after the hierarchy (a second ROOT is not supported)", n)
    if tk.motion_line is None:
        raise SessionError("no MOTION section", path)
    lines = text.splitlines()
    ln = tk.motion_line
    n_frames = frame_time = None
    body_start = None
    for k in range(ln, min(ln + 10, len(lines))):
        s = lines[k].strip()
        if not s:
            continue
        low = s.lower()
        try:
            if low.startswith("frames:"):
                n_frames = int(s.split(":", 1)[1])
            elif low.startswith("frame time:"):
                frame_time = float(s.split(":", 1)[1])
                body_start = k + 1
                break
            else:
                raise ValueError
        except ValueError:
            raise SessionError(f"line {k + 1}: expected 'Frames: n' / 'Frame Time: t', got {s[:40]!r}", path) from None
    if n_frames is None or frame_time is None or n_frames < 0 or not frame_time > 0:
        raise SessionError(f"line {ln}: MOTION needs 'Frames: n' and a positive 'Frame Time: t'", path)
    n_ch = sum(len(c) for c in channels)
    rows = [(k + 1, lines[k]) for k in range(body_start, len(lines)) if lines[k].strip()]
    if len(rows) < n_frames:
        raise SessionError(f"line {len(lines)}: {len(rows)} frames of motion, the header says {n_frames}", path)
    motion = np.empty((n_frames, n_ch))
    for f, (k, line) in enumerate(rows[:n_frames]):
        vals = line.split()
        if len(vals) != n_ch:
            raise SessionError(f"line {k}: frame {f} has {len(vals)} values, expected {n_ch}", path)
        try:
            motion[f] = [float(v) for v in vals]
        except ValueError:
            raise SessionError(f"line {k}: frame {f} has a non-numeric value", path) from None
    return BvhMotion(
        joint_names=tuple(names),
        parents=np.array(parents, dtype=np.int64),
        offsets=np.array(offsets, dtype=np.float64).reshape(-1, 3),
        channels=tuple(channels),
        motion=motion,
        frame_time=float(frame_time),
        is_end_site=np.array(end, dtype=bool),
    )


def write_bvh(path, motion: BvhMotion) -> None:
    """Write ``motion`` as a BVH file (floats written exactly: read back gives the same numbers)."""
    m = motion
    J = len(m.joint_names)
    check_array("motion.offsets", m.offsets, (J, 3), "f")
    check_array("motion.motion", m.motion, (None, sum(len(c) for c in m.channels)), "f")
    children: list[list[int]] = [[] for _ in range(J)]
    for j, p in enumerate(m.parents):
        if p >= 0:
            children[p].append(j)
    out = ["HIERARCHY"]
    order: list[int] = []

    def emit(j: int, depth: int):
        order.append(j)
        ind = "\t" * depth
        if m.is_end_site[j]:
            out.append(f"{ind}End Site")
        else:
            out.append(f"{ind}{'ROOT' if m.parents[j] < 0 else 'JOINT'} {m.joint_names[j]}")
        out.append(f"{ind}{{")
        out.append(f"{ind}\tOFFSET " + " ".join(repr(float(v)) for v in m.offsets[j]))
        if not m.is_end_site[j]:
            out.append(f"{ind}\tCHANNELS {len(m.channels[j])} " + " ".join(m.channels[j]))
        for c in children[j]:
            emit(c, depth + 1)
        out.append(f"{ind}}}")

    roots = [j for j in range(J) if m.parents[j] < 0]
    if len(roots) != 1:
        raise ConfigError(f"a BVH motion needs exactly one root joint, got {len(roots)}")
    emit(roots[0], 0)
    if order != list(range(J)):
        raise ConfigError("BVH joints must be listed depth-first (parents before children, as in the file)")
    out.append("MOTION")
    out.append(f"Frames: {m.n_frames}")
    out.append(f"Frame Time: {float(m.frame_time)!r}")
    for row in m.motion.tolist():
        out.append(" ".join(map(repr, row)))
    Path(path).write_text("\n".join(out) + "\n")


# model (x forward, y left, z up) -> BVH Y-up (X left, Y up, Z forward): a cyclic permutation
_TO_Y_UP = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


def motion_to_bvh(
    skeleton: Skeleton, size: BodySize, poses: np.ndarray, fps: float, up: str = "z", scale: float = 1.0
) -> BvhMotion:
    """The model's motion as BVH: one joint per bone (+ end sites), exact to rounding.

    Every bone gets three rotation channels: its DOF rotations in DOF order (each DOF's signed
    axis written as a positive channel with the angle negated where needed), padded with zero
    channels of the missing axes; the root also gets its three position channels.

    Parameters
    ----------
    poses : (F, D) float
        Active-DOF poses of ``skeleton``, one per frame.
    fps : float
    up : {"z", "y"}
        ``"z"``: the model frame (x forward, y left, z up). ``"y"``: the usual BVH frame
        (X left, Y up, Z forward), an exact relabelling of the axes.
    scale : float
        Length unit factor (100 writes centimetres).
    """
    q = check_array("poses", poses, (None, skeleton.n_dofs), "fiu")
    if not fps > 0:
        raise ConfigError(f"fps must be > 0, got {fps!r}")
    if up not in ("z", "y"):
        raise ConfigError(f"up must be 'z' or 'y', got {up!r}")
    C = np.eye(3) if up == "z" else _TO_Y_UP
    full = skeleton.expand(q.astype(np.float64))  # (F, 51)
    F = full.shape[0]
    B = skeleton.n_bones
    names, parents, offsets, channels, cols, end = [], [], [], [], [], []
    children = [[c for c in range(B) if skeleton.parents[c] == b] for b in range(B)]
    ends = {"head": (size.head_front, 0.0, size.head_top), "l_hand": (0.0, 0.0, -size.hand_length),
            "r_hand": (0.0, 0.0, -size.hand_length),
            "l_toes": (size.foot_length - size.heel_length - size.offsets[skeleton.bone_index("l_toes")][0], 0, 0),
            "r_toes": (size.foot_length - size.heel_length - size.offsets[skeleton.bone_index("r_toes")][0], 0, 0)}
    index_of = {}

    def add(b: int, parent: int):
        index_of[b] = len(names)
        names.append(skeleton.bone_names[b])
        parents.append(parent)
        offsets.append(C @ size.offsets[b] * scale)
        end.append(False)
        ch, col = [], []
        dofs = [k for k in range(N_FULL_DOF) if skeleton.full_dof_bone[k] == b]
        for k in dofs:
            if not skeleton.dof_is_rot[k]:
                ax = C @ skeleton.dof_axis[k]
                a = int(np.argmax(np.abs(ax)))
                ch.append("XYZ"[a] + "position")
                col.append(scale * ax[a] * full[:, k])
        used = set()
        for k in dofs:
            if skeleton.dof_is_rot[k]:
                ax = C @ skeleton.dof_axis[k]
                a = int(np.argmax(np.abs(ax)))
                ch.append("XYZ"[a] + "rotation")
                col.append(np.rad2deg(ax[a] * full[:, k]))
                used.add(a)
        for a in range(3):
            if a not in used:
                ch.append("XYZ"[a] + "rotation")
                col.append(np.zeros(F))
        channels.append(tuple(ch))
        cols.extend(col)
        me = len(names) - 1
        for c in children[b]:
            add(c, me)
        if not children[b]:
            names.append(f"{skeleton.bone_names[b]}_end")
            parents.append(me)
            offsets.append(C @ np.asarray(ends.get(skeleton.bone_names[b], (0.0, 0.0, 0.0)), float) * scale)
            end.append(True)
            channels.append(())

    add(0, -1)
    return BvhMotion(
        joint_names=tuple(names),
        parents=np.array(parents, dtype=np.int64),
        offsets=np.array(offsets, dtype=np.float64),
        channels=tuple(channels),
        motion=np.stack(cols, axis=1) if cols else np.zeros((F, 0)),
        frame_time=1.0 / float(fps),
        is_end_site=np.array(end, dtype=bool),
    )


def bvh_bone_index(motion: BvhMotion, skeleton: Skeleton) -> np.ndarray:
    """(B,) row of each model bone in a :func:`motion_to_bvh` motion's joints."""
    return np.array([motion.joint_names.index(b) for b in skeleton.bone_names], dtype=np.int64)

