"""Every bad input is a clear refusal: one message naming the file and the problem, a non-zero
exit, no traceback, nothing written to OUT (issue 12).

One small synthetic session is made per module; each case copies it, breaks one thing and
runs the command line in-process (click's CliRunner). Session breakages run through BOTH
``pfmocap session check`` and ``pfmocap track`` and must give the same message (check and
track agree).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import expect
from conftest import run_cli as run

NOT_UTF8 = b"# \xff\xfe not utf-8\n"




# ---- the session ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    """A valid, trackable 3-frame synthetic session (kitchen, 4 cameras, quarter size, 2 plates)."""
    from pfmocap.synth import generate, preset

    root = tmp_path_factory.mktemp("bad_inputs") / "good"
    generate(root, preset("test", frames=3, seed=1))
    return root


@pytest.fixture
def sess(good, tmp_path) -> Path:
    """A private copy of the good session (mtimes kept)."""
    dst = tmp_path / "s"
    shutil.copytree(good, dst)
    return dst


def _cams(s: Path) -> list[str]:
    return sorted(p.name for p in (s / "frames").iterdir())


def _rewrite_toml(path: Path, text: str):
    path.write_text(text)


def _edit(path: Path, old: str, new: str):
    t = path.read_text()
    assert old in t, (path, old)
    path.write_text(t.replace(old, new, 1))


def _scale_joints(s: Path, name: str, factor: float):
    from pfmocap.io.joints import read_joints_csv, write_joints_csv

    t = read_joints_csv(s / name)
    write_joints_csv(s / name, t.frames, t.positions * factor)


def _init_known(s: Path, k: int):
    from pfmocap.io.joints import read_joints_csv, write_joints_csv

    t = read_joints_csv(s / "init_joints.csv")
    pos = np.array(t.positions)
    pos[:, k:] = np.nan
    write_joints_csv(s / "init_joints.csv", t.frames, pos)


def _init_shuffled(s: Path):
    from pfmocap.io.joints import read_joints_csv, write_joints_csv

    t = read_joints_csv(s / "init_joints.csv")
    pos = np.array(t.positions)
    pos[:, [0, 2, 11, 14, 5, 8]] = pos[:, [11, 14, 2, 0, 8, 5]]  # pelvis<->ankle, head<->ankle, wrists
    pos[:, 2, 2] += 0.6
    write_joints_csv(s / "init_joints.csv", t.frames, pos)


def _frames_gray(s: Path, cam_index: int = 0):
    cam = _cams(s)[cam_index]
    for p in sorted((s / "frames" / cam).glob("*.png")):
        img = cv2.imread(str(p))
        cv2.imwrite(str(p), cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))


def _plates_gray(s: Path):
    for p in (s / "background").rglob("*.png"):
        img = cv2.imread(str(p))
        cv2.imwrite(str(p), cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))


def _first_frame_is_plate(s: Path):
    for cam in _cams(s):
        plate = min((s / "background").glob(f"{cam}*"))
        plate = plate if plate.is_file() else min(plate.glob("*.png"))
        shutil.copy(plate, s / "frames" / cam / "000000.png")


def _first_frame_inverted(s: Path):
    for cam in _cams(s):
        p = s / "frames" / cam / "000000.png"
        cv2.imwrite(str(p), 255 - cv2.imread(str(p)))


def _static_person_no_plates(s: Path):
    shutil.rmtree(s / "background")
    for cam in _cams(s):
        for f in (1, 2):
            shutil.copy(s / "frames" / cam / "000000.png", s / "frames" / cam / f"{f:06d}.png")


def _tiny_images(s: Path):
    """Every image and the calibration at 8x6 px."""
    cal = s / "calibration.toml"
    import tomllib

    import tomli_w

    d = tomllib.loads(cal.read_text())
    for tab in d.values():
        if isinstance(tab, dict) and "size" in tab:
            w, h = tab["size"]
            tab["size"] = [8, 6]
            K = tab["matrix"]
            K[0] = [v * 8 / w for v in K[0]]
            K[1] = [v * 6 / h for v in K[1]]
    cal.write_text(tomli_w.dumps(d))
    for p in list((s / "frames").rglob("*.png")) + list((s / "background").rglob("*.png")):
        cv2.imwrite(str(p), cv2.resize(cv2.imread(str(p)), (8, 6), interpolation=cv2.INTER_AREA))
    shutil.rmtree(s / "groundtruth" / "masks")


def _bad_plate_size(s: Path):
    p = min((s / "background").rglob("*.png"))
    img = cv2.imread(str(p))
    cv2.imwrite(str(p), img[:-3])


def _unreadable_first(s: Path):
    (s / "frames" / _cams(s)[0] / "000000.png").write_bytes(b"not a png")


def _extra_camera(s: Path):
    shutil.copytree(s / "frames" / _cams(s)[0], s / "frames" / "cam_zz")


def _missing_camera(s: Path):
    shutil.rmtree(s / "frames" / _cams(s)[-1])


def _nan_calibration(s: Path):
    _edit(s / "calibration.toml", "matrix = [", "matrix = [ [ nan, 0.0, 1.0,], [ 0.0, 1.0, 1.0,], [ 0.0, 0.0, 1.0,],]\nold_matrix = [")


def _duplicate_names(s: Path):
    cams = _cams(s)
    _edit(s / "calibration.toml", f'name = "{cams[1]}"', f'name = "{cams[0]}"')


def _wrong_size(s: Path):
    _edit(s / "calibration.toml", "size = [", "size = [ 100, 100,]\nold_size = [")


# (id, breakage, message snippet): each runs through `session check` AND `track`
SESSION_CASES = [
    ("session-toml-not-utf8", lambda s: (s / "session.toml").write_bytes((s / "session.toml").read_bytes() + NOT_UTF8),
     "session.toml: not UTF-8"),
    ("session-toml-invalid", lambda s: _rewrite_toml(s / "session.toml", "fps = = 3\n"), "session.toml: invalid TOML"),
    ("session-toml-no-fps", lambda s: _rewrite_toml(s / "session.toml", "count = 3\n"), "missing required key 'fps'"),
    ("session-toml-fps-0", lambda s: _rewrite_toml(s / "session.toml", "fps = 0\ncount = 3\n"),
     "fps must be a number > 0"),
    ("session-toml-count-0", lambda s: _rewrite_toml(s / "session.toml", "fps = 10.0\ncount = 0\n"),
     "count must be an integer > 0"),
    ("session-toml-up", lambda s: _rewrite_toml(s / "session.toml", 'fps = 10.0\ncount = 3\nup = "w"\n'),
     "up must be one of"),
    ("session-toml-first", lambda s: _rewrite_toml(s / "session.toml", "fps = 10.0\ncount = 3\nfirst = -1\n"),
     "first must be an integer >= 0"),
    ("session-toml-count-too-big", lambda s: _rewrite_toml(s / "session.toml", "fps = 10.0\ncount = 5\n"),
     "missing 000003.png"),
    ("session-toml-folder", lambda s: ((s / "session.toml").unlink(), (s / "session.toml").mkdir()),
     "session.toml: is a folder"),
    ("calibration-missing", lambda s: (s / "calibration.toml").unlink(), "calibration.toml: file not found"),
    ("calibration-not-utf8", lambda s: (s / "calibration.toml").write_bytes(NOT_UTF8 * 3),
     "calibration.toml: not a valid TOML file"),
    ("calibration-nan", _nan_calibration, "non-finite"),
    ("calibration-duplicate-names", _duplicate_names, "calibration.toml"),
    ("calibration-wrong-size", _wrong_size, "calibration says 100x100"),
    ("frames-missing-camera", _missing_camera, "missing camera folder"),
    ("frames-extra-camera", _extra_camera, "are not cameras of calibration.toml"),
    ("frames-unreadable-first", _unreadable_first, "unreadable image"),
    ("frames-and-videos-missing", lambda s: shutil.rmtree(s / "frames"), "neither frames/ nor videos/"),
    ("plate-wrong-size", _bad_plate_size, "calibration says"),
    ("subject-not-utf8", lambda s: (s / "subject.toml").write_bytes(NOT_UTF8), "subject.toml: not UTF-8"),
    ("subject-height-0.4", lambda s: _rewrite_toml(s / "subject.toml", "height_m = 0.4\n"),
     "height_m must be a number between 0.5 and 2.6"),
    ("subject-height-2.8", lambda s: _rewrite_toml(s / "subject.toml", "height_m = 2.8\n"),
     "height_m must be a number between 0.5 and 2.6"),
    ("subject-height-mm", lambda s: _rewrite_toml(s / "subject.toml", "height_m = 1780\n"),
     "height_m must be a number between 0.5 and 2.6"),
    ("subject-sex", lambda s: _rewrite_toml(s / "subject.toml", 'sex = "x"\n'), "sex must be 'm' or 'f'"),
    ("occluders-not-utf8", lambda s: (s / "occluders.toml").write_bytes(NOT_UTF8), "occluders.toml: not UTF-8"),
    ("occluders-unknown-camera", lambda s: _rewrite_toml(
        s / "occluders.toml", '[[region]]\ncamera = "nope"\npolygon = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]\n'),
     "unknown camera 'nope'"),
    ("init-joints-mm", lambda s: _scale_joints(s, "init_joints.csv", 1000.0), "looks like millimetres"),
    ("init-joints-cm", lambda s: _scale_joints(s, "init_joints.csv", 100.0), "looks like centimetres"),
    ("groundtruth-joints-mm", lambda s: _scale_joints(s, "groundtruth/joints.csv", 1000.0),
     "groundtruth/joints.csv: the joints of frame"),
    ("init-joints-all-empty", lambda s: _init_known(s, 0), "has 0 known joint(s)"),
    ("init-joints-3-known", lambda s: _init_known(s, 3), "has 3 known joint(s)"),
    # no init_joints.csv is not a breakage: the automatic start (tests/test_tracking_autostart.py)
    ("init-joints-bad-header", lambda s: _edit(s / "init_joints.csv", "pelvis_x", "hip_x"), "line 1: bad header"),
    ("init-joints-not-utf8", lambda s: (s / "init_joints.csv").write_bytes(NOT_UTF8), "init_joints.csv: cannot read"),
    ("init-joints-residual", _init_shuffled, "75th-percentile joint residual"),
    ("frames-gray-plates-colour", _frames_gray, "frames are grayscale but the background plates are colour"),
    ("frames-colour-plates-gray", _plates_gray, "frames are colour but the background plates are grayscale"),
    ("foreground-empty", _first_frame_is_plate, "no person is seen"),
    ("foreground-everything", _first_frame_inverted, "most of the image differs from the background"),
    # no plates: the person model masks the static person (here too small in some views to be found)
    ("foreground-static-no-plates", _static_person_no_plates, "no person is seen"),
    ("images-too-small", _tiny_images, "too small to track"),
]


def _error_line(out: str) -> str:
    return next(ln for ln in out.splitlines() if ln.startswith("Error:"))


@pytest.mark.parametrize("case", SESSION_CASES, ids=[c[0] for c in SESSION_CASES])
def test_session_breakage_is_refused_alike(case, sess, tmp_path):
    """``session check`` and ``track`` refuse with the same exit code and the same first line."""
    _, breakage, snippet = case
    breakage(sess)
    out_dir = tmp_path / "out"
    checked = expect(run("session", "check", sess), 1, snippet)
    tracked = expect(run("track", sess, "-o", out_dir, "--budget", 100, "--no-progress"), 1, snippet)
    assert _error_line(checked) == _error_line(tracked)
    assert not (out_dir / "joints.csv").exists() and not (out_dir / "run.toml").exists()  # nothing mixed in


GATE_CASES = [
    ("colour", _frames_gray),
    ("foreground", _first_frame_is_plate),
    ("init-residual", _init_shuffled),
    ("image-size", _tiny_images),
]


@pytest.mark.parametrize("gate, breakage", GATE_CASES, ids=[c[0] for c in GATE_CASES])
def test_each_gate_names_its_override_and_the_override_passes(gate, breakage, sess):
    breakage(sess)
    expect(run("session", "check", sess), 1, f"--accept {gate}")
    # 8x6 px show no person; grayscale frames against colour plates differ everywhere
    extra = ["--accept", "foreground"] if gate in ("image-size", "colour") else []
    out = expect(run("session", "check", sess, "--accept", gate, *extra), 0, "(accepted)")
    assert out.rstrip().endswith("OK")


def test_good_session_passes_check(good):
    out = expect(run("session", "check", good), 0, "init fit: 75th-percentile joint residual", "foreground")
    assert out.rstrip().endswith("OK")


# ---- options and config files ----------------------------------------------------------------

def _cfg(tmp_path: Path, text: str | bytes, name: str = "c.toml") -> Path:
    p = tmp_path / name
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return p


TRACK_OPTION_CASES = [
    ("seed-negative", lambda t: ["--seed", "-1"], 2, "--seed"),
    ("frames-empty", lambda t: ["--frames", "2:1"], 2, "empty range"),
    ("frames-equal", lambda t: ["--frames", "1:1"], 2, "empty range"),
    ("frames-dash", lambda t: ["--frames", "3-5"], 2, "expected A:B"),
    ("frames-letters", lambda t: ["--frames", "a:b"], 2, "expected integers"),
    ("frames-negative", lambda t: ["--frames", "-1:2"], 2, "frame numbers are >= 0"),
    ("frames-outside", lambda t: ["--frames", "0:999"], 1, "are not inside the session's 0:3"),
    ("budget-0", lambda t: ["--budget", "0"], 2, "--budget"),
    ("particles-gone", lambda t: ["--particles", "800"], 2, "--particles"),
    ("config-budget-0", lambda t: ["--config", _cfg(t, "budget = 0\n")], 1, "budget and chunk must be >= 1"),
    ("config-budget-too-small", lambda t: ["--budget", "10"], 1, "hierarchical: budget 10 is too small"),
    ("config-old-particles", lambda t: ["--config", _cfg(t, "particles = 800\nlayers = 10\n")], 1,
     "'layers' was replaced: budget = particles x layers"),
    ("strategy-unknown", lambda t: ["--strategy", "magic"], 2, "--strategy"),
    ("accept-unknown", lambda t: ["--accept", "everything"], 2, "--accept"),
    ("config-passes-0", lambda t: ["--config", _cfg(t, "[init]\npasses = 0\n")], 1, "init.passes must be >= 1"),
    ("config-seed-negative", lambda t: ["--config", _cfg(t, "seed = -1\n")], 1, "seed must be an integer >= 0"),
    ("config-unknown-key", lambda t: ["--config", _cfg(t, "partikles = 3\n")], 1, "unknown key(s) ['partikles']"),
    ("config-wrong-type", lambda t: ["--config", _cfg(t, 'budget = "many"\n')], 1, "expected an integer"),
    ("config-not-utf8", lambda t: ["--config", _cfg(t, b"budget = 3\n" + NOT_UTF8)], 1, "c.toml: not UTF-8"),
    ("config-invalid-toml", lambda t: ["--config", _cfg(t, "budget = \n")], 1, "c.toml: invalid TOML"),
    ("config-missing", lambda t: ["--config", t / "nope.toml"], 2, "nope.toml"),
    ("config-folder", lambda t: ["--config", t], 2, "--config"),
    ("config-segment-bad", lambda t: ["--config", _cfg(t, "[segment]\nthreshold = -1.0\n")], 1,
     "threshold and min_sigma must be > 0"),
    ("config-likelihood-unknown", lambda t: ["--config", _cfg(t, "[likelihood]\nscal = 2\n")], 1, "unknown key"),
    ("cache-is-file", lambda t: ["--cache", _cfg(t, "x")], 2, "--cache"),
]


@pytest.mark.parametrize("case", TRACK_OPTION_CASES, ids=[c[0] for c in TRACK_OPTION_CASES])
def test_track_option_is_refused(case, good, tmp_path):
    _, args, code, snippet = case
    out_dir = tmp_path / "out"
    res = run("track", good, "-o", out_dir, "--no-progress", *args(tmp_path))
    expect(res, code, snippet)
    assert not (out_dir / "joints.csv").exists()


SEGMENT_CASES = [
    ("frames-empty", lambda t: ["--frames", "5:2"], 2, "empty range"),
    ("frames-outside", lambda t: ["--frames", "2:9"], 2, "is not inside the session's frames 0:3"),
    ("frames-letters", lambda t: ["--frames", "x:2"], 2, "expected integers"),
    ("config-not-utf8", lambda t: ["--config", _cfg(t, NOT_UTF8)], 1, "c.toml: not UTF-8"),
    ("config-unknown", lambda t: ["--config", _cfg(t, "treshold = 2\n")], 1, "unknown key(s) ['treshold']"),
    ("config-bad-value", lambda t: ["--config", _cfg(t, "median_frames = 0\n")], 1, "median_frames >= 1"),
]


@pytest.mark.parametrize("case", SEGMENT_CASES, ids=[c[0] for c in SEGMENT_CASES])
def test_segment_option_is_refused(case, sess, tmp_path):
    _, args, code, snippet = case
    expect(run("segment", sess, "--no-progress", *args(tmp_path)), code, snippet)
    assert not any((sess / "cache").rglob("manifest.json"))  # refused before any mask


def _nonempty(t: Path) -> Path:
    d = t / "mine"
    d.mkdir()
    (d / "notes.txt").write_text("mine")
    return d


SYNTH_CASES = [
    ("seed-negative", lambda t: [t / "o", "--seed", "-1"], 2, "--seed"),
    ("scale-1000", lambda t: [t / "o", "--scale", "1000", "--frames", "1"], 1, "too small to track"),
    ("scale-0", lambda t: [t / "o", "--scale", "0"], 2, "--scale"),
    ("frames-0", lambda t: [t / "o", "--frames", "0"], 2, "--frames"),
    ("config-not-utf8", lambda t: [t / "o", "--config", _cfg(t, NOT_UTF8)], 1, "c.toml: not UTF-8"),
    ("config-unknown", lambda t: [t / "o", "--config", _cfg(t, "frame = 3\n")], 1, "unknown key(s) ['frame']"),
    ("folder-not-empty", lambda t: [_nonempty(t)], 1, "not empty and holds no session"),
    ("out-is-file", lambda t: [_cfg(t, "x", "file")], 2, "file"),
    ("out-below-file", lambda t: [_cfg(t, "x", "file") / "s"], 1, "is a file"),
    ("bvh-missing", lambda t: [t / "o", "--bvh", t / "nope.bvh"], 2, "nope.bvh"),
]


@pytest.mark.parametrize("case", SYNTH_CASES, ids=[c[0] for c in SYNTH_CASES])
def test_synth_is_refused(case, tmp_path):
    _, args, code, snippet = case
    expect(run("synth", "--preset", "test", "--no-progress", *args(tmp_path)), code, snippet)
    assert not (tmp_path / "o" / "frames").exists()


def test_synth_into_a_session_needs_overwrite_and_leaves_nothing_old(tmp_path):
    out = tmp_path / "o"
    expect(run("synth", out, "--preset", "test", "--frames", "3", "--no-progress"), 0, "wrote")
    (out / "cache" / "masks").mkdir(parents=True)
    expect(run("synth", out, "--preset", "test", "--frames", "2", "--no-progress"), 1, "pass --overwrite")
    expect(run("synth", out, "--preset", "test", "--frames", "2", "--no-progress", "--overwrite"), 0, "wrote")
    for cam in (out / "frames").iterdir():
        assert sorted(p.name for p in cam.iterdir()) == ["000000.png", "000001.png"]  # no old frame 2
    assert not (out / "cache").exists()
    expect(run("session", "check", out), 0)


# ---- OUT folder, caches, read-only sessions ---------------------------------------------------

def test_out_below_a_file(good, tmp_path):
    f = _cfg(tmp_path, "x", "file")
    expect(run("track", good, "-o", f / "out", "--no-progress"), 1, "is a file")


def test_out_is_a_file(good, tmp_path):
    f = _cfg(tmp_path, "x", "file")
    expect(run("track", good, "-o", f, "--no-progress"), 2, "file")


def test_out_not_writable(good, tmp_path, monkeypatch):
    import os

    out = tmp_path / "ro"
    out.mkdir()
    real = os.access
    monkeypatch.setattr(os, "access",
                        lambda p, m, *a, **k: False if Path(p) == out and m & os.W_OK else real(p, m, *a, **k))
    expect(run("track", good, "-o", out, "--no-progress"), 1, "output folder is not writable")


def _read_only(s: Path):
    """A session whose cache cannot be created (SESSION/cache is a file): like a read-only folder."""
    (s / "cache").write_text("not a folder")


def test_read_only_session_segment_names_cache_option(sess):
    _read_only(sess)
    expect(run("segment", sess, "--no-progress"), 1, "--cache DIR")


def test_read_only_session_track_names_cache_option(sess, tmp_path):
    _read_only(sess)
    expect(run("track", sess, "-o", tmp_path / "o", "--budget", 100, "--no-progress",
               "--frames", "0:1"), 1, "--cache DIR")
    assert not (tmp_path / "o" / "joints.csv").exists()


def test_read_only_session_with_cache_dir(sess, tmp_path):
    _read_only(sess)
    cache = tmp_path / "cache"
    cache.mkdir()
    (cache / "unrelated.txt").write_text("kept")
    out = expect(run("segment", sess, "--no-progress", "--cache", cache), 0, f"masks in {cache / 'masks'}")
    assert "foreground" in out
    assert any((cache / "masks").rglob("manifest.json")) and (cache / "unrelated.txt").read_text() == "kept"


def test_read_only_session_check_with_cache_dir(sess, tmp_path):
    """``session check`` takes ``--cache DIR`` as track and segment do: without init_joints.csv
    its preflight runs the person detector on the first frame and caches the detection."""
    _read_only(sess)
    (sess / "init_joints.csv").unlink()
    expect(run("session", "check", sess), 1, "--cache DIR")
    cache = tmp_path / "cache"
    expect(run("session", "check", sess, "--cache", cache), 0, "OK")
    assert any((cache / "person").rglob("*")), "the first frame's detection is cached in DIR"


@pytest.mark.skipif(not hasattr(__import__("os"), "geteuid") or __import__("os").geteuid() == 0,
                    reason="root ignores file permissions (the same path is tested via a file in the way)")
def test_read_only_session_folder_by_permissions(sess, tmp_path):
    import os
    import stat

    mode = sess.stat().st_mode
    os.chmod(sess, stat.S_IRUSR | stat.S_IXUSR)
    try:
        expect(run("segment", sess, "--no-progress"), 1, "--cache DIR")
        expect(run("segment", sess, "--no-progress", "--cache", tmp_path / "c"), 0)
    finally:
        os.chmod(sess, mode)


# ---- eval and calib ------------------------------------------------------------------------------

def test_eval_plot_folder_missing(good, tmp_path):
    gt = good / "groundtruth" / "joints.csv"
    expect(run("eval", gt, good, "--plot", tmp_path / "nope" / "p.png"), 2, "does not exist")


def test_eval_plot_bad_suffix(good, tmp_path):
    gt = good / "groundtruth" / "joints.csv"
    expect(run("eval", gt, good, "--plot", tmp_path / "p.xyz"), 2, "unsupported file type")


def test_eval_plot_below_a_file(good, tmp_path):
    gt = good / "groundtruth" / "joints.csv"
    expect(run("eval", gt, good, "--plot", _cfg(tmp_path, "x", "f") / "p.png"), 2, "--plot")


def test_eval_pred_not_utf8(good, tmp_path):
    expect(run("eval", _cfg(tmp_path, NOT_UTF8, "p.csv"), good), 1, "p.csv: cannot read")


def test_eval_pred_bad_header(good, tmp_path):
    expect(run("eval", _cfg(tmp_path, "frame,x\n0,1\n", "p.csv"), good), 1, "p.csv: line 1: bad header")


def test_eval_pred_in_mm(good, tmp_path):
    from pfmocap.io.joints import read_joints_csv, write_joints_csv

    t = read_joints_csv(good / "groundtruth" / "joints.csv")
    write_joints_csv(tmp_path / "p.csv", t.frames, t.positions * 1000)
    res = run("eval", tmp_path / "p.csv", good)
    assert res.exit_code == 0 and "Traceback" not in res.output  # evaluating a bad prediction is allowed


CAL_VALUES = (1000, 1000, 320, 240, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 3000)  # fc cc a kc R T
CAL_TEXT = "\n".join(str(v) for v in CAL_VALUES)


CALIB_CASES = [
    ("cal-21-numbers", lambda t: ["show", _cfg(t, CAL_TEXT.rsplit("\n", 1)[0], "C1.cal")], 1, "got 21"),
    ("cal-not-utf8", lambda t: ["show", _cfg(t, NOT_UTF8, "C1.cal")], 1, "not a text file"),
    ("cal-non-numeric", lambda t: ["show", _cfg(t, CAL_TEXT.replace("320", "x"), "C1.cal")], 1, "non-numeric"),
    ("qca-not-xml", lambda t: ["show", _cfg(t, "<calibration><cameras>", "Calib.qca.txt")], 1,
     "not a valid Qualisys XML file"),
    ("toml-no-camera", lambda t: ["show", _cfg(t, "[metadata]\n", "c.toml")], 1, "no camera tables"),
    ("toml-not-utf8", lambda t: ["show", _cfg(t, NOT_UTF8, "c.toml")], 1, "not a valid TOML file"),
    ("unknown-format", lambda t: ["show", _cfg(t, "hello world", "c.txt")], 1, "c.txt"),
    ("convert-dst-below-file", lambda t: ["convert", _cfg(t, CAL_TEXT, "C1.cal"), _cfg(t, "x", "f") / "c.toml"],
     1, "f: File exists"),
]


@pytest.mark.parametrize("case", CALIB_CASES, ids=[c[0] for c in CALIB_CASES])
def test_calib_is_refused(case, tmp_path):
    _, args, code, snippet = case
    expect(run("calib", *args(tmp_path)), code, snippet)


def test_cal_count_message_names_the_count(tmp_path):
    from pfmocap.cameras.calibration import read_humaneva_cal
    from pfmocap.errors import CalibrationError

    with pytest.raises(CalibrationError, match=r"got 23\b") as info:
        read_humaneva_cal(_cfg(tmp_path, CAL_TEXT + "\n7", "C2.cal"))
    assert "{" not in str(info.value)


def test_qualisys_camera_removed_keeps_the_other_names(tmp_path):
    from conftest import shared_path

    src = shared_path("pose2sim_demo", "Calib.qca.txt").read_text()
    start = src.index('<camera active="1" avg-residual="0.444749"')
    end = src.index("</camera>", start) + len("</camera>")
    p = _cfg(tmp_path, src[:start] + src[end:], "Calib.qca.txt")
    from pfmocap.cameras.calibration import read_qualisys

    full = read_qualisys(shared_path("pose2sim_demo", "Calib.qca.txt"))
    less = read_qualisys(p)
    assert less.names == ("cam_01", "cam_03", "cam_04")
    for name in less.names:
        np.testing.assert_array_equal(less[less.names.index(name)].K, full[full.names.index(name)].K)


def test_qualisys_numeric_serials_are_named_by_position(tmp_path):
    from pfmocap.cameras.calibration import read_qualisys

    cam = ('<camera serial="{s}"><fov_video bottom="479" left="0" right="639" top="0"/>'
           '<transform r11="1" r12="0" r13="0" r21="0" r22="1" r23="0" r31="0" r32="0" r33="1" x="0" y="0" z="{z}"/>'
           '<intrinsic centerPointU="20000" centerPointV="15000" focalLengthU="32000" focalLengthV="32000" '
           'radialDistortion1="0" radialDistortion2="0" tangentalDistortion1="0" tangentalDistortion2="0"/></camera>')
    xml = ('<?xml version="1.0"?><calibration><cameras>' + cam.format(s="20785", z="-3000")
           + cam.format(s="20791", z="-3100") + "</cameras></calibration>")
    assert read_qualisys(_cfg(tmp_path, xml, "Calib.qca.txt")).names == ("cam_01", "cam_02")


def test_static_person_without_plates_by_background_subtraction(sess, tmp_path):
    """[segment] method = "background" without plates: the temporal median holds the static
    person; the refusal says so and names the person model."""
    _static_person_no_plates(sess)
    cfg = tmp_path / "bg.toml"
    cfg.write_text('[segment]\nmethod = "background"\n')
    for args in (("session", "check", sess, "--config", cfg),
                 ("track", sess, "-o", tmp_path / "o", "--config", cfg, "--budget", 100,
                  "--no-progress")):
        expect(run(*args), 1, "no background plates: a near-static person", 'method = "person"')
