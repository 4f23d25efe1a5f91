"""The layered observation model in the tracker: layer switches, eq. 2 score, learning, bad input."""

import logging

import numpy as np
import pytest

from pfmocap.errors import ConfigError, SessionError
from pfmocap.io.session import load_session
from pfmocap.observe.silhouette import ObservationFrame
from pfmocap.tracking import TrackConfig
from pfmocap.tracking.appearance import image_stack
from pfmocap.tracking.config import InitConfig, OutputConfig
from pfmocap.tracking.scoring import AppearanceScore, PostureAnchor, SilhouetteScore, make_score
from pfmocap.tracking.tracker import Tracker

SMALL = {"budget": 180, "masks": "groundtruth", "init": InitConfig(passes=1),
         "output": OutputConfig(overlays=False)}


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """A tiny kitchen (table, door, handled object) at quarter resolution."""
    from pfmocap.synth import generate, preset

    root = tmp_path_factory.mktemp("layers") / "s"
    generate(root, preset("test", frames=4, fps=10.0, seed=3))
    return load_session(root)


def _tracker(session, tmp_path, observation, **kw):
    tr = Tracker(session, tmp_path / observation, TrackConfig(**{**SMALL, "observation": observation, **kw}))
    start = tr.initializer.body(0)
    tr._attach_body(start.size)
    return tr, start.pose


def test_observation_modes_switch_the_layers(session, tmp_path):
    """shape: no blocking; static: the occluders; appearance/full: no colour term until learned,
    then the two-term score of eq. 2 with the configured weights; full: I'_F and I''_B."""
    shape, _ = _tracker(session, tmp_path, "shape")
    assert shape.observation(0).blocking.all() and shape.source.appearance is None
    static, _ = _tracker(session, tmp_path, "static")
    assert not static.observation(0).blocking.all()  # the kitchen's table is blocked
    assert static.source.appearance is None
    assert isinstance(make_score(static.body, static.cams, static.observation(0), static.config), SilhouetteScore)

    from pfmocap.observe.appearance import AppearanceConfig

    full, pose = _tracker(session, tmp_path, "full", appearance=AppearanceConfig(alpha=0.6, beta=0.4))
    obs = full.observation(0)
    assert obs.appearance is None  # nothing learned yet: scored as static
    assert isinstance(full.score_fn(0), SilhouetteScore)
    info = full.learn_appearance(0, pose, initial=True)
    assert info["added"] > 0 and full.source.appearance.model.is_learned
    score = full.score_fn(0)
    assert isinstance(score, AppearanceScore) and score.term_weights == (0.6, 0.4)
    lay = obs.layered
    fg, block = obs.foreground, obs.blocking
    assert lay.use.all()
    np.testing.assert_array_equal(lay.fg, fg & lay.human)                      # eq. 5
    np.testing.assert_array_equal(lay.block, (block & ~(fg & ~lay.human)) | (fg & lay.human))  # eqs. 6-7
    assert (fg & ~lay.human).any() and (block & ~lay.block).any()  # the door / object are blocked
    ref = ObservationFrame.build(lay.fg, lay.block)
    np.testing.assert_array_equal(obs.silhouette.bits, ref.bits)
    e = score(np.stack([pose, pose + 0.05]))
    assert e.shape == (2, 2) and np.all(e >= 0)
    # e_S of the two-term score equals the silhouette score on the same layered observation
    np.testing.assert_array_equal(e[:, 0], SilhouetteScore(full.body, full.cams, obs.silhouette)(
        np.stack([pose, pose + 0.05])))
    # the appearance mode keeps I_F and I_B
    app, pose_a = _tracker(session, tmp_path, "appearance")
    app.learn_appearance(0, pose_a, initial=True)
    la = app.observation(0).layered
    np.testing.assert_array_equal(la.fg, app.observation(0).foreground)
    np.testing.assert_array_equal(la.block, app.observation(0).blocking)


def test_posture_anchor_adds_its_prior_to_the_shape_term(session, tmp_path):
    full, pose = _tracker(session, tmp_path, "full")
    full.learn_appearance(0, pose, initial=True)
    score = full.score_fn(0)
    joints = full.initializer.source.joints(0)
    anchor = PostureAnchor(score, joints, 1.0, 0.0)
    poses = np.stack([pose, pose])
    poses[1, 10] += 0.5
    e, a = score(poses), anchor(poses)
    assert anchor.term_weights == score.term_weights
    np.testing.assert_allclose(a[:, 1], e[:, 1])
    np.testing.assert_allclose(a[:, 0], e[:, 0] + anchor.penalty(poses))
    assert anchor.penalty(poses)[1] > anchor.penalty(poses)[0]


def test_config_rejects_unknown_observation():
    with pytest.raises(ConfigError):
        from pfmocap._config import from_dict

        from_dict(TrackConfig, {"observation": "colour"})


def test_grayscale_camera_falls_back_and_tracks(session, tmp_path, caplog):
    """Grayscale frames of one camera (the background plates stay colour): that camera is logged
    and scored without colour; the run finishes, learns from the other cameras and resumes."""
    import shutil

    import cv2

    root = tmp_path / "gray"
    shutil.copytree(session.root, root)
    gray_cam = session.camera_names[1]
    for f in sorted((root / "frames" / gray_cam).glob("*.png")):
        g = cv2.cvtColor(cv2.imread(str(f)), cv2.COLOR_BGR2GRAY)
        cv2.imwrite(str(f), cv2.cvtColor(g, cv2.COLOR_GRAY2BGR))
    session = load_session(root)
    cfg = TrackConfig(**{**SMALL, "observation": "full"})
    with caplog.at_level(logging.WARNING):
        tr = Tracker(session, tmp_path / "g", cfg, frames=(0, 3))
        res = tr.run(progress=False)
    assert len(res.frames) == 3 and np.all(np.isfinite(res.poses))
    assert f"camera {gray_cam}" in caplog.text and "grayscale image" in caplog.text
    assert caplog.text.count("grayscale image") == 1  # logged once per camera and reason
    app = tr.source.appearance
    assert 1 not in app.model.learned_cameras and len(app.model.learned_cameras) >= 2
    assert gray_cam not in caplog.text.split("hidden in camera(s)")[-1].split("\n")[0]
    lay = tr.observation(2).layered
    assert not lay.use[1] and lay.use[[0, 2, 3]].all()
    np.testing.assert_array_equal(lay.fg[1], tr.observation(2).foreground[1])  # shape with static there
    # resume: the appearance model comes back with the particle state
    again = Tracker(session, tmp_path / "g", cfg, frames=(0, 4))
    res2 = again.run(progress=False)
    assert res2.resumed_from == 3
    assert again.source.appearance.model.learned_cameras == app.model.learned_cameras  # restored
    full = Tracker(session, tmp_path / "g2", cfg, frames=(0, 4)).run(progress=False)
    np.testing.assert_allclose(res2.poses, full.poses, atol=1e-7)


@pytest.mark.parametrize("kind", ["black", "saturated"])
def test_black_or_saturated_frames_are_logged_fallbacks(session, tmp_path, caplog, kind):
    full, pose = _tracker(session, tmp_path, "full")
    images = [np.asarray(session.read_frame(c, 0)) for c in session.camera_names]
    bad = np.zeros_like(images[0]) if kind == "black" else np.full_like(images[0], 255)
    obs = full.observation(0)
    obs._images = [bad] + images[1:]
    with caplog.at_level(logging.WARNING):
        info = full.learn_appearance(0, pose, initial=True)
    assert f"{kind} image" in caplog.text and session.camera_names[0] not in info["cameras"]
    assert info["added"] > 0
    lay = obs.layered
    assert not lay.use[0] and lay.use[1:].all()
    assert lay.appearance.count_a[0] == 0  # no colour evidence from that camera


def test_all_cameras_black_on_the_first_frame_learns_later(session, tmp_path, caplog):
    full, pose = _tracker(session, tmp_path, "full")
    obs = full.observation(0)
    obs._images = [np.zeros_like(np.asarray(session.read_frame(c, 0))) for c in session.camera_names]
    with caplog.at_level(logging.WARNING):
        full.learn_appearance(0, pose, initial=True)
    assert "nothing learned from frame 0" in caplog.text
    assert not full.source.appearance.model.is_learned
    assert isinstance(full.score_fn(0), SilhouetteScore)
    info = full.learn_appearance(1, pose)  # the next (colour) frame teaches, without waiting
    assert info["added"] > 0 and full.source.appearance.model.is_learned


def test_person_hidden_in_a_camera_at_the_first_frame_learns_later(session, tmp_path, caplog):
    from pfmocap.observe.appearance import AppearanceConfig

    full, pose = _tracker(session, tmp_path, "full", appearance=AppearanceConfig(refine_every=1))
    cam = session.camera_names[2]
    obs = full.observation(0)
    fg = obs.foreground.copy()
    fg[2] = False
    obs._fg = fg
    with caplog.at_level(logging.INFO):
        info = full.learn_appearance(0, pose, initial=True)
        assert cam in info["hidden"] and "learn later" in caplog.text
        assert 2 not in full.source.appearance.model.learned_cameras
        info = full.learn_appearance(1, pose)
    assert cam in info["cameras"] and f"camera {cam} taught the model first at frame 1" in caplog.text


def test_spatial_gate_keeps_the_colours_near_the_previous_estimate(session, tmp_path):
    """With gate_m, a pixel looks human only near the part of the previous estimate whose colours
    it matches: at the estimate I'_F keeps the subject, 1.5 m away it keeps nothing there (and
    blocks it); gate_m = 0 is the ungated I_H. The prior is saved with the model."""
    from pfmocap.observe.appearance import AppearanceConfig

    full, pose = _tracker(session, tmp_path, "full")
    full.learn_appearance(0, pose, initial=True)
    app = full.source.appearance
    obs = full.observation(0)
    fg, images = obs.foreground, obs.images
    here = app.layer(0, fg, images)
    gt = np.stack([session.read_gt_mask(cam, 0) for cam in session.camera_names])
    gt = np.pad(gt, [(0, 0), (0, fg.shape[1] - gt.shape[1]), (0, fg.shape[2] - gt.shape[2])])
    assert (here.fg & gt).sum() > 0.8 * (fg & gt & app.layer(0, fg, images).human).sum() > 0
    moved = pose.copy()
    moved[full.skeleton.dof_index("root_tx")] += 1.5
    app.prior = moved
    away = app.layer(0, fg, images)
    assert (away.fg & gt).sum() < 0.05 * (here.fg & gt).sum()
    assert not away.block[fg & gt & ~away.fg].any()  # the subject's pixels there are blocked, not penalized
    assert np.array_equal(app.state()["appearance_prior"], moved)
    off, pose0 = _tracker(session, tmp_path / "off", "full", appearance=AppearanceConfig(gate_m=0.0))
    off.learn_appearance(0, pose0, initial=True)
    ungated = off.source.appearance.layer(0, fg, images)
    assert not (here.human & ~ungated.human).any() and (ungated.human & ~here.human).any()
    # a "second person": the subject's pixels of camera 0 copied to where no foreground is
    app.prior = pose
    c = 0
    img = np.asarray(images[c])
    sub = gt[c, :img.shape[0], :img.shape[1]]
    ys, xs = np.nonzero(sub)
    y0, y1, xa, xb = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    w = xb - xa
    from pfmocap.observe.appearance import near_part_bits

    near = near_part_bits(full.body.vertices(pose[None])[0], full.body.mesh.part_ranges, full.cams, 0.3,
                          fg.shape)[c] != 0
    busy = fg[c] | near
    free = [x0 for x0 in range(img.shape[1] - w) if not busy[:, max(0, x0 - 1):x0 + w + 1].any()]
    assert free, "the test session has no free column band"
    x0 = free[len(free) // 2]
    patch = sub[y0:y1, xa:xb]
    fg2, im2 = fg.copy(), [np.array(im) for im in images]
    fg2[c, y0:y1, x0:x0 + w] |= patch
    im2[c][y0:y1, x0:x0 + w][patch] = img[y0:y1, xa:xb][patch]
    copy = np.zeros_like(fg2)
    copy[c, y0:y1, x0:x0 + w] = patch
    looks = off.source.appearance.layer(0, fg2, im2)
    assert (looks.fg & copy).sum() > 0.5 * copy.sum()      # ungated: the copy looks human, pulls a limb
    for gate in ("components", "parts"):
        app.config = AppearanceConfig(gate=gate)
        lay = app.layer(0, fg2, im2)
        assert not (lay.fg & copy).any() and not lay.block[copy].any()  # gated: blocked, not counted
        assert (lay.fg & gt).sum() > 0.8 * (here.fg & gt).sum()


def test_images_of_the_wrong_kind_are_a_clear_error():
    names, size = ("a", "b"), np.array([[4, 3], [4, 3]])
    good = np.zeros((3, 4, 3), np.uint8)
    assert image_stack([good, good[..., 0]], size, names).shape == (2, 3, 4, 3)  # gray 2D: repeated
    with pytest.raises(SessionError, match="camera b"):
        image_stack([good, good.astype(np.uint16)], size, names)
    with pytest.raises(SessionError, match="camera b"):
        image_stack([good, np.zeros((3, 4, 4), np.uint8)], size, names)


def test_full_model_tracks_the_kitchen(session, tmp_path):
    """End to end on a tiny kitchen: the first frame teaches the model, every later frame is
    scored with both terms, and the track stays on."""
    kinds = []

    def factory(body, cams, obs, config):
        score = make_score(body, cams, obs, config)
        kinds.append(type(score).__name__)
        return score

    tr = Tracker(session, tmp_path / "t", TrackConfig(**{**SMALL, "observation": "full", "budget": 280}),
                 score_factory=factory)
    res = tr.run(progress=False)
    assert kinds == ["SilhouetteScore"] + ["AppearanceScore"] * 3
    gt = session.groundtruth.positions
    err = np.linalg.norm(res.joints - gt[res.frames], axis=2).mean(axis=1)
    assert err[-1] < 0.1, err


def test_bench_layers_summary_is_over_seeds(tmp_path):
    from pfmocap.bench.layers import plot, summarize

    def run(mode, seed, mean):
        per = [mean - 10, mean, mean + 10]
        return {"preset": "kitchen-busy", "mode": mode, "seed": seed, "frames": [0, 1, 2], "per_frame_mm": per,
                "mean_mm": mean, "median_mm": mean, "offset_corrected_mm": mean - 5, "lost_fraction": 0.0,
                "head_mm": 2 * mean, "seconds_per_frame": 1.0 + 0.5 * (mode == "full"), "wall_s": 9.0,
                "budget": 100}

    runs = [run("shape", 0, 80.0), run("shape", 1, 100.0), run("full", 0, 45.0), run("full", 1, 45.0)]
    table, summary = summarize(runs)
    s = summary["kitchen-busy"]
    assert s["shape"]["mean_mm"] == (90.0, 10.0) and s["full"]["mean_mm"] == (45.0, 0.0)
    assert s["shape"]["head_mm"][0] == 180.0 and s["full"]["seconds_per_frame"] == 1.5
    assert "full vs shape: mean error 50 % lower, lost 0.0 -> 0.0 %, s/frame x1.50" in table
    plot(runs, tmp_path / "p.png")
    assert (tmp_path / "p.png").stat().st_size > 1000


def test_cli_observation_option_reaches_the_config():
    from pfmocap.cli.track import build_config

    assert build_config(None, observation="full").observation == "full"
    assert build_config(None, observation=None).observation == "full"  # the default
    assert build_config(None, observation="static").observation == "static"


def test_colour_layers_at_the_likelihood_scale(session, tmp_path):
    """With likelihood.scale 2 the colour layers are built on the coarse images and masks: the
    layered observation has the coarse shape and scale, eqs. 5-7 hold there, and the two-term
    score's e_S equals the silhouette score on it."""
    from pfmocap.observe.silhouette import downsample_mask
    from pfmocap.tracking.appearance import coarse_images
    from pfmocap.tracking.config import LikelihoodConfig

    full, pose = _tracker(session, tmp_path, "full", likelihood=LikelihoodConfig(scale=2))
    full.learn_appearance(0, pose, initial=True)
    obs = full.observation(0)
    lay = obs.layered
    fg2 = downsample_mask(obs.foreground, 2)
    assert lay.scale == 2 and lay.fg.shape == fg2.shape and obs.silhouette.scale == 2
    assert obs.silhouette.fg.shape == fg2.shape and np.array_equal(obs.silhouette.fg, lay.fg)
    np.testing.assert_array_equal(lay.fg, fg2 & lay.human)                                   # eq. 5
    block2 = downsample_mask(obs.blocking, 2)
    np.testing.assert_array_equal(lay.block, (block2 & ~(fg2 & ~lay.human)) | (fg2 & lay.human))  # 6-7
    imgs = np.stack([np.asarray(im) for im in obs.images])
    np.testing.assert_array_equal(lay.images[:, 3, 5], imgs[:, 7, 11])  # the centre pixel of the block
    assert coarse_images(imgs, 2).shape[1:3] == fg2.shape[1:]
    score = full.score_fn(0)
    assert isinstance(score, AppearanceScore)
    poses = np.stack([pose, pose + 0.03])
    np.testing.assert_array_equal(score(poses)[:, 0], SilhouetteScore(full.body, full.cams, obs.silhouette)(poses))
    assert obs.silhouette_at(1).fg.shape == obs.foreground.shape  # another scale: the plain masks


def test_learning_at_the_likelihood_scale_uses_the_coarse_images(session, tmp_path):
    """With likelihood.scale 2 the model learns from what the colour layers see: the centre pixels
    of the coarse images, the majority-downsampled masks and the estimate rendered by the coarse
    cameras, eroded by erode_px in full-resolution pixels (ceil(erode_px / scale) coarse ones)."""
    from pfmocap.observe.appearance import AppearanceModel
    from pfmocap.observe.silhouette import downsample_mask
    from pfmocap.render.reference import triangle_parts
    from pfmocap.render.zbuffer import facing_cameras, render_triangle_ids
    from pfmocap.tracking.appearance import coarse_images
    from pfmocap.tracking.config import LikelihoodConfig

    full, pose = _tracker(session, tmp_path, "full", likelihood=LikelihoodConfig(scale=2))
    info = full.learn_appearance(0, pose, initial=True)
    learned = full.source.appearance.model
    assert info["added"] > 0
    obs = full.observation(0)
    mesh, cfg = full.body.mesh, full.config.appearance
    cams2 = full.cams.scaled(2)
    wv = full.body.vertices(pose[None])[0]
    imgs2 = coarse_images(np.stack([np.asarray(im) for im in obs.images]), 2)
    ref = AppearanceModel(mesh.triangles, triangle_parts(mesh.triangles, mesh.part_ranges), mesh.part_ranges.shape[0],
                          cfg)
    ref.learn(imgs2, render_triangle_ids(wv, mesh.part_ranges, mesh.triangles, cams2).ids,
              facing_cameras(wv, mesh.triangles, cams2, cfg.facing_cos), downsample_mask(obs.foreground, 2),
              downsample_mask(obs.blocking, 2), initial=True, erode_px=1)
    np.testing.assert_array_equal(learned.count, ref.count)
    np.testing.assert_array_equal(learned.samples, ref.samples)
    np.testing.assert_array_equal(learned.part_lut, ref.part_lut)
    # a full-resolution learner sees other pixels
    one, pose1 = _tracker(session, tmp_path / "one", "full")
    one.learn_appearance(0, pose1, initial=True)
    assert not np.array_equal(one.source.appearance.model.samples, learned.samples)


@pytest.mark.parametrize("kind", ["black", "saturated"])
def test_a_black_or_saturated_frame_after_learning_is_scored_on_shape(session, tmp_path, caplog, kind):
    """Every camera's image of a later frame black (or white): logged once per camera, the frame is
    scored as ``static`` (I_F and I_B unchanged, no colour evidence) with finite errors, and the
    model neither learns from it nor changes."""
    from pfmocap.observe.appearance import AppearanceConfig

    full, pose = _tracker(session, tmp_path, "full", appearance=AppearanceConfig(refine_every=1))
    full.learn_appearance(0, pose, initial=True)
    version = full.source.appearance.version
    obs = full.observation(1)
    bad = [np.zeros_like(np.asarray(session.read_frame(c, 1))) for c in session.camera_names]
    obs._images = bad if kind == "black" else [b + 255 for b in bad]
    with caplog.at_level(logging.WARNING):
        lay = obs.layered
        info = full.learn_appearance(1, pose)
    for cam in session.camera_names:
        assert f"camera {cam}, frame 1: {kind} image" in caplog.text
    assert not lay.use.any() and lay.appearance.count_a.sum() == 0
    np.testing.assert_array_equal(lay.fg, obs.foreground)
    np.testing.assert_array_equal(lay.block, obs.blocking)
    terms = full.score_fn(1)(np.stack([pose, pose + 0.02]))
    assert np.all(np.isfinite(terms)) and np.all(terms[:, 1] == 0)
    assert info["added"] == 0 and full.source.appearance.version == version


def test_keypoint_term_also_on_the_appearance_score(session, tmp_path):
    """With keypoints.weight > 0 the full model keeps the keypoint term (it was dropped once the
    appearance model was learned): ``add`` joins e_S and keeps (alpha, beta); ``terms`` appends
    a third term weighed alpha x weight."""
    from types import SimpleNamespace

    from pfmocap.tracking.config import KeypointConfig
    from pfmocap.tracking.scoring import KeypointTerm

    full, pose = _tracker(session, tmp_path, "full")
    full.learn_appearance(0, pose, initial=True)
    app = full.score_fn(0)
    assert isinstance(app, AppearanceScore)
    J = full.body.joints(pose[None])[0]
    uv = np.stack([cam.project(J @ full.A) for cam in session.rig]) + 6.0  # 6 px off in x and y
    conf = np.ones((len(session.rig), 15))
    obs = SimpleNamespace(appearance=full.observation(0).appearance, keypoints=(uv, conf))
    poses = np.stack([pose, pose + 0.02])
    for combine in ("add", "terms"):
        cfg = TrackConfig(**{**SMALL, "observation": "full", "keypoints": KeypointConfig(weight=2.0, combine=combine)})
        score = make_score(full.body, full.cams, obs, cfg)
        assert isinstance(score, KeypointTerm) and isinstance(score.score, AppearanceScore)
        e, base, pen = score(poses), app(poses), score.penalty(poses)
        assert np.all(pen > 0)
        if combine == "add":
            assert score.term_weights == app.term_weights and e.shape == (2, 2)
            np.testing.assert_allclose(e[:, 0], base[:, 0] + pen)
            np.testing.assert_allclose(e[:, 1], base[:, 1])
        else:
            assert score.term_weights == (0.7, 0.3, 0.7 * 2.0) and e.shape == (2, 3)
            np.testing.assert_allclose(e[:, :2], base)
            np.testing.assert_allclose(e[:, 2], pen)
    plain = make_score(full.body, full.cams, obs, TrackConfig(**{**SMALL, "observation": "full",
                                                                 "keypoints": KeypointConfig(weight=0.0)}))
    assert isinstance(plain, AppearanceScore)  # weight 0: no keypoint term


def test_cuda_device_with_the_colour_term(session, tmp_path, caplog):
    """The colour score has CUDA kernels too (tests/test_gpu_sim.py): with engine.device = 'cuda'
    and a colour observation the tracker builds (no GPU needed for that) without a CPU fallback."""
    from pfmocap.tracking.config import EngineConfig

    for observation in ("full", "static"):
        caplog.clear()
        with caplog.at_level(logging.WARNING):
            tr, _ = _tracker(session, tmp_path / observation, observation, engine=EngineConfig(device="cuda"))
        assert tr.config.engine.device == "cuda"
        assert "CPU" not in caplog.text
