"""Another tool's 2D keypoint files against the videos' frame numbers (pfmocap.observe.keypoint_sync),
the OpenPose json reader (pfmocap.io.pose2sim) and ``import pose2sim``'s check on the real demo."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import SHARED_DATA

from pfmocap.cli import main
from pfmocap.errors import SessionError
from pfmocap.io.create import record_import
from pfmocap.io.pose2sim import find_pose2d, pose2d_files, read_openpose_people
from pfmocap.observe.keypoint_sync import SHIFTS, keypoint_frame_shift, outside_fraction

H, W = 120, 200
CAMS = ("cam01", "cam02", "cam03")


def _body(c: int, t: float):
    """Box (x0, y0, x1, y1) of a subject walking right: camera c sees it at its own speed."""
    x0 = 20 + (5 + 2 * c) * t
    return x0, 30.0, x0 + 30, 100.0


def _mask(c: int, f: int) -> np.ndarray:
    x0, y0, x1, y1 = _body(c, f)
    yy, xx = np.mgrid[0:H, 0:W]
    return (xx >= x0) & (xx <= x1) & (yy >= y0) & (yy <= y1)


def _keypoints(c: int, t: float, rng) -> np.ndarray:
    """(2, 12, 3): the subject at time t (points near its outline, jittered) and a bystander."""
    x0, y0, x1, y1 = _body(c, t)
    u = np.concatenate([np.full(4, x0 + 1.5), np.full(4, x1 - 1.5), np.linspace(x0 + 5, x1 - 5, 4)])
    v = np.concatenate([np.linspace(y0 + 5, y1 - 5, 4)] * 2 + [np.full(4, 0.5 * (y0 + y1))])
    subj = np.stack([u + rng.normal(0, 0.3, 12), v, np.full(12, 0.9)], axis=1)
    other = np.stack([np.full(12, 190.0), np.linspace(10, 110, 12), np.full(12, 0.8)], axis=1)
    return np.stack([subj, other])


@pytest.mark.parametrize("true_shift", [-1, 0, 1, 2])
def test_the_shift_whose_masks_hold_the_keypoints(true_shift):
    rng = np.random.default_rng(3)
    frames = list(range(3, 12, 2))
    # json n shows the subject as video frame n + true_shift
    kp = {(c, n): _keypoints(c, n + true_shift, rng) for c in range(3) for n in range(-5, 25)}
    res = keypoint_frame_shift(CAMS, frames, _mask, lambda c, n: kp.get((c, n)))
    assert res.shift == true_shift
    assert res.shifts == SHIFTS and res.frames == tuple(frames) and res.cameras == CAMS
    k = SHIFTS.index(true_shift)
    assert np.argmin(res.pooled) == k and res.pooled[k] == 0.0
    # every keypoint of the subject was compared at every shift (the bystander never)
    np.testing.assert_array_equal(res.counts, np.full((3, len(SHIFTS)), 12 * len(frames)))
    d = res.to_dict()
    assert d["frame_shift"] == true_shift and d["shifts"] == list(SHIFTS) and len(d["outside_percent"]) == 5
    assert set(d["outside_percent_per_camera"]) == set(CAMS)
    assert ("in step" in res.describe()) == (true_shift == 0)


def test_no_keypoints_or_no_clear_minimum_is_undecided():
    frames = [3, 5, 7]
    res = keypoint_frame_shift(CAMS, frames, _mask, lambda c, n: None)
    assert res.shift is None and res.counts.sum() == 0 and res.to_dict()["frame_shift"] == "undecided"
    # a subject that stands still: every shift holds the keypoints alike -> no reason to shift
    rng = np.random.default_rng(0)
    still = {(c, n): _keypoints(c, 0, rng) for c in range(3) for n in range(-5, 25)}
    res = keypoint_frame_shift(CAMS, frames, lambda c, f: _mask(c, 0), lambda c, n: still.get((c, n)))
    assert res.shift == 0
    with pytest.raises(ValueError, match="hold 0"):
        keypoint_frame_shift(CAMS, frames, _mask, lambda c, n: None, shifts=(1, 2))


def test_outside_fraction_compares_the_subject_only():
    m = np.zeros((10, 10), bool)
    m[2:8, 2:8] = True
    subject = [[3, 3, 0.9], [6, 6, 0.9], [9, 9, 0.9], [4, 4, 0.2], [50, 5, 0.9]]  # 1 outside, 1 weak, 1 off
    other = [[0, 0, 0.9], [9, 0, 0.9], [0, 9, 0.9], [5, 5, 0.9]]  # one point inside only
    assert outside_fraction(m, np.array([other, subject[:4]], float)) == (1, 3)
    assert outside_fraction(m, np.array([subject], float)) == (1, 3)
    assert outside_fraction(m, np.zeros((0, 5, 3))) == (0, 0)


def _write_json(path, people):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"version": 1.3, "people": [
        {"person_id": [-1], "pose_keypoints_2d": np.asarray(p, float).ravel().tolist(), "face_keypoints_2d": []}
        for p in people]}))


def test_openpose_files_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    people = rng.uniform(0, 100, (2, 25, 3))
    for cam in ("cam01", "cam02"):
        for n in (0, 1, 12):
            _write_json(tmp_path / "pose2d" / f"{cam}_json" / f"{cam}.{n:04d}.json", people + n)
    (tmp_path / "pose2d" / "notes").mkdir()
    folders = find_pose2d(tmp_path / "pose2d", ("Cam_01", "cam02", "cam03"))
    assert folders == {"Cam_01": tmp_path / "pose2d" / "cam01_json", "cam02": tmp_path / "pose2d" / "cam02_json"}
    files = pose2d_files(folders["cam02"])
    assert sorted(files) == [0, 1, 12]
    np.testing.assert_allclose(read_openpose_people(files[12]), people + 12)
    _write_json(tmp_path / "empty.json", [])
    assert read_openpose_people(tmp_path / "empty.json").shape == (0, 0, 3)
    assert find_pose2d(tmp_path / "missing", ("cam01",)) == {}
    (tmp_path / "bad.json").write_text('{"people": [{"pose_keypoints_2d": [1, 2]}]}')
    with pytest.raises(SessionError, match="bad.json.*triples"):
        read_openpose_people(tmp_path / "bad.json")
    (tmp_path / "notjson.json").write_text("{")
    with pytest.raises(SessionError, match="not an OpenPose keypoint file"):
        read_openpose_people(tmp_path / "notjson.json")


def test_record_import_adds_a_table(tmp_path):
    (tmp_path / "import.toml").write_text('importer = "pose2sim"\n')
    record_import(tmp_path, "pose2d", {"frame_shift": 1, "shifts": [0, 1]})
    d = tomllib.loads((tmp_path / "import.toml").read_text())
    assert d == {"importer": "pose2sim", "pose2d": {"frame_shift": 1, "shifts": [0, 1]}}
    with pytest.raises(SessionError, match="import.toml"):
        record_import(tmp_path / "nothing", "x", 1)


# ------------------------------------------------------------------ the real demo
def test_import_finds_the_demos_one_frame_shift(tmp_path, caplog):
    """Pose2Sim's OpenPose json N of the balancing trial shows video frame N+1 (README): the import
    records it (person masks of 12 frames per camera, ~15 s)."""
    demo = SHARED_DATA / "pose2sim_demo"
    if not (demo / "balancing" / "pose2d").is_dir():
        pytest.skip(f"shared data {demo} is absent")
    r = CliRunner().invoke(main, ["import", "pose2sim", str(demo), str(tmp_path / "s"), "--no-progress"])
    assert r.exit_code == 0, r.output
    assert "pose2d" not in tomllib.loads((tmp_path / "s" / "static" / "import.toml").read_text())  # no pose2d/
    d = tomllib.loads((tmp_path / "s" / "balancing" / "import.toml").read_text())["pose2d"]
    assert d["frame_shift"] == 1, d
    out = d["outside_percent"]
    assert out[SHIFTS.index(1)] < 0.8 * out[SHIFTS.index(0)] and out[SHIFTS.index(-1)] > out[SHIFTS.index(0)]
    assert len(d["frames_checked"]) == 12 and set(d["outside_percent_per_camera"]) == {"cam01", "cam02", "cam03", "cam04"}
    r = CliRunner().invoke(main, ["import", "pose2sim", str(demo), str(tmp_path / "s2"), "--no-check-pose2d"])
    assert r.exit_code == 0 and "pose2d" not in tomllib.loads((tmp_path / "s2" / "balancing" / "import.toml").read_text())
