"""Colour learning over all triangles at once: the batched statistics, the vectorized boxes, the
add kernel and the batched rebuild equal the per-triangle numpy loops bit for bit."""

import numpy as np
import pytest

from pfmocap.errors import ShapeError
from pfmocap.observe.appearance import (
    AppearanceConfig,
    AppearanceModel,
    ClusterConfig,
    ColourConfig,
    _kernels,
)
from pfmocap.observe.appearance.colour import (
    HUE_COS,
    HUE_SIN,
    circular_mean_hue,
    cluster_box_reference,
    cluster_from_stats,
    cluster_stats,
    int_mean_var,
)
from pfmocap.observe.appearance.model import add_reference, clusters_reference


def _colour_sets(rng, T, M):
    """T sets of up to M HLS colours: narrow clusters (hue round the 0/255 seam too), greys,
    extreme luminance, single colours, exact repeats."""
    out = np.zeros((T, M, 3), np.uint8)
    n = rng.integers(1, M + 1, T)
    for t in range(T):
        kind = t % 5
        centre = rng.integers(0, 256, 3)
        spread = rng.integers(0, 30, 3)
        x = centre + rng.integers(-1, 2, (M, 3)) * rng.integers(0, 1 + spread, (M, 3))
        if kind == 1:
            x[:, 0] = rng.integers(-12, 12, M)  # hue across the seam
        elif kind == 2:
            x[:, 2] = rng.integers(0, 24, M)  # low saturation: no hue
        elif kind == 3:
            x[:, 1] = rng.choice([5, 250], M)  # extreme luminance
        elif kind == 4:
            x[:] = x[0]
        out[t] = np.mod(x, 256)
        out[t, :, 1:] = np.clip(x[:, 1:], 0, 255)
    return out, n.astype(np.int64)


def test_int_mean_var_and_circular_mean():
    rng = np.random.default_rng(0)
    v = rng.integers(0, 256, 41)
    m, var = int_mean_var(v)
    assert m == pytest.approx(v.mean(), abs=1e-12) and var == pytest.approx(v.var(), rel=1e-12)
    assert int_mean_var(np.full(7, 9)) == (9.0, 0.0)
    on_circle = lambda m: min(m, 256.0 - m)
    assert on_circle(circular_mean_hue(np.array([250, 6]))) == pytest.approx(0.0, abs=1e-9)
    assert circular_mean_hue(np.array([10, 20, 30])) == pytest.approx(20.0)
    # hue statistics unwrap round the seam: 250 and 6 are 12 apart
    mean, cov, chrom = cluster_stats(np.array([[250, 128, 200], [6, 128, 200]], np.uint8))
    assert on_circle(mean[0]) == pytest.approx(0.0, abs=1e-9) and cov[0, 0] == 36.0 and chrom == 1.0


@pytest.mark.parametrize("ccfg", [ColourConfig(), ColourConfig(lum_low=0, lum_high=31, sat_low=0),
                                  ColourConfig(lum_low=10, lum_high=20, sat_low=12)])
def test_stats_kernel_equals_cluster_stats(ccfg):
    rng = np.random.default_rng(1 + ccfg.sat_low)
    x, n = _colour_sets(rng, 300, 64)
    mean = np.empty((300, 3))
    var = np.empty((300, 3))
    chrom = np.empty(300)
    _kernels.colour_stats_kernel(x, n, ccfg.lum_low, ccfg.lum_high, ccfg.sat_low, HUE_SIN, HUE_COS, mean, var, chrom)
    for t in range(300):
        m, c, f = cluster_stats(x[t, :n[t]], ccfg)
        np.testing.assert_array_equal(mean[t], m)
        np.testing.assert_array_equal(var[t], np.diag(c))
        assert chrom[t] == f
    assert np.isfinite(mean[:, 0]).any()
    assert np.isnan(mean[:, 0]).any() == (ccfg.sat_low > 0)  # some sets without a hue


@pytest.mark.parametrize("cfg", [ClusterConfig(), ClusterConfig(min_half=0.0, max_half=200.0, min_chromatic=0.0),
                                 ClusterConfig(k_sigma=1.0, min_half=4.0, max_half=8.0)])
def test_vectorized_boxes_equal_the_scalar_boxes(cfg):
    """Random statistics and boundary cases (bounds on voxel edges, off the 0..255 range, the hue
    circle's seam, half widths of 128 and more, undefined hue / saturation)."""
    rng = np.random.default_rng(2)
    K = 600
    mean = rng.uniform(-20, 275, (K, 3))
    mean[::3] = np.round(mean[::3] / 8) * 8  # on voxel edges
    var = rng.choice([0.0, 1.0, 36.0, 64.0, 2500.0, 20000.0], (K, 3)) * rng.uniform(0.5, 1.5, (K, 3))
    var[::4] = (8 * rng.integers(0, 6, (len(var[::4]), 3)) / cfg.k_sigma) ** 2  # k sigma a whole voxel count
    mean[::7, 0] = np.nan
    mean[::11, 2] = np.nan
    mean[:, 0] = np.where(np.isfinite(mean[:, 0]), np.mod(mean[:, 0], 256), np.nan)
    var[np.isnan(mean)] = np.nan
    chrom = rng.uniform(0, 1, K)
    got = cluster_from_stats(mean, var, chrom, cfg)
    want = np.array([cluster_box_reference(mean[k], var[k], chrom[k], cfg) for k in range(K)])
    np.testing.assert_array_equal(got, want)
    assert (got[:, 0] == np.uint32(0xFFFFFFFF)).any() and (got[:, 0] != np.uint32(0xFFFFFFFF)).any()


def _models(rng, T=240, Q=6, cfg=None):
    cfg = AppearanceConfig(max_samples=16, min_samples=5) if cfg is None else cfg
    tri = rng.integers(0, 50, (T, 3))
    tri_part = np.sort(rng.integers(0, Q, T))
    tri_part[rng.permutation(T)[:30]] = rng.integers(0, Q, 30)  # a part's triangles not contiguous
    return AppearanceModel(tri, tri_part, Q, cfg), AppearanceModel(tri, tri_part, Q, cfg)


def _batch(rng, model, n, spread=12):
    """Colours for random triangles: each triangle's own base colour (its part's, off by a little),
    some far off (rejected when refining), some triangles with runs longer than max_samples."""
    t = rng.integers(0, model.n_triangles, n)
    t[: n // 5] = rng.integers(0, 8, n // 5)  # long runs
    base = (np.array([[37, 90, 150], [200, 140, 60], [3, 60, 200], [128, 20, 20], [250, 128, 128],
                      [90, 240, 90]])[model.tri_part[t] % 6])
    x = base + rng.integers(-spread, spread + 1, (n, 3))
    far = rng.random(n) < 0.2
    x[far] += rng.integers(40, 120, (int(far.sum()), 3))
    x[:, 0] %= 256
    return t, np.clip(x, 0, 255).astype(np.uint8)


def test_add_kernel_equals_the_per_triangle_loop():
    """A first learning then refinements: ring buffers wrap, triangles seen too little refine
    against their part's colours (which earlier triangles of the call changed), unseen parts take
    anything; every call adds the same colours in the same slots as the loop."""
    rng = np.random.default_rng(3)
    fast, ref = _models(rng)
    hidden = fast.tri_part == 5
    for step in range(6):
        t, x = _batch(rng, fast, 900 if step == 0 else 400)
        if step < 3:  # part 5 hidden at first: it learns later, from any colour
            keep = ~hidden[t]
            t, x = t[keep], x[keep]
        close = step > 0
        assert fast.add(t, x, only_close=close) == add_reference(ref, t, x, only_close=close)
        np.testing.assert_array_equal(fast.count, ref.count)
        np.testing.assert_array_equal(fast.samples, ref.samples)
    assert fast.count.max() > fast.config.max_samples  # wrapped
    assert (np.minimum(fast.count, 16) < fast.config.min_samples).any()  # part references used
    assert fast.add(np.zeros(0, np.int64), np.zeros((0, 3), np.uint8)) == 0
    with pytest.raises(ShapeError, match="tri"):
        fast.add(np.array([fast.n_triangles]), np.zeros((1, 3), np.uint8))


def test_batched_rebuild_equals_the_per_triangle_loop():
    rng = np.random.default_rng(4)
    for cfg in (AppearanceConfig(max_samples=16, min_samples=5),
                AppearanceConfig(max_samples=24, min_samples=12, cluster=ClusterConfig(part_groups=3))):
        model, _ = _models(rng, cfg=cfg)
        for step in range(3):
            t, x = _batch(rng, model, 1500 if step == 0 else 300, spread=20)
            seen = model.tri_part[t] != 4 if step == 0 else np.ones(len(t), bool)
            model.add(t[seen], x[seen], only_close=step > 0)
            model.rebuild()
            clusters, extra, parts = clusters_reference(model)
            np.testing.assert_array_equal(model.clusters, clusters)
            got = model._clusters()
            np.testing.assert_array_equal(np.array(got[1]).reshape(-1, 3), np.array(extra).reshape(-1, 3))
            assert got[2] == parts
        n = np.minimum(model.count, cfg.max_samples)
        assert (n >= cfg.min_samples).any() and ((n > 0) & (n < cfg.min_samples)).any() and (n == 0).any()


@pytest.mark.parametrize("cfg", [ClusterConfig(), ClusterConfig(part_groups=3, max_half=8.0),
                                 ClusterConfig(part_groups=1), ClusterConfig(part_groups=12, min_group_fraction=0.0)])
def test_colour_groups_kernel_equals_the_numpy_k_means(cfg):
    """Mixtures of colour blobs (hue across the seam, greys, extreme luminance, outliers, repeats):
    the numba k-means gives the numpy reference's groups, index for index."""
    from pfmocap.observe.appearance.colour import colour_groups, colour_groups_reference

    rng = np.random.default_rng(7 + cfg.part_groups)
    for trial in range(40):
        k = rng.integers(1, 6)
        centres = rng.integers(0, 256, (k, 3))
        centres[0, 0] = 252 if trial % 2 else centres[0, 0]
        n = rng.integers(1, 400)
        x = centres[rng.integers(0, k, n)] + rng.integers(-10, 11, (n, 3))
        x[rng.random(n) < 0.05] = rng.integers(0, 256, 3)
        if trial % 7 == 0:
            x[:, 2] = rng.integers(0, 20, n)  # no hue
        x[:, 0] %= 256
        x = np.clip(x, 0, 255).astype(np.uint8)
        for its in (12, 0, 1):
            got = colour_groups(x, cfg=cfg, iterations=its)
            want = colour_groups_reference(x, cfg=cfg, iterations=its)
            assert len(got) == len(want)
            for g, w in zip(got, want):
                np.testing.assert_array_equal(g, w)
    assert colour_groups(np.zeros((0, 3), np.uint8)) == []


def test_label_clusters_equal_each_groups_cluster():
    from pfmocap.observe.appearance.colour import (
        cluster_from_samples,
        colour_group_labels,
        label_clusters,
    )

    rng = np.random.default_rng(8)
    x, n = _colour_sets(rng, 12, 40)
    pooled = np.concatenate([x[t, :n[t]] for t in range(12)])
    lab, K = colour_group_labels(pooled)
    assert K > 1
    boxes, means = label_clusters(pooled, lab, K)
    for k in range(K):
        np.testing.assert_array_equal(boxes[k], cluster_from_samples(pooled[lab == k]))
        np.testing.assert_array_equal(means[k], pooled[lab == k].astype(float).mean(axis=0))
