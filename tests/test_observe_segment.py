"""Foreground segmentation on small synthetic images: shadows rejected, IoU, median fallback."""

import logging

import numpy as np
import pytest

from pfmocap.errors import ConfigError
from pfmocap.observe.segment import (
    BackgroundModel,
    SegmentConfig,
    Segmenter,
    clean_mask,
    estimate_background,
    iou,
    raw_foreground,
    segment_image,
    segment_session,
)

H, W = 96, 128


def _scene(rng, n_plates=1):
    """Textured background plates, a frame with a person-like blob and a darker shadow region."""
    yy, xx = np.mgrid[0:H, 0:W]
    base = np.stack([60 + 80 * (xx / W), 90 + 50 * np.sin(yy / 9.0), 120 + 40 * np.cos(xx / 13.0)], axis=2)
    plates = [np.clip(base + rng.normal(0, 2.0, base.shape), 0, 255).astype(np.uint8) for _ in range(n_plates)]
    person = (((xx - 64) / 14.0) ** 2 + ((yy - 40) / 30.0) ** 2 <= 1) | (
        (np.abs(xx - 64) < 5) & (yy > 60) & (yy < 90)) | (((xx - 64) / 6.0) ** 2 + ((yy - 8) / 7.0) ** 2 <= 1)
    shadow = (((xx - 90) / 22.0) ** 2 + ((yy - 86) / 7.0) ** 2 <= 1) & ~person
    frame = base.copy()
    frame[shadow] *= 0.6  # same chromaticity, darker
    frame[person] = np.array([200.0, 40.0, 60.0]) + 10 * np.sin(xx[person] / 3.0)[:, None]
    frame = np.clip(frame + rng.normal(0, 2.0, frame.shape), 0, 255).astype(np.uint8)
    return plates, frame, person, shadow


def test_single_plate_shadow_rejected():
    rng = np.random.default_rng(0)
    plates, frame, person, shadow = _scene(rng)
    model = BackgroundModel.from_plates(plates)
    assert model.spread is None
    fg = segment_image(frame, model)
    assert iou(fg, person) > 0.9
    assert fg[shadow].mean() < 0.05
    raw, sh = raw_foreground(frame, model)
    assert sh[shadow].mean() > 0.9 and not raw[shadow].mean() > 0.05
    # without shadow suppression the shadow would be foreground
    raw_ns, _ = raw_foreground(frame, model, SegmentConfig(shadow_max_ratio=0.45, shadow_min_ratio=0.4))
    assert raw_ns[shadow].mean() > 0.9


def test_several_plates_per_pixel_spread():
    rng = np.random.default_rng(1)
    plates, frame, person, _shadow = _scene(rng, n_plates=4)
    model = BackgroundModel.from_plates(plates)
    assert model.spread.shape == (H, W, 3) and np.all(model.spread >= SegmentConfig().min_sigma)
    assert iou(segment_image(frame, model), person) > 0.9


def test_clean_mask_small_components_and_holes():
    m = np.zeros((H, W), bool)
    m[20:70, 30:80] = True
    m[40:42, 50:52] = False  # small hole -> filled
    m[30:60, 60:75] = False  # big hole (450 px > 0.002 * H * W) -> kept
    m[5, 5] = True  # speck -> removed
    m[85:88, 100:103] = True  # 9 px component < the 12 px minimum below -> removed
    out = clean_mask(m, SegmentConfig(open_radius=0, close_radius=0, min_component_frac=12 / (H * W)))
    assert out[40:42, 50:52].all()
    assert not out[35:55, 62:73].any()
    assert not out[5, 5] and not out[85:88, 100:103].any()
    assert out[20:30, 30:80].all()


def test_temporal_median_fallback(caplog):
    rng = np.random.default_rng(2)
    plates, _, _, _ = _scene(rng)
    bg = plates[0]
    frames, persons = [], []
    yy, xx = np.mgrid[0:H, 0:W]
    for i in range(9):  # a blob walking across the image
        p = ((xx - 15 - 12 * i) / 8.0) ** 2 + ((yy - 48) / 20.0) ** 2 <= 1
        f = bg.astype(float) + rng.normal(0, 2.0, bg.shape)
        f[p] = (30, 200, 40)
        frames.append(np.clip(f, 0, 255).astype(np.uint8))
        persons.append(p)
    est = estimate_background(frames)
    assert np.abs(est.astype(int) - bg.astype(int)).max() < 12

    class FakeSession:
        root = "fake"
        camera_names = ("c0",)
        frame_indices = np.arange(9)

        def __init__(self, tmp):
            self.mask_cache_dir = tmp

        def read_backgrounds(self, cam):
            return []

        def read_frame(self, cam, f):
            return frames[f]

        def read_gt_mask(self, cam, f):
            return persons[f]

    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        s = FakeSession(Path(tmp))
        with caplog.at_level(logging.WARNING):
            stats = segment_session(s)
        assert sum("temporal median" in r.message for r in caplog.records) == 1
        assert stats[0].iou > 0.9 and 0 < stats[0].foreground_fraction < 0.1
        assert (Path(tmp) / "c0" / "000003.png").is_file()
        seg = Segmenter(s)
        m = seg.mask("c0", 3)  # from the cache
        assert iou(m, persons[3]) > 0.9
        assert seg.frame_masks(3).shape == (1, H, W)


def test_config_validation():
    with pytest.raises(ConfigError):
        SegmentConfig(shadow_min_ratio=0.9, shadow_max_ratio=0.5)


def test_cli_segment_session(tmp_path):
    from click.testing import CliRunner
    from conftest import calibration_text

    from pfmocap.cli import main
    from pfmocap.io.session import (
        write_background_png,
        write_frame_png,
        write_gt_mask_png,
        write_session_toml,
    )

    rng = np.random.default_rng(3)
    root = tmp_path / "s"
    write_session_toml(root, fps=25.0, up="z", first=0, count=2)
    (root / "calibration.toml").write_text(calibration_text(("c1", "c2"), (W, H)))
    for cam in ("c1", "c2"):
        plates, frame, person, _ = _scene(rng)
        write_background_png(root, cam, plates[0])
        for f in range(2):
            write_frame_png(root, cam, f, frame)
            write_gt_mask_png(root, cam, f, person)
    res = CliRunner().invoke(main, ["segment", str(root), "--no-progress"])
    assert res.exit_code == 0, res.output
    lines = [ln.split() for ln in res.output.splitlines() if ln.startswith(("c1 ", "c2 "))]
    assert len(lines) == 2 and all(float(ln[3]) > 0.9 for ln in lines)
    cached = sorted(p.relative_to(root) for p in root.rglob("000001.png") if "frames" not in p.parts
                    and "groundtruth" not in p.parts)
    assert len(cached) == 2
    png = root / cached[0]
    png.write_bytes(b"")  # a corrupt cache entry is reported, --force recomputes it
    assert CliRunner().invoke(main, ["segment", str(root), "--no-progress"]).exit_code != 0
    assert CliRunner().invoke(main, ["segment", str(root), "--no-progress", "--force"]).exit_code == 0
    assert png.stat().st_size > 0
