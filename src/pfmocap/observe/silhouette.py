"""Silhouette shape likelihood (paper eqs. 3-4): e_S = sum_c COUNT((I_P XOR I_F) AND I_B).

With B and F&B prepared once per frame (per-row prefix sums, and bit-packed rows), the
error of a rendered silhouette P is |P&B| + |F&B| - 2 |P&F&B|, where the two P terms are
summed over P's row spans only. A dense per-triangle reference and the numba span kernels
(``silhouette_errors``: fold edges + bit rows with ``topology=``, else convex hulls +
prefix sums) compute it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from pfmocap.cameras.arrays import CameraArrays, as_camera_arrays
from pfmocap.errors import ConfigError, ShapeError, check_array
from pfmocap.render.project import DEFAULT_NEAR, check_part_ranges
from pfmocap.render.reference import reference_masks
from pfmocap.render.spans import PartTopology, resolve_topology

SCALES = (1, 2, 4)
#: ``LikelihoodConfig.scale = "auto"``: the coarsest of :data:`SCALES` that keeps the longest
#: image side at least this many pixels (656 x 490 synthetic / HumanEva views: 1; 1080 x 1920 or
#: 1920 x 1080 video: 4, i.e. 480 px, where scale 2 measured no better on the Pose2Sim demo).
AUTO_SCALE_MIN_SIDE_PX = 480


def auto_scale(image_sizes) -> int:
    """The ``"auto"`` likelihood scale for cameras of these ``(width, height)`` sizes: the
    coarsest of :data:`SCALES` keeping every camera's longest side >= :data:`AUTO_SCALE_MIN_SIDE_PX`
    (1 when even that is not possible)."""
    side = min(max(int(w), int(h)) for w, h in image_sizes)
    return max([s for s in SCALES if side / s >= AUTO_SCALE_MIN_SIDE_PX], default=1)


@dataclass(frozen=True)
class LikelihoodConfig:
    """Silhouette likelihood settings (defaults here only).

    scale : evaluate on masks downsampled by 1, 2 or 4, or ``"auto"`` (default): chosen from the
        session's image size by :func:`auto_scale` when the tracker starts (run.toml records
        the number used).
    near : parts with a vertex at camera depth <= near (m) are not drawn.
    """

    scale: int | str = "auto"
    near: float = DEFAULT_NEAR

    def __post_init__(self):
        if self.scale != "auto" and (isinstance(self.scale, bool) or self.scale not in SCALES):
            raise ConfigError(f"likelihood.scale: must be one of {SCALES} or \"auto\", got {self.scale!r}")
        if not self.near > 0:
            raise ConfigError(f"likelihood.near: must be > 0, got {self.near}")

    def resolved(self, image_sizes) -> LikelihoodConfig:
        """This config with ``scale = "auto"`` replaced by :func:`auto_scale` of ``image_sizes``."""
        if self.scale != "auto":
            return self
        return dataclasses.replace(self, scale=auto_scale(image_sizes))


def downsample_mask(mask, s: int) -> np.ndarray:
    """Majority downsampling of ``mask (..., H, W)`` by ``s`` -> ``(..., ceil(H/s), ceil(W/s))`` bool.

    A coarse pixel is set when at least half of its s x s block is set (ties set); the
    last partial blocks are padded with False. The coarse pixel centre (x', y') sits at
    fine (s x' + (s-1)/2, ...), matching ``CameraArrays.scaled``. Any dtype (nonzero = set);
    a numba kernel counting the blocks' pixels (exactly :func:`downsample_mask_reference`).
    """
    from pfmocap.observe import _kernels

    s = int(s)
    if s < 1:
        raise ShapeError(f"downsample_mask: the factor must be >= 1, got {s}")
    m = np.asarray(mask)
    if m.ndim < 2:
        raise ShapeError(f"mask: expected (..., H, W), got shape {m.shape}")
    m = m if m.dtype == bool else m.astype(bool)
    if s == 1:
        return m.copy()
    H, W = m.shape[-2:]
    lead = m.shape[:-2]
    out = np.empty(lead + (-(-H // s), -(-W // s)), dtype=bool)
    if out.size:
        m3 = np.ascontiguousarray(m).reshape((-1, H, W))
        _kernels.downsample_mask_kernel(m3, s, out.reshape((-1,) + out.shape[-2:]))
    return out


def downsample_mask_reference(mask, s: int) -> np.ndarray:
    """Plain-numpy :func:`downsample_mask` (the kernel's exact reference): pad to whole blocks,
    sum each block."""
    m = np.asarray(mask, dtype=bool)
    s = int(s)
    if s == 1:
        return m.copy()
    H, W = m.shape[-2:]
    Hc, Wc = -(-H // s), -(-W // s)
    pad = np.zeros(m.shape[:-2] + (Hc * s, Wc * s), dtype=np.uint8)
    pad[..., :H, :W] = m
    cnt = pad.reshape(m.shape[:-2] + (Hc, s, Wc, s)).sum(axis=(-3, -1), dtype=np.int32)
    return 2 * cnt >= s * s


@dataclass(frozen=True)
class ObservationFrame:
    """One frame's observation, prepared once and shared by every pose hypothesis.

    Attributes
    ----------
    fg : (C, H, W) bool foreground I_F (padded with False beyond each camera's size).
    block : (C, H, W) bool blocking layer I_B (True = pixel counts).
    count_fb : (C,) int64 |F & B| per camera.
    scale : downsampling factor of these masks relative to the cameras' images.

    The per-row prefix sums ``sums`` (convex-hull path) and the bit rows ``bits`` (fold-edge
    path) are computed on first use and kept: a frame builds only what its engine reads.
    """

    fg: np.ndarray
    block: np.ndarray
    count_fb: np.ndarray
    scale: int = 1

    @cached_property
    def sums(self) -> np.ndarray:
        """(C, H, W + 1, 2) int32 per-row prefix sums of block ([..., 0]) and of fg & block
        ([..., 1]), interleaved for the convex-hull kernel (computed once, on first use)."""
        from pfmocap.observe import _kernels

        C, H, W = self.fg.shape
        sums = np.empty((C, H, W + 1, 2), np.int32)
        _kernels.row_prefix_sums(self.fg, self.block, sums)
        sums.setflags(write=False)
        return sums

    @property
    def sum_b(self) -> np.ndarray:
        """(C, H, W + 1) int32 per-row prefix sums of the blocking layer."""
        return self.sums[..., 0]

    @property
    def sum_fb(self) -> np.ndarray:
        """(C, H, W + 1) int32 per-row prefix sums of fg & block."""
        return self.sums[..., 1]

    @classmethod
    def build(cls, fg, block=None, scale: int = 1) -> ObservationFrame:
        """Prepare from full-resolution masks.

        Parameters
        ----------
        fg : (C, H, W) bool foreground masks.
        block : (C, H, W) bool blocking layer (None: every pixel counts).
        scale : 1, 2 or 4: masks are majority-downsampled first.
        """
        if scale not in SCALES:
            raise ShapeError(f"scale: must be one of {SCALES}, got {scale}")
        f = check_array("fg", fg, (None, None, None), "bui").astype(bool)
        b = np.ones_like(f) if block is None else check_array("block", block, f.shape, "bui").astype(bool)
        if scale > 1:
            f = downsample_mask(f, scale)
            b = downsample_mask(b, scale)
        f = np.ascontiguousarray(f)
        b = np.ascontiguousarray(b)
        _, H, W = f.shape
        if H * (W + 1) >= 2**31:
            raise ShapeError(f"fg: image {W}x{H} too large for int32 prefix sums")
        count_fb = np.array([np.count_nonzero(fb) for fb in f & b], np.int64)  # 3x faster than axis=
        for a in (f, b, count_fb):
            a.setflags(write=False)
        return cls(f, b, count_fb, int(scale))

    @property
    def n_cameras(self) -> int:
        return self.fg.shape[0]

    @cached_property
    def bits(self) -> np.ndarray:
        """(C, H, ceil(W / 64), 2) uint64 bit-packed rows of block ([..., 0]) and fg & block
        ([..., 1]); bit j of word w is column 64 w + j (computed once, for the fold-edge kernel)."""
        from pfmocap.observe import _kernels

        C, H, W = self.fg.shape
        bits = np.empty((C, H, -(-W // 64), 2), np.uint64)
        _kernels.row_bitmasks(self.fg, self.block, bits)
        bits.setflags(write=False)
        return bits


def _check_obs(cams: CameraArrays, obs: ObservationFrame) -> CameraArrays:
    """Cameras scaled to the observation, checked against its size."""
    if cams.n != obs.n_cameras:
        raise ShapeError(f"obs: {obs.n_cameras} cameras in the observation, {cams.n} in the rig")
    cs = cams.scaled(obs.scale)
    _, H, W = obs.fg.shape
    for c in range(cs.n):
        w, h = cs.size[c]
        if w > W or h > H:
            raise ShapeError(f"obs: camera {cs.names[c]} image {w}x{h} (scale {obs.scale}) "
                             f"larger than its masks {W}x{H}")
    return cs


def _n_chunks(P: int) -> int:
    import numba

    return max(1, min(P, 4 * numba.get_num_threads()))


def silhouette_errors(world_vertices, part_ranges, cams, obs: ObservationFrame,
                      near: float = DEFAULT_NEAR, *, topology: PartTopology | None = None,
                      triangles=None) -> np.ndarray:
    """Fast silhouette errors of P pose hypotheses (numba, parallel over poses).

    Parameters
    ----------
    world_vertices : (P, V, 3) float posed vertices, metres.
    part_ranges : (Q, 2) int [start, stop) vertex rows of each convex part.
    cams : CameraArrays or CameraRig, C cameras at full resolution (scaled to ``obs.scale``).
    obs : ObservationFrame of the current frame.
    near : near plane (m).
    topology : ``PartTopology.build(triangles, part_ranges)``, built once per mesh: spans
        from the parts' fold edges, counted on bit rows (faster, and exact where the hull
        path drops collinear hull points). Or ``triangles (T, 3)``: a topology is built and
        memoized on the array contents. Neither: the older convex-hull path.

    Returns
    -------
    (P, C) int64 errors; ``.sum(axis=1)`` is e_S per pose.
    """
    from pfmocap.observe import _kernels

    cs = _check_obs(as_camera_arrays(cams), obs)
    wv = np.ascontiguousarray(check_array("world_vertices", world_vertices, (None, None, 3), "fiu"),
                              dtype=np.float64)
    pr = check_part_ranges(part_ranges, wv.shape[1])
    P = wv.shape[0]
    topo = resolve_topology(topology, triangles, pr, wv.shape[1])
    out = np.zeros((P, cs.n), np.int64)
    if P == 0:
        return out
    if topo is not None:
        _kernels.silhouette_edges_kernel(wv, pr, *topo.kernel_args(), cs.K, cs.dist, cs.R, cs.t, cs.size, float(near),
                                         obs.bits, obs.count_fb, _n_chunks(P), out)
        return out
    _kernels.silhouette_kernel(wv, pr, cs.K, cs.dist, cs.R, cs.t, cs.size, float(near),
                               obs.sums, obs.count_fb, _n_chunks(P), out)
    return out


def work_items(groups, n_chunks: int) -> tuple[np.ndarray, np.ndarray]:
    """Poses sorted by group and the work items of :func:`silhouette_errors_incremental`.

    Parameters
    ----------
    groups : (P,) int group label of every pose.
    n_chunks : parallel chunks; a group larger than ``ceil(P / n_chunks)`` poses is split into
        several work items (each renders the group's static parts once) so chunks stay balanced.

    Returns
    -------
    order : (P,) int64 pose indices, grouped (stable). work : (N, 3) int64 [start, stop) rows
    of ``order``, one group each, and the group's representative: its first pose (the lowest
    index), whose static parts are rendered for every work item of the group.
    """
    g = np.asarray(groups)
    P = g.shape[0]
    order = np.argsort(g, kind="stable").astype(np.int64)
    if P == 0:
        return order, np.zeros((0, 3), np.int64)
    gs = g[order]
    new = np.ones(P, bool)
    np.not_equal(gs[1:], gs[:-1], out=new[1:])
    starts = np.flatnonzero(new)
    stops = np.append(starts[1:], P)
    piece = max(1, -(-P // max(1, int(n_chunks))))
    n = -(-(stops - starts) // piece)  # work items per group
    first = np.repeat(starts, n)
    a = first + piece * (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n))
    items = np.empty((a.size, 3), np.int64)
    items[:, 0] = a
    items[:, 1] = np.minimum(a + piece, np.repeat(stops, n))
    items[:, 2] = order[first]
    return order, items


def group_representatives(groups) -> np.ndarray:
    """(G,) int64: the first pose (lowest index) of every group, sorted. The only poses whose
    static-part vertices :func:`silhouette_errors_incremental` reads."""
    g = np.asarray(groups)
    return np.sort(np.unique(g, return_index=True)[1]).astype(np.int64)


def incremental_plan(world_vertices, part_ranges, moving_parts, groups, topology=None, triangles=None,
                     check: bool = False, who: str = "incremental"):
    """Checked inputs of an incremental kernel (silhouette or appearance).

    Returns ``(wv (P, V, 3) float64, part_ranges (Q, 2), topology, static_parts (S,), moving_parts
    (M,) int64 sorted, order (P,), work (N, 3))`` (:func:`work_items`); ``check=True`` verifies that
    the poses of a group share their static parts' vertices (ShapeError otherwise).
    """
    wv = np.ascontiguousarray(check_array("world_vertices", world_vertices, (None, None, 3), "fiu"),
                              dtype=np.float64)
    pr = check_part_ranges(part_ranges, wv.shape[1])
    P, Q = wv.shape[0], pr.shape[0]
    topo = resolve_topology(topology, triangles, pr, wv.shape[1])
    if topo is None:
        raise ShapeError(f"{who}: needs topology= or triangles=")
    mv = np.asarray(moving_parts)
    mv = np.unique(check_array("moving_parts", mv if mv.size else mv.astype(np.int64), (None,), "iu")
                   .astype(np.int64))
    if mv.size and (mv[0] < 0 or mv[-1] >= Q):
        raise ShapeError(f"moving_parts: part indices must lie in [0, {Q})")
    g = check_array("groups", groups, (P,), "iu")
    keep = np.ones(Q, bool)
    keep[mv] = False
    st = np.flatnonzero(keep)  # the static parts, sorted
    order, work = work_items(g, _n_chunks(max(P, 1)))
    if check and P:
        rows = np.concatenate([np.arange(*pr[q]) for q in st]) if st.size else np.zeros(0, np.int64)
        _, inv, = np.unique(g, return_inverse=True)
        first = order[np.searchsorted(inv[order], inv)]  # the first pose of each pose's group
        if not np.array_equal(wv[:, rows], wv[first][:, rows], equal_nan=True):
            raise ShapeError("groups: poses of one group differ in a static part's vertices")
    return wv, pr, topo, st, mv, order, work


def silhouette_errors_incremental(world_vertices, part_ranges, cams, obs: ObservationFrame, moving_parts,
                                  groups, near: float = DEFAULT_NEAR, *, topology: PartTopology | None = None,
                                  triangles=None, check: bool = False) -> np.ndarray:
    """:func:`silhouette_errors` of poses that differ only in a few parts within each group.

    The parts not in ``moving_parts`` are rendered once per group (from the group's first
    pose) and camera into bit rows, the moving parts once per pose; the errors equal those
    of the full render exactly (the same spans, ORed and counted once). Only the
    representatives' (:func:`group_representatives`) static-part vertices are read: the
    other poses' static rows of ``world_vertices`` may hold anything (a caller may pose only
    the moving parts of those poses).

    Parameters
    ----------
    world_vertices : (P, V, 3) float posed vertices, metres.
    part_ranges : (Q, 2) int [start, stop) vertex rows of each convex part.
    cams : CameraArrays or CameraRig, C cameras at full resolution (scaled to ``obs.scale``).
    obs : ObservationFrame of the current frame.
    moving_parts : (M,) int part indices rendered per pose (any subset of 0..Q-1).
    groups : (P,) int group labels: the CALLER guarantees that poses with the same label have
        identical vertices in every part not in ``moving_parts`` (``check=True`` verifies it).
    topology, triangles : as :func:`silhouette_errors` (one of them is required).

    Returns
    -------
    (P, C) int64 errors.
    """
    from pfmocap.observe import _kernels

    cs = _check_obs(as_camera_arrays(cams), obs)
    wv, pr, topo, st, mv, order, work = incremental_plan(world_vertices, part_ranges, moving_parts, groups,
                                                         topology, triangles, check,
                                                         "silhouette_errors_incremental")
    P = wv.shape[0]
    out = np.zeros((P, cs.n), np.int64)
    if P == 0:
        return out
    _kernels.silhouette_incremental_kernel(wv, pr, *topo.kernel_args(), cs.K, cs.dist, cs.R, cs.t, cs.size,
                                           float(near), obs.bits, obs.count_fb, st, mv, order, work,
                                           min(_n_chunks(P), max(1, len(work))), out)
    return out


class BaseCache:
    """Bit rows of the base parts per distinct base key, kept by a caller across calls.

    While a sampler searches one limb group, the other parts (the torso, the other limb
    groups) keep their DOFs through every layer of the group's pipelines: their bit rows depend
    only on those DOFs' values, the base key. :meth:`assign` maps a call's keys to pool slots;
    a key seen before under the same ``signature`` (which base parts, which observation, which
    mesh) keeps its slot (a hit, not rendered again), a new key gets a fresh slot; a new
    signature drops every slot. The pool grows as needed up to ``max_bytes`` (then the slots
    are dropped and refilled; :meth:`assign` returns None when one call's keys do not fit) and
    is reused (never shrinks).

    ``planes = 1``: the silhouette's bit rows (``pool_bits``) and counts (|A&B|, |A&F&B|);
    ``planes = 2`` (the appearance score): also the consistent-colour bit rows (``pool_abits``,
    the same touched words) and a third count, |A_A| (``pfmocap.observe.appearance``).
    """

    def __init__(self, capacity: int = 256, max_bytes: int = 256 * 2**20, planes: int = 1):
        if planes not in (1, 2):
            raise ShapeError(f"BaseCache: planes must be 1 or 2, got {planes}")
        self.capacity = int(capacity)
        self.max_bytes = int(max_bytes)
        self.planes = int(planes)
        self.signature = None
        self.slots: dict[bytes, int] = {}
        self.pool_bits = self.pool_abits = self.pool_w = self.pool_range = self.pool_count = None
        self.hits = 0
        self.misses = 0

    def slot_bytes(self, shape) -> int:
        """Bytes of one slot of bit rows of ``shape`` (C, Hm, NW): bit rows, touched words, row
        range and counts."""
        C, Hm, NW = (int(v) for v in shape)
        return 8 * C * Hm * (self.planes * NW + 2) + 8 * C * (3 + self.planes)

    def _grow(self, n: int, shape) -> None:
        """At least ``n`` slots of ``shape`` (C, Hm, NW), keeping the slots' contents."""
        old = self.pool_bits
        if old is not None and old.shape[0] >= n:
            return
        keep = 0 if old is None else old.shape[0]
        m = max(n, min(max(2 * keep, self.capacity), self.max_bytes // self.slot_bytes(shape)))
        bits = np.zeros((m, *shape), np.uint64)
        abits = np.zeros((m, *shape), np.uint64) if self.planes == 2 else None
        w = np.zeros((m, *shape[:2], 2), np.int64)
        rng = np.zeros((m, shape[0], 2), np.int64)
        cnt = np.zeros((m, shape[0], self.planes + 1), np.int64)
        if keep:
            bits[:keep] = old
            if abits is not None:
                abits[:keep] = self.pool_abits
            w[:keep] = self.pool_w
            rng[:keep] = self.pool_range
            cnt[:keep] = self.pool_count
        self.pool_bits, self.pool_abits, self.pool_w, self.pool_range, self.pool_count = bits, abits, w, rng, cnt

    def assign(self, signature, keys, shape) -> tuple[np.ndarray, np.ndarray] | None:
        """(slot (G,) int64, fresh (G,) bool) of the G base ``keys`` (bytes; a repeated key gets
        one slot, fresh at its first occurrence only); ``shape`` = (C, Hm, NW) of the bit rows.
        None (nothing assigned) when the call's distinct keys exceed ``max_bytes`` of slots."""
        shape = tuple(int(v) for v in shape)
        max_slots = self.max_bytes // self.slot_bytes(shape)
        if self.pool_bits is not None and self.pool_bits.shape[1:] != shape:
            self.pool_bits = None
            self.signature = None
        if signature != self.signature:
            self.slots = {}
            self.signature = signature
        new = len(set(keys) - self.slots.keys())
        if len(self.slots) + new > max_slots:
            if len(set(keys)) > max_slots:
                return None
            self.slots = {}
        slot = np.empty(len(keys), np.int64)
        fresh = np.zeros(len(keys), bool)
        for g, k in enumerate(keys):
            s = self.slots.get(k)
            if s is None:
                s = self.slots[k] = len(self.slots)
                fresh[g] = True
            slot[g] = s
        self._grow(len(self.slots), shape)
        self.misses += int(fresh.sum())
        self.hits += len(keys) - int(fresh.sum())
        return slot, fresh


def silhouette_errors_based(world_vertices, part_ranges, cams, obs: ObservationFrame, base_parts, moving_parts,
                            groups, base_keys, cache: BaseCache, signature, near: float = DEFAULT_NEAR, *,
                            topology: PartTopology | None = None, triangles=None, check: bool = False) -> np.ndarray:
    """:func:`silhouette_errors_incremental` with the base parts' bit rows kept in ``cache`` across
    calls: exactly the same errors.

    Parameters
    ----------
    world_vertices, part_ranges, cams, obs, moving_parts, groups, topology, triangles, check :
        as :func:`silhouette_errors_incremental` (``groups`` labels 0..G-1).
    base_parts : (A,) int parts, none of them moving, rendered once per distinct base key.
    base_keys : G bytes, the base key of every group label: the CALLER guarantees that equal
        keys (under one ``signature``) mean equal vertices of the base parts.
    cache : BaseCache of the caller (e.g. one per frame's score).
    signature : hashable, equal only for calls whose keys mean the same base vertices.

    Returns
    -------
    (P, C) int64 errors.
    """
    from pfmocap.observe import _kernels

    cs = _check_obs(as_camera_arrays(cams), obs)
    wv, pr, topo, st, mv, order, work = incremental_plan(world_vertices, part_ranges, moving_parts, groups,
                                                         topology, triangles, check, "silhouette_errors_based")
    P = wv.shape[0]
    out = np.zeros((P, cs.n), np.int64)
    if P == 0:
        return out
    bits = obs.bits
    plan = based_plan(wv, pr, st, groups, base_parts, base_keys, cache, 1, signature, bits.shape[:3], check)
    if plan is None:  # more distinct bases than the cache holds
        return silhouette_errors_incremental(wv, pr, cams, obs, mv, groups, near, topology=topo)
    base, work_slot, fill_rep, fill_slot = plan
    own = np.zeros(pr.shape[0], bool)  # the static parts outside the base, rendered per work item
    own[st] = True
    own[base] = False
    _kernels.silhouette_based_kernel(wv, pr, *topo.kernel_args(), cs.K, cs.dist, cs.R, cs.t, cs.size,
                                     float(near), bits, obs.count_fb, base, np.flatnonzero(own), mv, order,
                                     work, work_slot[work[:, 2]], fill_rep, fill_slot, cache.pool_bits,
                                     cache.pool_w, cache.pool_range, cache.pool_count,
                                     min(_n_chunks(P), max(1, len(work))), out)
    return out


def based_plan(wv, pr, static_parts, groups, base_parts, base_keys, cache: BaseCache, planes: int, signature,
               shape, check: bool = False):
    """Checked base-cache inputs of a based kernel (silhouette or appearance), slots assigned.

    Parameters
    ----------
    wv : (P, V, 3) float64, P > 0; pr : (Q, 2); static_parts : (S,) int64 (:func:`incremental_plan`).
    groups : (P,) int labels 0..G-1; base_parts : (A,) int, among the static parts; base_keys : G bytes.
    cache : BaseCache with ``planes`` planes; signature : hashable; shape : (C, Hm, NW) of the bit rows.
    check : verify that groups of one key share their base parts' vertices in this call.

    Returns
    -------
    ``(base (A,) int64 sorted, slot_of_pose (P,) int64, fill_rep (F,) int64, fill_slot (F,) int64)``:
    every pose's slot (the slot of its group), the poses whose base parts fill the fresh slots and
    those slots; None (nothing assigned) when the call's distinct keys do not fit the cache.
    """
    if cache.planes != planes:
        raise ShapeError(f"cache: a BaseCache with planes={planes} is needed, got planes={cache.planes}")
    base = np.unique(check_array("base_parts", base_parts, (None,), "iu").astype(np.int64))
    static = np.zeros(pr.shape[0], bool)
    static[static_parts] = True
    if base.size and (base[0] < 0 or base[-1] >= pr.shape[0] or not static[base].all()):
        raise ShapeError("base_parts: must be static parts (not in moving_parts, within [0, Q))")
    g = np.asarray(groups, np.int64)
    G = int(g.max()) + 1
    if len(base_keys) != G:
        raise ShapeError(f"base_keys: expected {G} keys (one per group label), got {len(base_keys)}")
    labels, first = np.unique(g, return_index=True)
    if len(labels) != G:
        raise ShapeError(f"groups: labels must be 0..{G - 1}, each used")
    if check and base.size:  # within this call: groups of one key share their base vertices
        rows = np.concatenate([np.arange(*pr[q]) for q in base])
        seen: dict = {}
        same = np.array([seen.setdefault(k, i) for i, k in enumerate(base_keys)])
        if not np.array_equal(wv[first][:, rows], wv[first[same]][:, rows], equal_nan=True):
            raise ShapeError("base_keys: groups with one key differ in a base part's vertices")
    assigned = cache.assign(signature, list(base_keys), shape)
    if assigned is None:
        return None
    gslot, fresh = assigned
    fill = np.flatnonzero(fresh)
    return base, gslot[g], first[fill], gslot[fill]  # first: each label's first pose


def dense_errors(masks, obs: ObservationFrame) -> np.ndarray:
    """COUNT((M XOR F) AND B) of dense silhouettes ``masks (P, C, H, W)`` -> (P, C) int64."""
    m = check_array("masks", masks, (None, obs.n_cameras, None, None), "b")
    _, H, W = obs.fg.shape
    full = np.zeros(m.shape[:2] + (H, W), bool)
    full[:, :, :m.shape[2], :m.shape[3]] = m[:, :, :H, :W]
    return ((full ^ obs.fg) & obs.block).sum(axis=(2, 3), dtype=np.int64)


def silhouette_errors_reference(world_vertices, part_ranges, triangles, cams, obs: ObservationFrame,
                                near: float = DEFAULT_NEAR) -> np.ndarray:
    """Reference errors: dense per-triangle masks, XOR F, AND B, count (slow, exact).

    Parameters
    ----------
    world_vertices : (P, V, 3) float; part_ranges : (Q, 2) int; triangles : (T, 3) int.
    cams : CameraArrays or CameraRig (full resolution); obs : ObservationFrame.

    Returns
    -------
    (P, C) int64.
    """
    cs = _check_obs(as_camera_arrays(cams), obs)
    masks = reference_masks(world_vertices, part_ranges, triangles, cs, near)
    return dense_errors(masks, obs)


def silhouette_errors_naive(world_vertices, triangles, cams, obs: ObservationFrame) -> np.ndarray:
    """Baseline for benchmarks: numpy projection + cv2.fillConvexPoly per triangle, XOR, count.

    Not exact (cv2's own fill rule, no near plane): a timing baseline, not a reference.
    world_vertices (P, V, 3); triangles (T, 3) -> (P, C) int64.
    """
    import cv2

    from pfmocap.render.project import project_points

    cs = _check_obs(as_camera_arrays(cams), obs)
    uv, _ = project_points(world_vertices, cs)
    tri = np.asarray(triangles)
    P, C = uv.shape[:2]
    _, H, W = obs.fg.shape
    out = np.zeros((P, C), np.int64)
    fgu = obs.fg.view(np.uint8)
    bu = obs.block.view(np.uint8)
    mask = np.zeros((H, W), np.uint8)
    for p in range(P):
        for c in range(C):
            mask[:] = 0
            pts = np.round(uv[p, c] * 16).astype(np.int32)
            for tr in pts[tri]:
                cv2.fillConvexPoly(mask, tr, 1, lineType=cv2.LINE_8, shift=4)
            out[p, c] = int(np.count_nonzero(cv2.bitwise_xor(mask, fgu[c]) & bu[c]))
    return out

