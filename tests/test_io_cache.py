"""Caches keyed by their inputs (pfmocap.io.cache) and the mask cache built on them."""

from __future__ import annotations

import logging
import os
import shutil

import numpy as np
import pytest

from pfmocap.errors import CacheError
from pfmocap.io.cache import MANIFEST, CacheKey, open_cache, read_manifest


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
    (lambda t: (os.utime(t / "in" / "a.png", ns=(1, 1)), _key(t))[1], "frames: changed a.png"),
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
    assert (tmp_path / "c" / "masks" / MANIFEST).is_file() and not (sess / "cache").exists()
    _, _, b = _masks(sess)
    np.testing.assert_array_equal(a, b)
