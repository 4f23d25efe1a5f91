"""The colour appearance model of the body mesh: one HLS bitmask cluster per triangle (sec. 3.3).

Learned from the first pose estimate and refined during tracking: the estimate is rendered with
a z-buffer and the triangle index as colour (``pfmocap.render.zbuffer``); every visible
foreground pixel (inside the mesh silhouette and the foreground, both eroded so that border
pixels of mixed colour stay out, outside the static blocking layer) goes to its triangle
when the triangle faces that camera. Each triangle keeps a ring buffer of its colours; its
cluster is the box of their mean +- k sigma (:func:`colour.cluster_from_samples`). Triangles
with too few colours use the cluster of all colours of their convex part. Refinement adds
only colours close to the triangle's current mean, only when the caller says the estimate is
confident.

From the clusters, two lookup tables over the 32,768 colour voxels are rebuilt whenever the
model changes: ``part_lut`` (bit q set = the colour matches a cluster of part q) and
``human_lut`` (any part: the human appearance mask I_H).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from pfmocap.errors import ConfigError, ShapeError, check_array
from pfmocap.observe.appearance.colour import (
    HUE_COS,
    HUE_SIN,
    ClusterConfig,
    ColourConfig,
    cluster_from_samples,
    cluster_from_stats,
    cluster_stats,
    colour_group_labels,
    colour_groups,
    colour_masks,
    groups_of_labels,
    label_clusters,
    to_hls,
)

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AppearanceConfig:
    """Appearance model and weighting settings (defaults here only; TOML table ``[appearance]``).

    alpha, beta : eq. 2 weights of the shape term ``1 - NORM(e_S)`` and the appearance term
        ``NORM(c_A)``.
    max_samples : colours kept per triangle (ring buffer).
    min_samples : a triangle with fewer colours uses its part's cluster.
    facing_cos : a triangle learns from a camera when cos(normal, direction to the camera)
        exceeds this.
    erode_px : mesh silhouette and foreground are eroded by this many (full-resolution) pixels
        before learning (the tracker learns at ``likelihood.scale``: ceil(erode_px / scale) coarse pixels).
    min_overlap : a camera learns only when this fraction of the rendered estimate (outside
        the static blocking layer) is foreground; otherwise the person is taken as hidden
        there and the camera learns later.
    refine_every : refine the model every N tracked frames (0: never).
    refine_k_sigma : refinement adds colours within this many std of the triangle's mean.
    confident_error : refine only when the estimate's silhouette error is below this fraction
        of the foreground area.
    min_human_fraction : per camera and frame, if fewer than this fraction of the foreground
        pixels look human, the camera's image is not trusted for appearance (logged) and its
        observation falls back to shape only (e.g. a grayscale, black or saturated frame).
    gate_m, gate : spatial gate of the colour masks (``gate_m = 0``: off). A pixel's colour
        matches part q "nearby" when it lies within ``gate_m`` (metres, at the part's depth) of
        part q's projection in the previous frame's estimate
        (:func:`~pfmocap.observe.appearance.near_part_bits`). ``gate = "components"``: the
        person-coloured foreground (I_F AND I_H) is kept in the 8-connected blobs that hold such
        a nearby match, whole (:func:`~pfmocap.observe.appearance.components_touching`): the
        subject's limb that moved out of its gate stays, being connected to the body, while a
        second person's skin and trousers, cut off by their own non-human shirt, are blocked
        like non-human foreground. ``"parts"``: every pixel must match a nearby part (stricter:
        a limb that outran its gate is lost). Measured on both kitchens (README, "Layered
        observation model").
    colour, cluster : the lookup-table thresholds and the cluster box.
    """

    alpha: float = 0.7
    beta: float = 0.3
    max_samples: int = 64
    min_samples: int = 12
    facing_cos: float = 0.3
    erode_px: int = 2
    min_overlap: float = 0.6
    refine_every: int = 5
    refine_k_sigma: float = 2.0
    confident_error: float = 0.35
    min_human_fraction: float = 0.2
    gate_m: float = 0.3
    gate: Literal["components", "parts"] = "components"
    colour: ColourConfig = field(default_factory=ColourConfig)
    cluster: ClusterConfig = field(default_factory=ClusterConfig)

    def __post_init__(self):
        bad = []
        if self.alpha < 0 or self.beta < 0 or self.alpha + self.beta <= 0:
            bad.append("alpha, beta must be >= 0 with alpha + beta > 0")
        if self.max_samples < 1 or self.min_samples < 1:
            bad.append("max_samples, min_samples must be >= 1")
        if not -1 <= self.facing_cos < 1:
            bad.append("facing_cos must be in [-1, 1)")
        if self.erode_px < 0 or self.refine_every < 0:
            bad.append("erode_px, refine_every must be >= 0")
        if not 0 <= self.min_overlap <= 1 or not 0 <= self.min_human_fraction <= 1:
            bad.append("min_overlap, min_human_fraction must be in [0, 1]")
        if self.gate not in ("parts", "components"):
            bad.append(f"gate must be 'parts' or 'components', got {self.gate!r}")
        if not self.gate_m >= 0:
            bad.append("gate_m must be >= 0 (0: no spatial gate)")
        if not self.refine_k_sigma > 0 or not self.confident_error > 0:
            bad.append("refine_k_sigma, confident_error must be > 0")
        if bad:
            raise ConfigError("appearance: " + "; ".join(bad))


def part_lut_reference(clusters, tri_part, masks) -> np.ndarray:
    """Numpy reference of the part lookup table: (32768,) uint64, bit q = matches a cluster of part q.

    clusters (T, 3) uint32; tri_part (T,) int; masks (32768, 3) uint32 (``colour_masks``).
    """
    out = np.zeros(masks.shape[0], np.uint64)
    cl = np.asarray(clusters, np.uint32)
    for k in range(len(cl)):
        if not np.all(cl[k] != 0):
            continue
        hit = np.all((masks & cl[k]) != 0, axis=1)
        out[hit] |= np.uint64(1) << np.uint64(int(tri_part[k]))
    return out


def part_lut(clusters, tri_part, masks) -> np.ndarray:
    """(32768,) uint64 part lookup table (numba; equals :func:`part_lut_reference`).

    Parameters
    ----------
    clusters : (T, 3) uint32 per-triangle clusters (0 masks: no cluster).
    tri_part : (T,) int part index of each triangle, 0 <= q < 64.
    masks : (32768, 3) uint32 colour masks of every voxel.
    """
    from pfmocap.observe.appearance import _kernels

    cl = np.ascontiguousarray(check_array("clusters", clusters, (None, 3), "u"), dtype=np.uint32)
    tp = np.ascontiguousarray(check_array("tri_part", tri_part, (cl.shape[0],), "iu"), dtype=np.int64)
    if len(tp) and (tp.min() < 0 or tp.max() >= 64):
        raise ShapeError("tri_part: part indices must lie in [0, 64) (one bit per part)")
    m = np.ascontiguousarray(check_array("masks", masks, (None, 3), "u"), dtype=np.uint32)
    # distinct (cluster, part) pairs only: neighbouring triangles share clusters
    key = np.concatenate([cl.astype(np.uint64), tp[:, None].astype(np.uint64)], axis=1)
    key = np.unique(key, axis=0) if len(key) else key
    out = np.zeros(m.shape[0], np.uint64)
    _kernels.part_lut_kernel(np.ascontiguousarray(key[:, :3].astype(np.uint32)),
                             np.ascontiguousarray(key[:, 3].astype(np.int64)), m, out)
    return out


class AppearanceModel:
    """Per-triangle colour clusters of one body mesh, learned and refined from images.

    Parameters
    ----------
    triangles : (T, 3) int mesh triangles (outward winding); tri_part : (T,) int their parts.
    n_parts : Q (<= 64).
    config : AppearanceConfig.
    cameras : camera names (for the log).
    """

    def __init__(self, triangles, tri_part, n_parts: int, config: AppearanceConfig = AppearanceConfig(),
                 cameras=()):
        self.triangles = np.ascontiguousarray(check_array("triangles", triangles, (None, 3), "iu"), dtype=np.int64)
        T = len(self.triangles)
        self.tri_part = np.ascontiguousarray(check_array("tri_part", tri_part, (T,), "iu"), dtype=np.int64)
        if n_parts > 64:
            raise ShapeError(f"appearance: at most 64 parts (one bit each), got {n_parts}")
        self.n_parts = int(n_parts)
        self.config = config
        self.cameras = tuple(cameras)
        self.samples = np.zeros((T, config.max_samples, 3), np.uint8)
        self.count = np.zeros(T, np.int64)      # colours seen (ring buffer position = count % max)
        self.masks = colour_masks(config.colour)
        self.clusters = np.zeros((T, 3), np.uint32)
        self.part_lut = np.zeros(32768, np.uint64)
        self.human_lut = np.zeros(32768, bool)
        self.learned_cameras: set[int] = set()
        self.version = 0
        self._pidx = None

    @property
    def n_triangles(self) -> int:
        return len(self.triangles)

    @property
    def is_learned(self) -> bool:
        """Whether any colour has been learned."""
        return bool(self.count.any())

    def kept(self, t: int) -> np.ndarray:
        """The colours (n, 3) uint8 HLS currently kept for triangle t."""
        return self.samples[t, :min(int(self.count[t]), self.config.max_samples)]

    # ---- learning --------------------------------------------------------------------------
    def visible_colours(self, hls, ids, facing, fg, block, cams_ok, erode_px: int | None = None):
        """Per camera the (pixel triangle, HLS colour) pairs that may teach the model.

        hls (C, H, W, 3) uint8; ids (C, H, W) int32 (-1: no triangle); facing (C, T) bool;
        fg, block (C, H, W) bool; cams_ok (C,) bool; erode_px: the erosion of mesh silhouette
        and foreground (default ``config.erode_px``). Returns a list of (tri (N,), colours (N, 3)).
        """
        import cv2

        out = []
        C = ids.shape[0]
        erode_px = self.config.erode_px if erode_px is None else int(erode_px)
        k = 2 * erode_px + 1
        kernel = np.ones((k, k), np.uint8)
        for c in range(C):
            if not cams_ok[c]:
                out.append((np.zeros(0, np.int64), np.zeros((0, 3), np.uint8)))
                continue
            H, W = hls.shape[1:3]
            idc = ids[c, :H, :W]
            model = (idc >= 0).astype(np.uint8)
            good = fg[c, :H, :W].astype(np.uint8)
            if erode_px:
                model = cv2.erode(model, kernel)
                good = cv2.erode(good, kernel)
            sel = (model > 0) & (good > 0) & block[c, :H, :W]
            t = idc[sel].astype(np.int64)
            face = facing[c, t]
            out.append((t[face], hls[c, :H, :W][sel][face]))
        return out

    def add(self, tri, colours, only_close: bool = False) -> int:
        """Add colours (N, 3) uint8 HLS to triangles tri (N,) (ring buffers; at most
        ``max_samples`` per triangle per call, evenly strided). ``only_close``: keep only colours
        within ``refine_k_sigma`` std (floored by the cluster's ``min_half``) of the triangle's
        current mean (a triangle seen too little so far: its part's mean, as of the moment its
        colours are added, triangles in index order; a part never seen, e.g. hidden at the
        start: any colour). Returns how many were added.

        One numba pass over the triangles (``_kernels.add_colours_kernel``), equal to the
        per-triangle loop :func:`add_reference` bit for bit."""
        from pfmocap.observe.appearance import _kernels

        tri = np.asarray(tri, np.int64)
        col = np.ascontiguousarray(colours, np.uint8)
        if len(tri) == 0:
            return 0
        check_array("colours", col, (len(tri), 3), "u")
        if tri.min() < 0 or tri.max() >= self.n_triangles:
            raise ShapeError(f"tri: triangle indices must lie in [0, {self.n_triangles})")
        order = np.argsort(tri, kind="stable")
        starts, stops = _runs(tri[order])
        M = self.config.max_samples
        lengths = stops - starts
        rows = []
        for a, n in zip(starts, lengths):  # every colour, or M evenly strided ones of a long run
            rows.append(order[a:a + n] if n <= M else order[a + _strided(int(n), M)])
        gstart = np.zeros(len(starts) + 1, np.int64)
        gstart[1:] = np.cumsum(np.minimum(lengths, M))
        cfg = self.config
        return int(_kernels.add_colours_kernel(
            tri[order[starts]], np.concatenate(rows), gstart, col, self.samples, self.count, self.tri_part,
            *self._part_index, bool(only_close), cfg.min_samples, float(cfg.refine_k_sigma),
            float(cfg.cluster.min_half), cfg.colour.lum_low, cfg.colour.lum_high, cfg.colour.sat_low,
            HUE_SIN, HUE_COS))

    @property
    def _part_index(self) -> tuple[np.ndarray, np.ndarray]:
        """(part_tris (T,), part_start (Q + 1,)): the triangles of part q, in index order, are
        part_tris[part_start[q]:part_start[q + 1]]."""
        if self._pidx is None:
            tris = np.argsort(self.tri_part, kind="stable").astype(np.int64)
            start = np.searchsorted(self.tri_part[tris], np.arange(self.n_parts + 1)).astype(np.int64)
            self._pidx = (tris, start)
        return self._pidx

    def _part_kept(self, q: int) -> np.ndarray:
        tris = np.flatnonzero(self.tri_part == q)
        return np.concatenate([self.kept(t) for t in tris]) if len(tris) else np.zeros((0, 3), np.uint8)

    def rebuild(self) -> None:
        """Recompute every cluster and the lookup tables from the kept colours.

        A triangle with ``min_samples`` colours has its own cluster. The part's pooled colours
        are split into colour groups (``colour.colour_groups``: stripes, skin and sleeve of one
        part stay apart, outliers are dropped), one cluster each; a triangle seen too little
        takes the group cluster nearest to its own colours (the largest group without any).
        The part lookup table holds every triangle cluster and every group cluster of the part.
        The triangles' own clusters come from one batched kernel (``_kernels.colour_stats_kernel``),
        equal to the per-triangle loop :func:`clusters_reference` bit for bit.
        """
        clusters, extra_cl, extra_part = self._clusters()
        self.clusters = clusters
        all_cl = np.concatenate([clusters, np.array(extra_cl, np.uint32).reshape(-1, 3)])
        all_part = np.concatenate([self.tri_part, np.array(extra_part, np.int64)])
        self.part_lut = part_lut(all_cl, all_part, self.masks)
        self.human_lut = self.part_lut != 0
        self.version += 1

    def _clusters(self):
        """(clusters (T, 3) uint32, group clusters [(3,)], their parts [int]) of the kept colours."""
        from pfmocap.observe.appearance import _kernels

        cfg = self.config
        T = self.n_triangles
        clusters = np.zeros((T, 3), np.uint32)
        extra_cl, extra_part = [], []
        n = np.minimum(self.count, cfg.max_samples)
        own = np.flatnonzero(n >= cfg.min_samples)
        if len(own):
            mean = np.empty((len(own), 3))
            var = np.empty((len(own), 3))
            chrom = np.empty(len(own))
            cc = cfg.colour
            _kernels.colour_stats_kernel(np.ascontiguousarray(self.samples[own]), n[own], cc.lum_low, cc.lum_high,
                                         cc.sat_low, HUE_SIN, HUE_COS, mean, var, chrom)
            clusters[own] = cluster_from_stats(mean, var, chrom, cfg.cluster)
        # per triangle the mean of its kept colours (integer sums / n: exact, as a numpy mean)
        valid = np.arange(cfg.max_samples)[None] < n[:, None]
        sums = (self.samples.astype(np.int64) * valid[..., None]).sum(axis=1)
        tris_of, start = self._part_index
        for q in range(self.n_parts):
            tris = tris_of[start[q]:start[q + 1]]
            if not len(tris):
                continue
            pooled = self.samples[tris][valid[tris]]  # = concatenated kept(t), triangles in order
            if len(pooled) < cfg.min_samples:
                continue
            lab, K = colour_group_labels(pooled, cfg.colour, cfg.cluster)
            groups = groups_of_labels(lab, K, len(pooled), cfg.cluster)
            if not groups:
                continue
            order = np.array([lab[g[0]] for g in groups])  # the groups' labels, largest group first
            boxes, means = label_clusters(pooled, lab, K, cfg.colour, cfg.cluster)
            boxes, means = boxes[order], means[order]
            extra_cl += list(boxes)
            extra_part += [q] * len(boxes)
            low = tris[n[tris] < cfg.min_samples]
            j = np.zeros(len(low), np.int64)
            seen = n[low] > 0
            if seen.any():
                m = sums[low[seen]] / n[low[seen], None]
                j[seen] = np.argmin(np.abs(means[None] - m[:, None]).sum(axis=2), axis=1)
            clusters[low] = boxes[j]
        return clusters, extra_cl, extra_part

    def learn(self, frame_bgr, ids, facing, fg, block, frame: int = 0, confident: bool = True,
              initial: bool = False, cameras_ok=None, erode_px: int | None = None) -> dict:
        """Learn (``initial``) or refine from one frame; rebuilds the lookup tables if anything changed.

        Parameters
        ----------
        frame_bgr : (C, H, W, 3) uint8 camera images.
        ids : (C, Hm, Wm) int32 triangle index per pixel of the estimate (z-buffer; -1 none).
        facing : (C, T) bool triangle faces camera.
        fg : (C, Hm, Wm) bool foreground I_F; block : (C, Hm, Wm) bool static blocking layer.
        frame : frame number (for the log); confident : refine only when True.
        initial : accept any colour (the first pose); else only colours close to the mean.
        cameras_ok : (C,) bool cameras that may teach (default all; the others, e.g. with an
            untrustworthy image, are skipped without being reported as hidden).
        erode_px : erosion of mesh silhouette and foreground in these images' pixels (default
            ``config.erode_px``; the tracker passes it in coarse pixels at the likelihood's scale).

        Returns
        -------
        dict with ``added`` (colours), ``cameras`` (names that taught), ``hidden`` (names
        skipped because the person seemed hidden there).
        """
        img = np.asarray(frame_bgr)
        if img.ndim != 4 or img.shape[-1] != 3 or img.dtype != np.uint8:
            raise ShapeError(f"frame_bgr: expected (C, H, W, 3) uint8, got {img.shape} {img.dtype}")
        C = img.shape[0]
        ids = check_array("ids", ids, (C, None, None), "i")
        facing = check_array("facing", facing, (C, self.n_triangles), "b")
        H, W = img.shape[1:3]
        names = self.cameras or tuple(f"cam{c}" for c in range(C))
        if not confident and not initial:
            return {"added": 0, "cameras": (), "hidden": ()}
        hls = to_hls(img)
        cams_ok = np.zeros(C, bool)
        hidden = []
        allowed = np.ones(C, bool) if cameras_ok is None else check_array("cameras_ok", cameras_ok, (C,), "b")
        for c in range(C):
            if not allowed[c]:
                continue
            model = (ids[c, :H, :W] >= 0) & block[c, :H, :W]
            area = int(model.sum())
            overlap = float((model & fg[c, :H, :W]).sum()) / area if area else 0.0
            if area and overlap >= self.config.min_overlap:
                cams_ok[c] = True
            else:
                hidden.append(names[c])
        pairs = self.visible_colours(hls, ids, facing, fg, block, cams_ok, erode_px)
        added = 0
        taught = []
        for c, (t, col) in enumerate(pairs):
            k = self.add(t, col, only_close=not initial and self.is_learned)
            added += k
            if k:
                taught.append(names[c])
                if c not in self.learned_cameras:
                    self.learned_cameras.add(c)
                    if not initial or self.version:
                        log.info("appearance: camera %s taught the model first at frame %d", names[c], frame)
        if initial and hidden:
            log.warning("appearance: the person looks hidden in camera(s) %s at frame %d (estimate "
                        "overlaps the foreground < %.0f %%); they learn later", ", ".join(hidden), frame,
                        100 * self.config.min_overlap)
        if added:
            self.rebuild()
        return {"added": added, "cameras": tuple(taught), "hidden": tuple(hidden)}


    # ---- persistence (the tracker keeps it with its particle state, for resume) -------------
    def state(self) -> dict:
        """The learned colours as named arrays (:meth:`restore` takes them back)."""
        return {"samples": self.samples.copy(), "count": self.count.copy(),
                "learned": np.array(sorted(self.learned_cameras), np.int64)}

    def restore(self, state: dict) -> AppearanceModel:
        """Restore the colours of :meth:`state` (same mesh and ``max_samples``); rebuilds the tables."""
        samples = np.asarray(state["samples"])
        if samples.shape != self.samples.shape:
            raise ShapeError(f"appearance model of shape {samples.shape}, expected {self.samples.shape} "
                             "(another mesh or max_samples)")
        self.samples[:] = samples
        self.count[:] = np.asarray(state["count"])
        self.learned_cameras = {int(c) for c in np.asarray(state["learned"])}
        if self.is_learned:
            self.rebuild()
        return self


def _runs(sorted_keys) -> tuple[np.ndarray, np.ndarray]:
    """[start, stop) of the runs of equal values of a sorted (N,) array, N > 0."""
    starts = np.flatnonzero(np.r_[True, sorted_keys[1:] != sorted_keys[:-1]])
    return starts, np.r_[starts[1:], len(sorted_keys)]


_STRIDES: dict = {}


def _strided(n: int, m: int) -> np.ndarray:
    """The m evenly strided indices of n > m colours (``np.linspace(0, n - 1, m)`` rounded), memoized."""
    k = (n, m)
    if k not in _STRIDES:
        _STRIDES[k] = np.linspace(0, n - 1, m).round().astype(np.int64)
    return _STRIDES[k]


def add_reference(model: AppearanceModel, tri, colours, only_close: bool = False) -> int:
    """The per-triangle loop of :meth:`AppearanceModel.add` (numpy; the kernel's reference)."""
    tri = np.asarray(tri, np.int64)
    col = np.asarray(colours, np.uint8)
    if len(tri) == 0:
        return 0
    order = np.argsort(tri, kind="stable")
    tri, col = tri[order], col[order]
    starts, stops = _runs(tri)
    cfg = model.config
    M = cfg.max_samples
    added = 0
    for a, b in zip(starts, stops):
        t = int(tri[a])
        x = col[a:b]
        if len(x) > M:
            x = x[np.linspace(0, len(x) - 1, M).round().astype(int)]
        if only_close:
            ref = model.kept(t)
            if len(ref) < cfg.min_samples:
                ref = model._part_kept(int(model.tri_part[t]))
            if len(ref) >= cfg.min_samples:
                x = x[_close_reference(cfg, ref, x)]
        for row in x:
            model.samples[t, model.count[t] % M] = row
            model.count[t] += 1
            added += 1
    return added


def _close_reference(cfg: AppearanceConfig, kept, x) -> np.ndarray:
    """(n,) bool: colours x (n, 3) within refine_k_sigma std of the mean of ``kept``."""
    mean, cov, _ = cluster_stats(kept, cfg.colour)
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    half = np.maximum(cfg.refine_k_sigma * sd, cfg.cluster.min_half)
    xf = x.astype(float)
    ok = np.abs(xf[:, 1] - mean[1]) <= half[1]
    if np.isfinite(mean[2]):
        ok &= np.abs(xf[:, 2] - mean[2]) <= max(half[2], cfg.cluster.min_half)
    if np.isfinite(mean[0]):
        dh = np.abs((xf[:, 0] - mean[0] + 128.0) % 256.0 - 128.0)
        chrom = ((x[:, 2] >> 3) >= cfg.colour.sat_low)
        ok &= ~chrom | (dh <= half[0])
    return ok


def clusters_reference(model: AppearanceModel):
    """The per-triangle loop of :meth:`AppearanceModel.rebuild`'s clusters (numpy; the kernel's
    reference): (clusters (T, 3) uint32, group clusters [(3,)], their parts [int])."""
    cfg = model.config
    T = model.n_triangles
    clusters = np.zeros((T, 3), np.uint32)
    extra_cl, extra_part = [], []
    n = np.minimum(model.count, cfg.max_samples)
    for q in range(model.n_parts):
        tris = np.flatnonzero(model.tri_part == q)
        if not len(tris):
            continue
        pooled = model._part_kept(q)
        groups = colour_groups(pooled, cfg.colour, cfg.cluster) if len(pooled) >= cfg.min_samples else []
        boxes = [cluster_from_samples(pooled[g], cfg.colour, cfg.cluster) for g in groups]
        means = np.array([pooled[g].astype(float).mean(axis=0) for g in groups]) if groups else None
        extra_cl += boxes
        extra_part += [q] * len(boxes)
        for t in tris:
            if n[t] >= cfg.min_samples:
                clusters[t] = cluster_from_samples(model.kept(t), cfg.colour, cfg.cluster)
            elif boxes:
                own = model.kept(t)
                j = 0 if not len(own) else int(np.argmin(np.abs(means - own.astype(float).mean(axis=0)).sum(axis=1)))
                clusters[t] = boxes[j]
    return clusters, extra_cl, extra_part
