import cv2
import numpy as np
import pytest

from pfmocap.errors import SessionError, ShapeError
from pfmocap.export import read_pose_csv, write_pose_csv
from pfmocap.viz import draw_joints, overlay_silhouette, plot_error_per_frame, tile_images


def test_pose_csv_round_trip_and_append(tmp_path):
    rng = np.random.default_rng(1)
    names = ("root_tx", "root_ty", "l_knee_flex")
    poses = rng.normal(size=(4, 3))
    path = tmp_path / "pose.csv"
    write_pose_csv(path, np.arange(2), poses[:2], names)
    write_pose_csv(path, np.arange(2, 4), poses[2:], names, append=True)
    table = read_pose_csv(path)
    assert table.dof_names == names
    np.testing.assert_array_equal(table.frames, np.arange(4))
    np.testing.assert_allclose(table.poses, poses, atol=1e-7)


def test_pose_csv_append_refuses_other_model(tmp_path):
    path = tmp_path / "pose.csv"
    write_pose_csv(path, [0], np.zeros((1, 2)), ("a", "b"))
    with pytest.raises(SessionError, match="header"):
        write_pose_csv(path, [1], np.zeros((1, 2)), ("a", "c"), append=True)


def test_pose_csv_shape_checked(tmp_path):
    with pytest.raises(ShapeError):
        write_pose_csv(tmp_path / "p.csv", [0, 1], np.zeros((1, 2)), ("a", "b"))


def test_overlay_draws_outline_on_mask_boundary_only():
    img = np.zeros((40, 50, 3), np.uint8)
    mask = np.zeros((40, 50), bool)
    mask[10:30, 15:35] = True
    out = overlay_silhouette(img, mask, thickness=1)
    changed = (out != img).any(axis=2)
    assert changed[10, 20] and changed[20, 15]          # on the boundary
    assert not changed[20, 25] and not changed[2, 2]     # interior and far outside untouched


def test_draw_joints_skips_unknown():
    img = np.zeros((30, 30, 3), np.uint8)
    uv = np.full((15, 2), np.nan)
    uv[0] = (10, 10)
    out = draw_joints(img, uv, radius=2)
    assert out[10, 10].any() and not out[25, 25].any()


def test_tile_and_plot(tmp_path):
    grid = tile_images([np.full((10, 12, 3), i * 40, np.uint8) for i in range(3)], columns=2)
    assert grid.shape == (20, 24, 3) and grid[15, 5, 0] == 80 and grid[15, 20, 0] == 0
    p = plot_error_per_frame(tmp_path / "e.png", {"a": (np.arange(5), np.arange(5.0)),
                                                  "b": (np.arange(5), np.ones(5), np.ones(5))})
    img = cv2.imread(str(p))  # a picture with two coloured lines on it, not just a file
    assert img.ndim == 3 and min(img.shape[:2]) > 100
    colours = {tuple(int(v) for v in px) for px in img.reshape(-1, 3)[::7]}
    assert len(colours) > 10
