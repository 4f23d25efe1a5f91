"""Session folders: a tiny valid session loads and reads back exactly; every class of bad input
raises SessionError naming the file; the videos/ variant reads the right frames."""

from __future__ import annotations

import logging
import pickle
import shutil

import cv2
import numpy as np
import pytest
from conftest import TINY_CAMERAS, TINY_SIZE, calibration_text, make_tiny_session, tiny_frame

from pfmocap.errors import CalibrationError, SessionError
from pfmocap.io import (
    OccluderRegion,
    load_session,
    read_joints_csv,
    write_background_png,
    write_gt_mask_png,
    write_joints_csv,
    write_occluders_toml,
    write_session_toml,
    write_subject_toml,
)

W, H = TINY_SIZE


def test_tiny_session_loads_and_reads_exact(tiny_session):
    s = load_session(tiny_session)
    assert s.fps == 25.0 and s.up == "z" and s.first == 0 and s.count == 3
    np.testing.assert_array_equal(s.up_vector, [0.0, 0.0, 1.0])
    np.testing.assert_array_equal(s.frame_indices, [0, 1, 2])
    assert s.camera_names == TINY_CAMERAS and s.source == "frames"
    assert s.image_size("c2") == TINY_SIZE
    assert s.occluders == () and s.init_joints is None and s.groundtruth is None
    assert s.subject == {} and not s.has_backgrounds
    img = s.read_frame("c2", 2)
    assert img.shape == (H, W, 3) and img.dtype == np.uint8
    np.testing.assert_array_equal(img, tiny_frame(1, 2))
    np.testing.assert_array_equal(s.read_frame(0, 1), tiny_frame(0, 1))  # camera by index
    frames = s.iter_frames(1)
    assert len(frames) == 2
    np.testing.assert_array_equal(frames[1], tiny_frame(1, 1))
    assert s.read_backgrounds("c1") == []
    assert s.read_gt_mask("c1", 0) is None
    assert s.mask_cache_dir.parent == tiny_session / "cache" / "masks"  # one folder per input source


def test_missing_optional_parts_log_one_info_line_each(tiny_session, caplog):
    with caplog.at_level(logging.INFO, logger="pfmocap.io.session"):
        load_session(tiny_session)
    msgs = [r.getMessage() for r in caplog.records if r.levelno == logging.INFO]
    for part in ("background/", "occluders.toml", "init_joints.csv", "subject.toml",
                 "groundtruth/joints.csv", "groundtruth/masks/"):
        assert sum(part in m for m in msgs) == 1, part
    root = str(tiny_session)
    assert f"{root}: no occluders.toml: no blocking layer (every pixel counts)" in msgs
    assert f"{root}: no groundtruth/joints.csv: no evaluation against ground truth" in msgs


def test_first_offset_and_up_axis(tmp_path):
    root = make_tiny_session(tmp_path / "s", first=100, count=2)
    write_session_toml(root, fps=60, up="-y", first=100, count=2)
    s = load_session(root)
    np.testing.assert_array_equal(s.frame_indices, [100, 101])
    np.testing.assert_array_equal(s.up_vector, [0.0, -1.0, 0.0])
    np.testing.assert_array_equal(s.read_frame("c1", 101), tiny_frame(0, 101))
    with pytest.raises(SessionError, match="camera c1: frame 0 outside the session range 100..101"):
        s.read_frame("c1", 0)


def test_optional_parts_round_trip(tiny_session):
    root = tiny_session
    bg = np.full((H, W, 3), 7, np.uint8)
    write_background_png(root, "c1", bg)
    write_background_png(root, "c2", bg + 1, index=0)
    write_background_png(root, "c2", bg + 2, index=1)
    poly = np.array([[1.0, 2.0], [30.0, 2.5], [16.0, 23.0]])
    write_occluders_toml(root / "occluders.toml",
                         [OccluderRegion("c2", "table", poly), {"camera": "c1", "label": "door",
                                                                 "polygon": poly + 1}])
    write_subject_toml(root / "subject.toml", {"height_m": 1.78, "sex": "m"})
    joints = np.random.default_rng(3).normal(size=(3, 15, 3)).round(6)
    joints[1, 5] = np.nan
    write_joints_csv(root / "init_joints.csv", [0], joints[:1])
    write_joints_csv(root / "groundtruth" / "joints.csv", [0, 1, 2], joints)
    mask = np.zeros((H, W), bool)
    mask[5:10, 3:20] = True
    write_gt_mask_png(root, "c1", 1, mask)
    s = load_session(root)
    assert s.has_backgrounds and s.has_background("c2")
    np.testing.assert_array_equal(s.read_backgrounds("c1")[0], bg)
    b2 = s.read_backgrounds("c2")
    assert len(b2) == 2
    np.testing.assert_array_equal(b2[1], bg + 2)
    assert [(r.camera, r.label) for r in s.occluders] == [("c2", "table"), ("c1", "door")]
    np.testing.assert_array_equal(s.occluders[0].polygon, poly)
    assert s.occluders_for("c1")[0].label == "door"
    assert s.subject == {"height_m": 1.78, "sex": "m"}
    np.testing.assert_array_equal(s.init_joints.frames, [0])
    np.testing.assert_allclose(s.groundtruth.positions, joints, atol=5e-7, equal_nan=True)
    assert s.gt_mask_cameras == ("c1",) and not s.has_gt_masks
    got = s.read_gt_mask("c1", 1)
    assert got.dtype == bool
    np.testing.assert_array_equal(got, mask)
    assert s.read_gt_mask("c1", 2) is None


# ---- bad input: every problem names its file ------------------------------------------------

def _expect(root, *patterns, cls=SessionError):
    with pytest.raises(cls) as ei:
        load_session(root)
    msg = str(ei.value)
    for p in patterns:
        assert p in msg, msg
    return msg


def test_missing_camera_folder(tiny_session):
    shutil.rmtree(tiny_session / "frames" / "c2")
    _expect(tiny_session, "frames/", "missing camera folder(s) ['c2']")


def test_frame_count_mismatch(tiny_session):
    (tiny_session / "frames" / "c1" / "000002.png").unlink()
    _expect(tiny_session, "frames/c1: 2 frames", "count = 3", "missing 000002.png")


def test_extra_frame_is_a_count_mismatch(tiny_session):
    cv2.imwrite(str(tiny_session / "frames" / "c2" / "000003.png"), tiny_frame(1, 3))
    _expect(tiny_session, "frames/c2: 4 frames", "outside the range 000003.png")


def test_calibration_names_must_match_frames(tiny_session):
    (tiny_session / "calibration.toml").write_text(calibration_text(("c1", "cX")))
    msg = _expect(tiny_session, "missing camera folder(s) ['cX']", "['c2'] are not cameras of calibration.toml")
    assert msg.count("\n  - ") == 2  # two problems collected into one message


def test_unreadable_first_image(tiny_session):
    (tiny_session / "frames" / "c2" / "000000.png").write_bytes(b"not a png")
    _expect(tiny_session, "frames/c2/000000.png: unreadable image")


def test_unreadable_later_image_on_read(tiny_session):
    bad = tiny_session / "frames" / "c1" / "000001.png"
    bad.write_bytes(b"\x89PNG broken")
    s = load_session(tiny_session)
    with pytest.raises(SessionError, match="camera c1, frame 1: missing or unreadable image") as ei:
        s.read_frame("c1", 1)
    assert str(bad) in str(ei.value)


def test_image_size_mismatch(tiny_session):
    cv2.imwrite(str(tiny_session / "frames" / "c1" / "000000.png"), np.zeros((H, W + 2, 3), np.uint8))
    _expect(tiny_session, "frames/c1/000000.png: image is 34x24, calibration says 32x24 for camera c1")


def test_nan_in_calibration(tiny_session):
    text = calibration_text().replace("translation = [0.1, 0.2, 4.0]", "translation = [nan, 0.2, 4.0]")
    (tiny_session / "calibration.toml").write_text(text)
    _expect(tiny_session, "calibration.toml", "non-finite", cls=CalibrationError)


def test_wrong_matrix_shape(tiny_session):
    text = calibration_text().replace("[0.0, 0.0, 1.0]]", "[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]", 1)
    (tiny_session / "calibration.toml").write_text(text)
    _expect(tiny_session, "calibration.toml", "shape", cls=CalibrationError)


def test_duplicate_camera_names_in_calibration(tiny_session):
    (tiny_session / "calibration.toml").write_text(calibration_text(("c1", "c1")))
    msg = _expect(tiny_session, "calibration.toml", "duplicate camera names: ['c1']", cls=CalibrationError)
    assert msg.startswith(str(tiny_session / "calibration.toml"))


def test_missing_calibration(tiny_session):
    (tiny_session / "calibration.toml").unlink()
    _expect(tiny_session, "calibration.toml", cls=CalibrationError)


@pytest.mark.parametrize("toml, pattern", [
    ('fps = 25.0\nup = "w"\ncount = 3\n', "up must be one of"),
    ('fps = 0.0\ncount = 3\n', "fps must be a number > 0"),
    ('fps = 25.0\ncount = 0\n', "count must be an integer > 0"),
    ('fps = 25.0\nfirst = -1\ncount = 3\n', "first must be an integer >= 0"),
    ('up = "z"\ncount = 3\n', "missing required key 'fps'"),
    ('fps = 25.0\n', "missing required key 'count'"),
    ('fps = 25.0\ncount = [3\n', "invalid TOML"),
])
def test_bad_session_toml(tiny_session, toml, pattern):
    (tiny_session / "session.toml").write_text(toml)
    _expect(tiny_session, "session.toml", pattern)


def test_writer_validates_like_loader(tmp_path):
    with pytest.raises(SessionError, match="up must be one of"):
        write_session_toml(tmp_path, fps=25, up="up", count=3)
    assert not (tmp_path / "session.toml").exists()


def test_neither_frames_nor_videos(tiny_session):
    shutil.rmtree(tiny_session / "frames")
    _expect(tiny_session, "neither frames/ nor videos/")


def test_bad_optional_parts_collected(tiny_session):
    root = tiny_session
    (root / "occluders.toml").write_text(
        '[[region]]\ncamera = "c9"\nlabel = "table"\npolygon = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]\n'
        '[[region]]\ncamera = "c1"\nlabel = "door"\npolygon = [[0.0, 0.0], [1.0, 0.0]]\n')
    (root / "subject.toml").write_text("height_m = 17.8\n")
    write_joints_csv(root / "init_joints.csv", [5], np.zeros((1, 15, 3)))
    write_background_png(root, "c1", np.zeros((H + 1, W, 3), np.uint8))
    msg = _expect(root, "5 problems", "occluders.toml: region 0: unknown camera 'c9'",
                  "region 1 (c1, door): 'polygon' must be a list of >= 3",
                  "subject.toml: height_m", "init_joints.csv: frame(s) 5 outside the session range 0..2",
                  "background/c1.png: image is 32x25, calibration says 32x24")
    assert "groundtruth" not in msg and "for camera" not in msg


def test_bad_joint_file_inside_session(tiny_session):
    (tiny_session / "groundtruth").mkdir()
    (tiny_session / "groundtruth" / "joints.csv").write_text("frame,x\n")
    _expect(tiny_session, "groundtruth/joints.csv: line 1: bad header")


# ---- videos/ variant -------------------------------------------------------------------------

def _write_video(path, cam_index, count):
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, TINY_SIZE)
    assert vw.isOpened()
    for f in range(count):
        vw.write(tiny_frame(cam_index, f))
    vw.release()


def _video_session(root, count=3, video_count=None):
    make_tiny_session(root, count=count)
    shutil.rmtree(root / "frames")
    (root / "videos").mkdir()
    for c, n in enumerate(TINY_CAMERAS):
        _write_video(root / "videos" / f"{n}.mp4", c, count if video_count is None else video_count)
    return root


def test_video_session_reads_frames(tmp_path):
    s = load_session(_video_session(tmp_path / "v", count=4))
    assert s.source == "videos" and s.count == 4
    levels = [[s.read_frame(c, f).astype(float).mean() for f in (0, 1, 2, 3)] for c in TINY_CAMERAS]
    again = s.read_frame("c1", 1).astype(float).mean()  # backwards: a seek
    s.close()
    for c in range(2):
        want = [tiny_frame(c, f).astype(float).mean() for f in range(4)]
        np.testing.assert_allclose(levels[c], want, atol=8.0)
    assert abs(again - levels[0][1]) < 1.0
    assert s.read_frame("c2", 3).shape == (H, W, 3)  # reopens after close
    s2 = pickle.loads(pickle.dumps(s))  # open captures are dropped, not pickled
    np.testing.assert_array_equal(s2.read_frame("c2", 3), s.read_frame("c2", 3))
    s.close()
    s2.close()


def test_video_frame_count_mismatch(tmp_path):
    root = _video_session(tmp_path / "v", count=3, video_count=2)
    _expect(root, "videos/c1.mp4: 2 frames, session.toml says count = 3")


def test_video_missing_camera(tmp_path):
    root = _video_session(tmp_path / "v")
    (root / "videos" / "c2.mp4").unlink()
    _expect(root, "videos/", "no video for camera(s) ['c2']")


def test_folders_that_are_no_camera(tmp_path):
    root = _video_session(tmp_path / "v")
    _write_video(root / "videos" / "c7.mp4", 0, 3)
    write_background_png(root, "c8", np.zeros((H, W, 3), np.uint8))
    (root / "groundtruth" / "masks" / "c9").mkdir(parents=True)
    names = list(TINY_CAMERAS)
    msg = _expect(root, "3 problems",
                  f"videos/: video(s) ['c7'] are not cameras of calibration.toml ({names})",
                  f"background/: ['c8'] are not cameras of calibration.toml ({names})",
                  f"groundtruth/masks/: ['c9'] are not cameras of calibration.toml ({names})")
    assert "frames/" not in msg


def test_shared_pose2sim_videos(shared_data, tmp_path):
    vids = shared_data / "pose2sim_demo" / "balancing" / "videos"
    if not vids.is_dir():
        pytest.skip("pose2sim balancing videos absent")
    sizes = {}
    for i in range(1, 5):
        cap = cv2.VideoCapture(str(vids / f"cam0{i}.mp4"))
        n, w, h = (int(cap.get(p)) for p in (cv2.CAP_PROP_FRAME_COUNT, cv2.CAP_PROP_FRAME_WIDTH,
                                              cv2.CAP_PROP_FRAME_HEIGHT))
        cap.release()
        sizes[f"cam_0{i}"] = (w, h)
    root = tmp_path / "p2s"
    write_session_toml(root, fps=60, up="z", count=n)
    calib = (shared_data / "pose2sim_demo" / "Calib_qualisys_converted_by_pose2sim.toml").read_text()
    (root / "calibration.toml").write_text(calib)
    (root / "videos").mkdir()
    for i in range(1, 5):
        (root / "videos" / f"cam_0{i}.mp4").symlink_to(vids / f"cam0{i}.mp4")
    wrong = [c for c, wh in sizes.items() if wh != (1088, 1920)]
    if wrong:  # Pose2Sim's converted toml says 1088x1920 for every camera: the loader must notice
        msg = _expect(root, *(f"videos/{c}.mp4: video is {sizes[c][0]}x{sizes[c][1]}" for c in wrong))
        assert all(f"videos/{c}.mp4" not in msg for c in sizes if c not in wrong)
        blocks = calib.split("[cam_")
        calib = blocks[0] + "".join(
            "[cam_" + (b.replace("size = [ 1088.0, 1920.0]", "size = [ {}.0, {}.0]".format(*sizes["cam_" + b[:2]]))
                       if "cam_" + b[:2] in sizes else b) for b in blocks[1:])
        (root / "calibration.toml").write_text(calib)
    s = load_session(root)
    assert s.camera_names == ("cam_01", "cam_02", "cam_03", "cam_04")
    img = s.read_frame("cam_03", 50)
    assert img.shape == (sizes["cam_03"][1], sizes["cam_03"][0], 3) and img.std() > 5
    s.close()


def test_read_joints_via_session_writer_matches(tiny_session):
    # init_joints written with the io writer is what the session exposes
    pos = np.arange(45, dtype=float).reshape(1, 15, 3) / 10
    write_joints_csv(tiny_session / "init_joints.csv", [0], pos)
    s = load_session(tiny_session)
    np.testing.assert_array_equal(s.init_joints.positions, read_joints_csv(tiny_session / "init_joints.csv").positions)
    np.testing.assert_allclose(s.init_joints.positions, pos)


# ---- CLI -------------------------------------------------------------------------------------

def test_cli_check_and_info(tiny_session):
    from click.testing import CliRunner

    from pfmocap.cli import main

    write_occluders_toml(tiny_session / "occluders.toml",
                         [OccluderRegion("c2", "table", np.array([[0.0, 0.0], [5.0, 0.0], [5.0, 5.0]]))])
    runner = CliRunner()
    r = runner.invoke(main, ["session", "check", "--deep", str(tiny_session)])
    # a valid folder, but `track` cannot start without init_joints.csv: check says so, like track
    assert r.exit_code == 1, r.output
    assert "fps      25" in r.output and "c2           32x24" in r.output
    assert "occluder regions: 1 (table)" in r.output and "cannot track: no init_joints.csv" in r.output
    assert "OK" not in r.output.splitlines()[-1]
    r = runner.invoke(main, ["session", "info", str(tiny_session)])
    assert r.exit_code == 0 and "fx" in r.output
    (tiny_session / "frames" / "c1" / "000002.png").write_bytes(b"junk")
    r = runner.invoke(main, ["session", "check", str(tiny_session)])
    assert "frame 2" not in r.output  # only the first frame is decoded on a plain check
    r = runner.invoke(main, ["session", "check", "--deep", str(tiny_session)])
    assert r.exit_code == 1 and "camera c1, frame 2" in r.output and "Traceback" not in r.output
    (tiny_session / "session.toml").write_text("fps = -1.0\ncount = 3\n")
    r = runner.invoke(main, ["session", "check", str(tiny_session)])
    assert r.exit_code == 1 and "session.toml: fps must be a number > 0" in r.output
    assert r.exception is None or isinstance(r.exception, SystemExit)


# ---- reading ahead (engine.prefetch) ---------------------------------------------------------

def test_prefetch_frame_hands_over_the_same_images(tiny_session):
    s = load_session(tiny_session)
    s.prefetch_frame(1)
    assert {n: f for n, (f, _) in s._ahead.items()} == {"c1": 1, "c2": 1}
    kept = s._ahead["c2"][1]
    a = s.read_frame("c2", 1)
    assert a is kept and "c2" not in s._ahead  # handed over (no copy), no longer kept
    np.testing.assert_array_equal(a, tiny_frame(1, 1))
    a[:] = 0  # the caller's array: a second read decodes the frame again
    np.testing.assert_array_equal(s.read_frame("c2", 1), tiny_frame(1, 1))
    np.testing.assert_array_equal(s.read_frame("c1", 2), tiny_frame(0, 2))  # other frames as before
    assert set(s._ahead) == {"c1"}
    s2 = pickle.loads(pickle.dumps(s))  # locks and images read ahead are not pickled
    assert s2._ahead == {} and s2._locks == {}
    np.testing.assert_array_equal(s2.read_frame("c1", 1), tiny_frame(0, 1))


def test_prefetch_frame_skips_unreadable_images(tiny_session):
    (tiny_session / "frames" / "c1" / "000002.png").write_bytes(b"not a png")
    s = load_session(tiny_session)
    s.prefetch_frame(2)
    assert set(s._ahead) == {"c2"}
    with pytest.raises(SessionError, match=r"camera c1, frame 2: missing or unreadable image"):
        s.read_frame("c1", 2)


def test_prefetch_video_keeps_the_sequential_reads(tmp_path):
    """A video is read ahead only where its capture stands at the frame: the same images, and no
    seek (a capture not opened yet, or standing elsewhere, is left alone)."""
    root = _video_session(tmp_path / "v", count=5)
    plain = load_session(root)
    want = [[plain.read_frame(c, f) for f in range(5)] for c in TINY_CAMERAS]
    plain.close()
    s = load_session(root)
    s.prefetch_frame(1)  # no capture open yet: nothing read
    assert s._ahead == {} and s._captures == {}
    got = [[s.read_frame(c, 0)] for c in TINY_CAMERAS]
    for f in range(1, 5):
        s.prefetch_frame(f)  # each capture stands at f: read ahead, in order
        assert all(s._ahead[c][0] == f and s._captures[c][1] == f + 1 for c in TINY_CAMERAS)
        for i, c in enumerate(TINY_CAMERAS):
            got[i].append(s.read_frame(c, f))
    assert s._ahead == {}  # every image read ahead was taken
    s.prefetch_frame(2)  # the captures stand at 5: reading 2 would seek, so it is skipped
    assert s._ahead == {}
    for i in range(len(TINY_CAMERAS)):
        for f in range(5):
            np.testing.assert_array_equal(got[i][f], want[i][f])
    s.close()
    assert s._ahead == {}
