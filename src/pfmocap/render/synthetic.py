"""Small synthetic fixtures for tests and benchmarks: convex solids and a ring of cameras.

Body-agnostic stand-ins so the engine can be built and checked without ``pfmocap.body``.
"""

from __future__ import annotations

import numpy as np

from pfmocap.cameras import CameraArrays, look_at


def ring_rig(n_cameras: int = 4, radius: float = 3.5, height: float = 1.5, size=(656, 490),
             focal: float = 760.0, dist=(-0.25, 0.1, 0.001, -0.001, 0.0), target=(0.0, 0.0, 0.9),
             rng: np.random.Generator | None = None) -> CameraArrays:
    """A HumanEva-like rig: cameras on a circle around the origin, looking at ``target``."""
    Ks, Rs, ts, ds = [], [], [], []
    W, H = size
    for i in range(n_cameras):
        a = 2 * np.pi * i / n_cameras + 0.3
        jitter = rng.normal(0, 0.05, 3) if rng is not None else np.zeros(3)
        R, t = look_at((radius * np.cos(a), radius * np.sin(a), height), np.asarray(target) + jitter)
        K = np.array([[focal, 0, (W - 1) / 2 + 3.1 * i], [0, focal * 1.001, (H - 1) / 2 - 2.3 * i], [0, 0, 1]])
        Ks.append(K)
        Rs.append(R)
        ts.append(t)
        ds.append(dist)
    return CameraArrays(np.array(Ks), np.array(ds, float), np.array(Rs), np.array(ts),
                        np.tile(np.array(size, np.int64), (n_cameras, 1)),
                        tuple(f"C{i + 1}" for i in range(n_cameras)))


def convex_solid(points) -> tuple[np.ndarray, np.ndarray]:
    """Convex hull of 3D points: (vertices (V, 3) on the hull, outward triangles (T, 3))."""
    from scipy.spatial import ConvexHull

    pts = np.asarray(points, float)
    hull = ConvexHull(pts)
    keep = np.unique(hull.simplices)
    remap = -np.ones(len(pts), np.int64)
    remap[keep] = np.arange(len(keep))
    tri = remap[hull.simplices]
    verts = pts[keep]
    # outward winding: normal points away from the centroid
    cen = verts.mean(axis=0)
    a, b, c = verts[tri[:, 0]], verts[tri[:, 1]], verts[tri[:, 2]]
    flip = np.einsum("ij,ij->i", np.cross(b - a, c - a), a - cen) < 0
    tri[flip] = tri[flip][:, [0, 2, 1]]
    return verts, tri


def capsule_points(p0, p1, r0: float, r1: float, n_ring: int = 12, n_rings: int = 3) -> np.ndarray:
    """Points of a tapered cylinder from p0 to p1 (radii r0, r1) with rounded-ish ends."""
    p0 = np.asarray(p0, float)
    p1 = np.asarray(p1, float)
    ax = p1 - p0
    L = np.linalg.norm(ax)
    ax /= L
    tmp = np.array([1.0, 0, 0]) if abs(ax[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(ax, tmp)
    u /= np.linalg.norm(u)
    v = np.cross(ax, u)
    ang = np.linspace(0, 2 * np.pi, n_ring, endpoint=False)
    pts = []
    for k in range(n_rings):
        s = k / (n_rings - 1)
        r = (1 - s) * r0 + s * r1
        c = p0 + s * L * ax
        pts.append(c + r * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v))
    pts.append((p0 - 0.5 * r0 * ax)[None])
    pts.append((p1 + 0.5 * r1 * ax)[None])
    return np.concatenate(pts)


def assemble(solids) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Concatenate convex solids -> (vertices (V, 3), part_ranges (Q, 2), triangles (T, 3))."""
    verts, ranges, tris = [], [], []
    n = 0
    for v, t in solids:
        verts.append(v)
        tris.append(t + n)
        ranges.append((n, n + len(v)))
        n += len(v)
    return np.concatenate(verts), np.array(ranges, np.int64), np.concatenate(tris)


def standin_body(n_ring: int = 12) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A ~1.75 m person of 14 convex parts (standing, z up), about 600 vertices."""
    segs = [  # (p0, p1, r0, r1)
        ((0, 0, 0.90), (0, 0, 1.15), 0.15, 0.14),   # pelvis / lower torso
        ((0, 0, 1.15), (0, 0, 1.45), 0.15, 0.17),   # upper torso
        ((0, 0, 1.50), (0, 0, 1.72), 0.09, 0.08),   # head
        ((0.1, 0, 0.90), (0.1, 0, 0.48), 0.08, 0.06), ((-0.1, 0, 0.90), (-0.1, 0, 0.48), 0.08, 0.06),
        ((0.1, 0, 0.48), (0.1, 0, 0.08), 0.055, 0.04), ((-0.1, 0, 0.48), (-0.1, 0, 0.08), 0.055, 0.04),
        ((0.1, 0, 0.08), (0.1, 0.2, 0.03), 0.04, 0.035), ((-0.1, 0, 0.08), (-0.1, 0.2, 0.03), 0.04, 0.035),
        ((0.2, 0, 1.42), (0.25, 0, 1.13), 0.05, 0.04), ((-0.2, 0, 1.42), (-0.25, 0, 1.13), 0.05, 0.04),
        ((0.25, 0, 1.13), (0.28, 0.05, 0.87), 0.04, 0.03), ((-0.25, 0, 1.13), (-0.28, 0.05, 0.87), 0.04, 0.03),
        ((0, 0, 1.43), (0, 0, 1.52), 0.05, 0.05),    # neck
    ]
    solids = [convex_solid(capsule_points(a, b, r0, r1, n_ring=n_ring, n_rings=3 + (i < 2)))
              for i, (a, b, r0, r1) in enumerate(segs)]
    return assemble(solids)


def random_poses(rng: np.random.Generator, vertices, part_ranges, n: int, sigma_rot: float = 0.15,
                 sigma_pos: float = 0.03, sigma_root: float = 0.1) -> np.ndarray:
    """(n, V, 3) rigidly perturbed copies: every part rotated about its centroid + shifted."""
    from scipy.spatial.transform import Rotation

    V = len(vertices)
    out = np.empty((n, V, 3))
    root = rng.normal(0, sigma_root, (n, 3)) * np.array([1, 1, 0.2])
    for q, (s, e) in enumerate(part_ranges):
        v = vertices[s:e]
        c = v.mean(axis=0)
        R = Rotation.from_rotvec(rng.normal(0, sigma_rot, (n, 3))).as_matrix()
        out[:, s:e] = np.einsum("nij,vj->nvi", R, v - c) + c + rng.normal(0, sigma_pos, (n, 1, 3)) + root[:, None]
    return out


def grouped_poses(rng: np.random.Generator, vertices, part_ranges, n_groups: int, per_group: int,
                  moving) -> tuple[np.ndarray, np.ndarray]:
    """Poses in groups, as a partitioned layer makes them: the parts not in ``moving`` are
    shared by the poses of a group (one random pose per group), the ``moving`` parts differ per
    pose.

    Returns
    -------
    wv : (n_groups * per_group, V, 3) float, shuffled; groups : (P,) int, each pose's group
    """
    base = random_poses(rng, vertices, part_ranges, n_groups, sigma_root=0.3)
    P = n_groups * per_group
    groups = np.repeat(np.arange(n_groups), per_group)
    rng.shuffle(groups)
    wv = base[groups].copy()
    own = random_poses(rng, vertices, part_ranges, P, sigma_root=0.3)
    for q in moving:
        s, e = part_ranges[q]
        wv[:, s:e] = own[:, s:e]
    return wv, groups


def standin_scene(size=(161, 121), seed: int = 8):
    """A small scene for the incremental-kernel tests: the stand-in body (8-vertex rings), a
    3-camera ring rig of ``size``, a foreground of one random pose plus a box in every camera,
    and the body's part topology.

    Returns
    -------
    (vertices (V, 3), part_ranges (Q, 2), triangles (T, 3), cams, fg (C, H, W) bool, PartTopology)
    """
    from pfmocap.render.reference import reference_masks
    from pfmocap.render.spans import PartTopology

    v, pr, tri = standin_body(n_ring=8)
    cams = ring_rig(3, size=size, focal=190.0, rng=np.random.default_rng(7))
    fg = reference_masks(random_poses(np.random.default_rng(seed), v, pr, 1)[:1], pr, tri, cams)[0]
    fg[:, 5:20, 5:30] = True
    return v, pr, tri, cams, fg, PartTopology.build(tri, pr)
