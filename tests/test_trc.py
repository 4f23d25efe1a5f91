"""TRC files: write/read round trip, NaN cells, units, axis mapping, the shared Pose2Sim reference."""

from __future__ import annotations

import numpy as np
import pytest

from pfmocap.errors import SessionError
from pfmocap.io.joints import JOINT_NAMES, JointTable
from pfmocap.io.trc import (
    POSE2SIM_JOINT_MAP,
    TrcData,
    axis_matrix,
    joints_to_trc,
    read_trc,
    trc_to_joints,
    write_trc,
)


def _trc(n=4, m=3, units="m", seed=0):
    rng = np.random.default_rng(seed)
    pos = rng.normal(size=(n, m, 3))
    pos[1, 0] = np.nan
    return TrcData(tuple(f"M{i}" for i in range(m)), np.arange(1, n + 1), np.arange(1, n + 1) / 50.0,
                   pos, rate=50.0, units=units)


def test_round_trip_exact_with_nan(tmp_path):
    d = _trc()
    p = write_trc(tmp_path / "a.trc", d)
    lines = p.read_text().splitlines()
    assert lines[0].startswith("PathFileType\t4\t(X/Y/Z)\ta.trc")
    assert lines[1].split("\t")[:5] == ["DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units"]
    assert lines[2].split("\t")[:5] == ["50", "50", "4", "3", "m"]
    assert lines[3].split("\t")[:6] == ["Frame#", "Time", "M0", "", "", "M1"]
    assert lines[4].split("\t")[2:5] == ["X1", "Y1", "Z1"]
    assert "\t\t\t" in lines[7]  # frame 2: marker M0 empty cells
    r = read_trc(p)
    assert r.marker_names == d.marker_names and r.rate == 50.0 and r.units == "m"
    np.testing.assert_array_equal(r.frames, d.frames)
    np.testing.assert_array_equal(r.times, d.times)
    np.testing.assert_array_equal(r.positions, d.positions)  # repr() floats: exact
    np.testing.assert_array_equal(r.marker("M2"), d.positions[:, 2])
    with pytest.raises(KeyError):
        r.marker("nope")


def test_units_mm(tmp_path):
    d = _trc(units="mm")
    r = read_trc(write_trc(tmp_path / "mm.trc", d))
    assert r.units == "mm"
    np.testing.assert_allclose(r.in_metres(), d.positions / 1000.0, equal_nan=True)


def test_axis_matrix():
    M = axis_matrix(("y", "z", "x"))
    np.testing.assert_array_equal(M @ np.array([1.0, 2.0, 3.0]), [2.0, 3.0, 1.0])
    np.testing.assert_array_equal(axis_matrix(("x", "z", "-y")) @ np.array([1.0, 2.0, 3.0]), [1.0, 3.0, -2.0])
    for bad in (("x", "x", "z"), ("x", "y"), ("x", "y", "w")):
        with pytest.raises(ValueError):
            axis_matrix(bad)


@pytest.mark.parametrize("axes, units", [(("y", "z", "x"), "m"), (("x", "z", "-y"), "mm")])
def test_joints_trc_round_trip(tmp_path, axes, units):
    rng = np.random.default_rng(1)
    pos = rng.normal(size=(3, 15, 3))
    pos[2, 7] = np.nan
    table = JointTable(np.array([0, 1, 2]), pos)
    d = joints_to_trc(table, fps=60.0, axes=axes, units=units)
    assert d.marker_names == JOINT_NAMES
    np.testing.assert_array_equal(d.frames, [1, 2, 3])
    np.testing.assert_allclose(d.times, [0.0, 1 / 60, 2 / 60])
    scale = 1000.0 if units == "mm" else 1.0
    M = axis_matrix(axes)
    np.testing.assert_allclose(d.positions[0, 4], scale * (M @ pos[0, 4]))
    back = trc_to_joints(read_trc(write_trc(tmp_path / "j.trc", d)), axes=axes)
    np.testing.assert_array_equal(back.frames, table.frames)
    np.testing.assert_allclose(back.positions, pos, rtol=1e-12, atol=1e-12, equal_nan=True)


@pytest.mark.parametrize("edit, match", [
    (lambda ls: ["Hello"] + ls[1:], "not a TRC file"),
    (lambda ls: ls[:2] + [ls[2].replace("\tm\t", "\tinch\t")] + ls[3:], "unknown Units"),
    (lambda ls: ls[:-1], "3 data rows, NumFrames says 4"),
    (lambda ls: ls[:-1] + ["x\t0.1"], "line 10"),
])
def test_bad_trc_names_file(tmp_path, edit, match):
    p = write_trc(tmp_path / "b.trc", _trc())
    p.write_text("\n".join(edit(p.read_text().splitlines())) + "\n")
    with pytest.raises(SessionError, match=match) as ei:
        read_trc(p)
    assert "b.trc" in str(ei.value)


def test_missing_or_binary_trc_names_file(tmp_path):
    with pytest.raises(SessionError, match="nope.trc: file not found"):
        read_trc(tmp_path / "nope.trc")
    p = tmp_path / "bin.trc"
    p.write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(SessionError, match="bin.trc: cannot read"):
        read_trc(p)


def test_shared_pose2sim_reference(shared_data):
    p = shared_data / "pose2sim_demo" / "reference" / "balancing_pose2sim_keypoints.trc"
    if not p.is_file():
        pytest.skip("pose2sim reference TRC absent")
    d = read_trc(p)
    assert d.rate == 60.0 and d.units == "m" and len(d.marker_names) == 21
    assert d.positions.shape == (100, 21, 3) and d.marker_names[:2] == ("RHip", "RKnee")
    np.testing.assert_array_equal(d.frames, np.arange(1, 101))
    np.testing.assert_allclose(d.positions[0, 0], [-0.06497214796810755, 0.9015045550714222,
                                                   -1.4005886926185436])
    j = trc_to_joints(d, axes=("y", "z", "x"), marker_map=POSE2SIM_JOINT_MAP)
    np.testing.assert_array_equal(j.frames, np.arange(100))
    # Z-up world: the head is ~0.8 m above the pelvis and the ankles are near the floor
    assert np.all(np.isfinite(j.positions))
    up = j.positions[..., 2]
    assert np.all(up[:, 2] - up[:, 0] > 0.5)
    assert np.all(up[:, [11, 14]].min(axis=1) < 0.3)
    np.testing.assert_allclose(j.positions[:, 0], (j.positions[:, 9] + j.positions[:, 12]) / 2)
    with pytest.raises(KeyError, match="not in the TRC file"):
        trc_to_joints(d)  # markers are not named like the 15 joints
