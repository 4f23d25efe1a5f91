"""Body proportions from silhouettes: the size search finds a segment length the masks show."""

import dataclasses

import numpy as np
import pytest

from pfmocap.body.fit import fit_to_joints
from pfmocap.body.shape import N_SIZE_COEFFS
from pfmocap.errors import ConfigError
from pfmocap.io.session import load_session, write_gt_mask_png
from pfmocap.tracking import TrackConfig
from pfmocap.tracking.config import InitConfig, OutputConfig, SizeConfig
from pfmocap.tracking.scoring import BodyModel
from pfmocap.tracking.sizing import SizeSearch, refine_start
from pfmocap.tracking.tracker import Tracker

SHANK, UPPER_ARM = 6, 7


@pytest.fixture(scope="module")
def model_session(tmp_path_factory):
    """A 4-frame synthetic session whose true masks are the tracker's own body, shank +2 std and
    upper arm -2 std, posed by the ground-truth joints; and that body's coefficients and poses."""
    from pfmocap.body.shape import size_from_coefficients
    from pfmocap.synth import generate, preset

    root = tmp_path_factory.mktemp("sizing") / "s"
    generate(root, preset("test", scene="lab", motion="walk", frames=4, fps=10.0, seed=4, backgrounds=1))
    session = load_session(root)
    tr = Tracker(session, root / "unused", TrackConfig(masks="groundtruth"))
    h = float(session.subject["height_m"])
    true = np.zeros(N_SIZE_COEFFS)
    true[[SHANK, UPPER_ARM]] = [2.0, -2.0]
    body = BodyModel.build(tr.skeleton, size_from_coefficients(true, h))
    gt = session.groundtruth.positions @ tr.A.T
    poses = np.array([fit_to_joints(tr.skeleton, gt[f], height_m=h, size_coeffs=true).pose
                      for f in range(len(gt))])
    for f, pose in enumerate(poses):
        for cam, mask in zip(session.camera_names, body.masks(pose, tr.cams)):
            write_gt_mask_png(root, cam, f, mask)
    return load_session(root), h, true, poses


def test_size_search_finds_the_segments_the_silhouettes_show(model_session, tmp_path):
    session, h, true, poses = model_session
    size = SizeConfig(modes=(SHANK, UPPER_ARM), sweeps=2, step=1.0, budget=300, scale=1, prior_weight=0.0)
    tr = Tracker(session, tmp_path / "o", TrackConfig(masks="groundtruth", size=size))
    start = np.zeros(N_SIZE_COEFFS)  # the population mean: shank 2 std short, upper arm 2 std long
    search = SizeSearch(tr, [0, 2], poses[[0, 2]], h, None)
    base, _ = search.cost(start)
    right, _ = search.cost(true)
    assert right < 0.5 * base  # the true body fits its own masks much better
    c, cost = search.search(start)
    assert c[SHANK] >= 1.0 and c[UPPER_ARM] <= -1.0, c
    assert cost < base and search.evaluations > 0
    np.testing.assert_array_equal(np.delete(c, [SHANK, UPPER_ARM]), 0.0)  # other modes untouched


def test_a_short_run_keeps_the_joints_size_and_a_long_one_records_its_window(model_session, tmp_path):
    session, _h, _true, _poses = model_session
    small = {"budget": 180, "masks": "groundtruth", "init": InitConfig(passes=1),
             "output": OutputConfig(overlays=False)}
    cfg = TrackConfig(**small, size=SizeConfig(frames=2, span=4, min_run=10, modes=(SHANK,), sweeps=1,
                                               budget=200, track_budget=200))
    tr = Tracker(session, tmp_path / "o", cfg)
    start = tr.initializer.body(0)
    assert refine_start(tr, start, [0, 1, 2, 3]) is start  # 4 frames < min_run
    tr2 = Tracker(session, tmp_path / "o2", dataclasses.replace(cfg, size=dataclasses.replace(cfg.size, min_run=4)))
    first = tr2.initializer.body(0)
    new = refine_start(tr2, first, [0, 1, 2, 3])
    assert new.meta["size_frames"] == [0, 3] and len(new.meta["coeffs"]) == N_SIZE_COEFFS
    assert new.meta["coeffs"][SHANK] > first.meta["coeffs"][SHANK]  # towards the masks' long shank
    assert new.size.segment_length("l_foot") > first.size.segment_length("l_foot")
    assert new.pose.shape == (tr.skeleton.n_dofs,)
    # a size measured on several frames of joints is searched too (when = "always", the
    # default), kept with when = "one_frame"
    tr1 = Tracker(session, tmp_path / "o1", dataclasses.replace(cfg, size=dataclasses.replace(
        cfg.size, min_run=4, when="one_frame")))
    kept = tr1.initializer.body(0)
    assert refine_start(tr1, kept, [0, 1, 2, 3], measured=True) is kept
    assert cfg.size.when == "always"
    tr3 = Tracker(session, tmp_path / "o3", dataclasses.replace(cfg, size=dataclasses.replace(
        cfg.size, min_run=4)))
    again = refine_start(tr3, tr3.initializer.body(0), [0, 1, 2, 3], measured=True)
    assert again.meta["coeffs"] == new.meta["coeffs"]  # the same search as without the measurement


@pytest.mark.parametrize("bad", [{"frames": -1}, {"budget": 10}, {"scale": 3}, {"modes": (17,)},
                                 {"prior_weight": -1.0}, {"when": "sometimes"}])
def test_size_config_is_checked(bad):
    with pytest.raises(ConfigError, match="size"):
        SizeConfig(**bad)
