"""Appearance in the observation model: I_H, the blocking equations and c_A (secs. 3.3-3.4).

Per frame (:meth:`AppearanceFrame.build`):

- the human appearance mask I_H = ``human_lut[voxel(pixel)]`` and the per-part match masks
  M_q = ``part_lut[voxel] >> q & 1`` (lookup tables of :class:`AppearanceModel`);
- optionally the dynamic blocking equations (``BlockingLayer.with_human``):
  I'_F = AND(I_F, I_H); I'_B = AND(I_B, NOT(DIFF(I_F, I'_F))); I''_B = OR(I'_B, I'_F);
- the silhouette observation of (I'_F, I''_B) (or (I_F, I_B)) and, per part, the bit-packed
  rows of M_q AND F AND B.

Per pose (:func:`appearance_errors`): e_S = COUNT(XOR(I_P, F) AND B) and the appearance
correlation c_A = COUNT(OR_q(AND(I_Pq, M_q)) AND F AND B): the counted pixels under the
projected model whose colour is consistent with the part that covers them (a part's
appearance is the union of its triangles' clusters: the span engine renders parts, not
triangles). Both come from one pass over the same fold-edge row spans; in a layer that moves only some
parts, :func:`appearance_errors_incremental` renders the other parts once per group of poses, and
:func:`appearance_errors_based` keeps the base parts (outside the sampled limb group) across calls.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from pfmocap.errors import ShapeError, check_array
from pfmocap.observe.appearance.colour import N_VOXELS, to_hls, voxel_index
from pfmocap.observe.silhouette import (
    BaseCache,
    ObservationFrame,
    _check_obs,
    _n_chunks,
    based_plan,
    downsample_mask,
    incremental_plan,
)
from pfmocap.render.project import DEFAULT_NEAR, as_camera_arrays, check_part_ranges, project_mesh
from pfmocap.render.reference import rasterize_triangles, triangle_parts
from pfmocap.render.spans import PartTopology, resolve_topology

log = logging.getLogger(__name__)


def frame_problem(image) -> str | None:
    """Why a camera image cannot be trusted for colour, or None: 'black' (almost no light),
    'saturated' (almost all white) or 'grayscale' (all channels equal). ``image (H, W, 3)`` uint8 BGR."""
    img = np.asarray(image)
    sub = img[::4, ::4].astype(np.int16)
    if sub.size == 0:
        return "empty"
    b, g, r = sub[..., 0], sub[..., 1], sub[..., 2]  # channel max / min elementwise (max(axis=2) is slow)
    if _percentile_below(np.maximum(np.maximum(b, g), r).ravel(), 99, 16):
        return "black"
    if _percentile_above(np.minimum(np.minimum(b, g), r).ravel(), 5, 247):
        return "saturated"
    if np.array_equal(sub[..., 0], sub[..., 1]) and np.array_equal(sub[..., 1], sub[..., 2]):
        return "grayscale"
    return None


def _percentile_below(x, q: float, t: int) -> bool:
    """``np.percentile(x, q) < t`` for integers x (N,); counts first: when at least N - k of them
    are >= t (k one below the percentile's lower order statistic) the percentile is >= t for
    sure, and np.percentile only runs otherwise (the same answer, ~1 ms less per image)."""
    n = x.size
    k = max(0, int(q / 100.0 * (n - 1)) - 1)
    if np.count_nonzero(x >= t) >= n - k:
        return False
    return bool(np.percentile(x, q) < t)


def _percentile_above(x, q: float, t: int) -> bool:
    """``np.percentile(x, q) > t`` for integers x (N,), as :func:`_percentile_below`: when more than
    k of them are <= t (k one above the percentile's upper order statistic) it is <= t for sure."""
    n = x.size
    k = min(n - 1, int(q / 100.0 * (n - 1)) + 2)
    if np.count_nonzero(x <= t) >= k + 1:
        return False
    return bool(np.percentile(x, q) > t)


def human_and_part_bits(images, model) -> tuple[np.ndarray, np.ndarray]:
    """I_H (C, H, W) bool and the per-pixel part bits (C, H, W) uint64 of images (C, H, W, 3) BGR
    (or one (H, W, 3) image: (H, W) results): ``part_lut[voxel_index(to_hls(images))]`` and its
    nonzero pixels, the voxel index and the lookup fused in one numba pass
    (:func:`human_and_part_bits_reference`)."""
    from pfmocap.observe.appearance import _kernels

    hls = to_hls(images)
    lut = np.ascontiguousarray(check_array("part_lut", model.part_lut, (N_VOXELS,), "u"), dtype=np.uint64)
    shape = hls.shape[:-1]
    bits = np.empty(shape, np.uint64)
    human = np.empty(shape, bool)
    if bits.size:
        h4 = np.ascontiguousarray(hls).reshape((-1,) + hls.shape[-3:])
        _kernels.voxel_lut_kernel(h4, lut, bits.reshape(h4.shape[:-1]), human.reshape(h4.shape[:-1]))
    return human, bits


def human_and_part_bits_reference(images, model) -> tuple[np.ndarray, np.ndarray]:
    """Plain-numpy :func:`human_and_part_bits` (its kernel's exact reference)."""
    bits = model.part_lut[voxel_index(to_hls(images))]
    return bits != 0, bits


def near_part_bits(world_vertices, part_ranges, cams, margin_m: float, shape, near: float = DEFAULT_NEAR
                   ) -> np.ndarray:
    """Where each part of one pose is near, per camera: (C, H, W) uint64, bit q set within
    ``margin_m`` of part q's projection (the gate of the colour masks, ``AppearanceConfig.gate_m``).

    Each convex part's projection is its vertices' convex hull, grown by ``margin_m`` metres at
    the part's mean depth (``margin_m x focal / depth`` pixels, at least 1). A part with a
    vertex at depth <= ``near`` or off every finite pixel sets no bit.

    Parameters
    ----------
    world_vertices : (V, 3) float posed vertices of one pose (metres).
    part_ranges : (Q, 2) int, Q <= 64.
    cams : CameraArrays or CameraRig, at the resolution of ``shape``.
    margin_m : float >= 0.
    shape : (C, H, W) of the masks.
    """
    from pfmocap.observe.appearance import _kernels

    return _near_part_bits(world_vertices, part_ranges, cams, margin_m, shape, near, _kernels.or_bit_kernel)


def near_part_bits_reference(world_vertices, part_ranges, cams, margin_m: float, shape, near: float = DEFAULT_NEAR
                             ) -> np.ndarray:
    """Plain-numpy :func:`near_part_bits` (each part's region ORed in with numpy: its kernel's
    exact reference)."""
    return _near_part_bits(world_vertices, part_ranges, cams, margin_m, shape, near, _or_bit_numpy)


def _or_bit_numpy(out, tile, y0, x0, h, w, q) -> None:
    out[y0:y0 + h, x0:x0 + w] |= tile[:h, :w].astype(np.uint64) << np.uint64(q)


def _near_part_bits(world_vertices, part_ranges, cams, margin_m, shape, near, or_bit) -> np.ndarray:
    import cv2

    cs = as_camera_arrays(cams)
    wv = check_array("world_vertices", world_vertices, (None, 3), "fiu").astype(np.float64)
    pr = check_part_ranges(part_ranges, wv.shape[0])
    C, H, W = (int(x) for x in shape)
    if cs.n != C:
        raise ShapeError(f"shape: {C} cameras, the rig has {cs.n}")
    if pr.shape[0] > 64:
        raise ShapeError(f"part_ranges: at most 64 parts, got {pr.shape[0]}")
    from pfmocap.render.project import project_points

    uv, z = project_points(wv[None], cs)
    out = np.zeros((C, H, W), np.uint64)
    tile = np.zeros((H, W), np.uint8)
    for c in range(C):
        f = 0.5 * (cs.K[c, 0, 0] + cs.K[c, 1, 1])
        for q, (s, e) in enumerate(pr):
            if e <= s or not np.all(z[0, c, s:e] > near):
                continue
            pts = uv[0, c, s:e]
            if not np.all(np.isfinite(pts)):
                continue
            r = max(1, int(np.ceil(margin_m * f / float(np.mean(z[0, c, s:e])))))
            lo = np.floor(pts.min(axis=0)).astype(int) - r - 1
            hi = np.ceil(pts.max(axis=0)).astype(int) + r + 2
            x0, y0 = max(lo[0], 0), max(lo[1], 0)
            x1, y1 = min(hi[0], W), min(hi[1], H)
            if x0 >= x1 or y0 >= y1:
                continue
            hull = cv2.convexHull(np.round(pts - [x0, y0]).astype(np.int32))
            roi = tile[:y1 - y0, :x1 - x0]
            roi[:] = 0
            cv2.fillConvexPoly(roi, hull, 1)
            cv2.polylines(roi, [hull], True, 1, thickness=2 * r + 1)
            or_bit(out[c], tile, y0, x0, y1 - y0, x1 - x0, q)
    return out


def gate_by_components(fg, bits, near) -> tuple[np.ndarray, np.ndarray]:
    """The colour gate ``gate = "components"``: the part bits (C, H, W) uint64 kept only on the
    foreground blobs of matching colour that touch a pixel whose bits match a near part, and
    their nonzero pixels: ``keep = components_touching(fg & (bits != 0), (bits & near) != 0)``,
    ``(where(keep, bits, 0), that != 0)``, the per-pixel passes as numba kernels
    (:func:`gate_by_components_reference`).

    Parameters
    ----------
    fg : (C, H, W) bool; bits, near : (C, H, W) uint64 (:func:`human_and_part_bits`,
    :func:`near_part_bits`).
    """
    from pfmocap.observe.appearance import _kernels

    f = np.ascontiguousarray(check_array("fg", fg, (None, None, None), "bui"), dtype=bool)
    b = np.ascontiguousarray(check_array("bits", bits, f.shape, "u"), dtype=np.uint64)
    nr = np.ascontiguousarray(check_array("near", near, f.shape, "u"), dtype=np.uint64)
    mask = np.empty(f.shape, bool)
    seed = np.empty(f.shape, bool)
    _kernels.gate_masks_kernel(f, b, nr, mask, seed)
    keep = components_touching(mask, seed)
    out = np.empty(f.shape, np.uint64)
    human = np.empty(f.shape, bool)
    _kernels.keep_bits_kernel(np.ascontiguousarray(keep), b, out, human)
    return out, human


def gate_by_components_reference(fg, bits, near) -> tuple[np.ndarray, np.ndarray]:
    """Plain-numpy :func:`gate_by_components` (its kernels' exact reference)."""
    keep = components_touching(fg & (bits != 0), (bits & near) != 0)
    out = np.where(keep, bits, np.uint64(0))
    return out, out != 0


def components_touching(mask, seed) -> np.ndarray:
    """(C, H, W) bool: the 8-connected components of ``mask (C, H, W)`` that contain a ``seed``
    pixel (e.g. the foreground blobs that touch the region of the previous estimate). The
    labels by ``cv2.connectedComponents``, the touched labels and their pixels in numba
    (:func:`components_touching_reference`)."""
    import cv2

    from pfmocap.observe.appearance import _kernels

    m = np.ascontiguousarray(check_array("mask", mask, (None, None, None), "bui"), dtype=bool)
    sd = np.ascontiguousarray(check_array("seed", seed, m.shape, "bui"), dtype=bool)
    out = np.zeros(m.shape, bool)
    for c in range(m.shape[0]):
        n, labels = cv2.connectedComponents(m[c].view(np.uint8), connectivity=8)
        if n <= 1:
            continue
        hit = np.zeros(n, bool)
        _kernels.touched_labels_kernel(labels, m[c], sd[c], hit)
        _kernels.hit_labels_kernel(labels, hit, out[c])
    return out


def components_touching_reference(mask, seed) -> np.ndarray:
    """Plain-numpy :func:`components_touching` (its kernels' exact reference)."""
    import cv2

    m = check_array("mask", mask, (None, None, None), "bui").astype(bool)
    sd = check_array("seed", seed, m.shape, "bui").astype(bool)
    out = np.zeros(m.shape, bool)
    for c in range(m.shape[0]):
        n, labels = cv2.connectedComponents(m[c].view(np.uint8), connectivity=8)
        if n <= 1:
            continue
        hit = np.zeros(n, bool)
        hit[labels[sd[c] & m[c]]] = True
        hit[0] = False
        out[c] = hit[labels]
    return out


def _pack_bits(partbits, valid, n_parts: int) -> np.ndarray:
    from pfmocap.observe.appearance import _kernels

    C, H, W = partbits.shape
    out = np.empty((C, n_parts, H, -(-W // 64)), np.uint64)
    _kernels.match_bits_kernel(np.ascontiguousarray(partbits, dtype=np.uint64),
                               np.ascontiguousarray(valid, dtype=bool), out)
    return out


def match_bits_reference(partbits, valid, n_parts: int) -> np.ndarray:
    """Numpy reference of the per-part match rows: (C, Q, H, NW) uint64."""
    C, H, W = partbits.shape
    NW = -(-W // 64)
    out = np.zeros((C, n_parts, H, NW), np.uint64)
    for q in range(n_parts):
        m = ((partbits >> np.uint64(q)) & np.uint64(1)).astype(bool) & valid
        pad = np.zeros((C, H, NW * 64), bool)
        pad[:, :, :W] = m
        # bit j of word w is column 64 w + j: little-endian bit order per byte, bytes little-endian
        packed = np.packbits(pad.reshape(C, H, NW, 64), axis=-1, bitorder="little")
        out[:, q] = packed.reshape(C, H, NW * 8).view("<u8").reshape(C, H, NW)
    return out


@dataclass(frozen=True, eq=False)
class AppearanceFrame:
    """One frame's observation with appearance, prepared once for every pose hypothesis.

    Attributes
    ----------
    obs : ObservationFrame of the foreground and blocking layer the shape error uses.
    mbits : (C, Q, Hs, NW) uint64 per part the bit rows of M_q AND F AND B (at ``obs.scale``).
    count_a : (C,) int64 |OR_q M_q AND F AND B| (the largest possible c_A).
    use : (C,) bool cameras whose appearance is used (False: a fallback to shape only).
    """

    obs: ObservationFrame
    mbits: np.ndarray
    count_a: np.ndarray
    use: np.ndarray

    @classmethod
    def build(cls, fg, block, partbits, n_parts: int, scale: int = 1, use=None) -> AppearanceFrame:
        """From full-resolution masks.

        Parameters
        ----------
        fg : (C, H, W) bool foreground the shape term uses (I_F or I'_F).
        block : (C, H, W) bool blocking layer (I_B or I''_B).
        partbits : (C, H, W) uint64 bit q = the pixel's colour matches part q.
        n_parts : Q.
        scale : 1, 2, 4 (the masks M_q AND F AND B are majority-downsampled per part).
        use : (C,) bool cameras with appearance (default all); the others get no match bits.
        """
        obs = ObservationFrame.build(fg, block, scale)
        f = np.asarray(check_array("fg", fg, (None, None, None), "bui"), dtype=bool)  # no copies: only read
        b = np.asarray(check_array("block", block, f.shape, "bui"), dtype=bool)
        pb = np.asarray(check_array("partbits", partbits, f.shape, "u"), dtype=np.uint64)
        C = f.shape[0]
        use = np.ones(C, bool) if use is None else check_array("use", use, (C,), "b").astype(bool)
        valid = f & b & use[:, None, None]
        if scale == 1:
            mbits = _pack_bits(pb, valid, n_parts)
        else:
            Cq = np.zeros((C,) + obs.fg.shape[1:], np.uint64)
            for q in range(n_parts):
                m = ((pb >> np.uint64(q)) & np.uint64(1)).astype(bool) & valid
                Cq |= downsample_mask(m, scale).astype(np.uint64) << np.uint64(q)
            mbits = _pack_bits(Cq, np.ones(Cq.shape, bool), n_parts)
        union = np.bitwise_or.reduce(mbits, axis=1) if n_parts else np.zeros(mbits.shape[:1] + mbits.shape[2:], np.uint64)
        count_a = np.unpackbits(union.view(np.uint8).reshape(C, -1), axis=1).sum(axis=1).astype(np.int64)
        for a in (mbits, count_a, use):
            a.setflags(write=False)
        return cls(obs, mbits, count_a, use)

    @property
    def n_parts(self) -> int:
        return self.mbits.shape[1]


def appearance_errors(world_vertices, part_ranges, cams, frame: AppearanceFrame, near: float = DEFAULT_NEAR, *,
                      topology: PartTopology | None = None, triangles=None) -> np.ndarray:
    """Shape error and appearance correlation of P poses (numba, parallel over poses).

    Parameters
    ----------
    world_vertices : (P, V, 3) float posed vertices, metres.
    part_ranges : (Q, 2) int [start, stop) vertex rows of each convex part (Q = frame.n_parts).
    cams : CameraArrays or CameraRig, full resolution (scaled to the observation's scale).
    frame : AppearanceFrame of the current frame.
    topology : PartTopology of the mesh (or ``triangles (T, 3)``): required (fold-edge spans).

    Returns
    -------
    (P, C, 2) int64: [..., 0] = e_S per camera, [..., 1] = c_A per camera.
    """
    from pfmocap.observe.appearance import _kernels

    obs = frame.obs
    cs = _check_obs(as_camera_arrays(cams), obs)
    wv = np.ascontiguousarray(check_array("world_vertices", world_vertices, (None, None, 3), "fiu"),
                              dtype=np.float64)
    pr = check_part_ranges(part_ranges, wv.shape[1])
    if pr.shape[0] != frame.n_parts:
        raise ShapeError(f"part_ranges: {pr.shape[0]} parts, the appearance frame has {frame.n_parts}")
    topo = resolve_topology(topology, triangles, pr, wv.shape[1])
    if topo is None:
        raise ShapeError("appearance_errors: needs the mesh topology (topology= or triangles=)")
    P = wv.shape[0]
    out = np.zeros((P, cs.n, 2), np.int64)
    if P == 0:
        return out
    _kernels.appearance_edges_kernel(wv, pr, *topo.kernel_args(), cs.K, cs.dist, cs.R, cs.t, cs.size, float(near),
                                     obs.bits, obs.count_fb, frame.mbits, _n_chunks(P), out)
    return out


def appearance_errors_incremental(world_vertices, part_ranges, cams, frame: AppearanceFrame, moving_parts, groups,
                                  near: float = DEFAULT_NEAR, *, topology: PartTopology | None = None,
                                  triangles=None, check: bool = False) -> np.ndarray:
    """:func:`appearance_errors` of poses that differ only in a few parts within each group.

    As :func:`pfmocap.observe.silhouette.silhouette_errors_incremental` for e_S: the parts not in
    ``moving_parts`` are rendered once per group (from its first pose) and camera into silhouette
    and consistent-colour bit rows, the moving parts once per pose, and only the bits they add
    are counted; [e_S, c_A] equal the full render's exactly. Only the group representatives'
    static-part vertices are read.

    Parameters
    ----------
    world_vertices : (P, V, 3) float posed vertices, metres.
    part_ranges : (Q, 2) int (Q = frame.n_parts).
    cams : CameraArrays or CameraRig, full resolution.
    frame : AppearanceFrame of the current frame.
    moving_parts : (M,) int part indices rendered per pose.
    groups : (P,) int group labels: poses with the same label have identical vertices in every
        part not in ``moving_parts`` (the CALLER guarantees it; ``check=True`` verifies it).
    topology, triangles : as :func:`appearance_errors` (one of them is required).

    Returns
    -------
    (P, C, 2) int64 [e_S, c_A] per camera.
    """
    from pfmocap.observe.appearance import _kernels

    obs, cs, (wv, pr, topo, st, mv, order, work), out = _incremental_setup(
        world_vertices, part_ranges, cams, frame, moving_parts, groups, topology, triangles, check,
        "appearance_errors_incremental")
    P = wv.shape[0]
    if P == 0:
        return out
    _kernels.appearance_incremental_kernel(wv, pr, *topo.kernel_args(), cs.K, cs.dist, cs.R, cs.t, cs.size,
                                           float(near), obs.bits, obs.count_fb, frame.mbits, st, mv, order, work,
                                           min(_n_chunks(P), max(1, len(work))), out)
    return out


def _incremental_setup(world_vertices, part_ranges, cams, frame: AppearanceFrame, moving_parts, groups,
                       topology, triangles, check: bool, name: str):
    """The checked inputs of the incremental and base-cached appearance kernels: (the frame's
    silhouette observation, the cameras, :func:`incremental_plan`'s tuple, a zeroed (P, C, 2)
    int64 output)."""
    obs = frame.obs
    cs = _check_obs(as_camera_arrays(cams), obs)
    plan = incremental_plan(world_vertices, part_ranges, moving_parts, groups, topology, triangles, check, name)
    if plan[1].shape[0] != frame.n_parts:
        raise ShapeError(f"part_ranges: {plan[1].shape[0]} parts, the appearance frame has {frame.n_parts}")
    return obs, cs, plan, np.zeros((plan[0].shape[0], cs.n, 2), np.int64)


def appearance_errors_based(world_vertices, part_ranges, cams, frame: AppearanceFrame, base_parts, moving_parts,
                            groups, base_keys, cache: BaseCache, signature, near: float = DEFAULT_NEAR, *,
                            topology: PartTopology | None = None, triangles=None, check: bool = False) -> np.ndarray:
    """:func:`appearance_errors_incremental` with the base parts' silhouette and consistent-colour
    bit rows kept in ``cache`` across calls: exactly the same [e_S, c_A].

    As :func:`pfmocap.observe.silhouette.silhouette_errors_based` does for e_S: the base parts are
    rendered once per distinct base key (under one ``signature``), the group's other static
    parts once per work item, the moving parts per pose.

    Parameters
    ----------
    world_vertices, part_ranges, cams, frame, moving_parts, groups, topology, triangles, check :
        as :func:`appearance_errors_incremental` (``groups`` labels 0..G-1).
    base_parts : (A,) int parts, none of them moving, rendered once per distinct base key.
    base_keys : G bytes, the base key of every group label: the CALLER guarantees that equal
        keys (under one ``signature``) mean equal vertices of the base parts.
    cache : ``BaseCache(planes=2)`` of the caller (e.g. one per frame's score).
    signature : hashable, equal only for calls whose keys mean the same base vertices and frame.

    Returns
    -------
    (P, C, 2) int64 [e_S, c_A] per camera.
    """
    from pfmocap.observe.appearance import _kernels

    obs, cs, (wv, pr, topo, st, mv, order, work), out = _incremental_setup(
        world_vertices, part_ranges, cams, frame, moving_parts, groups, topology, triangles, check,
        "appearance_errors_based")
    P = wv.shape[0]
    if P == 0:
        return out
    plan = based_plan(wv, pr, st, groups, base_parts, base_keys, cache, 2, signature, obs.bits.shape[:3], check)
    if plan is None:  # more distinct bases than the cache holds
        return appearance_errors_incremental(wv, pr, cams, frame, mv, groups, near, topology=topo)
    base, work_slot, fill_rep, fill_slot = plan
    own = np.zeros(pr.shape[0], bool)  # the static parts outside the base, rendered per work item
    own[st] = True
    own[base] = False
    _kernels.appearance_based_kernel(wv, pr, *topo.kernel_args(), cs.K, cs.dist, cs.R, cs.t, cs.size, float(near),
                                     obs.bits, obs.count_fb, frame.mbits, base, np.flatnonzero(own), mv, order,
                                     work, work_slot[work[:, 2]], fill_rep, fill_slot, cache.pool_bits,
                                     cache.pool_abits, cache.pool_w, cache.pool_range, cache.pool_count,
                                     min(_n_chunks(P), max(1, len(work))), out)
    return out


def _unpack(mbits_cq, W) -> np.ndarray:
    """(H, NW) uint64 bit rows -> (H, W) bool."""
    H, NW = mbits_cq.shape
    b = np.unpackbits(np.ascontiguousarray(mbits_cq).view(np.uint8).reshape(H, NW * 8), axis=1, bitorder="little")
    return b[:, :W].astype(bool)


def appearance_errors_reference(world_vertices, part_ranges, triangles, cams, frame: AppearanceFrame,
                                near: float = DEFAULT_NEAR) -> np.ndarray:
    """Dense reference of :func:`appearance_errors`: every part rasterized per triangle (slow, exact).

    Returns (P, C, 2) int64 [e_S, c_A].
    """
    obs = frame.obs
    cs = _check_obs(as_camera_arrays(cams), obs)
    wv = check_array("world_vertices", world_vertices, (None, None, 3), "fiu").astype(np.float64)
    pr = check_part_ranges(part_ranges, wv.shape[1])
    tri = check_array("triangles", triangles, (None, 3), "iu")
    tpart = triangle_parts(tri, pr)
    uv, drawable = project_mesh(cs, wv, pr, near)
    P, C = uv.shape[:2]
    _, H, W = obs.fg.shape
    out = np.zeros((P, C, 2), np.int64)
    for c in range(C):
        w, h = cs.size[c]
        M = [np.zeros((H, W), bool) for _ in range(pr.shape[0])]
        for q in range(pr.shape[0]):
            M[q] = _unpack(frame.mbits[c, q], W)
        for p in range(P):
            union = np.zeros((H, W), bool)
            cons = np.zeros((H, W), bool)
            for q in range(pr.shape[0]):
                if not drawable[p, c, q]:
                    continue
                mq = np.zeros((H, W), bool)
                mq[:h, :w] = rasterize_triangles(uv[p, c], tri[tpart == q], (w, h))
                union |= mq
                cons |= mq & M[q]
            out[p, c, 0] = int(((union ^ obs.fg[c]) & obs.block[c]).sum())
            out[p, c, 1] = int((cons & obs.fg[c] & obs.block[c]).sum())
    return out
