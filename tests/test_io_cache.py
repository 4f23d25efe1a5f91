"""Caches keyed by their inputs (pfmocap.io.cache) and the mask cache built on them."""

from __future__ import annotations

import logging
import os
import shutil
import typing

import numpy as np
import pytest

from pfmocap.errors import CacheError
from pfmocap.io.cache import (
    MANIFEST,
    CacheKey,
    file_fingerprint,
    open_cache,
    read_manifest,
    source_slot,
)


def _entry(folder, name="c1/000000.png", text="x"):
    p = folder / name
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text)
    return p


def _key(tmp_path, **cfg):
    f = tmp_path / "in" / "a.png"
    f.parent.mkdir(exist_ok=True)
    if not f.exists():
        f.write_text("frame")
    return CacheKey.build("masks", "v1", {"threshold": 2.5, **cfg}, {"frames": [f]}, root=tmp_path / "in")


def test_same_key_keeps_entries(tmp_path):
    c = tmp_path / "cache"
    open_cache(c, _key(tmp_path))
    e = _entry(c)
    open_cache(c, _key(tmp_path))
    assert e.is_file() and read_manifest(c)["files"] == {"frames": {"a.png": _key(tmp_path).files["frames"]["a.png"]}}


@pytest.mark.parametrize("change, why", [
    (lambda t: _key(t, threshold=3.0), "config.threshold 2.5 -> 3.0"),
    (lambda t: _key(t, extra=1), "config.extra new"),
    (lambda t: CacheKey.build("masks", "v2", {"threshold": 2.5}, {"frames": [t / "in" / "a.png"]}, root=t / "in"),
     "version 'v1' -> 'v2'"),
    (lambda t: ((t / "in" / "a.png").write_text("another frame"), _key(t))[1], "frames: changed a.png"),
    (lambda t: CacheKey.build("masks", "v1", {"threshold": 2.5}, {"frames": []}, root=t / "in"),
     "frames: removed a.png"),
    (lambda t: CacheKey.build("person", "v1", {"threshold": 2.5}, {}, root=t), "not 'person'"),
])
def test_stale_entries_are_rebuilt_or_refused(tmp_path, caplog, change, why):
    c = tmp_path / "cache"
    open_cache(c, _key(tmp_path))
    e = _entry(c)
    other = _entry(c, "notes.txt")
    key = change(tmp_path)
    with pytest.raises(CacheError, match="stale") as info:
        open_cache(c, key, on_stale="refuse")
    assert why in str(info.value) and e.is_file()
    with caplog.at_level(logging.WARNING, logger="pfmocap.io.cache"):
        open_cache(c, key)
    assert not e.exists() and other.is_file()  # only the entries go
    assert any(why in r.getMessage() for r in caplog.records)
    assert read_manifest(c) == key.as_dict()


def test_entries_without_manifest_are_stale(tmp_path):
    c = tmp_path / "cache"
    e = _entry(c)
    with pytest.raises(CacheError, match="no manifest"):
        open_cache(c, _key(tmp_path), on_stale="refuse")
    open_cache(c, _key(tmp_path))
    assert not e.exists() and (c / MANIFEST).is_file()


def test_damaged_manifest_is_stale(tmp_path):
    c = tmp_path / "cache"
    open_cache(c, _key(tmp_path))
    e = _entry(c)
    (c / MANIFEST).write_bytes(b"\xff{")
    open_cache(c, _key(tmp_path))
    assert not e.exists()


def test_cache_folder_that_is_a_file(tmp_path):
    (tmp_path / "cache").write_text("x")
    with pytest.raises(CacheError, match="is a file"):
        open_cache(tmp_path / "cache", _key(tmp_path))


def test_cache_below_a_file_names_the_cache_option(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(CacheError, match="--cache DIR"):
        open_cache(tmp_path / "f" / "masks", _key(tmp_path))


def test_touched_or_copied_input_keeps_the_entries(tmp_path):
    """The fingerprint is size + sampled bytes: a touched file (or a copy) with the same bytes
    is the same input (a re-extracted data folder keeps its caches)."""
    c = tmp_path / "cache"
    open_cache(c, _key(tmp_path))
    e = _entry(c)
    os.utime(tmp_path / "in" / "a.png", ns=(1, 1))
    open_cache(c, _key(tmp_path), on_stale="refuse")
    assert e.is_file()
    big = tmp_path / "big.bin"
    data = bytearray(np.random.default_rng(0).integers(0, 256, 50_000, dtype=np.uint8).tobytes())
    big.write_bytes(bytes(data))
    before = file_fingerprint(big)
    shutil.copy(big, tmp_path / "copy.bin")
    assert file_fingerprint(tmp_path / "copy.bin") == before
    for at in (10, len(data) // 2, len(data) - 10):  # head, middle, tail: each sampled
        changed = bytearray(data)
        changed[at] ^= 0xFF
        big.write_bytes(bytes(changed))
        assert file_fingerprint(big) != before


def test_source_slot_follows_links_not_names(tmp_path):
    a = tmp_path / "a.mp4"
    a.write_bytes(b"video")
    (tmp_path / "s1").mkdir()
    (tmp_path / "s2").mkdir()
    (tmp_path / "s1" / "cam.mp4").symlink_to(a)
    (tmp_path / "s2" / "cam.mp4").symlink_to(a)
    shutil.copy(a, tmp_path / "b.mp4")
    slot = source_slot([tmp_path / "s1" / "cam.mp4"])
    assert slot == source_slot([tmp_path / "s2" / "cam.mp4"]) == source_slot([a])
    assert slot != source_slot([tmp_path / "b.mp4"])  # a copy is another source
    assert slot != source_slot([a], {"first": 0, "count": 3})
    assert len(slot) == 12 and all(ch in "0123456789abcdef" for ch in slot)


def test_content_fingerprint_ignores_mtime(tmp_path):
    f = tmp_path / "a.bin"
    f.write_bytes(b"abc")
    a = CacheKey.build("k", "1", {}, {"x": [f]}, content=True)
    os.utime(f, ns=(5, 5))
    assert CacheKey.build("k", "1", {}, {"x": [f]}, content=True) == a
    assert CacheKey.build("k", "1", {}, {"x": [f]}) != CacheKey.build("k", "1", {}, {"x": [tmp_path / "b"]})


# ---- the mask cache of a session ----------------------------------------------------------------

@pytest.fixture(scope="module")
def synth_session(tmp_path_factory):
    from pfmocap.synth import generate, preset

    root = tmp_path_factory.mktemp("cache") / "s"
    generate(root, preset("test", frames=3, seed=2))
    return root


@pytest.fixture
def sess(synth_session, tmp_path):
    dst = tmp_path / "s"
    shutil.copytree(synth_session, dst)
    return dst


def _masks(root, config=None, cache_dir=None):
    from pfmocap.io.session import load_session
    from pfmocap.observe.segment import SegmentConfig, Segmenter

    s = load_session(root, cache_dir=cache_dir)
    seg = Segmenter(s, config or SegmentConfig())
    return s, seg, np.stack([seg.frame_masks(f) for f in s.frame_indices])


def test_changed_frame_recomputes_the_masks(sess, caplog):
    import cv2

    s, _, before = _masks(sess)
    cam = s.camera_names[0]
    p = s.frame_path(cam, 1)
    cv2.imwrite(str(p), s.read_backgrounds(cam)[0])  # the person leaves camera 1 at frame 1
    with caplog.at_level(logging.WARNING):
        _, _, after = _masks(sess)
    assert any("stale masks cache" in r.getMessage() and "frames: changed" in r.getMessage() for r in caplog.records)
    assert before[1, 0].any() and not after[1, 0].any()  # not the stale mask
    np.testing.assert_array_equal(after[0], before[0])


def test_changed_segment_config_recomputes_the_masks(sess):
    from pfmocap.observe.segment import SegmentConfig

    _, _, a = _masks(sess)
    _, _, b = _masks(sess, SegmentConfig(threshold=40.0))
    _, _, fresh = _masks(sess, SegmentConfig(threshold=40.0))
    assert b.sum() < a.sum()
    np.testing.assert_array_equal(b, fresh)


def test_resynthesized_session_recomputes_the_masks(sess):
    from pfmocap.synth import generate, preset

    _, _, a = _masks(sess)
    generate(sess, preset("test", frames=3, seed=5), overwrite=True)
    _, _, b = _masks(sess)
    shutil.rmtree(sess / "cache")
    _, _, fresh = _masks(sess)
    np.testing.assert_array_equal(b, fresh)
    assert not np.array_equal(a, b)


def test_cache_dir_holds_the_masks_elsewhere(sess, tmp_path):
    _, _, a = _masks(sess, cache_dir=tmp_path / "c")
    assert (_mask_dir(sess, tmp_path / "c") / MANIFEST).is_file() and not (sess / "cache").exists()
    _, _, b = _masks(sess)
    np.testing.assert_array_equal(a, b)


def _mask_dir(root, cache_dir=None):
    from pfmocap.io.session import load_session

    return load_session(root, cache_dir=cache_dir).mask_cache_dir


def _counting(monkeypatch):
    """Count Segmenter.compute calls (the masks not read from the cache)."""
    from pfmocap.observe.segment import Segmenter

    calls = []
    real = Segmenter.compute

    def compute(self, cam, frame):
        calls.append((str(self.session.root), cam, int(frame)))
        return real(self, cam, frame)

    monkeypatch.setattr(Segmenter, "compute", compute)
    return calls


def test_two_sessions_share_one_cache_dir(sess, tmp_path, monkeypatch, caplog):
    """Two sessions with the same camera names in one --cache DIR: each has its own folder,
    neither rebuilds the other's, and each reads only its own masks."""
    from pfmocap.synth import generate, preset

    other = tmp_path / "other"
    generate(other, preset("test", frames=3, seed=7))
    cache = tmp_path / "shared"
    calls = _counting(monkeypatch)
    _, _, a = _masks(sess, cache_dir=cache)
    _, _, b = _masks(other, cache_dir=cache)
    assert len(calls) == 2 * a.shape[0] * a.shape[1]  # every mask of both computed once
    assert _mask_dir(sess, cache) != _mask_dir(other, cache) and _mask_dir(sess, cache).parent == cache / "masks"
    calls.clear()
    with caplog.at_level(logging.WARNING, logger="pfmocap.io.cache"):
        _, _, a2 = _masks(sess, cache_dir=cache)
        _, _, b2 = _masks(other, cache_dir=cache)
    assert calls == [] and not [r for r in caplog.records if "stale" in r.getMessage()]
    np.testing.assert_array_equal(a2, a)
    np.testing.assert_array_equal(b2, b)
    assert not np.array_equal(a, b)
    _, _, fresh = _masks(other, cache_dir=tmp_path / "fresh")
    np.testing.assert_array_equal(b, fresh)


# ---- re-imported videos and the person cache ---------------------------------------------------

W, H, N = 64, 48, 3


def _video_trial(root, names=("cam01", "cam02")):
    import cv2

    root.mkdir(parents=True)
    for i, nm in enumerate(names):
        vw = cv2.VideoWriter(str(root / f"{nm}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (W, H))
        assert vw.isOpened()
        for f in range(N):
            img = np.full((H, W, 3), 40 + 30 * i, np.uint8)
            img[10:30, 5 + 8 * f: 25 + 8 * f] = 230  # a bright block that moves
            vw.write(img)
        vw.release()
    return root


class _FakeDetector:
    """Stands in for MediaPipe: a person mask and landmarks computed from the image."""

    calls: typing.ClassVar[list] = []

    def __init__(self, config=None):
        pass

    def detect(self, image):
        from pfmocap.observe.person import N_LANDMARKS, PersonObservation

        _FakeDetector.calls.append(1)
        bright = image[..., 0] > 128
        vs, us = np.nonzero(bright)
        lm = np.tile([us.mean(), vs.mean()], (N_LANDMARKS, 1)).astype(np.float64)
        return PersonObservation(lm, np.ones(N_LANDMARKS, np.float32), bright.astype(np.float32))

    def close(self):
        pass


def test_reimported_videos_hit_the_cache(tmp_path, monkeypatch, caplog):
    """The same videos linked into a new session folder (and touched meanwhile, as a re-extracted
    data folder is) find their masks and detections in the shared cache: nothing recomputed."""
    from conftest import calibration_text

    from pfmocap.cameras.calibration import read_calibration
    from pfmocap.io.create import create_session
    from pfmocap.io.session import load_session
    from pfmocap.observe import person as person_mod
    from pfmocap.observe.person import detect_session, person_camera_cache_dir
    from pfmocap.observe.segment import SegmentConfig

    monkeypatch.setattr(person_mod, "PersonDetector", _FakeDetector)
    _FakeDetector.calls = []
    videos = _video_trial(tmp_path / "rec" / "videos")
    (tmp_path / "Calib.toml").write_text(calibration_text(("cam_01", "cam_02"), (W, H)))
    rig = read_calibration(tmp_path / "Calib.toml")
    cache = tmp_path / "cache"
    cfg = SegmentConfig(method="person")
    calls = _counting(monkeypatch)
    s1 = create_session(tmp_path / "s1", videos, rig)
    lm1 = detect_session(load_session(s1, cache_dir=cache)).landmarks
    _, _, m1 = _masks(s1, cfg, cache_dir=cache)
    assert len(_FakeDetector.calls) == 2 * N and len(calls) == 2 * N and m1.any()
    for v in videos.iterdir():
        os.utime(v, ns=(10**18, 10**18))
    s2 = create_session(tmp_path / "s2", videos, rig)
    _FakeDetector.calls.clear()
    calls.clear()
    with caplog.at_level(logging.WARNING, logger="pfmocap.io.cache"):
        lm2 = detect_session(load_session(s2, cache_dir=cache)).landmarks
        _, _, m2 = _masks(s2, cfg, cache_dir=cache)
    assert _FakeDetector.calls == [] and calls == [] and not caplog.records
    np.testing.assert_array_equal(lm2, lm1)
    np.testing.assert_array_equal(m2, m1)
    a, b = load_session(s1, cache_dir=cache), load_session(s2, cache_dir=cache)
    assert person_camera_cache_dir(a, "cam01") == person_camera_cache_dir(b, "cam01")
    assert person_camera_cache_dir(a, "cam01") != person_camera_cache_dir(a, "cam02")
    # a copied session is another source: its own folders, computed once
    s3 = create_session(tmp_path / "s3", videos, rig, mode="copy")
    detect_session(load_session(s3, cache_dir=cache))
    assert len(_FakeDetector.calls) == 2 * N
    assert person_camera_cache_dir(load_session(s3, cache_dir=cache), "cam01") != person_camera_cache_dir(a, "cam01")
