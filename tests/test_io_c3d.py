"""C3D files (ezc3d): round trip, missing points, frame numbers, gaps, units, bad files, the
tracked output's joints.c3d and `pfmocap eval` with C3D on either side."""

from __future__ import annotations

import numpy as np
import pytest

from pfmocap.errors import SessionError
from pfmocap.evaluate import evaluate_files
from pfmocap.io.c3d import joints_to_c3d, read_c3d, read_c3d_joints, write_c3d
from pfmocap.io.joints import JOINT_NAMES, JointTable, write_joints_csv
from pfmocap.io.trc import POSE2SIM_JOINT_MAP, TrcData, trc_to_joints


def _joints(n=5, first=10, seed=0):
    rng = np.random.default_rng(seed)
    pos = rng.normal(scale=0.5, size=(n, 15, 3)) + [0.0, 0.0, 1.0]
    pos[2, 4] = np.nan  # one joint not known in one frame
    return JointTable(np.arange(first, first + n), pos)


def test_joints_round_trip_keeps_frames_positions_and_missing(tmp_path):
    table = _joints()
    p = write_c3d(tmp_path / "j.c3d", joints_to_c3d(table, 60.0))
    data = read_c3d(p)
    assert data.marker_names == tuple(JOINT_NAMES) and data.units == "mm" and data.rate == 60.0
    np.testing.assert_array_equal(data.frames, table.frames + 1)  # 1-based, like TRC's Frame#
    np.testing.assert_allclose(data.times, table.frames / 60.0)
    back = read_c3d_joints(p)
    np.testing.assert_array_equal(back.frames, table.frames)
    assert np.isnan(back.positions[2, 4]).all() and np.isfinite(np.delete(back.positions.reshape(-1, 3),
                                                                            2 * 15 + 4, axis=0)).all()
    # float32 storage in mm: within 1e-4 mm of metres-scale values
    np.testing.assert_allclose(back.positions, table.positions, atol=1e-7, equal_nan=True)


def test_gaps_are_written_as_points_not_seen(tmp_path):
    t = _joints(n=4)
    gapped = JointTable(t.frames[[0, 1, 3]], t.positions[[0, 1, 3]])
    back = read_c3d_joints(write_c3d(tmp_path / "g.c3d", joints_to_c3d(gapped, 30.0)))
    np.testing.assert_array_equal(back.frames, np.arange(t.frames[0], t.frames[3] + 1))
    assert np.isnan(back.positions[2]).all()
    np.testing.assert_allclose(back.positions[[0, 1, 3]], gapped.positions, atol=1e-7, equal_nan=True)
    with pytest.raises(ValueError, match="must increase"):
        d = joints_to_c3d(t, 30.0)
        write_c3d(tmp_path / "x.c3d", TrcData(d.marker_names, d.frames[::-1], d.times, d.positions, rate=30.0))


def test_units_and_negative_residuals_of_a_marker_system_file(tmp_path):
    import ezc3d

    # a file as a marker system writes it: metres, a point with residual -1 and zero coordinates
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [100.0]
    c["parameters"]["POINT"]["LABELS"]["value"] = ("A", "B")
    c["parameters"]["POINT"]["UNITS"]["value"] = ["m"]
    pts = np.ones((4, 2, 3))
    pts[:3] = np.arange(18, dtype=float).reshape(3, 2, 3)
    pts[:3, 1, 2] = 0.0
    c["data"]["points"] = pts
    res = np.zeros((1, 2, 3))
    res[0, 1, 2] = -1.0
    c["data"]["meta_points"] = {"residuals": res, "camera_masks": np.zeros((7, 2, 3), dtype=bool)}
    c.write(str(tmp_path / "m.c3d"))
    d = read_c3d(tmp_path / "m.c3d")
    assert d.units == "m" and d.marker_names == ("A", "B") and d.rate == 100.0
    np.testing.assert_array_equal(d.frames, [1, 2, 3])
    assert np.isnan(d.positions[2, 1]).all()
    np.testing.assert_allclose(d.marker("A"), pts[:3, 0].T)
    np.testing.assert_allclose(d.in_metres()[:2, 1], pts[:3, 1, :2].T)


def test_pose2sim_named_points_map_to_the_joints(tmp_path):
    names = sorted({m for ms in POSE2SIM_JOINT_MAP.values() for m in ms})
    rng = np.random.default_rng(1)
    pos = rng.normal(size=(3, len(names), 3)) * 500.0  # mm
    data = TrcData(tuple(names), np.arange(1, 4), np.arange(3) / 60.0, pos, rate=60.0, units="mm")
    p = write_c3d(tmp_path / "p2s.c3d", data)
    expect = trc_to_joints(data, axes=("x", "y", "z"), marker_map=POSE2SIM_JOINT_MAP)
    np.testing.assert_allclose(read_c3d_joints(p).positions, expect.positions, atol=1e-6)


def test_bad_files_are_one_line_session_errors(tmp_path):
    with pytest.raises(SessionError, match="no such C3D file"):
        read_c3d(tmp_path / "absent.c3d")
    (tmp_path / "junk.c3d").write_bytes(b"not a c3d file" * 40)
    with pytest.raises(SessionError, match="junk.c3d: not a readable C3D file"):
        read_c3d(tmp_path / "junk.c3d")
    other = TrcData(("X", "Y"), np.arange(1, 3), np.arange(2) / 60.0, np.zeros((2, 2, 3)), rate=60.0,
                    units="mm")
    with pytest.raises(SessionError, match="neither pfmocap's 15 joints nor Pose2Sim's keypoints"):
        read_c3d_joints(write_c3d(tmp_path / "o.c3d", other))


def test_eval_reads_c3d_on_either_side(tmp_path):
    gt = _joints(n=6, first=0, seed=2)
    pred = JointTable(gt.frames, gt.positions + [0.01, 0.0, 0.0])  # 10 mm off everywhere
    write_joints_csv(tmp_path / "pred.csv", pred.frames, pred.positions)
    write_c3d(tmp_path / "gt.c3d", joints_to_c3d(gt, 60.0))
    write_c3d(tmp_path / "pred.c3d", joints_to_c3d(pred, 60.0))
    a = evaluate_files(tmp_path / "pred.csv", tmp_path / "gt.c3d")
    b = evaluate_files(tmp_path / "pred.c3d", tmp_path / "gt.c3d")
    for r in (a, b):
        np.testing.assert_allclose(r.mean, 10.0, atol=1e-3)
        np.testing.assert_allclose(r.offset_corrected, 0.0, atol=1e-3)
