"""Foreground segmentation on small synthetic images: shadows rejected, IoU, median fallback."""

import logging
from typing import ClassVar

import cv2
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
            stats = segment_session(s, SegmentConfig(method="background"))
        assert sum("temporal median" in r.message for r in caplog.records) == 1
        assert stats[0].iou > 0.9 and 0 < stats[0].foreground_fraction < 0.1
        assert (Path(tmp) / "c0" / "000003.png").is_file()
        seg = Segmenter(s, SegmentConfig(method="background"))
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
    fixed = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)  # a mask again, not an empty file
    assert fixed.shape == (H, W) and set(np.unique(fixed)) <= {0, 255} and fixed.any()


# ------------------------------------------------------------- the person model's masks
def _two_people():
    """A background-subtraction foreground with the subject and a second blob (another person),
    and a person probability that covers the subject only (a bit smaller, softer at the rim)."""
    yy, xx = np.mgrid[0:H, 0:W]
    subject = ((xx - 40) / 12.0) ** 2 + ((yy - 48) / 30.0) ** 2 <= 1
    other = ((xx - 105) / 8.0) ** 2 + ((yy - 40) / 20.0) ** 2 <= 1
    r = np.sqrt(((xx - 40) / 12.0) ** 2 + ((yy - 48) / 30.0) ** 2)
    prob = np.clip(1.6 - 1.0 * r, 0.0, 1.0).astype(np.float32)  # >= 0.5 up to r = 1.1, >= 0.9 to r = 0.7
    return subject, other, prob


def test_combine_person_keeps_the_subject_drops_other_people():
    from pfmocap.observe.segment import combine_person

    subject, other, prob = _two_people()
    fg = subject | other
    fg_holey = fg.copy()
    fg_holey[40:50, 36:44] = False  # background subtraction misses a patch of the subject
    out = combine_person(fg_holey, prob)
    assert not out[other].any()
    assert iou(out, subject) > 0.97
    assert out[40:50, 36:44].all()  # the model is sure there (prob >= person_core)
    # person_core > 1: only background-subtraction pixels near the person
    core_off = combine_person(fg_holey, prob, SegmentConfig(person_core=1.5, max_hole_frac=0.0, close_radius=0))
    assert not core_off[40:50, 36:44].any() and not core_off[other].any()
    with pytest.raises(Exception, match="person"):
        combine_person(fg, prob[:10])


def test_person_foreground_thresholds_and_cleans():
    from pfmocap.observe.segment import person_foreground

    prob = _two_people()[2]
    speck = prob.copy()
    speck[5, 5] = 1.0  # one isolated pixel: below min_component_frac
    m = person_foreground(speck)
    assert not m[5, 5]
    np.testing.assert_array_equal(m, clean_mask(prob >= 0.5))
    assert person_foreground(prob, SegmentConfig(person_threshold=0.95)).sum() < m.sum()


def test_method_config_validation():
    with pytest.raises(ConfigError, match="method"):
        SegmentConfig(method="magic")
    with pytest.raises(ConfigError):
        SegmentConfig(person_threshold=1.0)


class _FakeObserver:
    """Stands in for pfmocap.observe.person.PersonObserver: a fixed probability per camera."""

    made: ClassVar[list] = []

    def __init__(self, session, config):
        self.calls = []
        _FakeObserver.made.append(self)

    def mask(self, cam, frame):
        self.calls.append((cam, frame))
        return _two_people()[2]

    def observe(self, cam, frame):
        from pfmocap.observe.person import PersonObservation

        self.calls.append((cam, frame))
        return PersonObservation(np.zeros((33, 2)), np.ones(33), _two_people()[2])

    def close(self):
        pass


def _plate_session(tmp_path, plates_for=("c1",)):
    from conftest import calibration_text

    from pfmocap.io.session import (
        load_session,
        write_background_png,
        write_frame_png,
        write_session_toml,
    )

    rng = np.random.default_rng(5)
    root = tmp_path / "s"
    write_session_toml(root, fps=25.0, up="z", first=0, count=2)
    (root / "calibration.toml").write_text(calibration_text(("c1", "c2"), (W, H)))
    plates, _, _, _ = _scene(rng)
    subject, other, _ = _two_people()
    frame = plates[0].copy()
    frame[subject | other] = (200, 40, 60)
    for cam in ("c1", "c2"):
        if cam in plates_for:
            write_background_png(root, cam, plates[0])
        for f in range(2):
            write_frame_png(root, cam, f, frame)
    return load_session(root)


def test_segmenter_methods(tmp_path, monkeypatch):
    from pfmocap.observe import person

    monkeypatch.setattr(person, "PersonObserver", _FakeObserver)
    _FakeObserver.made.clear()
    s = _plate_session(tmp_path)
    subject, other, prob = _two_people()
    # auto: plates -> background subtraction only (the person model is never run)
    seg = Segmenter(s)
    assert seg.method("c1") == "background" and seg.method("c2") == "person"
    m1 = seg.compute("c1", 0)
    assert m1[other].all() and iou(m1, subject | other) > 0.95 and not _FakeObserver.made
    # no plates -> the person model
    m2 = seg.compute("c2", 0)
    np.testing.assert_array_equal(m2, clean_mask(prob >= 0.5))
    assert _FakeObserver.made[0].calls == [("c2", 0)]
    # both: the plate's precise silhouette, without the other person
    both = Segmenter(s, SegmentConfig(method="both"))
    m3 = both.compute("c1", 1)
    assert not m3[other].any() and iou(m3, subject) > 0.97
    # an explicit method applies to every camera
    assert Segmenter(s, SegmentConfig(method="background")).method("c2") == "background"
    # segment_session reports the method and the time per computed mask, then reads the cache
    stats = segment_session(s, SegmentConfig(method="both"), frames=[0])
    assert [st.method for st in stats] == ["both", "both"]
    assert all(st.seconds is not None and st.seconds > 0 for st in stats)
    again = segment_session(s, SegmentConfig(method="both"), frames=[0])
    assert all(st.seconds is None for st in again)
