"""Joint tables: exact header, NaN as empty cells, row errors with line numbers, append."""

from __future__ import annotations

import numpy as np
import pytest

from pfmocap.errors import SessionError, ShapeError
from pfmocap.io.joints import (
    CSV_COLUMNS,
    JOINT_NAMES,
    JointTable,
    read_joints_csv,
    write_joints_csv,
)


def _positions(n_frames: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(-2.0, 2.0, size=(n_frames, 15, 3)).round(6)


def test_joint_names_order_and_header():
    assert JOINT_NAMES == ("pelvis", "thorax", "head", "l_shoulder", "l_elbow", "l_wrist",
                           "r_shoulder", "r_elbow", "r_wrist", "l_hip", "l_knee", "l_ankle",
                           "r_hip", "r_knee", "r_ankle")
    assert CSV_COLUMNS[:4] == ("frame", "pelvis_x", "pelvis_y", "pelvis_z")
    assert CSV_COLUMNS[-1] == "r_ankle_z" and len(CSV_COLUMNS) == 46


def test_round_trip_with_nan_cells(tmp_path):
    pos = _positions(4)
    pos[1, 2] = np.nan          # head unknown in frame 11
    pos[3, :] = np.nan          # nothing known in frame 13
    frames = np.array([10, 11, 12, 13])
    p = tmp_path / "joints.csv"
    write_joints_csv(p, frames, pos)
    lines = p.read_text().splitlines()
    assert lines[0] == ",".join(CSV_COLUMNS)
    cells = lines[2].split(",")
    assert cells[0] == "11" and cells[7:10] == ["", "", ""]
    assert lines[4] == "13" + "," * 45          # all empty, never 0
    assert "nan" not in p.read_text().lower()
    t = read_joints_csv(p)
    assert t.frames.dtype == np.int64 and t.positions.dtype == np.float64
    np.testing.assert_array_equal(t.frames, frames)
    np.testing.assert_array_equal(np.isnan(t.positions), np.isnan(pos))
    np.testing.assert_allclose(t.positions, pos, atol=5e-7, equal_nan=True)
    np.testing.assert_array_equal(t.get(12), t.positions[2])
    assert t.get(99) is None


def test_micrometre_precision(tmp_path):
    pos = np.full((1, 15, 3), 1.23456789)
    write_joints_csv(tmp_path / "j.csv", [0], pos)
    t = read_joints_csv(tmp_path / "j.csv")
    assert np.max(np.abs(t.positions - pos)) <= 5e-7


def test_append_writes_header_once(tmp_path):
    p = tmp_path / "out" / "joints.csv"
    pos = _positions(3, seed=1)
    write_joints_csv(p, [0], pos[:1], append=True)     # new file: header written
    write_joints_csv(p, [1, 2], pos[1:], append=True)  # existing: rows only
    text = p.read_text()
    assert text.count("frame,pelvis_x") == 1 and len(text.splitlines()) == 4
    t = read_joints_csv(p)
    np.testing.assert_array_equal(t.frames, [0, 1, 2])
    np.testing.assert_allclose(t.positions, pos, atol=5e-7)
    write_joints_csv(p, [5], pos[:1])                  # append=False overwrites
    np.testing.assert_array_equal(read_joints_csv(p).frames, [5])


def test_append_drops_partial_last_row(tmp_path):
    p = tmp_path / "joints.csv"
    pos = _positions(2, seed=2)
    write_joints_csv(p, [0], pos[:1])
    with open(p, "a") as fh:
        fh.write("1,0.5,0.25")  # an interrupted write
    write_joints_csv(p, [1], pos[1:], append=True)
    t = read_joints_csv(p)
    np.testing.assert_array_equal(t.frames, [0, 1])
    np.testing.assert_allclose(t.positions[1], pos[1], atol=5e-7)


def test_append_refuses_other_header(tmp_path):
    p = tmp_path / "joints.csv"
    p.write_text("frame,a,b\n")
    with pytest.raises(SessionError, match="joints.csv.*different header"):
        write_joints_csv(p, [0], _positions(1), append=True)


@pytest.mark.parametrize("header, where", [
    (",".join(CSV_COLUMNS[:-1]), "column 46"),
    (",".join(("frame", "pelvis_y", "pelvis_x") + CSV_COLUMNS[3:]), "column 2 is 'pelvis_y'"),
    (",".join(("Frame",) + CSV_COLUMNS[1:]), "column 1"),
    ("", "empty file"),
])
def test_bad_header(tmp_path, header, where):
    p = tmp_path / "bad.csv"
    p.write_text(header + "\n")
    with pytest.raises(SessionError, match=where) as ei:
        read_joints_csv(p)
    assert "bad.csv" in str(ei.value)


def _good_row(frame: int) -> list[str]:
    return [str(frame)] + ["0.5"] * 45


@pytest.mark.parametrize("mutate, match", [
    (lambda r: r[:-1], "line 3: expected 46"),
    (lambda r: ["x"] + r[1:], "line 3: frame 'x' is not an integer"),
    (lambda r: r[:5] + ["abc"] + r[6:], "line 3: column thorax_y: 'abc' is not a number"),
    (lambda r: r[:1] + ["", "", "0.1"] + r[4:], "line 3: joint\\(s\\) pelvis have only some"),
    (lambda r: r[:1] + ["inf"] + r[2:], "line 3: column pelvis_x: infinite"),
    (lambda r: ["0"] + r[1:], "line 3: frame 0 does not follow frame 0"),
])
def test_bad_rows_name_file_and_line(tmp_path, mutate, match):
    p = tmp_path / "rows.csv"
    lines = [",".join(CSV_COLUMNS), ",".join(_good_row(0)), ",".join(mutate(_good_row(1)))]
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(SessionError, match=match) as ei:
        read_joints_csv(p)
    assert str(p) in str(ei.value)


def test_missing_file(tmp_path):
    with pytest.raises(SessionError, match="nope.csv: file not found"):
        read_joints_csv(tmp_path / "nope.csv")


def test_header_only_is_empty_table(tmp_path):
    p = tmp_path / "j.csv"
    write_joints_csv(p, np.zeros(0, np.int64), np.zeros((0, 15, 3)))
    t = read_joints_csv(p)
    assert len(t) == 0 and t.positions.shape == (0, 15, 3)


def test_write_rejects_partial_nan_and_bad_shapes(tmp_path):
    pos = _positions(1)
    pos[0, 4, 1] = np.nan
    with pytest.raises(SessionError, match="frame 7: joint l_elbow"):
        write_joints_csv(tmp_path / "j.csv", [7], pos)
    with pytest.raises(ShapeError):
        write_joints_csv(tmp_path / "j.csv", [0, 1], _positions(1))
    with pytest.raises(ShapeError):
        write_joints_csv(tmp_path / "j.csv", [0], np.zeros((1, 14, 3)))


def test_joint_table_validation():
    with pytest.raises(ValueError, match="strictly increasing"):
        JointTable(np.array([2, 1]), np.zeros((2, 15, 3)))
    with pytest.raises(ShapeError):
        JointTable(np.array([0]), np.zeros((1, 15)))
    t = JointTable(np.array([0, 3]), np.zeros((2, 15, 3), np.float32))
    assert t.positions.dtype == np.float64 and not t.positions.flags.writeable


def test_append_refuses_frames_not_after_the_last(tmp_path):
    p = tmp_path / "joints.csv"
    write_joints_csv(p, [0, 1], _positions(2))
    with pytest.raises(SessionError, match="cannot append frame 1: the file already ends at frame 1"):
        write_joints_csv(p, [1], _positions(1), append=True)
    with pytest.raises(SessionError, match="strictly increasing"):
        write_joints_csv(tmp_path / "k.csv", [3, 2], _positions(2))
    np.testing.assert_array_equal(read_joints_csv(p).frames, [0, 1])  # untouched
