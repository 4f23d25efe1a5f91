"""Appearance model (HLS bitmask clusters, lookup tables, c_A, blocking equations): every kernel
against a numpy reference, and invariants on rendered scenes."""

import logging

import numpy as np
import pytest

from pfmocap.errors import ConfigError, ShapeError
from pfmocap.observe import BlockingLayer, silhouette_errors
from pfmocap.observe.appearance import (
    AppearanceConfig,
    AppearanceFrame,
    AppearanceModel,
    ClusterConfig,
    ColourConfig,
    appearance_errors,
    appearance_errors_reference,
    cluster_from_samples,
    colour_masks,
    frame_problem,
    human_and_part_bits,
    match_bits_reference,
    matches,
    part_lut,
    part_lut_reference,
    to_hls,
    voxel_index,
)
from pfmocap.observe.appearance.colour import hue_bits, range_bits
from pfmocap.observe.appearance.likelihood import _pack_bits
from pfmocap.render.reference import triangle_parts
from pfmocap.render.spans import PartTopology
from pfmocap.render.synthetic import random_poses, ring_rig, standin_body
from pfmocap.render.zbuffer import facing_cameras, render_triangle_ids

SIZE = (120, 96)


@pytest.fixture(scope="module")
def body():
    return standin_body(n_ring=6)


@pytest.fixture(scope="module")
def cams():
    return ring_rig(3, size=SIZE, focal=150.0, rng=np.random.default_rng(5))


def test_colour_masks_mask_hue_and_saturation():
    cfg = ColourConfig()
    m = colour_masks(cfg)
    idx = np.arange(32768)
    h, l, s = idx >> 10, (idx >> 5) & 31, idx & 31
    full = np.uint32(0xFFFFFFFF)
    assert np.all(m[:, 1] == (np.uint32(1) << l.astype(np.uint32)))
    extreme = (l < cfg.lum_low) | (l > cfg.lum_high)
    assert np.all(m[extreme, 0] == full) and np.all(m[extreme, 2] == full)
    grey = ~extreme & (s < cfg.sat_low)
    assert np.all(m[grey, 0] == full) and np.all(m[grey, 2] == (np.uint32(1) << s[grey].astype(np.uint32)))
    chrom = ~extreme & ~grey
    assert np.all(m[chrom, 0] == (np.uint32(1) << h[chrom].astype(np.uint32)))


def test_cluster_contains_its_colours_and_not_others():
    rng = np.random.default_rng(0)
    for mean_h in (10.0, 128.0, 250.0):  # 250 and 10: hue wraps round the circle
        x = np.stack([(mean_h + rng.normal(0, 4, 400)) % 256, rng.normal(120, 10, 400),
                      rng.normal(150, 12, 400)], axis=1).clip(0, 255).astype(np.uint8)
        cl = cluster_from_samples(x, cfg=ClusterConfig(max_half=255.0, shading=1.0))  # the k-sigma box, uncapped
        m = colour_masks()
        from pfmocap.observe.appearance import voxel_index

        assert matches(cl, m, voxel_index(x)).mean() > 0.95
        other = x.copy()
        other[:, 0] = (other[:, 0].astype(int) + 128) % 256
        assert matches(cl, m, voxel_index(other)).mean() < 0.02
        darker = x.copy()
        darker[:, 1] = 40
        assert matches(cl, m, voxel_index(darker)).mean() < 0.02
    grey = np.stack([rng.integers(0, 256, 200), rng.normal(128, 5, 200), rng.integers(0, 10, 200)],
                    axis=1).clip(0, 255).astype(np.uint8)
    assert cluster_from_samples(grey)[0] == np.uint32(0xFFFFFFFF)  # no hue from achromatic colours
    assert np.all(cluster_from_samples(np.zeros((0, 3), np.uint8)) == 0)
    assert hue_bits(2.0, 5.0) == np.uint32(1 | (1 << 31))  # -3..7 wraps: voxels 31 and 0


def test_part_lut_kernel_equals_reference():
    rng = np.random.default_rng(1)
    T = 60
    cl = rng.integers(0, 2**32, (T, 3), dtype=np.uint64).astype(np.uint32)
    cl &= rng.integers(0, 2**32, (T, 3), dtype=np.uint64).astype(np.uint32)  # sparser masks
    cl[5] = 0
    tp = rng.integers(0, 40, T)
    m = colour_masks()
    fast = part_lut(cl, tp, m)
    ref = part_lut_reference(cl, tp, m)
    assert np.array_equal(fast, ref)
    assert fast.any() and not fast.all()
    with pytest.raises(ShapeError):
        part_lut(cl, np.full(T, 64), m)


def test_match_bits_kernel_equals_reference():
    rng = np.random.default_rng(2)
    C, H, W, Q = 2, 7, 150, 5
    pb = rng.integers(0, 2**Q, (C, H, W)).astype(np.uint64)
    valid = rng.random((C, H, W)) < 0.6
    assert np.array_equal(_pack_bits(pb, valid, Q), match_bits_reference(pb, valid, Q))


def _random_frame(rng, body, cams, Q, scale=1):
    W, H = SIZE
    C = cams.n
    fg = np.zeros((C, H, W), bool)
    fg[:, 10:80, 30:90] = True
    fg ^= rng.random((C, H, W)) < 0.05
    block = rng.random((C, H, W)) > 0.1
    pb = rng.integers(0, 2**Q, (C, H, W)).astype(np.uint64) & rng.integers(0, 2**Q, (C, H, W)).astype(np.uint64)
    return AppearanceFrame.build(fg, block, pb, Q, scale)


@pytest.mark.parametrize("scale", [1, 2])
def test_appearance_errors_equal_reference_and_silhouette(body, cams, scale):
    v, pr, tri = body
    rng = np.random.default_rng(3 + scale)
    Q = len(pr)
    frame = _random_frame(rng, body, cams, Q, scale)
    poses = random_poses(rng, v, pr, 6, sigma_rot=0.3, sigma_root=0.15)
    topo = PartTopology.build(tri, pr, len(v))
    fast = appearance_errors(poses, pr, cams, frame, topology=topo)
    ref = appearance_errors_reference(poses, pr, tri, cams, frame)
    assert np.array_equal(fast, ref)
    assert np.array_equal(fast[..., 0], silhouette_errors(poses, pr, cams, frame.obs, topology=topo))
    assert np.all(fast[..., 1] > 0) and np.all(fast[..., 1] <= frame.count_a)


def test_use_flags_switch_a_camera_off(body, cams):
    v, pr, tri = body
    rng = np.random.default_rng(9)
    Q = len(pr)
    fr = _random_frame(rng, body, cams, Q)
    off = AppearanceFrame.build(fr.obs.fg, fr.obs.block, np.full(fr.obs.fg.shape, 2**Q - 1, np.uint64), Q,
                                use=np.array([True, False, True]))
    e = appearance_errors(v[None], pr, cams, off, triangles=tri)
    assert e[0, 1, 1] == 0 and off.count_a[1] == 0 and e[0, 0, 1] > 0


def test_blocking_equations_literal():
    rng = np.random.default_rng(4)
    C, H, W = 2, 30, 40
    names = ("a", "b")
    poly = np.array([[5.0, 5], [30, 5], [30, 20], [5, 20]])
    bl = BlockingLayer.static(names, [(W, H)] * C, [("a", poly)])
    I_F = rng.random((C, H, W)) < 0.5
    I_H = rng.random((C, H, W)) < 0.5
    I_B = bl.mask
    new, fgp = bl.with_human(I_F, I_H)
    Fp = I_F & I_H                                   # eq. 5
    Bp = I_B & ~(I_F & ~Fp)                          # eq. 6 (DIFF = A and not B)
    Bpp = Bp | Fp                                    # eq. 7
    assert np.array_equal(fgp, Fp)
    assert np.array_equal(new.mask, Bpp)
    assert [n for n, _ in new.layers] == ["static", "nonhuman"]
    assert np.array_equal(new.without("nonhuman").mask, I_B | Fp)


def _paint(zb, tri_part, palette, background):
    """A BGR image per camera: each pixel the colour of the part its triangle belongs to."""
    ids = zb.ids
    img = np.broadcast_to(np.asarray(background, np.uint8), ids.shape + (3,)).copy()
    m = ids >= 0
    img[m] = palette[tri_part[ids[m]]]
    return img


def _palette(Q, rng):
    import cv2

    hls = np.stack([np.linspace(0, 240, Q).astype(np.uint8), np.full(Q, 120, np.uint8), np.full(Q, 200, np.uint8)],
                   axis=1)[None]
    return cv2.cvtColor(hls, cv2.COLOR_HLS2BGR_FULL)[0]


def test_model_learns_rendered_colours(body, cams, caplog):
    v, pr, tri = body
    Q = len(pr)
    rng = np.random.default_rng(6)
    tpart = triangle_parts(tri, pr)
    palette = _palette(Q, rng)
    zb = render_triangle_ids(v, pr, tri, cams)
    img = _paint(zb, tpart, palette, (90, 90, 90))
    noise = rng.normal(0, 2, img.shape)
    img = np.clip(img + noise, 0, 255).astype(np.uint8)
    fg = zb.mask.copy()
    block = np.ones_like(fg)
    fg[2] = False  # the person is hidden in camera 2: it must not teach, and is logged
    model = AppearanceModel(tri, tpart, Q, AppearanceConfig(erode_px=0), cameras=("c0", "c1", "c2"))
    face = facing_cameras(v, tri, cams, model.config.facing_cos)
    with caplog.at_level(logging.WARNING):
        info = model.learn(img, zb.ids, face, fg, block, frame=0, initial=True)
    assert info["hidden"] == ("c2",) and "c2" in caplog.text and "learn later" in caplog.text
    assert set(info["cameras"]) == {"c0", "c1"}
    human, bits = human_and_part_bits(img, model)
    body_px = zb.mask[:2]
    assert human[:2][body_px].mean() > 0.95
    assert human[:2][~body_px].mean() < 0.01         # grey background is not human
    # a pixel's part bit holds for the part that drew it
    q = tpart[zb.ids[:2][body_px]]
    assert (((bits[:2][body_px] >> q.astype(np.uint64)) & np.uint64(1)) == 1).mean() > 0.9
    # later, camera 2 teaches when the person is visible there
    n0 = model.count.sum()
    with caplog.at_level(logging.INFO):
        info2 = model.learn(img, zb.ids, face, zb.mask, block, frame=7, confident=True)
    assert "c2" in info2["cameras"] and model.count.sum() > n0
    # refinement keeps only colours close to the mean: a repainted body teaches nothing
    red = _paint(zb, np.zeros_like(tpart), np.array([[0, 0, 255]], np.uint8), (90, 90, 90))
    assert model.learn(red, zb.ids, face, zb.mask, block, frame=8, confident=True)["added"] == 0
    assert model.learn(img, zb.ids, face, zb.mask, block, frame=9, confident=False)["added"] == 0


def test_c_a_prefers_the_true_pose(body, cams):
    v, pr, tri = body
    Q = len(pr)
    rng = np.random.default_rng(7)
    tpart = triangle_parts(tri, pr)
    zb = render_triangle_ids(v, pr, tri, cams)
    img = _paint(zb, tpart, _palette(Q, rng), (90, 90, 90))
    model = AppearanceModel(tri, tpart, Q, AppearanceConfig(erode_px=0))
    model.learn(img, zb.ids, facing_cameras(v, tri, cams, 0.3), zb.mask, np.ones_like(zb.mask), initial=True)
    _, bits = human_and_part_bits(img, model)
    frame = AppearanceFrame.build(zb.mask, np.ones_like(zb.mask), bits, Q)
    poses = np.concatenate([v[None], random_poses(rng, v, pr, 20, sigma_rot=0.2, sigma_root=0.05)])
    e = appearance_errors(poses, pr, cams, frame, triangles=tri).sum(axis=1)
    assert e[0, 1] >= e[1:, 1].max()
    assert e[0, 1] > 0.9 * frame.count_a.sum()


def test_human_and_part_bits_kernel_equals_the_numpy_reference():
    """The fused voxel-index + lookup kernel == part_lut[voxel_index(to_hls(images))] on every
    pixel (a lookup table with empty voxels; stacked images and one image)."""
    from types import SimpleNamespace

    from pfmocap.observe.appearance.likelihood import human_and_part_bits_reference

    rng = np.random.default_rng(12)
    lut = rng.integers(0, 2**63, 32768, dtype=np.int64).astype(np.uint64) << np.uint64(1)
    lut[rng.random(32768) < 0.6] = 0
    model = SimpleNamespace(part_lut=lut)
    for shape in [(3, 37, 53, 3), (1, 1, 1, 3), (45, 61, 3)]:
        img = rng.integers(0, 256, shape).astype(np.uint8)
        human, bits = human_and_part_bits(img, model)
        rh, rb = human_and_part_bits_reference(img, model)
        assert bits.dtype == np.uint64 and human.dtype == bool and bits.shape == shape[:-1]
        np.testing.assert_array_equal(bits, rb)
        np.testing.assert_array_equal(human, rh)
    assert human.any() and not human.all()


def test_gate_by_components_equals_the_numpy_reference():
    """The gate's per-pixel kernels == the numpy expressions: blobs of matching colour that touch a
    near-part match keep their bits, the rest is 0; human = bits kept != 0."""
    from pfmocap.observe.appearance import gate_by_components
    from pfmocap.observe.appearance.likelihood import gate_by_components_reference

    rng = np.random.default_rng(13)
    for shape in [(3, 40, 57), (1, 1, 1), (2, 90, 130)]:
        bits = rng.integers(0, 2**62, shape, dtype=np.int64).astype(np.uint64)
        bits[rng.random(shape) < 0.5] = 0
        near = (rng.integers(0, 2**62, shape, dtype=np.int64).astype(np.uint64)) * (rng.random(shape) < 0.05)
        fg = rng.random(shape) < 0.7
        out, human = gate_by_components(fg, bits, near)
        ref, rh = gate_by_components_reference(fg, bits, near)
        assert out.dtype == np.uint64 and human.dtype == bool
        np.testing.assert_array_equal(out, ref)
        np.testing.assert_array_equal(human, rh)
    assert 0 < human.sum() < (bits != 0).sum()  # some blobs kept, some dropped


def test_frame_problems():
    rng = np.random.default_rng(0)
    col = rng.integers(0, 256, (40, 50, 3), dtype=np.uint8)
    assert frame_problem(col) is None
    assert frame_problem(np.repeat(col[..., :1], 3, axis=2)) == "grayscale"
    assert frame_problem(np.zeros((40, 50, 3), np.uint8) + rng.integers(0, 3, (40, 50, 3)).astype(np.uint8)) == "black"
    assert frame_problem(np.full((40, 50, 3), 255, np.uint8) - rng.integers(0, 3, (40, 50, 3)).astype(np.uint8)) \
        == "saturated"


def test_frame_problem_shortcuts_give_the_percentile_answers():
    """The counting shortcuts of frame_problem decide exactly as np.percentile, also at the edge:
    near 1 % bright / 5 % dark pixels, values at the thresholds, tiny images."""
    from pfmocap.observe.appearance.likelihood import _percentile_above, _percentile_below

    rng = np.random.default_rng(5)
    for n in (1, 2, 3, 7, 20, 99, 100, 101, 333, 20172):
        for frac in (0.0, 0.005, 0.009, 0.01, 0.011, 0.02, 0.04, 0.05, 0.06, 0.5, 1.0):
            for lo, hi in ((0, 16), (15, 17), (247, 249), (240, 256), (0, 256)):
                x = rng.integers(lo, hi, n).astype(np.int16)
                m = rng.random(n) < frac
                x[m] = rng.integers(0, 256, int(m.sum()))
                for t in (15, 16, 17, 246, 247, 248):
                    assert _percentile_below(x, 99, t) == bool(np.percentile(x, 99) < t)
                    assert _percentile_above(x, 5, t) == bool(np.percentile(x, 5) > t)

    def old(img):  # the per-pixel rule as first written (np.percentile of the channel max / min)
        sub = img[::4, ::4].astype(np.int16)
        if np.percentile(sub.max(axis=2), 99) < 16:
            return "black"
        if np.percentile(sub.min(axis=2), 5) > 247:
            return "saturated"
        if np.array_equal(sub[..., 0], sub[..., 1]) and np.array_equal(sub[..., 1], sub[..., 2]):
            return "grayscale"
        return None

    for frac in (0.0, 0.008, 0.01, 0.012, 0.03, 0.05, 0.07, 1.0):
        for base in (5, 15, 16, 247, 248, 252):
            img = np.full((81, 97, 3), base, np.uint8) + rng.integers(0, 2, (81, 97, 3)).astype(np.uint8)
            m = rng.random((81, 97)) < frac
            img[m] = rng.integers(0, 256, (int(m.sum()), 3))
            assert frame_problem(img) == old(img), (frac, base)


def test_config_and_input_errors(body):
    _, pr, tri = body
    with pytest.raises(ConfigError):
        AppearanceConfig(alpha=-1)
    with pytest.raises(ConfigError):
        ColourConfig(lum_low=30, lum_high=3)
    with pytest.raises(ShapeError):
        to_hls(np.zeros((4, 4, 3), np.uint16))
    model = AppearanceModel(tri, triangle_parts(tri, pr), len(pr))
    with pytest.raises(ShapeError):
        model.learn(np.zeros((2, 4, 4), np.uint8), np.zeros((2, 4, 4), np.int32), np.zeros((2, len(tri)), bool),
                    np.zeros((2, 4, 4), bool), np.zeros((2, 4, 4), bool), initial=True)


def test_colour_groups_split_stripes_and_drop_outliers():
    from pfmocap.observe.appearance.colour import colour_groups

    rng = np.random.default_rng(3)
    purple = np.clip(rng.normal((190, 90, 150), 3, (300, 3)), 0, 255).astype(np.uint8)
    skin = np.clip(rng.normal((20, 150, 120), 3, (200, 3)), 0, 255).astype(np.uint8)
    stray = np.array([[90, 200, 200]] * 10, np.uint8)  # 2 %: background pixels learned by mistake
    x = np.concatenate([purple, skin, stray])
    groups = colour_groups(x, cfg=ClusterConfig(part_groups=4, min_group_fraction=0.05))
    assert [len(g) for g in groups] == [300, 200]
    assert set(groups[0]) == set(range(300)) and set(groups[1]) == set(range(300, 500))
    # the group boxes leave the stray colour out and hold far fewer colours than one box of all
    masks = colour_masks()
    wide = cluster_from_samples(x, cfg=ClusterConfig(max_half=255.0))
    boxes = [cluster_from_samples(x[g]) for g in groups]
    stray_v = voxel_index(stray[:1])
    assert not any(matches(b, masks, stray_v)[0] for b in boxes)
    every = np.arange(32768)
    assert matches(wide, masks, every).sum() > sum(matches(b, masks, every).sum() for b in boxes)


def test_cluster_half_width_is_capped():
    rng = np.random.default_rng(4)
    x = np.clip(rng.normal((100, 128, 128), 40, (400, 3)), 0, 255).astype(np.uint8)
    cl = cluster_from_samples(x, cfg=ClusterConfig(max_half=16.0, shading=1.0))
    assert all(int(m).bit_count() <= 5 for m in cl)  # 2 x 16 grey levels span at most 5 voxels of 8
    assert int(cluster_from_samples(x, cfg=ClusterConfig(max_half=255.0))[1]).bit_count() > 20
    # a chromatic cluster's luminance box: [lo * shading, hi / shading] of its capped box
    lo, hi = x[:, 1].mean() - 16.0, x[:, 1].mean() + 16.0
    cl = cluster_from_samples(x, cfg=ClusterConfig(max_half=16.0, shading=0.5))
    assert cl[1] == range_bits(0.5 * lo, hi / 0.5)
    assert int(cl[0]).bit_count() <= 5 and int(cl[2]).bit_count() <= 5  # hue and saturation as before
    # without hue (low saturation: grey) luminance keeps its box: it is all that tells grey apart
    grey = x.copy()
    grey[:, 2] = 10
    assert np.array_equal(cluster_from_samples(grey, cfg=ClusterConfig(max_half=16.0, shading=0.5)),
                          cluster_from_samples(grey, cfg=ClusterConfig(max_half=16.0, shading=1.0)))
    with pytest.raises(ConfigError, match="shading"):
        ClusterConfig(shading=0.0)


def test_chromatic_cluster_holds_its_colour_under_other_shading():
    """Shading scales a surface's RGB: hue (and up to mid-grey saturation) stay, luminance scales.
    A part learned in shade matches its colour lit (up to 1 / shading brighter), not another hue
    at that luminance, and not its colour much brighter than 1 / shading."""
    import cv2

    rng = np.random.default_rng(5)
    albedo = np.array([60.0, 90.0, 170.0])  # BGR skin-like

    def shaded(k, n):
        bgr = np.clip(albedo[None] * np.asarray(k)[:, None] + rng.normal(0, 2, (n, 3)), 0, 255)
        return cv2.cvtColor(bgr.astype(np.uint8)[None], cv2.COLOR_BGR2HLS_FULL)[0]

    seen = shaded(np.full(400, 0.45), 400)  # the first pose: in shade
    lit = shaded(np.full(200, 0.8), 200)    # the limb turned into the light
    masks = colour_masks()
    flat = cluster_from_samples(seen, cfg=ClusterConfig(shading=1.0))
    wide = cluster_from_samples(seen)
    assert matches(flat, masks, voxel_index(lit)).mean() < 0.05
    assert matches(wide, masks, voxel_index(lit)).mean() > 0.95
    assert matches(wide, masks, voxel_index(seen)).mean() > 0.95
    other_hue = lit.copy()
    other_hue[:, 0] = (other_hue[:, 0].astype(int) + 64) % 256
    assert matches(wide, masks, voxel_index(other_hue)).mean() < 0.02
    assert matches(wide, masks, voxel_index(shaded(np.full(200, 1.4), 200))).mean() < 0.05


def test_near_part_bits_cover_each_part_grown_by_the_margin(body, cams):
    """Bit q covers part q's raster and reaches margin x focal / depth pixels beyond it, not much
    further; a part behind the camera sets nothing; a larger margin covers a superset."""
    import cv2

    from pfmocap.observe.appearance import near_part_bits
    from pfmocap.render.project import project_points
    from pfmocap.render.reference import rasterize_triangles

    v, pr, tri = body
    W, H = SIZE
    shape = (cams.n, H, W)
    small = near_part_bits(v, pr, cams, 0.05, shape)
    big = near_part_bits(v, pr, cams, 0.15, shape)
    assert np.all(small & ~big == 0)
    uv, z = project_points(v[None], cams)
    tpart = triangle_parts(tri, pr)
    checked = 0
    for q, (s, e) in enumerate(pr):
        raster = np.stack([rasterize_triangles(uv[0, c], tri[tpart == q], (W, H)) for c in range(cams.n)])
        for c in range(cams.n):
            bit = ((small[c] >> np.uint64(q)) & np.uint64(1)).astype(bool)
            if not raster[c].any():
                continue
            checked += 1
            assert bit[raster[c]].all()
            r = 0.05 * 0.5 * (cams.K[c, 0, 0] + cams.K[c, 1, 1]) / z[0, c, s:e].mean()
            dist = cv2.distanceTransform((~raster[c]).astype(np.uint8), cv2.DIST_L2, 5)
            assert dist[bit].max() <= np.ceil(r) + 3.5  # the hull of rounded vertices, thick-line ends
            assert bit[dist <= max(1.0, r - 1.5)].all()
    assert checked > 10
    behind = v.copy()
    s, e = pr[0]
    behind[s:e] = -behind[s:e] * 100  # far behind every camera of the ring
    assert not np.any(near_part_bits(behind, pr, cams, 0.05, shape) & np.uint64(1))
    with pytest.raises(ShapeError):
        near_part_bits(v, pr, cams, 0.05, (cams.n + 1, H, W))


def test_near_part_bits_equals_the_numpy_reference(body, cams):
    """The parts' regions ORed in by the kernel == the numpy OR, for random poses (parts partly
    off the image and behind the cameras included) and margins."""
    from pfmocap.observe.appearance import near_part_bits
    from pfmocap.observe.appearance.likelihood import near_part_bits_reference

    v, pr, _tri = body
    W, H = SIZE
    rng = np.random.default_rng(4)
    shape = (cams.n, H, W)
    seen = 0
    for k in range(6):
        wv = v + rng.normal(0.0, 0.05 * k, v.shape)
        if k == 5:
            s, e = pr[1]
            wv[s:e] = -wv[s:e] * 100
        for margin in (0.0, 0.04, 0.2):
            got = near_part_bits(wv, pr, cams, margin, shape)
            np.testing.assert_array_equal(got, near_part_bits_reference(wv, pr, cams, margin, shape))
            seen |= int(np.bitwise_or.reduce(got, axis=None))
    assert seen.bit_count() == len(pr)  # every part's bit set somewhere


def test_components_touching_equals_the_numpy_reference():
    """The touched labels and their pixels in numba == the numpy indexing, on random masks."""
    from pfmocap.observe.appearance import components_touching
    from pfmocap.observe.appearance.likelihood import components_touching_reference

    rng = np.random.default_rng(8)
    for shape, p in [((3, 40, 57), 0.45), ((1, 1, 1), 1.0), ((2, 90, 130), 0.55), ((1, 5, 6), 0.0)]:
        m = rng.random(shape) < p
        seed = rng.random(shape) < 0.01
        got = components_touching(m, seed)
        np.testing.assert_array_equal(got, components_touching_reference(m, seed))
    m = rng.random((2, 90, 130)) < 0.55
    got = components_touching(m, rng.random(m.shape) < 0.002)
    assert 0 < got.sum() < m.sum()  # some blobs kept, some dropped


def test_components_touching_keeps_whole_blobs_with_a_seed():
    from pfmocap.observe.appearance import components_touching

    m = np.zeros((2, 12, 14), bool)
    m[0, 1:4, 1:4] = True      # blob a
    m[0, 6:10, 6:12] = True    # blob b
    m[0, 4, 4] = True          # joins a diagonally (8-connected)
    m[1, 2:5, 2:5] = True
    seed = np.zeros_like(m)
    seed[0, 8, 11] = True      # inside b only
    seed[0, 0, 13] = True      # on background: no blob
    seed[1, 3, 3] = True
    got = components_touching(m, seed)
    want = np.zeros_like(m)
    want[0, 6:10, 6:12] = True
    want[1] = m[1]
    assert np.array_equal(got, want)
    seed[0, 4, 4] = True       # the diagonal pixel brings blob a along
    got = components_touching(m, seed)
    assert np.array_equal(got[0], m[0])
    assert not components_touching(np.zeros_like(m), np.ones_like(m)).any()
