"""TEMPORARY minimal BVH reader, used only while ``pfmocap.body.bvh`` has not landed (delete then)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pfmocap.errors import SessionError


@dataclass(frozen=True)
class BvhMotion:
    joint_names: tuple
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple
    motion: np.ndarray
    frame_time: float

    def global_positions(self) -> np.ndarray:
        F, J = len(self.motion), len(self.joint_names)
        G = np.zeros((F, J, 3, 3))
        X = np.zeros((F, J, 3))
        col = 0
        for j in range(J):
            R = np.broadcast_to(np.eye(3), (F, 3, 3)).copy()
            T = np.broadcast_to(self.offsets[j], (F, 3)).copy()
            for ch in self.channels[j]:
                v = self.motion[:, col]
                col += 1
                ax = "xyz".index(ch[0].lower())
                if ch.endswith("position"):
                    T[:, ax] = v
                else:
                    a = np.deg2rad(v)
                    c, s = np.cos(a), np.sin(a)
                    M = np.zeros((F, 3, 3))
                    i, k = [(1, 2), (2, 0), (0, 1)][ax]
                    M[:, ax, ax] = 1
                    M[:, i, i] = c
                    M[:, k, k] = c
                    M[:, i, k] = -s
                    M[:, k, i] = s
                    R = R @ M
            p = self.parents[j]
            if p < 0:
                G[:, j], X[:, j] = R, T
            else:
                G[:, j] = G[:, p] @ R
                X[:, j] = X[:, p] + np.einsum("fab,fb->fa", G[:, p], T)
        return X


def read_bvh(path) -> BvhMotion:
    try:
        tokens = Path(path).read_text().split()
    except OSError as exc:
        raise SessionError(f"cannot read BVH: {exc}", path) from exc
    names, parents, offsets, channels, stack = [], [], [], [], []
    i = 0
    try:
        while tokens[i] != "MOTION":
            t = tokens[i]
            if t in ("ROOT", "JOINT"):
                names.append(tokens[i + 1])
                parents.append(stack[-1] if stack else -1)
                i += 2
            elif t == "End":
                names.append(None)
                parents.append(stack[-1])
                i += 2
            elif t == "{":
                stack.append(len(names) - 1)
                i += 1
            elif t == "}":
                stack.pop()
                i += 1
            elif t == "OFFSET":
                offsets.append([float(x) for x in tokens[i + 1:i + 4]])
                if names[-1] is None:
                    channels.append(())
                i += 4
            elif t == "CHANNELS":
                n = int(tokens[i + 1])
                channels.append(tuple(tokens[i + 2:i + 2 + n]))
                i += 2 + n
            else:
                i += 1
        F = int(tokens[i + 2])
        dt = float(tokens[i + 5])
        data = np.array(tokens[i + 6:], float).reshape(F, -1)
    except (IndexError, ValueError) as exc:
        raise SessionError(f"malformed BVH: {exc}", path) from exc
    keep = [k for k, n in enumerate(names) if n is not None]
    remap = {k: n for n, k in enumerate(keep)}
    par = np.array([remap.get(parents[k], -1) if parents[k] >= 0 else -1 for k in keep])
    return BvhMotion(tuple(names[k] for k in keep), par, np.array([offsets[k] for k in keep]),
                     tuple(channels[k] for k in keep), data, dt)
