"""HumanEva error: known answers from synthetic joints, NaN handling, frame matching, CLI."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from pfmocap.cli import main
from pfmocap.evaluate import EvalError, evaluate_files, humaneva_error, resolve_joints_path
from pfmocap.io.joints import JOINT_NAMES, write_joints_csv


def _gt(f=20, seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(f, 15, 3)) * 0.3 + np.array([0.0, 0.0, 1.0])


def test_constant_offset_is_removed_by_offset_correction():
    gt = _gt()
    offs = np.random.default_rng(1).normal(size=(15, 3)) * 0.02  # per-joint, constant in time
    res = humaneva_error(gt + offs, gt)
    expect = np.linalg.norm(offs, axis=1).mean() * 1000.0  # every frame has the same error
    assert res.mean == pytest.approx(expect, rel=1e-12)
    assert res.median == pytest.approx(expect, rel=1e-12)
    np.testing.assert_allclose(res.per_joint, np.linalg.norm(offs, axis=1) * 1000.0, rtol=1e-12)
    np.testing.assert_allclose(res.joint_offset, offs * 1000.0, rtol=1e-9, atol=1e-9)
    assert res.offset_corrected == pytest.approx(0.0, abs=1e-9)
    assert res.matched == 20 and res.evaluated == 20
    assert res.joint_names == tuple(JOINT_NAMES)


def test_random_errors_against_independent_loop():
    gt = _gt(12)
    rng = np.random.default_rng(2)
    pred = gt + rng.normal(size=gt.shape) * 0.05
    res = humaneva_error(pred, gt)
    per_frame = [np.mean([np.sqrt(np.sum((pred[f, j] - gt[f, j]) ** 2)) for j in range(15)]) * 1000
                 for f in range(12)]
    np.testing.assert_allclose(res.per_frame, per_frame, rtol=1e-12)
    assert res.mean == pytest.approx(np.mean(per_frame))
    assert res.median == pytest.approx(np.median(per_frame))
    # offset-corrected: subtract each joint's mean offset, then the same loop
    off = (pred - gt).mean(axis=0)
    corr = [np.mean([np.linalg.norm(pred[f, j] - off[j] - gt[f, j]) for j in range(15)]) * 1000
            for f in range(12)]
    assert res.offset_corrected == pytest.approx(np.mean(corr), rel=1e-12)
    assert res.offset_corrected < res.mean


def test_lost_fraction_counts_frames_above_threshold():
    gt = _gt(10)
    pred = gt.copy()
    pred[[2, 5, 7], :, 0] += 0.15  # 150 mm on every joint of 3 frames
    pred[4, :, 1] += 0.05  # 50 mm: not lost
    res = humaneva_error(pred, gt)
    assert res.lost_fraction == pytest.approx(0.3)
    assert humaneva_error(pred, gt, lost_mm=40.0).lost_fraction == pytest.approx(0.4)
    np.testing.assert_allclose(res.per_frame[[2, 5, 7]], 150.0)


def test_nan_cells_are_skipped():
    gt = _gt(4)
    pred = gt.copy()
    pred[:, :, 2] += 0.01  # 10 mm everywhere
    pred[0, 3] = np.nan  # unknown predicted joint
    gt[1, 5, 1] = np.nan  # one unknown gt coordinate makes the joint unknown
    pred[1, 0] += np.array([0.0, 0.0, 0.09])  # 100 mm on a known joint of frame 1
    gt[2] = np.nan  # frame 2: nothing known -> not evaluated
    res = humaneva_error(pred, gt)
    assert res.per_frame[0] == pytest.approx(10.0)
    assert res.per_frame[1] == pytest.approx((13 * 10.0 + 100.0) / 14)
    assert np.isnan(res.per_frame[2])
    assert res.evaluated == 3 and res.matched == 4
    assert res.mean == pytest.approx((10.0 + (13 * 10.0 + 100.0) / 14 + 10.0) / 3)
    assert np.all(np.isfinite(res.per_joint))
    # per joint: the mean over the frames where that joint is known in both
    assert res.per_joint[0] == pytest.approx((10.0 + 100.0 + 10.0) / 3)
    assert res.per_joint[3] == pytest.approx(10.0) and res.per_joint[5] == pytest.approx(10.0)
    pred[:, 7] = np.nan  # a joint known in no frame: NaN, not 0
    res = humaneva_error(pred, gt)
    assert np.isnan(res.per_joint[7]) and np.all(np.isnan(res.joint_offset[7]))
    assert np.isfinite(res.per_joint[np.arange(15) != 7]).all()


def test_frames_matched_by_index():
    gt = _gt(10)
    gt_frames = np.arange(100, 110)
    pred_frames = np.arange(105, 115)  # 5 common frames: 105..109
    pred = np.zeros((10, 15, 3))
    pred[:5] = gt[5:] + 0.002  # the matching rows, 2 mm off in x, y, z
    pred[5:] = 99.0  # frames 110..114 have no gt and must be ignored
    res = humaneva_error(pred, gt, pred_frames, gt_frames)
    np.testing.assert_array_equal(res.frames, np.arange(105, 110))
    assert res.matched == 5 and res.pred_frames == 10 and res.gt_frames == 10
    assert res.mean == pytest.approx(2.0 * np.sqrt(3.0))


def test_errors_are_typed():
    gt = _gt(3)
    with pytest.raises(EvalError, match="no common frame"):
        humaneva_error(gt, gt, np.arange(3), np.arange(10, 13))
    with pytest.raises(EvalError, match="frame indices"):
        humaneva_error(gt[:2], gt)
    with pytest.raises(EvalError, match="no joint"):
        humaneva_error(np.full_like(gt, np.nan), gt)
    from pfmocap.errors import ShapeError

    with pytest.raises(ShapeError):
        humaneva_error(gt[:, :14], gt)


def _write_pair(tmp_path):
    gt = _gt(6)
    offs = np.zeros((15, 3))
    offs[:, 0] = 0.03
    out = tmp_path / "out"
    sess = tmp_path / "session" / "groundtruth"
    out.mkdir()
    sess.mkdir(parents=True)
    write_joints_csv(out / "joints.csv", np.arange(6), gt + offs)
    write_joints_csv(sess / "joints.csv", np.arange(6), gt)
    return out, tmp_path / "session"


def test_files_and_folders(tmp_path):
    out, session = _write_pair(tmp_path)
    assert resolve_joints_path(out) == out / "joints.csv"
    assert resolve_joints_path(session) == session / "groundtruth" / "joints.csv"
    res = evaluate_files(out, session)
    assert res.mean == pytest.approx(30.0, abs=1e-6)  # csv keeps enough digits for 1e-6 mm
    assert res.offset_corrected == pytest.approx(0.0, abs=1e-3)
    from pfmocap.errors import SessionError

    with pytest.raises(SessionError, match="joints.csv"):
        resolve_joints_path(tmp_path)


def test_cli_table_json_and_plot(tmp_path):
    out, session = _write_pair(tmp_path)
    runner = CliRunner()
    r = runner.invoke(main, ["eval", str(out / "joints.csv"), str(session)])
    assert r.exit_code == 0, r.output
    assert "mean error" in r.output and "30.0 mm" in r.output and "l_wrist" in r.output
    png = tmp_path / "err.png"
    r = runner.invoke(main, ["eval", str(out), str(session), "--json", "--plot", str(png)])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["mean_mm"] == pytest.approx(30.0, abs=1e-6)
    assert d["matched_frames"] == 6 and d["lost_fraction"] == 0.0
    assert set(d["per_joint_mm"]) == set(JOINT_NAMES)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = runner.invoke(main, ["eval", str(out), str(tmp_path)])
    assert r.exit_code != 0 and "joints.csv" in r.output


def test_frame_offset_compares_shifted_frames(tmp_path):
    """A prediction one frame behind its reference's numbering (the track's frame f + 1 shows
    the reference's frame f) scores exactly 0 with frame_offset 1, and is scored on the frames
    both then have; the other direction and no offset are not."""
    gt = _gt(8)
    (tmp_path / "gt").mkdir()
    write_joints_csv(tmp_path / "gt" / "joints.csv", np.arange(8), gt)
    pred = np.concatenate([gt[:1] + 0.1, gt[:-1]])  # pred frame f + 1 = gt frame f
    write_joints_csv(tmp_path / "pred.csv", np.arange(8), pred)
    res = evaluate_files(tmp_path / "pred.csv", tmp_path / "gt" / "joints.csv", frame_offset=1)
    assert res.mean == pytest.approx(0.0, abs=1e-6) and res.matched == 7
    np.testing.assert_array_equal(res.frames, np.arange(1, 8))  # the prediction's frames
    assert "tracked frame f +1" in res.note
    plain = evaluate_files(tmp_path / "pred.csv", tmp_path / "gt" / "joints.csv")
    back = evaluate_files(tmp_path / "pred.csv", tmp_path / "gt" / "joints.csv", frame_offset=-1)
    assert plain.matched == 8 and back.matched == 7
    assert plain.mean > 100.0 and back.mean > plain.mean  # gt moves ~0.5 m per frame
    with pytest.raises(ValueError, match="whole number"):
        evaluate_files(tmp_path / "pred.csv", tmp_path / "gt" / "joints.csv", frame_offset=0.5)
    r = CliRunner().invoke(main, ["eval", str(tmp_path / "pred.csv"), str(tmp_path / "gt"), "--frame-offset", "1",
                                  "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["matched_frames"] == 7 and d["mean_mm"] == pytest.approx(0.0, abs=1e-6)


def test_eval_notes_the_frame_shift_recorded_at_import(tmp_path):
    """An OUT whose session's import.toml records a pose2d frame shift (pfmocap import pose2sim):
    eval against a .trc says which --frame-offset compares in step; not with that offset given, not
    without the record."""
    from pfmocap.io.joints import JointTable
    from pfmocap.io.trc import joints_to_trc, write_trc

    gt = _gt(6)
    write_trc(tmp_path / "ref.trc", joints_to_trc(JointTable(np.arange(6), gt), fps=60.0))
    session, out = tmp_path / "S", tmp_path / "OUT"
    session.mkdir()
    out.mkdir()
    write_joints_csv(out / "joints.csv", np.arange(6), gt)
    (out / "run.toml").write_text(f'[pfmocap]\nsession = "{session}"\n')
    args = ["eval", str(out), str(tmp_path / "ref.trc")]
    for record, offset, noted in ((None, 0, False), (1, 0, True), (1, 1, False), (0, 0, False)):
        text = 'importer = "pose2sim"\n' + ("" if record is None else f"[pose2d]\nframe_shift = {record}\n")
        (session / "import.toml").write_text(text)
        r = CliRunner().invoke(main, [*args, "--frame-offset", str(offset)])
        assert r.exit_code == 0, r.output
        assert ("compares in step with --frame-offset 1" in r.output) == noted, (record, offset, r.output)
        d = json.loads(CliRunner().invoke(main, [*args, "--frame-offset", str(offset), "--json"]).output)
        assert d.get("recorded_pose2d_frame_shift") == (1 if noted else None)
