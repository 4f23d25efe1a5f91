"""The body surface: one closed CONVEX polytope per body part, rigidly attached to a bone.

Limbs, neck, hands, feet and toes are tapered elliptical cylinders of three rings
(proximal / middle / distal, the middle one bulging so the profile is convex), closed by a
low dome vertex at each end; the pelvis, abdomen and chest use superellipse rings
(``|x/a|^3 + |y/b|^3 = 1``, boxier than an ellipse, still strictly convex); the head is an
ellipsoid. Each part's triangles are its convex hull (scipy ``ConvexHull``), wound outward,
so a part's image silhouette is the convex hull of its projected vertices (what the fast
likelihood engine relies on). Full model: 21 parts, V = 858 vertices, T ~ 1630 triangles.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial import ConvexHull

from pfmocap._arrays import readonly
from pfmocap.body.shape import BodySize
from pfmocap.body.skeleton import Skeleton
from pfmocap.errors import ConfigError, ShapeError, check_array

__all__ = ["BodyMesh", "build_mesh", "posed_vertices", "posed_vertices_numpy"]


@dataclasses.dataclass(frozen=True, eq=False)
class BodyMesh:
    """Convex-part body surface in bone-local coordinates.

    Attributes
    ----------
    vertices : (V, 3) float
        Vertex positions in their bone's local frame.
    vertex_bone : (V,) int
        Bone index of every vertex.
    part_ranges : (Q, 2) int
        ``[start, stop)`` rows of ``vertices`` of each convex part (parts are contiguous).
    part_bone : (Q,) int
        Bone of each part.
    part_names : tuple of Q str
    triangles : (T, 3) int
        Global vertex indices; every triangle lies inside one part, counter-clockwise seen
        from outside (outward normals).
    part_tri_ranges : (Q, 2) int
        ``[start, stop)`` rows of ``triangles`` of each part.
    """

    vertices: np.ndarray
    vertex_bone: np.ndarray
    part_ranges: np.ndarray
    part_bone: np.ndarray
    part_names: tuple[str, ...]
    triangles: np.ndarray
    part_tri_ranges: np.ndarray

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_parts(self) -> int:
        return len(self.part_names)


def _ring(a: float, b: float, n: int, expo: float) -> np.ndarray:
    """n points (n, 2) on the superellipse |u/a|^expo + |v/b|^expo = 1 (expo >= 2: convex)."""
    phi = (np.arange(n) + 0.5) * (2.0 * np.pi / n)
    c, s = np.cos(phi), np.sin(phi)
    e = 2.0 / expo
    return np.stack([a * np.sign(c) * np.abs(c) ** e, b * np.sign(s) * np.abs(s) ** e], axis=1)


def _tube(axis: str, stations, centres, radii, n: int, expo: float) -> np.ndarray:
    """Points of a capped 3-ring tube along ``axis`` ('x', '-y', 'z', ...).

    stations (3,) positions along the axis; centres (3, 2) ring centre offsets in the
    cross-section plane (the middle one is re-placed on the line between the end ones); radii (3, 2) semi-axes in that plane. The middle ring is pushed out
    to at least 3 % beyond the straight line between the end rings (convex profile).
    """
    st = np.asarray(stations, float)
    ce = np.asarray(centres, float)
    ra = np.asarray(radii, float).copy()
    w = (st[1] - st[0]) / (st[2] - st[0])
    lin = (1 - w) * ra[0] + w * ra[2]
    ra[1] = np.maximum(ra[1], 1.03 * lin)
    ce = ce.copy()
    ce[1] = (1 - w) * ce[0] + w * ce[2]  # straight centre line, so the bulge keeps every ring extreme
    sign = -1.0 if axis.startswith("-") else 1.0
    a = "xyz".index(axis[-1])
    u, v = [i for i in range(3) if i != a]
    pts = []
    for k in range(3):
        r = _ring(ra[k, 0], ra[k, 1], n, expo)
        p = np.zeros((n, 3))
        p[:, a] = sign * st[k]
        p[:, u] = ce[k, 0] + r[:, 0]
        p[:, v] = ce[k, 1] + r[:, 1]
        pts.append(p)
    for k, d in ((0, -1.0), (2, 1.0)):  # domes beyond the end rings
        p = np.zeros((1, 3))
        direction = d * np.sign(st[2] - st[0])
        p[0, a] = sign * (st[k] + direction * 0.3 * ra[k].min())
        p[0, u], p[0, v] = ce[k]
        pts.append(p)
    return np.concatenate(pts)


def _ellipsoid(centre, radii, n_lon: int = 12, n_lat: int = 5) -> np.ndarray:
    th = (np.arange(n_lat) + 1.0) * np.pi / (n_lat + 1)
    ph = np.arange(n_lon) * 2.0 * np.pi / n_lon
    T, Ph = np.meshgrid(th, ph, indexing="ij")
    pts = np.stack([np.sin(T) * np.cos(Ph), np.sin(T) * np.sin(Ph), np.cos(T)], -1).reshape(-1, 3)
    pts = np.concatenate([pts, [[0, 0, 1.0], [0, 0, -1.0]]])
    return np.asarray(centre) + pts * np.asarray(radii)


def _hull(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hull vertices (n, 3) and outward triangles (t, 3) indexing them."""
    h = ConvexHull(points)
    keep = np.sort(h.vertices)
    remap = -np.ones(len(points), dtype=np.int64)
    remap[keep] = np.arange(len(keep))
    verts = points[keep]
    tris = remap[h.simplices]
    # orient outward: qhull's facet normals (h.equations[:, :3]) point outwards
    v0, v1, v2 = verts[tris[:, 0]], verts[tris[:, 1]], verts[tris[:, 2]]
    nrm = np.cross(v1 - v0, v2 - v0)
    flip = np.einsum("ij,ij->i", nrm, h.equations[:, :3]) < 0
    tris[flip] = tris[flip][:, ::-1]
    return verts, tris


#: ring vertices of the ``low`` detail mesh for each full-detail ring count (and the head's
#: (longitudes, latitudes)); see :func:`build_mesh`
LOW_DETAIL = {16: 10, 12: 8, "head": (8, 4)}
DETAILS = ("full", "low")


def _ring_area(n: int, expo: float) -> float:
    """Area of the n-vertex polygon of :func:`_ring` on the unit superellipse (a = b = 1)."""
    r = _ring(1.0, 1.0, n, expo)
    x, y = r[:, 0], r[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def _detail_shapes(detail: str):
    """(tube, ellipsoid) builders of a mesh detail: ``full`` = :func:`_tube`, :func:`_ellipsoid`;
    ``low`` = ``LOW_DETAIL`` ring vertices, radii scaled to the full ring's cross-section area."""
    if detail == "full":
        return _tube, _ellipsoid

    def tube(axis, stations, centres, radii, n, expo):
        m = LOW_DETAIL[n]
        k = np.sqrt(_ring_area(n, expo) / _ring_area(m, expo))
        return _tube(axis, stations, centres, np.asarray(radii, float) * k, m, expo)

    def ellipsoid(centre, radii):
        lon, lat = LOW_DETAIL["head"]
        k = np.sqrt(_ring_area(12, 2.0) / _ring_area(lon, 2.0))
        return _ellipsoid(centre, np.asarray(radii, float) * k, lon, lat)

    return tube, ellipsoid


def _part_specs(skeleton: Skeleton, size: BodySize, detail: str = "full"):
    """(part name, bone name, points (n, 3) in the bone frame)."""
    tube, ellipsoid = _detail_shapes(detail)
    H = size.height
    off = {b: size.offsets[i] for i, b in enumerate(skeleton.bone_names)}
    rad = {b: size.radii[i] for i, b in enumerate(skeleton.bone_names)}
    z0 = np.zeros((3, 2))
    specs = []
    L = off["lower_spine"][2]
    specs.append(("pelvis", "pelvis", tube("z", [-0.05 * H, 0.01 * H, L], z0, rad["pelvis"], 16, 3.0)))
    L = off["upper_spine"][2]
    specs.append(("abdomen", "lower_spine", tube("z", [0.0, 0.5 * L, L], z0, rad["lower_spine"], 16, 3.0)))
    L = off["neck"][2]
    specs.append(("chest", "upper_spine", tube("z", [0.0, 0.55 * L, L + 0.01 * H], z0, rad["upper_spine"], 16, 3.0)))
    L = off["head"][2]
    specs.append(("neck", "neck", tube("z", [-0.01 * H, 0.5 * L, L + 0.01 * H], z0, rad["neck"], 12, 2.0)))
    hr = size.head_radii
    specs.append(("head", "head", ellipsoid([size.head_front, 0.0, size.head_top - hr[2]], hr)))
    for s in "lr":
        sg = 1.0 if s == "l" else -1.0
        sh = off[f"{s}_upper_arm"]  # shoulder joint in the clavicle frame
        ly = abs(sh[1])
        ce = np.array([[0.0, sh[2] * t] for t in (0.35, 0.7, 1.0)])  # (x, z) centres
        specs.append((f"{s}_shoulder", f"{s}_clavicle",
                      tube("y" if sg > 0 else "-y", [0.35 * ly, 0.7 * ly, ly + 0.01 * H], ce,
                            rad[f"{s}_clavicle"], 12, 2.0)))
        L = abs(off[f"{s}_forearm"][2])
        specs.append((f"{s}_upper_arm", f"{s}_upper_arm",
                      tube("-z", [-0.01 * H, 0.45 * L, L], z0, rad[f"{s}_upper_arm"], 12, 2.0)))
        L = abs(off[f"{s}_hand"][2])
        specs.append((f"{s}_forearm", f"{s}_forearm",
                      tube("-z", [0.0, 0.4 * L, L], z0, rad[f"{s}_forearm"], 12, 2.0)))
        L = size.hand_length
        specs.append((f"{s}_hand", f"{s}_hand", tube("-z", [0.0, 0.45 * L, L], z0, rad[f"{s}_hand"], 12, 2.0)))
    for s in "lr":
        L = abs(off[f"{s}_shank"][2])
        specs.append((f"{s}_thigh", f"{s}_thigh",
                      tube("-z", [-0.01 * H, 0.4 * L, L], z0, rad[f"{s}_thigh"], 12, 2.0)))
        L = abs(off[f"{s}_foot"][2])
        specs.append((f"{s}_shank", f"{s}_shank", tube("-z", [0.0, 0.4 * L, L], z0, rad[f"{s}_shank"], 12, 2.0)))
        mtp = off[f"{s}_toes"][0]
        r = rad[f"{s}_foot"]  # (z half-height, y half-width)
        ce = np.array([[0.0, -size.ankle_height + r[k, 0]] for k in range(3)])  # (y, z) centres
        rr = r[:, ::-1]  # (y, z) semi-axes
        specs.append((f"{s}_foot", f"{s}_foot",
                      tube("x", [-size.heel_length, 0.15 * size.foot_length, mtp], ce, rr, 12, 2.0)))
        tl = size.foot_length - size.heel_length - mtp
        r = rad[f"{s}_toes"]
        specs.append((f"{s}_toes", f"{s}_toes", tube("x", [0.0, 0.45 * tl, tl], z0, r[:, ::-1], 12, 2.0)))
    return specs


def build_mesh(skeleton: Skeleton, size: BodySize, detail: str = "full") -> BodyMesh:
    """Build the convex-part surface of a body of ``size`` (same mesh for every variant).

    ``detail="low"``: the same parts with fewer ring vertices (``LOW_DETAIL``: 16 -> 10,
    12 -> 8, the head 12 x 5 -> 8 x 4), the radii scaled so every ring keeps the full ring's
    cross-section area; about 2/3 of the triangles (an approximation for coarse search
    layers, ``[engine] torso_mesh``).
    """
    if detail not in DETAILS:
        raise ConfigError(f"build_mesh: detail must be one of {DETAILS}, got {detail!r}")
    verts, vbone, pr, pbone, names, tris, tr = [], [], [], [], [], [], []
    nv = nt = 0
    for name, bone, pts in _part_specs(skeleton, size, detail):
        v, t = _hull(pts)
        b = skeleton.bone_index(bone)
        verts.append(v)
        vbone.append(np.full(len(v), b, dtype=np.int64))
        tris.append(t + nv)
        pr.append((nv, nv + len(v)))
        tr.append((nt, nt + len(t)))
        pbone.append(b)
        names.append(name)
        nv += len(v)
        nt += len(t)
    return BodyMesh(
        vertices=readonly(np.concatenate(verts), np.float64),
        vertex_bone=readonly(np.concatenate(vbone), np.int64),
        part_ranges=readonly(pr, np.int64),
        part_bone=readonly(pbone, np.int64),
        part_names=tuple(names),
        triangles=readonly(np.concatenate(tris), np.int64),
        part_tri_ranges=readonly(tr, np.int64),
    )


def posed_vertices(mesh: BodyMesh, transforms: np.ndarray, rows=None, out: np.ndarray | None = None,
                   partial=None) -> np.ndarray:
    """World positions of every mesh vertex for a batch of bone transforms (numba, parallel over P).

    Parameters
    ----------
    mesh : BodyMesh
    transforms : (P, B, 4, 4) float
        Bone-to-world transforms from :func:`pfmocap.body.kinematics.forward_kinematics`.
    rows : (R,) int, optional
        Only these vertices (e.g. the moving parts' rows), in this order.
    out : (P, V or R, 3) float64 C-contiguous, optional
        Written in place and returned (a caller's reused buffer: no fresh pages per batch).
    partial : (full (P,) bool, parts (M,) int), optional
        Pose every vertex of the poses with ``full``, and of the others only the vertices of
        ``parts`` (their other rows of the result are NOT written: whatever ``out`` held, or
        uninitialized); the written rows equal the full posing bit for bit. For the incremental
        likelihood, which reads only the group representatives' static parts. Not with ``rows``.

    Returns
    -------
    (P, V, 3) float64, or (P, R, 3) with ``rows``
    """
    from pfmocap.body._kernels import posed_kernel, posed_kernel_serial, posed_partial_kernel

    T = _check_transforms(mesh, transforms)
    T = np.ascontiguousarray(T, dtype=np.float64)
    verts, bone = mesh.vertices, mesh.vertex_bone
    if rows is not None:
        r = check_array("rows", rows, (None,), "iu").astype(np.int64)
        if r.size and (r.min() < 0 or r.max() >= mesh.n_vertices):
            raise ShapeError(f"rows: vertex indices must lie in [0, {mesh.n_vertices})")
        verts, bone = verts[r], bone[r]
    shape = (T.shape[0], len(verts), 3)
    if out is None:
        out = np.empty(shape)
    elif out.shape != shape or out.dtype != np.float64 or not out.flags.c_contiguous:
        raise ShapeError(f"out: expected a C-contiguous float64 array of shape {shape}, got "
                         f"{out.dtype} {out.shape}")
    if partial is not None:
        if rows is not None:
            raise ShapeError("posed_vertices: partial= and rows= exclude each other")
        full = check_array("partial[0] (full)", partial[0], (T.shape[0],), "b")
        parts = np.asarray(partial[1])
        parts = check_array("partial[1] (parts)", parts if parts.size else parts.astype(np.int64), (None,),
                            "iu").astype(np.int64)
        pr = np.asarray(mesh.part_ranges)
        if parts.size and (parts.min() < 0 or parts.max() >= pr.shape[0]):
            raise ShapeError(f"partial: part indices must lie in [0, {pr.shape[0]})")
        vmask = np.zeros(mesh.n_vertices, bool)
        for q in parts:
            vmask[pr[q, 0]:pr[q, 1]] = True
        b = np.asarray(bone)
        if np.any((b[1:] == b[:-1]) & (vmask[1:] != vmask[:-1])):
            raise ShapeError("partial: parts must cover whole runs of one bone's vertices")
        posed_partial_kernel(T, np.ascontiguousarray(verts), np.ascontiguousarray(bone),
                             np.ascontiguousarray(full), vmask, out)
        return out
    kern = posed_kernel if T.shape[0] >= 16 else posed_kernel_serial
    kern(T, np.ascontiguousarray(verts), np.ascontiguousarray(bone), out)
    return out


def posed_vertices_numpy(mesh: BodyMesh, transforms: np.ndarray) -> np.ndarray:
    """numpy reference of :func:`posed_vertices` (one matrix product per part).

    Parameters
    ----------
    transforms : (P, B, 4, 4) float

    Returns
    -------
    (P, V, 3) float64
    """
    T = _check_transforms(mesh, transforms)
    P = T.shape[0]
    out = np.empty((P, mesh.n_vertices, 3))
    for (a, b), bone in zip(mesh.part_ranges, mesh.part_bone):
        R = T[:, bone, :3, :3]  # (P, 3, 3)
        out[:, a:b] = mesh.vertices[a:b] @ R.transpose(0, 2, 1) + T[:, bone, None, :3, 3]
    return out


def _check_transforms(mesh: BodyMesh, transforms) -> np.ndarray:
    nb = int(mesh.part_bone.max()) + 1
    T = check_array("transforms", transforms, (None, None, 4, 4), "f")
    if T.shape[1] < nb:
        check_array("transforms", transforms, (None, nb, 4, 4))
    return T
