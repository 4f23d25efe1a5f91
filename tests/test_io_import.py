"""Sessions from videos + calibration: ``pfmocap session new`` and ``pfmocap import pose2sim``."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import SHARED_DATA, calibration_text

from pfmocap.cameras.calibration import read_calibration
from pfmocap.cli import main
from pfmocap.errors import CalibrationError, SessionError
from pfmocap.io.create import (
    create_session,
    find_sources,
    is_letterboxed,
    letterbox_fit,
    letterboxed_camera,
    match_cameras,
    normalize_camera_name,
    reconcile_size,
)
from pfmocap.io.pose2sim import find_trials, import_pose2sim
from pfmocap.io.session import load_session

W, H, N = 64, 48, 5


def _frame(cam: int, f: int, size=(W, H)) -> np.ndarray:
    w, h = size
    img = np.zeros((h, w, 3), np.uint8)
    img[:] = (30 + 40 * f, 60 + 50 * cam, 90)
    img[h // 4: h // 2, (cam * 7) % (w // 2): (cam * 7) % (w // 2) + w // 4] = (250, 250, 250)
    return img


def _write_video(path, cam: int, n=N, size=(W, H), fps=30.0):
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    assert vw.isOpened()
    for f in range(n):
        vw.write(_frame(cam, f, size))
    vw.release()
    return path


def _trial(root, names=("cam01", "cam02"), n=N, size=(W, H), fps=30.0):
    for i, nm in enumerate(names):
        _write_video(root / "videos" / f"{nm}.mp4", i, n, size, fps)
    return root


def _calib(path, names=("cam_01", "cam_02"), size=(W, H)):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(calibration_text(names, size))
    return path


def _video_frames(path):
    import cv2

    cap = cv2.VideoCapture(str(path))
    out = []
    while True:
        ok, img = cap.read()
        if not ok:
            return out
        out.append(img)


# ------------------------------------------------------------------ rules
def test_camera_names_normalize():
    assert normalize_camera_name("Cam_01") == normalize_camera_name("cam1") == "cam1"
    assert normalize_camera_name("cam-10") != normalize_camera_name("cam1")


def test_size_rule_pad_scale_refuse(tmp_path):
    cam = read_calibration(_calib(tmp_path / "c.toml", names=("cam_01",), size=(72, 48)))[0]
    c, how = reconcile_size(cam, (64, 48))
    assert how == "padded" and c.size == (64, 48)
    np.testing.assert_array_equal(c.K, cam.K)  # principal point kept: crop / pad at the right
    c, how = reconcile_size(cam, (72, 48))
    assert how == "same" and c is cam
    c, how = reconcile_size(cam, (144, 96))
    assert how == "scaled" and c.size == (144, 96)
    np.testing.assert_allclose(c.K[0, 0], 2 * cam.K[0, 0])
    np.testing.assert_allclose(c.K[0, 2], (cam.K[0, 2] + 0.5) * 2 - 0.5)
    # a 3D point projects to the same relative image position after scaling
    X = np.array([[0.1, 0.2, 0.0]])
    np.testing.assert_allclose(c.project(X) + 0.5, 2 * (cam.project(X) + 0.5), rtol=1e-9)
    with pytest.raises(CalibrationError, match="calibrate at the video size"):
        reconcile_size(cam, (100, 48))


def _letterboxed(img_cal, size):
    """The calibrated image scaled to fit ``size`` (aspect kept) between black bands."""
    import cv2

    f, px, py = letterbox_fit(img_cal.shape[1::-1], size)
    M = np.array([[f, 0, f * 0.5 - 0.5 + px], [0, f, f * 0.5 - 0.5 + py]])
    return cv2.warpAffine(img_cal, M, tuple(size), flags=cv2.INTER_LINEAR, borderValue=(0, 0, 0))


def test_size_rule_letterbox(tmp_path):
    """A video that holds the calibrated image scaled to fit between black bands (1088 x 1920 ->
    1080 x 1906 in 1080 x 1920, Pose2Sim's demo): the intrinsics scaled and shifted by the band,
    recognized from a frame; without the bands (or the frame) the padding rule as before."""
    cal = (136, 240)  # a band of 7.06 rows top and bottom in 128 x 240, as 1088 -> 1080
    cam = read_calibration(_calib(tmp_path / "c.toml", names=("cam_01",), size=cal))[0]
    img = np.full((cal[1], cal[0], 3), 120, np.uint8)
    img[60:180, 40:90] = 220
    box = _letterboxed(img, (128, 240))
    assert is_letterboxed(box, cal) and not is_letterboxed(np.full_like(box, 120), cal)
    c, how = reconcile_size(cam, (128, 240), box)
    assert how == "letterboxed" and c.size == (128, 240)
    f, px, py = letterbox_fit(cal, (128, 240))
    assert f == pytest.approx(128 / 136) and px == 0.0 and py == pytest.approx(0.5 * (240 - 240 * f))
    X = np.array([[0.1, 0.2, 0.0], [-0.2, 0.1, 0.3]])
    np.testing.assert_allclose(c.project(X), f * (cam.project(X) + 0.5) - 0.5 + [px, py], atol=1e-9)
    assert reconcile_size(cam, (128, 240), np.full_like(box, 120))[1] == "padded"
    assert reconcile_size(cam, (128, 240))[1] == "padded"
    dark = box.copy()
    dark[:20] = 0  # a dark scene edge inside the band: no contrast, not a letterbox
    assert reconcile_size(cam, (128, 240), dark)[1] == "padded"

    # through create_session: the first frame of the video decides, one log line says so
    import cv2

    vid = tmp_path / "t" / "videos" / "cam01.mp4"
    vid.parent.mkdir(parents=True)
    vw = cv2.VideoWriter(str(vid), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (128, 240))
    for _ in range(3):
        vw.write(box)
    vw.release()
    rig = read_calibration(tmp_path / "c.toml")
    root = create_session(tmp_path / "s", vid.parent, rig)
    got = load_session(root).rig["cam01"]
    np.testing.assert_allclose(got.K, c.K, atol=1e-6)
    assert "letterbox" in (root / "import.toml").read_text()


def test_match_cameras_by_name_then_order(tmp_path, caplog):
    rig = read_calibration(_calib(tmp_path / "c.toml", ("cam_02", "cam_01")))
    srcs = find_sources(_trial(tmp_path / "t", ("cam01", "cam02")) / "videos")
    pairs = match_cameras(rig, srcs)
    assert [(c.name, s.name) for c, s in pairs] == [("cam_01", "cam01"), ("cam_02", "cam02")]
    rig2 = read_calibration(_calib(tmp_path / "d.toml", ("left", "right")))
    with caplog.at_level(logging.WARNING):
        pairs = match_cameras(rig2, srcs)
    assert [(c.name, s.name) for c, s in pairs] == [("left", "cam01"), ("right", "cam02")]
    assert "sorted order" in caplog.text
    rig3 = read_calibration(_calib(tmp_path / "e.toml", ("a", "b", "c")))
    with pytest.raises(SessionError, match="3 calibrated cameras"):
        match_cameras(rig3, srcs)


# ------------------------------------------------------------------ session new
def test_create_session_links_videos_and_reads_back(tmp_path, caplog):
    trial = _trial(tmp_path / "rec")
    rig = read_calibration(_calib(tmp_path / "Calib.toml", size=(W + 8, H)))  # 72 vs 64: padding
    with caplog.at_level(logging.WARNING):
        root = create_session(tmp_path / "s", trial / "videos", rig)
    warn = [r for r in caplog.records if "calibration sizes differ" in r.getMessage()]
    assert len(warn) == 1 and "cam01 72x48 -> 64x48" in warn[0].getMessage()
    s = load_session(root)
    assert s.camera_names == ("cam01", "cam02") and s.count == N and s.fps == pytest.approx(30.0)
    assert s.source == "videos" and (root / "videos" / "cam01.mp4").is_symlink()
    np.testing.assert_array_equal(s.rig["cam01"].K, rig["cam_01"].K)
    src = _video_frames(trial / "videos" / "cam02.mp4")
    with s:
        for f in (0, 3, 4):
            np.testing.assert_array_equal(s.read_frame("cam02", f), src[f])
    # an existing session is not overwritten by accident
    with pytest.raises(SessionError, match="already exists"):
        create_session(root, trial / "videos", rig)
    root = create_session(root, trial / "videos", rig, mode="copy", overwrite=True)
    assert not (root / "videos" / "cam01.mp4").is_symlink()
    assert (root / "videos" / "cam01.mp4").stat().st_size == (trial / "videos" / "cam01.mp4").stat().st_size
    load_session(root)


def test_create_session_from_image_folders(tmp_path, caplog):
    import cv2

    for c, (nm, ext) in enumerate((("c1", ".jpg"), ("c2", ".png"))):
        d = tmp_path / "imgs" / nm
        d.mkdir(parents=True)
        for f in range(N + c):  # c2 has one frame more: the common first N are used
            cv2.imwrite(str(d / f"img_{f}{ext}"), _frame(c, f))
    rig = read_calibration(_calib(tmp_path / "c.toml", ("c1", "c2")))
    with pytest.raises(SessionError, match="--fps"):
        create_session(tmp_path / "s", tmp_path / "imgs", rig)
    with caplog.at_level(logging.WARNING):
        root = create_session(tmp_path / "s", tmp_path / "imgs", rig, fps=25.0)
    assert "different frame counts" in caplog.text
    s = load_session(root)
    assert s.source == "frames" and s.count == N
    assert (root / "frames" / "c2" / "000000.png").is_symlink()  # png: linked
    assert not (root / "frames" / "c1" / "000000.png").is_symlink()  # jpg: converted
    np.testing.assert_array_equal(s.read_frame("c2", 4), _frame(1, 4))
    assert np.abs(s.read_frame("c1", 2).astype(int) - _frame(0, 2)).max() < 40  # jpeg loss


def test_videos_of_different_lengths_are_an_error(tmp_path):
    _write_video(tmp_path / "v" / "cam01.mp4", 0, 5)
    _write_video(tmp_path / "v" / "cam02.mp4", 1, 4)
    rig = read_calibration(_calib(tmp_path / "c.toml"))
    with pytest.raises(SessionError, match="different frame counts"):
        create_session(tmp_path / "s", tmp_path / "v", rig)


def test_cli_session_new(tmp_path):
    trial = _trial(tmp_path / "rec")
    cal = _calib(tmp_path / "Calib.toml")
    r = CliRunner().invoke(main, ["session", "new", str(tmp_path / "s"), "--videos", str(trial / "videos"),
                                  "--calibration", str(cal), "--copy"])
    assert r.exit_code == 0, r.output
    assert "2 cameras (cam01, cam02), 5 frames at 30 fps from videos/ (copied)" in r.output
    r = CliRunner().invoke(main, ["session", "new", str(tmp_path / "s"), "--videos", str(trial / "videos"),
                                  "--calibration", str(cal)])
    assert r.exit_code == 1 and "already exists" in r.output and "Traceback" not in r.output


# ------------------------------------------------------------------ Pose2Sim layouts
def test_pose2sim_single_trial(tmp_path):
    trial = _trial(tmp_path / "Trial")
    _calib(trial / "calibration" / "Calib_board.toml")
    (trial / "Config.toml").write_text("[project]\nparticipant_height = 1.72\nframe_rate = 'auto'\n")
    out = import_pose2sim(trial, tmp_path / "s")
    assert out == [tmp_path / "s"]
    s = load_session(out[0])
    assert s.camera_names == ("cam01", "cam02") and s.subject == {"height_m": 1.72}


def test_pose2sim_batch_layout(tmp_path):
    proj = tmp_path / "Project"
    _calib(proj / "calibration" / "Calib_scene.toml")
    _trial(proj / "S00_P00" / "T01_walk", n=5)
    _trial(proj / "S00_P00" / "T02_run", n=3)
    (proj / "not_a_trial").mkdir()
    trials = find_trials(proj)
    assert [t.name for t in trials] == ["S00_P00_T01_walk", "S00_P00_T02_run"]
    r = CliRunner().invoke(main, ["import", "pose2sim", str(proj), str(tmp_path / "out")])
    assert r.exit_code == 0, r.output
    assert load_session(tmp_path / "out" / "S00_P00_T01_walk").count == 5
    assert load_session(tmp_path / "out" / "S00_P00_T02_run").count == 3


def test_pose2sim_calibration_search(tmp_path):
    proj = tmp_path / "P"
    _trial(proj / "a")
    with pytest.raises(SessionError, match="no calibration found"):
        find_trials(proj)
    _calib(proj / "Calib_one.toml")
    _calib(proj / "Calib_two.toml")
    with pytest.raises(SessionError, match="several calibration files"):
        find_trials(proj)
    assert find_trials(proj, calibration=proj / "Calib_two.toml")[0].calibration.name == "Calib_two.toml"
    near = _calib(proj / "a" / "calibration" / "Calib.toml")  # the trial's own wins
    assert find_trials(proj)[0].calibration == near.resolve()
    r = CliRunner().invoke(main, ["import", "pose2sim", str(tmp_path / "empty_missing"), str(tmp_path / "o")])
    assert r.exit_code != 0 and "Traceback" not in r.output


# ------------------------------------------------------------------ the real demo
def test_import_the_pose2sim_demo(tmp_path):
    demo = SHARED_DATA / "pose2sim_demo"
    if not (demo / "balancing" / "videos").is_dir():
        pytest.skip(f"shared data {demo} is absent")
    import json

    from pfmocap.io.trc import axis_matrix, read_trc

    out = import_pose2sim(demo, tmp_path / "sessions")
    assert sorted(p.name for p in out) == ["balancing", "static"]
    bal = load_session(tmp_path / "sessions" / "balancing")
    st = load_session(tmp_path / "sessions" / "static")
    assert bal.count == 100 and st.count == 11 and bal.fps == pytest.approx(60.0)
    assert bal.camera_names == ("cam01", "cam02", "cam03", "cam04")
    # the sizes follow each trial's videos (the two trials differ)
    assert [bal.image_size(c)[0] for c in bal.camera_names] == [1080, 1080, 1088, 1088]
    assert [st.image_size(c)[0] for c in st.camera_names] == [1088, 1088, 1080, 1080]
    qca = read_calibration(demo / "Calib.qca.txt")
    for i, c in enumerate(bal.camera_names):
        # the 1080-wide videos are the 1088 x 1920 image scaled to 1080 x 1906 between 7 black
        # rows top and bottom (letterbox): their intrinsics scaled and shifted
        K = letterboxed_camera(qca[i], (1080, 1920)).K if bal.image_size(c)[0] == 1080 else qca[i].K
        np.testing.assert_allclose(bal.rig[c].K, K, atol=1e-9)
        np.testing.assert_allclose(bal.rig[c].R, qca[i].R, atol=1e-9)
    # camera <-> video pairing is right: Pose2Sim's own 2D keypoints (BODY_25B) of frame 0 lie
    # near its triangulated joints reprojected through the imported cameras
    trc = read_trc(demo / "reference" / "balancing_pose2sim_keypoints.trc")
    world = trc.in_metres() @ axis_matrix(("y", "z", "x"))
    body25b = {"LShoulder": 5, "RShoulder": 6, "LHip": 11, "RHip": 12, "LKnee": 13, "RKnee": 14}
    with bal:
        for c in bal.camera_names:
            kps = json.loads((demo / "balancing" / "pose2d" / f"{c}_json" / f"{c}.0000.json").read_text())
            uv = bal.rig[c].project(world[0])
            best = []
            for person in kps["people"]:
                kp = np.asarray(person["pose_keypoints_2d"]).reshape(-1, 3)
                d = [np.linalg.norm(kp[k, :2] - uv[trc.marker_names.index(m)]) for m, k in body25b.items()]
                best.append(np.median(d))
            assert min(best) < 25.0, (c, best)
            img = bal.read_frame(c, 99)
            assert img.shape == (1920, bal.image_size(c)[0], 3)
