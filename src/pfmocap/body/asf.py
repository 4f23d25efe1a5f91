"""Acclaim ASF (skeleton) + AMC (motion) files, read into a :class:`~pfmocap.body.bvh.BvhMotion`.

ASF semantics (CMU / Acclaim): each bone has a rest ``direction`` and ``length`` in world
axes and a local frame ``C`` given by ``axis a b c ORDER`` (Euler angles, the first letter
applied first). An AMC frame gives the bone's DOF angles ``M`` (applied in the listed DOF
order). The bone's world rotation is ``R = R_parent C M C^-1`` and its tip is
``start + R (direction * length)``; its start is the parent's tip. The result is a BVH-like
motion: one joint per bone at the bone's START (plus ``<bone>_end`` end sites at the tips of
leaves), all rest frames world aligned, ``Zrotation Yrotation Xrotation`` channels (degrees)
decomposed from ``C M C^-1``. Lengths stay in ASF units (CMU: metres = value * 0.0254 / 0.45).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pfmocap.body.bvh import BvhMotion
from pfmocap.errors import SessionError

__all__ = ["read_asf_amc"]


def _rot(axis: str, deg: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation about X/Y/Z by angles in degrees."""
    t = np.deg2rad(np.asarray(deg, float))
    c, s = np.cos(t), np.sin(t)
    R = np.zeros(t.shape + (3, 3))
    a = "XYZ".index(axis.upper())
    i, j = (a + 1) % 3, (a + 2) % 3
    R[..., a, a] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., j, i] = s
    R[..., i, j] = -s
    return R


def _euler(angles, order: str) -> np.ndarray:
    """Rotation applying ``order[0]`` first: R = R_order[-1] ... R_order[0]."""
    R = np.eye(3)
    for ax, ang in zip(order, angles):
        R = _rot(ax, ang) @ R
    return R


def _read_asf(path: Path):
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError as exc:
        raise SessionError(f"cannot read ASF file: {exc}", path) from None
    bones: dict[str, dict] = {}
    hierarchy: list[tuple[str, list[str]]] = []
    root = {"order": ["TX", "TY", "TZ", "RX", "RY", "RZ"], "axis": "XYZ", "position": np.zeros(3),
            "orientation": np.zeros(3)}
    section = None
    cur = None
    angle_deg = True
    for n, raw in enumerate(lines, 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        tok = line.split()
        try:
            if tok[0].startswith(":"):
                section = tok[0][1:].lower()
                continue
            if section == "units" and tok[0] == "angle":
                angle_deg = tok[1].lower().startswith("deg")
            elif section == "root":
                if tok[0] == "order":
                    root["order"] = [t.upper() for t in tok[1:]]
                elif tok[0] == "axis":
                    root["axis"] = tok[1].upper()
                elif tok[0] in ("position", "orientation"):
                    root[tok[0]] = np.array([float(v) for v in tok[1:4]])
            elif section == "bonedata":
                if tok[0] == "begin":
                    cur = {"dof": [], "axis": np.zeros(3), "order": "XYZ", "line": n}
                elif tok[0] == "end":
                    if cur is None or "name" not in cur or "direction" not in cur or "length" not in cur:
                        raise SessionError(f"line {n}: bone block without name/direction/length", path)
                    bones[cur["name"]] = cur
                    cur = None
                elif cur is not None:
                    if tok[0] == "name":
                        cur["name"] = tok[1]
                    elif tok[0] == "direction":
                        cur["direction"] = np.array([float(v) for v in tok[1:4]])
                    elif tok[0] == "length":
                        cur["length"] = float(tok[1])
                    elif tok[0] == "axis":
                        cur["axis"] = np.array([float(v) for v in tok[1:4]])
                        cur["order"] = tok[4].upper() if len(tok) > 4 else "XYZ"
                    elif tok[0] == "dof":
                        cur["dof"] = [t.lower() for t in tok[1:]]
            elif section == "hierarchy":
                if tok[0] in ("begin", "end"):
                    continue
                hierarchy.append((tok[0], tok[1:]))
        except (ValueError, IndexError):
            raise SessionError(f"line {n}: cannot parse {line[:60]!r}", path) from None
    if not angle_deg:
        raise SessionError("ASF angles in radians are not supported (':units angle rad')", path)
    if not hierarchy:
        raise SessionError("no :hierarchy section", path)
    return root, bones, hierarchy


def _read_amc(path: Path, names: set[str]) -> list[dict[str, np.ndarray]]:
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError as exc:
        raise SessionError(f"cannot read AMC file: {exc}", path) from None
    frames: list[dict[str, np.ndarray]] = []
    for n, raw in enumerate(lines, 1):
        line = raw.strip()
        if not line or line.startswith(("#", ":")):
            if line.lower().startswith(":radians"):
                raise SessionError(f"line {n}: AMC angles in radians are not supported", path)
            continue
        tok = line.split()
        if len(tok) == 1 and tok[0].isdigit():
            frames.append({})
            continue
        if not frames:
            raise SessionError(f"line {n}: bone values before the first frame number", path)
        if tok[0] not in names:
            raise SessionError(f"line {n}: unknown bone {tok[0]!r}", path)
        try:
            frames[-1][tok[0]] = np.array([float(v) for v in tok[1:]])
        except ValueError:
            raise SessionError(f"line {n}: non-numeric value for bone {tok[0]!r}", path) from None
    if not frames:
        raise SessionError("no frames", path)
    return frames


def _zyx(R: np.ndarray) -> np.ndarray:
    """(F, 3) degrees (z, y, x) with R = Rz Ry Rx, for R (F, 3, 3)."""
    y = np.arcsin(np.clip(-R[:, 2, 0], -1.0, 1.0))
    z = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    x = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    return np.rad2deg(np.stack([z, y, x], axis=1))


def read_asf_amc(asf_path, amc_path, fps: float = 120.0) -> BvhMotion:
    """Read an ASF skeleton and an AMC motion as a BVH-like :class:`BvhMotion` (ASF units).

    Parameters
    ----------
    asf_path, amc_path : path
    fps : float
        Frame rate (AMC files do not store it; CMU: 120).
    """
    asf_path, amc_path = Path(asf_path), Path(amc_path)
    root, bones, hierarchy = _read_asf(asf_path)
    children: dict[str, list[str]] = {}
    for parent, kids in hierarchy:
        children.setdefault(parent, []).extend(kids)
    for p, kids in children.items():
        for k in [p, *kids]:
            if k != "root" and k not in bones:
                raise SessionError(f"hierarchy names unknown bone {k!r}", asf_path)
    frames = _read_amc(amc_path, set(bones) | {"root"})
    F = len(frames)

    def values(name: str, count: int) -> np.ndarray:
        out = np.zeros((F, count))
        for f, fr in enumerate(frames):
            v = fr.get(name)
            if v is None:
                continue
            if v.size != count:
                raise SessionError(f"frame {f + 1}: bone {name!r} has {v.size} values, expected {count}", amc_path)
            out[f] = v
        return out

    names, parents, offsets, channels, cols, end = [], [], [], [], [], []
    # root
    rv = values("root", len(root["order"]))
    Cr = _euler(root["orientation"], root["axis"])
    Mr = np.broadcast_to(np.eye(3), (F, 3, 3)).copy()
    pos = np.broadcast_to(root["position"], (F, 3)).copy()
    for k, o in enumerate(root["order"]):
        if o.startswith("T"):
            pos[:, "XYZ".index(o[1])] = rv[:, k]
        else:
            Mr = _rot(o[1], rv[:, k]) @ Mr
    names.append("root")
    parents.append(-1)
    offsets.append(np.zeros(3))
    end.append(False)
    channels.append(("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"))
    cols.append(np.concatenate([pos, _zyx(Cr @ Mr @ Cr.T)], axis=1))

    def add(bone: str, parent_index: int, offset: np.ndarray):
        b = bones[bone]
        C = _euler(b["axis"], b["order"])
        v = values(bone, len(b["dof"]))
        M = np.broadcast_to(np.eye(3), (F, 3, 3)).copy()
        for k, d in enumerate(b["dof"]):
            if not d.startswith("r"):
                raise SessionError(f"bone {bone!r}: translation / length DOF {d!r} is not supported", asf_path)
            M = _rot(d[1], v[:, k]) @ M
        me = len(names)
        names.append(bone)
        parents.append(parent_index)
        offsets.append(offset)
        end.append(False)
        channels.append(("Zrotation", "Yrotation", "Xrotation"))
        cols.append(_zyx(C @ M @ C.T))
        tip = b["direction"] * b["length"]
        kids = children.get(bone, [])
        for c in kids:
            add(c, me, tip)
        if not kids:
            names.append(f"{bone}_end")
            parents.append(me)
            offsets.append(tip)
            end.append(True)
            channels.append(())

    for c in children.get("root", []):
        add(c, 0, np.zeros(3))
    return BvhMotion(
        joint_names=tuple(names),
        parents=np.array(parents, dtype=np.int64),
        offsets=np.array(offsets, dtype=np.float64),
        channels=tuple(channels),
        motion=np.concatenate(cols, axis=1),
        frame_time=1.0 / float(fps),
        is_end_site=np.array(end, dtype=bool),
    )
