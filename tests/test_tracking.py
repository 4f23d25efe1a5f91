"""Tracker: outputs per the session format, determinism, resume, limits, convergence."""

import numpy as np
import pytest

from pfmocap._config import load_toml
from pfmocap.errors import ConfigError, OutputError
from pfmocap.export.pose_csv import read_pose_csv
from pfmocap.io.joints import read_joints_csv
from pfmocap.io.session import load_session
from pfmocap.tracking import TrackConfig, track
from pfmocap.tracking.config import InitConfig, OutputConfig
from pfmocap.tracking.frames import world_to_model

SMALL = {"budget": 480, "masks": "groundtruth", "init": InitConfig(passes=2),
         "output": OutputConfig(overlays=False)}


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    from pfmocap.synth import generate, preset

    root = tmp_path_factory.mktemp("track") / "s"
    generate(root, preset("test", scene="lab", motion="walk", frames=6, fps=30.0, seed=3, backgrounds=1))
    return load_session(root)


def test_outputs_follow_the_session_format(session, tmp_path):
    cfg = TrackConfig(**{**SMALL, "output": OutputConfig(overlays=True)})
    res = track(session, tmp_path / "out", cfg, progress=False)
    out = tmp_path / "out"
    for name in ("joints.csv", "pose.csv", "motion.bvh", "joints.trc", "joints.c3d", "run.toml",
                 "overlay_000005.png"):
        assert (out / name).is_file(), name
    from pfmocap.io.c3d import read_c3d_joints
    from pfmocap.io.trc import read_trc, trc_to_joints

    back = trc_to_joints(read_trc(out / "joints.trc"))
    np.testing.assert_allclose(back.positions, res.joints, atol=1e-6)  # world z-up: exact axis relabel
    c3d = read_c3d_joints(out / "joints.c3d")  # the world frame in mm (float32: < 1e-4 mm)
    np.testing.assert_array_equal(c3d.frames, session.frame_indices)
    np.testing.assert_allclose(c3d.positions, res.joints, atol=1e-6)
    joints = read_joints_csv(out / "joints.csv")
    np.testing.assert_array_equal(joints.frames, session.frame_indices)
    assert np.isfinite(joints.positions).all()
    pose = read_pose_csv(out / "pose.csv")
    assert pose.poses.shape == (6, 38)
    # the resolved config is written beside the output and reads back to the same config (with
    # likelihood.scale and keypoints.weight "auto" replaced by the numbers used: the session's
    # init_joints.csv gives the start, so the keypoint weight is 0)
    from dataclasses import replace

    from pfmocap._config import from_dict

    sizes = [session.image_size(c) for c in session.camera_names]
    used = replace(cfg, likelihood=cfg.likelihood.resolved(sizes),
                   keypoints=cfg.keypoints.resolved(detector_start=False))
    assert used.likelihood.scale in (1, 2, 4) and used.keypoints.weight == 0.0
    assert from_dict(TrackConfig, load_toml(out / "run.toml")["config"]) == used
    np.testing.assert_allclose(res.joints, joints.positions)


def test_poses_respect_joint_limits(session, tmp_path):
    from pfmocap.body.skeleton import make_skeleton

    res = track(session, tmp_path / "o", TrackConfig(**SMALL), progress=False)
    sk = make_skeleton("reduced")
    assert np.all(res.poses >= sk.lower - 1e-6) and np.all(res.poses <= sk.upper + 1e-6)


def test_same_seed_same_result_other_seed_differs(session, tmp_path):
    a = track(session, tmp_path / "a", TrackConfig(**SMALL), frames=(0, 3), progress=False)
    b = track(session, tmp_path / "b", TrackConfig(**SMALL), frames=(0, 3), progress=False)
    c = track(session, tmp_path / "c", TrackConfig(**SMALL, seed=1), frames=(0, 3), progress=False)
    np.testing.assert_array_equal(a.poses, b.poses)
    assert not np.allclose(a.poses, c.poses)


def test_resume_equals_uninterrupted_run(session, tmp_path):
    cfg = TrackConfig(**SMALL)
    full = track(session, tmp_path / "full", cfg, progress=False)
    part = track(session, tmp_path / "part", cfg, frames=(0, 3), progress=False)
    assert len(part.frames) == 3 and part.resumed_from is None
    resumed = track(session, tmp_path / "part", cfg, progress=False)
    assert resumed.resumed_from == 3
    np.testing.assert_array_equal(resumed.frames, full.frames)
    np.testing.assert_allclose(resumed.poses, full.poses, atol=1e-7)  # pose.csv keeps 7 decimals


def test_resume_refuses_another_configuration(session, tmp_path):
    track(session, tmp_path / "o", TrackConfig(**SMALL), frames=(0, 2), progress=False)
    with pytest.raises(OutputError, match="different configuration.*--restart"):
        track(session, tmp_path / "o", TrackConfig(**{**SMALL, "budget": 256}), progress=False)
    res = track(session, tmp_path / "o", TrackConfig(**{**SMALL, "budget": 256}), frames=(0, 2),
                progress=False, restart=True)
    assert res.resumed_from is None and len(res.frames) == 2


@pytest.mark.parametrize("strategy", ["hierarchical", "ps"])
def test_run_records_the_particles_and_layers_used(session, tmp_path, strategy):
    """One budget; run.toml [plan] and diagnostics.csv say what the strategy made of it."""
    import csv

    from pfmocap.tracking.tracker import Tracker

    cfg = TrackConfig(**{**SMALL, "strategy": strategy, "budget": 700})
    tr = Tracker(session, tmp_path / "o", cfg, frames=(0, 3))
    plan = tr.plan
    assert plan.budget == 700 and plan.particles == 700 // plan.layers
    assert plan == cfg.plan(tr.space)
    tr.run(progress=False)
    run = load_toml(tmp_path / "o" / "run.toml")
    assert run["config"]["budget"] == 700 and "budget" not in run["config"][strategy]
    assert run["plan"] == {"strategy": strategy, "budget": 700, "particles": plan.particles,
                           "layers": plan.layers, "evaluations": plan.evaluations}
    with open(tmp_path / "o" / "diagnostics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["particles"]) for r in rows] == [plan.particles] * 3
    later = rows[1:]  # the first frame: init.passes steps, their evaluations and layers summed
    assert all(int(r["evaluations"]) <= 700 and int(r["layers"]) == plan.layers for r in later)
    assert int(rows[0]["layers"]) == 2 * plan.layers
    assert 2 * 700 - 2 * plan.particles < int(rows[0]["evaluations"]) <= 2 * 700


def test_old_particles_layers_keys_say_what_replaced_them(tmp_path):
    from pfmocap._config import from_dict

    with pytest.raises(ConfigError, match="'particles' was replaced: budget = particles x layers"):
        from_dict(TrackConfig, {"particles": 800, "layers": 10}, where="run.toml")
    assert TrackConfig().budget == 8000 and TrackConfig().build_strategy().budget == 8000


def test_locks_on_from_an_offset_start(session, tmp_path):
    """Initial pelvis 0.4 m off (posture right): within a few frames the tracker is back on."""
    cfg = TrackConfig(budget=1200, masks="groundtruth", output=OutputConfig(overlays=False))
    res = track(session, tmp_path / "o", cfg, progress=False, init_pose_offset=(0.3, -0.25, 0.0))
    gt = session.groundtruth.positions
    pelvis_err = np.linalg.norm(res.joints[:, 0] - gt[res.frames, 0], axis=1)
    assert pelvis_err[-1] < 0.08, pelvis_err


@pytest.mark.parametrize("up", ["x", "y", "z", "-x", "-y", "-z"])
def test_world_to_model_takes_up_to_z(up):
    A = world_to_model(up)
    v = np.zeros(3)
    v["xyz".index(up[-1])] = -1.0 if up.startswith("-") else 1.0
    np.testing.assert_allclose(A @ v, [0, 0, 1])
    np.testing.assert_allclose(A @ A.T, np.eye(3))
    assert np.isclose(np.linalg.det(A), 1.0)


def test_posture_anchor_penalizes_posture_not_position(session):
    """Zero at the anchor's own posture and under any root shift; linear beyond the free radius."""
    from pfmocap.tracking.scoring import BodyModel, PostureAnchor
    from pfmocap.tracking.tracker import Tracker

    tr = Tracker(session, "unused", TrackConfig(**SMALL))
    size, pose, _ = tr.initialize()
    tr.body = BodyModel.build(tr.skeleton, size)
    score = tr.score_fn(int(session.frame_indices[0]))
    joints = tr.body.joints(pose[None])[0]
    anchor = PostureAnchor(score, joints, weight=1.0, free_m=0.05)
    fg = float(np.sum(score.obs.count_fb))
    assert fg > 0
    shifted = pose.copy()
    shifted[:3] += (0.4, -0.3, 0.1)  # the whole body moved: posture unchanged
    np.testing.assert_allclose(anchor.penalty(np.stack([pose, shifted])), 0.0, atol=1e-6 * fg)
    # one joint moved by 0.25 m relative to the pelvis: (0.25 - 0.05) m beyond -> 0.2 x foreground
    far = joints.copy()
    far[8] += (0.25, 0.0, 0.0)  # r_wrist
    moved = PostureAnchor(score, far, weight=1.0, free_m=0.05)
    assert moved.penalty(pose[None])[0] == pytest.approx(0.2 * fg, rel=1e-6)
    np.testing.assert_allclose(moved(pose[None]), score(pose[None]) + 0.2 * fg, rtol=1e-9)
    with pytest.raises(ValueError, match="pelvis"):
        PostureAnchor(score, np.full((15, 3), np.nan), 1.0, 0.05)


def test_one_observation_and_one_score_per_frame(session, tmp_path):
    """Masks are read once per frame and the score is built once per frame through the factory
    (the pluggable place of the likelihood); the estimate's error comes from that same score."""
    from pfmocap.tracking.scoring import make_score
    from pfmocap.tracking.tracker import Tracker

    built = []

    def factory(body, cams, obs, config):
        built.append(obs.frame)
        return make_score(body, cams, obs, config)

    tr = Tracker(session, tmp_path / "o", TrackConfig(**SMALL), frames=(0, 4), score_factory=factory)
    reads = []
    fg = tr.source.foreground
    tr.source.foreground = lambda f: (reads.append(f), fg(f))[1]
    res = tr.run(progress=False)
    assert built == reads == [0, 1, 2, 3]
    plain = track(session, tmp_path / "p", TrackConfig(**SMALL), frames=(0, 4), progress=False)
    np.testing.assert_array_equal(res.poses, plain.poses)


def test_engine_speed_settings_keep_the_result_and_stages_add_up(session, tmp_path):
    """Incremental rendering changes no pose (the same errors as the full render); coarse torso
    layers read the masks once per frame too; per-stage seconds cover the frames' time."""
    from pfmocap.tracking.config import EngineConfig
    from pfmocap.tracking.tracker import STAGES, Tracker

    full = track(session, tmp_path / "f", TrackConfig(**SMALL, engine=EngineConfig(incremental=False)),
                 frames=(0, 3), progress=False)
    inc = track(session, tmp_path / "i", TrackConfig(**SMALL), frames=(0, 3), progress=False)
    np.testing.assert_array_equal(inc.poses, full.poses)
    assert set(inc.stage_seconds) == set(STAGES) and min(inc.stage_seconds.values()) >= 0
    assert inc.stage_seconds["render"] > 0 and inc.stage_seconds["fk"] > 0
    # the render stage split by batch kind: limb layers ran incrementally, the torso in full
    assert inc.render_seconds["limbs"] > 0 and inc.render_seconds["full"] > 0
    assert sum(inc.render_seconds.values()) == pytest.approx(inc.stage_seconds["render"], rel=1e-9)
    assert full.render_seconds["limbs"] == 0
    import csv

    with open(tmp_path / "i" / "diagnostics.csv") as fh:
        total = sum(float(r["seconds"]) for r in csv.DictReader(fh))
    assert sum(inc.stage_seconds.values()) == pytest.approx(total, rel=0.05, abs=0.05)
    tr = Tracker(session, tmp_path / "c", TrackConfig(**SMALL, engine=EngineConfig(torso_scale=2)), frames=(0, 3))
    reads = []
    fg = tr.source.foreground
    tr.source.foreground = lambda f: (reads.append(f), fg(f))[1]
    coarse = tr.run(progress=False)
    assert reads == [0, 1, 2] and np.isfinite(coarse.poses).all()
    assert tr.observation(2).silhouette_at(2).scale == 2 and reads == [0, 1, 2]


def test_tracks_on_half_resolution_masks(session, tmp_path):
    """likelihood.scale = 2: the score sees masks halved per axis (a quarter of the pixels) with
    the cameras scaled to them, and the track stays about as close to the truth as at full size."""
    from pfmocap.evaluate import humaneva_error
    from pfmocap.observe.silhouette import LikelihoodConfig
    from pfmocap.tracking.tracker import Tracker

    tr = Tracker(session, tmp_path / "half", TrackConfig(**SMALL, likelihood=LikelihoodConfig(scale=2)))
    half = tr.run(progress=False)
    obs = tr.observation(int(session.frame_indices[-1])).silhouette
    w, h = session.image_size(session.camera_names[0])
    assert obs.scale == 2 and obs.fg.shape[1:] == ((h + 1) // 2, (w + 1) // 2)
    assert load_toml(tmp_path / "half" / "run.toml")["config"]["likelihood"]["scale"] == 2
    full = track(session, tmp_path / "full", TrackConfig(**SMALL), progress=False)
    gt = session.groundtruth
    err = {}
    for name, res in (("half", half), ("full", full)):
        err[name] = humaneva_error(res.joints, gt.positions, pred_frames=res.frames, gt_frames=gt.frames).mean
    assert err["half"] < 90.0 and err["half"] < err["full"] + 25.0, err
    assert not np.allclose(half.poses, full.poses)  # another likelihood, not the same run


def test_auto_scale_follows_the_image_size_and_run_toml_records_the_number(session, tmp_path):
    """likelihood.scale = "auto" (the default): the coarsest scale keeping the longest image side
    >= 480 px, resolved when the tracker starts; run.toml holds the number, and a resumed run
    with "auto" again is the same configuration."""
    from pfmocap._config import from_dict
    from pfmocap.observe.silhouette import LikelihoodConfig, auto_scale
    from pfmocap.tracking.tracker import Tracker

    assert auto_scale([(656, 490)] * 4) == 1
    assert auto_scale([(1080, 1920), (1088, 1920)]) == 4  # the Pose2Sim demo's portrait videos
    assert auto_scale([(1280, 720)]) == 2 and auto_scale([(1920, 1080), (656, 490)]) == 1  # smallest decides
    assert auto_scale([(100, 80)]) == 1
    assert LikelihoodConfig().scale == "auto"
    assert LikelihoodConfig(scale=2).resolved([(1920, 1080)]).scale == 2  # a given number is kept
    assert LikelihoodConfig().resolved([(1920, 1080)]).scale == 4
    for bad in (3, "coarse", True):
        with pytest.raises(ConfigError, match="likelihood.scale"):
            LikelihoodConfig(scale=bad)
    assert from_dict(TrackConfig, {"likelihood": {"scale": "auto"}}).likelihood.scale == "auto"
    assert from_dict(TrackConfig, {"likelihood": {"scale": 2}}).likelihood.scale == 2

    expect = auto_scale([session.image_size(c) for c in session.camera_names])
    cfg = TrackConfig(**SMALL)
    tr = Tracker(session, tmp_path / "auto", cfg, frames=(0, 1))
    assert tr.config.likelihood.scale == expect and tr.observations.scale == expect
    tr.run(progress=False)
    assert load_toml(tmp_path / "auto" / "run.toml")["config"]["likelihood"]["scale"] == expect
    more = Tracker(session, tmp_path / "auto", cfg, frames=(0, 2)).run(progress=False)  # resumes
    assert more.resumed_from == 1 and more.frames.tolist() == [0, 1]
