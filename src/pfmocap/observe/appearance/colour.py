"""HLS colour voxels and bitmask clusters (paper sec. 3.3).

The HLS colour space (OpenCV's full-range 8-bit HLS: hue 0..255 round the circle, luminance
and saturation 0..255) is split into 32 x 32 x 32 voxels (the top 5 bits of each channel),
voxel index ``h << 10 | l << 5 | s`` (32,768 colours). A colour cluster is 3 uint32
bitmasks (hue, luminance, saturation; bit i = voxel i of that channel is inside); a colour
matches when all three ANDs of its own channel masks with the cluster's are non-zero.

Hue and saturation mean little at very high or low luminance, and hue means little at low
saturation: the colour's own masks come from lookup tables (:func:`colour_masks`) that set
every hue / saturation bit there, so such a colour matches any hue / saturation of a cluster.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pfmocap.errors import ConfigError, ShapeError, check_array

N_VOXELS = 32 * 32 * 32
FULL = np.uint32(0xFFFFFFFF)


@dataclass(frozen=True)
class ColourConfig:
    """Thresholds of the colour lookup tables, in voxel units (0..31; 8 grey levels each).

    lum_low, lum_high : luminance voxels < lum_low or > lum_high have no hue and saturation.
    sat_low : saturation voxels < sat_low have no hue.
    """

    lum_low: int = 3
    lum_high: int = 28
    sat_low: int = 3

    def __post_init__(self):
        if not 0 <= self.lum_low <= self.lum_high <= 31 or not 0 <= self.sat_low <= 31:
            raise ConfigError("appearance.colour: need 0 <= lum_low <= lum_high <= 31 and 0 <= sat_low <= 31, "
                              f"got {self.lum_low}, {self.lum_high}, {self.sat_low}")


def to_hls(image) -> np.ndarray:
    """(..., H, W, 3) uint8 BGR image(s) -> same-shape uint8 HLS (H, L, S each 0..255)."""
    import cv2

    img = check_array("image", image, (None, None, 3), "u") if np.ndim(image) == 3 else \
        check_array("image", image, (None, None, None, 3), "u")
    if img.dtype != np.uint8:
        raise ShapeError(f"image: expected uint8 BGR, got {img.dtype}")
    if img.ndim == 3:
        return cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_BGR2HLS_FULL)
    return np.stack([cv2.cvtColor(np.ascontiguousarray(i), cv2.COLOR_BGR2HLS_FULL) for i in img])


def voxel_index(hls) -> np.ndarray:
    """(..., 3) uint8 HLS -> (...) uint16 voxel index ``h >> 3 << 10 | l >> 3 << 5 | s >> 3``."""
    a = np.asarray(hls)
    if a.shape[-1:] != (3,) or a.dtype != np.uint8:
        raise ShapeError(f"hls: expected (..., 3) uint8, got {a.shape} {a.dtype}")
    h = (a[..., 0] >> 3).astype(np.uint16)
    l = (a[..., 1] >> 3).astype(np.uint16)
    s = (a[..., 2] >> 3).astype(np.uint16)
    return (h << 10) | (l << 5) | s


def colour_masks(cfg: ColourConfig = ColourConfig()) -> np.ndarray:
    """The lookup table of every voxel's own channel masks: (32768, 3) uint32 (hue, lum, sat).

    Luminance: one bit. Saturation: one bit, all bits at extreme luminance. Hue: one bit, all
    bits at extreme luminance or low saturation.
    """
    idx = np.arange(N_VOXELS)
    h, l, s = idx >> 10, (idx >> 5) & 31, idx & 31
    one = np.uint32(1)
    out = np.empty((N_VOXELS, 3), np.uint32)
    extreme = (l < cfg.lum_low) | (l > cfg.lum_high)
    out[:, 0] = np.where(extreme | (s < cfg.sat_low), FULL, one << h.astype(np.uint32))
    out[:, 1] = one << l.astype(np.uint32)
    out[:, 2] = np.where(extreme, FULL, one << s.astype(np.uint32))
    out.setflags(write=False)
    return out


def matches(clusters, masks, idx) -> np.ndarray:
    """Does colour voxel ``idx`` lie in cluster k? Broadcast over ``clusters (..., 3)`` uint32 and
    ``idx (...)``: all three ANDs of the colour's masks (``masks`` from :func:`colour_masks`)
    with the cluster's are non-zero."""
    c = np.asarray(clusters, np.uint32)
    m = np.asarray(masks)[np.asarray(idx, np.int64)]
    return np.all((c & m) != 0, axis=-1)


def range_bits(lo: float, hi: float) -> np.uint32:
    """uint32 mask of the voxels (value >> 3) covering values lo..hi, clipped to 0..255."""
    a = int(np.clip(np.floor(lo), 0, 255)) >> 3
    b = int(np.clip(np.floor(hi), 0, 255)) >> 3
    m = 0
    for i in range(a, b + 1):
        m |= 1 << i
    return np.uint32(m)


def hue_bits(mean: float, half: float) -> np.uint32:
    """uint32 mask of the hue voxels covering mean +- half on the hue circle (0..256)."""
    if half >= 128:
        return FULL
    a = int(np.floor(mean - half)) >> 3
    b = int(np.floor(mean + half)) >> 3
    m = 0
    for i in range(a, b + 1):
        m |= 1 << (i % 32)
    return np.uint32(m)


@dataclass(frozen=True)
class ClusterConfig:
    """How a cluster's box is drawn round its colours.

    k_sigma : half width in standard deviations (the axis-aligned bounding box of the
        k-sigma ellipsoid of the colours' covariance: mean +- k sqrt(diag cov), i.e. from the
        mean and the eigenvalues / eigenvectors, as far as a box can hold it).
    min_half, max_half : smallest / largest half width in grey levels (sensor noise; one voxel
        = 8; the cap keeps a triangle of mixed colours from matching half the colour space).
    shading : the luminance box of a cluster that restricts hue (chromatic) holds its colours
        under any shading factor in [shading, 1 / shading]: [lo * shading, hi / shading] for
        its k-sigma box [lo, hi] (1: off). Shading (a limb turning to or from the light)
        scales a colour's RGB: its luminance scales, its hue stays (and, up to mid-grey, its
        saturation), so the principal axis of a surface's colours lies along luminance (paper
        sec. 3.3) and a box learned under one pose's light must reach further there; hue and
        saturation keep it from matching other colours. A cluster without hue (grey, dark or
        bright colours) keeps its k-sigma box: luminance is all that tells it apart.
    part_groups, min_group_fraction : a part's pooled colours (for its triangles seen too
        little) are split into at most ``part_groups`` colour groups (k-means), one box each;
        groups under ``min_group_fraction`` of the colours are outliers and dropped.
    min_chromatic : fraction of colours that must have a meaningful hue for the cluster to
        restrict hue (else every hue bit is set).
    """

    k_sigma: float = 2.5
    min_half: float = 6.0
    max_half: float = 16.0
    shading: float = 0.5
    min_chromatic: float = 0.5
    part_groups: int = 8
    min_group_fraction: float = 0.03

    def __post_init__(self):
        if not self.k_sigma > 0 or self.min_half < 0 or not 0 <= self.min_chromatic <= 1:
            raise ConfigError("appearance.cluster: need k_sigma > 0, min_half >= 0, 0 <= min_chromatic <= 1")
        if not 0 < self.shading <= 1:
            raise ConfigError(f"appearance.cluster: need 0 < shading <= 1, got {self.shading}")
        if self.max_half < self.min_half or self.part_groups < 1 or not 0 <= self.min_group_fraction < 1:
            raise ConfigError("appearance.cluster: need max_half >= min_half, part_groups >= 1, "
                              "0 <= min_group_fraction < 1")


#: sin / cos of the 256 hue values on their circle (the circular mean's terms)
HUE_SIN = np.sin(np.arange(256) * (2 * np.pi / 256.0))
HUE_COS = np.cos(np.arange(256) * (2 * np.pi / 256.0))
for _a in (HUE_SIN, HUE_COS):
    _a.setflags(write=False)


def hue_direction(counts) -> float:
    """The circular mean hue (0..256 circle) of a hue histogram ``counts (256,)`` int.

    atan2 of the sums of the counts' sines and cosines, each summed over the 256 hue values in
    order (one fixed order: the result is a function of the histogram alone, whatever order the
    colours came in, so a batched kernel reproduces it bit for bit)."""
    c = np.asarray(counts, np.float64)
    ss = float(np.cumsum(c * HUE_SIN)[-1])
    sc = float(np.cumsum(c * HUE_COS)[-1])
    return (math.atan2(ss, sc) * 256.0 / (2 * np.pi)) % 256.0


def circular_mean_hue(h) -> float:
    """Mean hue (0..256 circle) of integer hue values ``h (N,)`` in 0..255 (:func:`hue_direction`
    of their histogram)."""
    return hue_direction(np.bincount(np.asarray(h).astype(np.int64), minlength=256))


def int_mean_var(v) -> tuple[float, float]:
    """Mean and (biased) variance of integers ``v (N,)``, N > 0, from their exact integer sums:
    S1 / N and (N S2 - S1^2) / N^2, each rounded once (so equal in any summation order)."""
    a = np.asarray(v, np.int64)
    n = len(a)
    s1 = int(a.sum())
    s2 = int((a * a).sum())
    return s1 / n, float(n * s2 - s1 * s1) / float(n * n)


def hue_offsets(h, mh: float) -> np.ndarray:
    """The hues ``h (N,)`` unwrapped round the mean ``mh``: h + 256 k, k in {-1, 0, 1}, so that
    (h + 256 k) - mh lies in [-128, 128) (from ``u = h - mh + 128`` as computed in float64)."""
    hi = np.asarray(h, np.int64)
    u = hi - mh + 128.0
    return hi + 256 * np.where(u < 0, 1, np.where(u >= 256.0, -1, 0))


def cluster_stats(samples, ccfg: ColourConfig = ColourConfig()):
    """Mean (3,) and covariance (3, 3) of HLS ``samples (N, 3)`` (hue unwrapped round its circular
    mean) plus the chromatic fraction; hue / saturation statistics from the colours where
    they mean something (non-extreme luminance; and enough saturation for hue).

    Only the diagonal is filled (the boxes are axis-aligned; off-diagonal NaN). Exact integer
    arithmetic where the inputs are integers (:func:`int_mean_var`; the hue's circular mean by
    :func:`hue_direction`): the per-triangle reference of the batched kernel
    (``_kernels.colour_stats_kernel``), equal to it bit for bit.
    """
    x = check_array("samples", samples, (None, 3), "u").astype(np.int64)
    lv = x[:, 1] >> 3
    sv = x[:, 2] >> 3
    lum_ok = (lv >= ccfg.lum_low) & (lv <= ccfg.lum_high)
    chrom = lum_ok & (sv >= ccfg.sat_low)
    mean = np.full(3, np.nan)
    cov = np.full((3, 3), np.nan)
    if not len(x):
        return mean, cov, 0.0
    mean[1], cov[1, 1] = int_mean_var(x[:, 1])
    if lum_ok.any():
        mean[2], cov[2, 2] = int_mean_var(x[lum_ok, 2])
    if chrom.any():
        hc = x[chrom, 0]
        mh = circular_mean_hue(hc)
        mean[0] = mh
        cov[0, 0] = int_mean_var(hue_offsets(hc, mh))[1]
    return mean, cov, int(chrom.sum()) / len(x)


def _range_bits_v(lo, hi) -> np.ndarray:
    """Vectorized :func:`range_bits`: uint32 masks of the voxels covering lo..hi (arrays)."""
    a = np.clip(np.floor(lo), 0, 255).astype(np.int64) >> 3
    b = np.clip(np.floor(hi), 0, 255).astype(np.int64) >> 3
    m = ((np.int64(1) << (b + 1)) - 1) & ~((np.int64(1) << a) - 1)
    return np.where(b >= a, m, 0).astype(np.uint32)


def _hue_bits_v(mean, half) -> np.ndarray:
    """Vectorized :func:`hue_bits` (arrays of finite mean and half)."""
    wide = half >= 128
    safe = np.where(wide, 0.0, half)
    a = np.floor(mean - safe).astype(np.int64) >> 3
    b = np.floor(mean + safe).astype(np.int64) >> 3
    m = np.zeros(np.shape(mean), np.int64)
    for j in range(int(np.max(b - a, initial=-1)) + 1):  # bit (a + j) mod 32 for j = 0..b-a
        m |= np.where(j <= b - a, np.int64(1) << ((a + j) % 32), 0)
    return np.where(wide, np.int64(FULL), m).astype(np.uint32)


def cluster_from_stats(mean, var, chrom, cfg: ClusterConfig = ClusterConfig()) -> np.ndarray:
    """The clusters (K, 3) uint32 of K colour statistics: mean (K, 3), var (K, 3) (the covariance's
    diagonal; NaN where undefined) and the chromatic fraction chrom (K,) (:func:`cluster_stats`).

    Each channel's box is mean +- clip(k_sigma * std, min_half, max_half); hue only where at
    least ``min_chromatic`` of the colours have a hue (else all hue bits), and then the
    luminance box [lo, hi] widened to [lo * shading, hi / shading] (the colours under other
    shading, :class:`ClusterConfig`); saturation only from colours of non-extreme luminance
    (none: all bits). Elementwise: equal to :func:`cluster_box_reference` per row.
    """
    mean = np.asarray(mean, np.float64).reshape(-1, 3)
    var = np.asarray(var, np.float64).reshape(-1, 3)
    chrom = np.asarray(chrom, np.float64).reshape(-1)
    with np.errstate(invalid="ignore"):
        half = np.clip(cfg.k_sigma * np.sqrt(np.maximum(var, 0.0)), cfg.min_half, cfg.max_half)
    out = np.empty(mean.shape, np.uint32)
    ok0 = np.isfinite(mean[:, 0]) & ~(chrom < cfg.min_chromatic)
    lo, hi = mean[:, 1] - half[:, 1], mean[:, 1] + half[:, 1]
    shade = np.where(ok0, cfg.shading, 1.0)  # chromatic: its colours under other shading
    out[:, 1] = _range_bits_v(lo * shade, hi / shade)
    ok2 = np.isfinite(mean[:, 2])
    m2, h2 = np.where(ok2, mean[:, 2], 0.0), np.where(ok2, half[:, 2], 0.0)
    out[:, 2] = np.where(ok2, _range_bits_v(m2 - h2, m2 + h2), FULL)
    m0, h0 = np.where(ok0, mean[:, 0], 0.0), np.where(ok0, half[:, 0], 0.0)
    out[:, 0] = np.where(ok0, _hue_bits_v(m0, h0), FULL)
    return out


def cluster_from_samples(samples, ccfg: ColourConfig = ColourConfig(),
                         cfg: ClusterConfig = ClusterConfig()) -> np.ndarray:
    """The cluster (3,) uint32 (hue, lum, sat masks) of HLS colours ``samples (N, 3)`` uint8:
    :func:`cluster_from_stats` of their :func:`cluster_stats`. No samples: the empty cluster (0, 0, 0)."""
    x = np.asarray(samples)
    if len(x) == 0:
        return np.zeros(3, np.uint32)
    mean, cov, chrom = cluster_stats(x, ccfg)
    return cluster_from_stats(mean, np.diag(cov), chrom, cfg)[0]


def cluster_box_reference(mean, var, chrom, cfg: ClusterConfig = ClusterConfig()) -> np.ndarray:
    """Scalar reference of :func:`cluster_from_stats` for one statistic (mean (3,), var (3,), chrom)."""
    half = np.clip(cfg.k_sigma * np.sqrt(np.maximum(np.asarray(var, float), 0.0)), cfg.min_half, cfg.max_half)
    has_hue = bool(np.isfinite(mean[0])) and not chrom < cfg.min_chromatic
    lo, hi = mean[1] - half[1], mean[1] + half[1]
    if has_hue:
        lo, hi = lo * cfg.shading, hi / cfg.shading
    out = np.empty(3, np.uint32)
    out[1] = range_bits(lo, hi)
    out[2] = FULL if not np.isfinite(mean[2]) else range_bits(mean[2] - half[2], mean[2] + half[2])
    out[0] = hue_bits(mean[0], half[0]) if has_hue else FULL
    return out


def _hls_distance2(x, chrom, c, c_chrom) -> np.ndarray:
    """Squared distances (N, K) of HLS colours x (N, 3) to centres c (K, 3): luminance and
    saturation differences, and the hue difference round the circle where both have a hue."""
    dh = np.abs((x[:, None, 0] - c[None, :, 0] + 128.0) % 256.0 - 128.0)
    dh = np.where(chrom[:, None] & c_chrom[None], dh, 0.0)
    return dh ** 2 + (x[:, None, 1] - c[None, :, 1]) ** 2 + (x[:, None, 2] - c[None, :, 2]) ** 2


def colour_groups(samples, ccfg: ColourConfig = ColourConfig(), cfg: ClusterConfig = ClusterConfig(),
                  iterations: int = 12) -> list:
    """Split HLS colours ``samples (N, 3)`` into at most ``cfg.part_groups`` groups (k-means).

    Distances in grey levels: luminance, saturation, and hue round its circle where hue means
    something (non-extreme luminance and enough saturation, see :class:`ColourConfig`).
    Deterministic: farthest-point start, a new centre only for colours more than a box's width
    (``2 max_half``) from every centre so far. Returns index arrays, largest group first;
    groups under ``cfg.min_group_fraction`` of the colours are dropped (outliers: background
    pixels, mixed border colours). numba (``_kernels.colour_groups_kernel``), equal to
    :func:`colour_groups_reference` bit for bit.
    """
    lab, K = colour_group_labels(samples, ccfg, cfg, iterations)
    return groups_of_labels(lab, K, len(lab), cfg)


def colour_group_labels(samples, ccfg: ColourConfig = ColourConfig(), cfg: ClusterConfig = ClusterConfig(),
                        iterations: int = 12) -> tuple[np.ndarray, int]:
    """The k-means of :func:`colour_groups` before its groups are formed: labels (N,) int64 in
    0..K-1 and K (0 for no samples)."""
    from pfmocap.observe.appearance import _kernels

    x = np.ascontiguousarray(check_array("samples", samples, (None, 3), "u"), dtype=np.uint8)
    n = len(x)
    lab = np.zeros(n, np.int64)
    if n == 0:
        return lab, 0
    lv, sv = x[:, 1] >> 3, x[:, 2] >> 3
    chrom = (lv >= ccfg.lum_low) & (lv <= ccfg.lum_high) & (sv >= ccfg.sat_low)
    K = _kernels.colour_groups_kernel(x, chrom, int(cfg.part_groups), float((2 * cfg.max_half) ** 2), int(iterations),
                                      HUE_SIN, HUE_COS, lab)
    return lab, int(K)


def label_clusters(samples, labels, K: int, ccfg: ColourConfig = ColourConfig(),
                   cfg: ClusterConfig = ClusterConfig()) -> tuple[np.ndarray, np.ndarray]:
    """Per label k in 0..K-1 (each used) the cluster (K, 3) uint32 of the colours ``samples[labels == k]``
    (:func:`cluster_from_samples` of them, bit for bit) and their plain mean (K, 3) float64 (hue
    not circular, as ``samples[labels == k].astype(float).mean(axis=0)``)."""
    from pfmocap.observe.appearance import _kernels

    x = np.ascontiguousarray(check_array("samples", samples, (None, 3), "u"), dtype=np.uint8)
    lab = np.ascontiguousarray(check_array("labels", labels, (len(x),), "iu"), dtype=np.int64)
    mean = np.empty((K, 3))
    var = np.empty((K, 3))
    chrom = np.empty(K)
    _kernels.label_stats_kernel(x, lab, ccfg.lum_low, ccfg.lum_high, ccfg.sat_low, HUE_SIN, HUE_COS, mean, var, chrom)
    n = np.bincount(lab, minlength=K)
    plain = np.stack([np.bincount(lab, weights=x[:, a], minlength=K) for a in range(3)], axis=1) / n[:, None]
    return cluster_from_stats(mean, var, chrom, cfg), plain


def groups_of_labels(lab, K: int, n: int, cfg: ClusterConfig) -> list:
    """The index arrays of labels 0..K-1, those under ``min_group_fraction`` of n dropped, largest first."""
    groups = [np.flatnonzero(lab == j) for j in range(K)]
    groups = [g for g in groups if len(g) and len(g) >= cfg.min_group_fraction * n]
    return sorted(groups, key=len, reverse=True)


def colour_groups_reference(samples, ccfg: ColourConfig = ColourConfig(), cfg: ClusterConfig = ClusterConfig(),
                  iterations: int = 12) -> list:
    """numpy reference of :func:`colour_groups` (the k-means in numpy; equal bit for bit).

    Split HLS colours ``samples (N, 3)`` into at most ``cfg.part_groups`` groups (k-means).

    Distances in grey levels: luminance, saturation, and hue round its circle where hue means
    something (non-extreme luminance and enough saturation, see :class:`ColourConfig`).
    Deterministic: farthest-point start, a new centre only for colours more than a box's width
    (``2 max_half``) from every centre so far. Returns index arrays, largest group first;
    groups under ``cfg.min_group_fraction`` of the colours are dropped (outliers: background
    pixels, mixed border colours).
    """
    x = check_array("samples", samples, (None, 3), "u").astype(float)
    n = len(x)
    if n == 0:
        return []
    lv, sv = x[:, 1].astype(int) >> 3, x[:, 2].astype(int) >> 3
    chrom = (lv >= ccfg.lum_low) & (lv <= ccfg.lum_high) & (sv >= ccfg.sat_low)
    idx = [0]
    d = _hls_distance2(x, chrom, x[:1], chrom[:1])[:, 0]
    while len(idx) < cfg.part_groups:
        i = int(np.argmax(d))
        if d[i] <= (2 * cfg.max_half) ** 2:  # the rest lies within one (capped) box's width of a centre
            break
        idx.append(i)
        d = np.minimum(d, _hls_distance2(x, chrom, x[i:i + 1], chrom[i:i + 1])[:, 0])
    c, c_chrom = x[idx].copy(), chrom[idx].copy()
    lab = np.zeros(n, np.int64)
    for _ in range(iterations):
        lab = np.argmin(_hls_distance2(x, chrom, c, c_chrom), axis=1)
        new = c.copy()
        for j in range(len(c)):
            m = lab == j
            if not m.any():
                continue
            new[j, 1:] = x[m, 1:].mean(axis=0)
            mc = m & chrom
            c_chrom[j] = bool(mc.any())
            if mc.any():
                new[j, 0] = circular_mean_hue(x[mc, 0])
        if np.allclose(new, c):
            break
        c = new
    return groups_of_labels(lab, len(c), n, cfg)
