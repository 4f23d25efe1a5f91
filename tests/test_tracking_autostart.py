"""Automatic start (no init_joints.csv), body size over frames, per-frame health, loss recovery.

The synthetic tests (164 x 123 px cameras: 1 px ~ 2-3 cm) replace the MediaPipe detector by a "detector" that projects the ground-truth
joints into every camera (``HUMANEVA_JOINTS`` layout) with pixel noise and outliers (a view on
the wrong person, a left/right exchange), so they test the triangulation, sizing and health
logic against known joints; the real detector runs in the tests on the shared recording.
"""

import dataclasses

import numpy as np
import pytest

from pfmocap.body.landmarks import HUMANEVA_JOINTS
from pfmocap.errors import OutputError, SessionError
from pfmocap.evaluate import humaneva_error
from pfmocap.io.joints import JOINT_NAMES, read_joints_csv
from pfmocap.io.session import load_session
from pfmocap.tracking import TrackConfig
from pfmocap.tracking.config import HealthConfig, InitConfig, OutputConfig
from pfmocap.tracking.frames import world_to_model
from pfmocap.tracking.health import assess, landmark_residual, silhouette_ratio
from pfmocap.tracking.initialize import DetectedJoints, InitJointsFile, joints_source, spread_frames
from pfmocap.tracking.tracker import Tracker

SMALL = {"budget": 480, "masks": "groundtruth", "init": InitConfig(passes=2),
         "output": OutputConfig(overlays=False)}


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    from pfmocap.synth import generate, preset

    root = tmp_path_factory.mktemp("autostart") / "s"
    generate(root, preset("test", scene="lab", motion="walk", frames=6, fps=30.0, seed=3, backgrounds=1))
    return load_session(root)


class FakeDetector:
    """Ground-truth joints projected into every camera, noisy, with chosen outliers."""

    def __init__(self, session, noise_px=0.3, wrong_view=None, swap_view=None, seen=None, seed=0):
        self.session = session
        self.noise_px = noise_px
        self.wrong_view = wrong_view  # (camera index, frame): the whole view on something else
        self.swap_view = swap_view  # (camera index, frame): left and right exchanged
        self.seen = seen  # camera indices that see the subject (default all)
        self.rng = np.random.default_rng(seed)
        self.calls = []

    def __call__(self, frames):
        self.calls.append(list(frames))
        gt = self.session.groundtruth
        C = len(self.session.rig)
        uv = np.full((C, len(frames), 15, 2), np.nan)
        vis = np.zeros((C, len(frames), 15))
        for c, cam in enumerate(self.session.rig):
            if self.seen is not None and c not in self.seen:
                continue
            for k, f in enumerate(frames):
                p = cam.project(gt.positions[int(f)]) + self.rng.normal(0, self.noise_px, (15, 2))
                if self.wrong_view == (c, int(f)):
                    p = p + self.rng.choice([-1, 1], 2) * self.rng.uniform(20, 40, 2) + self.rng.normal(0, 8, (15, 2))
                if self.swap_view == (c, int(f)):
                    p = p[_SWAP]
                uv[c, k] = p
                vis[c, k] = 0.9
        return uv, vis


_SWAP = [0, 1, 2, 6, 7, 8, 3, 4, 5, 12, 13, 14, 9, 10, 11]


def detected(session, **kw):
    return DetectedJoints(session, world_to_model(session.up), detect=FakeDetector(session, **kw),
                          layout=HUMANEVA_JOINTS)


def without_init_joints(session):
    return dataclasses.replace(session, init_joints=None)


# ----------------------------------------------------------------------------- the source
def test_init_joints_file_wins_when_present(session):
    A = world_to_model(session.up)
    assert isinstance(joints_source(session, A, TrackConfig()), InitJointsFile)
    assert isinstance(joints_source(without_init_joints(session), A, TrackConfig()), DetectedJoints)
    forced = TrackConfig(init=InitConfig(source="detector"))
    assert isinstance(joints_source(session, A, forced), DetectedJoints)
    with pytest.raises(SessionError, match="init_joints.csv"):
        joints_source(without_init_joints(session), A, TrackConfig(init=InitConfig(source="file"))).joints(0)


def test_detected_joints_reject_a_wrong_view_and_repair_a_swap(session):
    gt = session.groundtruth.positions
    d = detected(session, wrong_view=(1, 2), swap_view=(0, 3))
    J = np.stack([d.joints(f) for f in range(6)])  # model frame = world for a z-up session
    err = np.linalg.norm(J - gt[:6], axis=2)
    assert np.nanmax(err) < 0.03, err.max(axis=1)  # 0.3 px noise at 164 x 123 px: ~1 cm
    assert not d.triangulated(2).views[1]  # the view on something else is dropped whole
    assert d.triangulated(2).views.sum() == len(session.rig) - 1
    assert len(d._detect.calls) == 1  # one detector pass over all frames
    uv, conf = d.joints_2d(4)
    assert uv.shape == (len(session.rig), 15, 2) and conf.shape == (len(session.rig), 15)
    np.testing.assert_allclose(conf, 0.9)


def test_fewer_than_two_cameras_is_an_error_naming_them(session, tmp_path):
    names = session.camera_names
    src = detected(session, seen={0})
    with pytest.raises(SessionError, match=rf"1 camera\(s\) \['{names[0]}'\].*{names[1]}"):
        Tracker(without_init_joints(session), tmp_path / "o", TrackConfig(**SMALL), joints_source=src).run(
            progress=False)


def test_body_size_from_several_frames(session, tmp_path):
    src = detected(session, noise_px=0.5)
    tr = Tracker(without_init_joints(session), tmp_path / "o", TrackConfig(**{**SMALL, "init": InitConfig(
        passes=2, size_frames=4)}), joints_source=src)
    J = tr.size_joints()
    assert J.shape == (4, 15, 3)
    np.testing.assert_array_equal(spread_frames(np.arange(6), 4), [0, 2, 3, 5])
    start = tr.initializer.body(0, J)
    # the subject's true size: its model joints at the true pose are the ground truth
    from pfmocap.body.sizing import segment_lengths

    gt = session.groundtruth.positions
    fitted = segment_lengths(_model_joints(tr, start))[0]
    true = np.median(segment_lengths(gt), axis=0)
    assert np.abs(fitted - true)[:8].max() < 0.03, (fitted - true).round(3)  # limbs within 3 cm


def _model_joints(tr, start):
    from pfmocap.tracking.scoring import BodyModel

    body = BodyModel.build(tr.skeleton, start.size)
    return body.joints(start.pose[None])


def test_automatic_start_tracks_as_well_as_the_given_joints(session, tmp_path):
    cfg = TrackConfig(**SMALL)
    gt = session.groundtruth
    given = Tracker(session, tmp_path / "file", cfg, frames=(0, 4)).run(progress=False)
    auto_tr = Tracker(without_init_joints(session), tmp_path / "auto", cfg, frames=(0, 4),
                      joints_source=detected(session))
    auto = auto_tr.run(progress=False)
    e_file = humaneva_error(given.joints, gt.positions, given.frames, gt.frames).mean
    e_auto = humaneva_error(auto.joints, gt.positions, auto.frames, gt.frames).mean
    assert e_auto < e_file + 10.0, (e_auto, e_file)
    import tomllib

    run = tomllib.loads((tmp_path / "auto" / "run.toml").read_text())
    assert run["pfmocap"]["start"] == "DetectedJoints"
    diag = (tmp_path / "auto" / "diagnostics.csv").read_text().splitlines()
    head = diag[0].split(",")
    for col in ("silhouette_ratio", "landmark_px", "landmark_ratio", "status"):
        assert col in head
    rows = [dict(zip(head, r.split(","))) for r in diag[1:]]
    assert all(r["status"] == "ok" for r in rows), rows
    assert all(float(r["landmark_ratio"]) < 0.05 for r in rows), rows
    assert all(0.0 < float(r["silhouette_ratio"]) < 0.6 for r in rows), rows


# ----------------------------------------------------------------------------- health
def test_landmark_residual_in_pixels_and_relative(session):
    gt = session.groundtruth.positions[0]
    C = len(session.rig)
    uv = np.stack([cam.project(gt) for cam in session.rig])
    conf = np.ones((C, 15))
    px, rel = landmark_residual(session.rig, gt, uv, conf)
    assert px == pytest.approx(0.0, abs=1e-6) and rel == pytest.approx(0.0, abs=1e-9)
    shifted = uv + np.array([6.0, 8.0])  # 10 px everywhere
    px, rel = landmark_residual(session.rig, gt, shifted, conf)
    heights = [np.ptp(u[1:, 1]) for u in uv]  # the head is not compared
    assert px == pytest.approx(10.0)
    assert min(10.0 / h for h in heights) - 1e-9 <= rel <= max(10.0 / h for h in heights) + 1e-9
    px, rel = landmark_residual(session.rig, gt, uv, np.zeros((C, 15)))  # nothing confident
    assert np.isnan(px) and np.isnan(rel)


def test_assess_thresholds():
    cfg = HealthConfig(max_silhouette_ratio=0.5, max_landmark_ratio=0.1)
    assert not assess(0.3, 5.0, 0.02, cfg).lost
    assert assess(0.6, 5.0, 0.02, cfg).lost
    assert assess(0.3, 50.0, 0.2, cfg).lost
    assert not assess(0.3, np.nan, np.nan, cfg).lost  # no detections: silhouettes alone
    assert silhouette_ratio(50, 100) == 0.5 and silhouette_ratio(5, 0) == np.inf
    assert assess(0.6, 5.0, 0.02, cfg).badness(cfg) == pytest.approx(1.2)


class Teleport:
    """A strategy that moves every particle 1 m away before its ``n``-th step: a lost track."""

    def __init__(self, inner, n):
        self.inner, self.n, self.calls = inner, n, 0

    def step(self, rng, state, score, space):
        self.calls += 1
        if self.calls == self.n:
            poses = state.poses.copy()
            poses[:, :3] += (1.0, 0.6, 0.0)
            state = dataclasses.replace(state, poses=poses)
        return self.inner.step(rng, state, score, space)


def test_a_lost_frame_is_detected_reinitialized_and_marked(session, tmp_path):
    cfg = TrackConfig(**SMALL)
    tr = Tracker(without_init_joints(session), tmp_path / "o", cfg, frames=(0, 5), joints_source=detected(session))
    tr.strategy = Teleport(tr.strategy, 3)  # frames 1, 2, 3: the third loop step is frame 3
    res = tr.run(progress=False)
    head, *rows = (tmp_path / "o" / "diagnostics.csv").read_text().splitlines()
    rows = {int(r.split(",")[0]): dict(zip(head.split(","), r.split(","))) for r in rows}
    assert rows[3]["status"] == "reinit", rows[3]
    assert [rows[f]["status"] for f in (0, 1, 2, 4)] == ["ok"] * 4
    assert int(rows[3]["evaluations"]) > int(rows[2]["evaluations"])  # the extra passes are counted
    gt = session.groundtruth.positions
    pelvis = np.linalg.norm(res.joints[:, 0] - gt[res.frames, 0], axis=1)
    assert pelvis.max() < 0.1, pelvis  # recovered on the lost frame itself
    # without re-initialization the same frame is only marked lost
    off = TrackConfig(**{**SMALL, "health": HealthConfig(reinit=False)})
    tr = Tracker(without_init_joints(session), tmp_path / "n", off, frames=(0, 4), joints_source=detected(session))
    tr.strategy = Teleport(tr.strategy, 3)
    tr.run(progress=False)
    j = read_joints_csv(tmp_path / "n" / "joints.csv")
    assert np.linalg.norm(j.positions[3, 0] - gt[3, 0]) > 0.3
    head, *rows = (tmp_path / "n" / "diagnostics.csv").read_text().splitlines()
    assert rows[3].split(",")[head.split(",").index("status")] == "lost"


# ----------------------------------------------------------------------------- the real recording
@pytest.fixture(scope="module")
def demo_sessions(tmp_path_factory):
    """The Pose2Sim demo imported (videos linked): {"balancing": Session, "static": Session}."""
    from conftest import shared_path

    from pfmocap.io.pose2sim import import_pose2sim

    demo = shared_path("pose2sim_demo")
    out = import_pose2sim(demo, tmp_path_factory.mktemp("demo") / "sessions")
    return {p.name: load_session(p) for p in out}


def _reference(name):
    from conftest import shared_path

    from pfmocap.io.trc import read_trc_joints

    return read_trc_joints(shared_path("pose2sim_demo", "reference", f"{name}_pose2sim_keypoints.trc"))


def test_real_recording_automatic_joints(demo_sessions):
    """MediaPipe in 4 cameras, triangulated: Pose2Sim's own triangulation (another detector,
    1-3 cm noise) within a few cm on the first frames."""
    from pfmocap.io.joints import JOINT_NAMES

    s = demo_sessions["balancing"]
    ref = _reference("balancing")
    d = DetectedJoints(s, world_to_model(s.up), frames=[0, 1])
    same = [j for j, n in enumerate(JOINT_NAMES) if n not in ("head", "thorax", "pelvis", "l_hip", "r_hip")]
    for f in (0, 1):
        tri = d.triangulated(f)
        assert tri.views.sum() >= 3, tri.views
        err = np.linalg.norm(d.joints(f)[same] - ref.positions[f, same], axis=1)  # z-up: model = world
        assert np.median(err) < 0.06 and err.max() < 0.15, (f, err.round(3))


def test_real_recording_people_search_finds_the_one_person_once(demo_sessions):
    """detect_people paints the found person out and searches again: on the real trial's cam01
    (one person near the cameras) it finds that person once, where the tracking detector sees it."""
    from pfmocap.observe.person import detect_people

    s = demo_sessions["balancing"]
    found = detect_people(s.read_frame("cam01", 0))
    assert len(found) == 1
    d = DetectedJoints(s, world_to_model(s.up), frames=[0])
    uv, vis = d._landmarks(0)
    ok = (vis[0] > 0.8) & (found[0].visibility > 0.8)
    assert ok.sum() >= 10
    assert np.median(np.linalg.norm(found[0].landmarks[ok] - uv[0][ok], axis=1)) < 15.0  # pixels of 1080 x 1920


def test_real_recording_size_from_the_static_trial(demo_sessions, tmp_path):
    """The T-pose trial's limb lengths agree with Pose2Sim's triangulation of it."""
    from pfmocap.body.sizing import estimate_size, segment_lengths
    from pfmocap.body.skeleton import make_skeleton

    static = demo_sessions["static"]
    d = DetectedJoints(static, world_to_model(static.up), frames=[0, 5, 10])
    est = estimate_size(make_skeleton("reduced"), d.joints_many([0, 5, 10]))
    ref = np.nanmedian(segment_lengths(_reference("static").positions), axis=0)
    limbs = np.abs(est.model_lengths - ref)[:8]  # thighs, shanks, upper arms, forearms
    # another detector's joint definitions (wrists, hips) differ by a few cm from MediaPipe's
    assert limbs.max() < 0.05, limbs.round(3)
    assert 1.55 < est.size.height < 1.85


def test_eval_reads_a_pose2sim_trc(tmp_path):
    from conftest import shared_path

    from pfmocap.evaluate import evaluate_files
    from pfmocap.io.joints import write_joints_csv

    trc = shared_path("pose2sim_demo", "reference", "balancing_pose2sim_keypoints.trc")
    ref = _reference("balancing")
    assert ref.positions.shape == (100, 15, 3) and ref.frames[0] == 0
    moved = ref.positions + np.array([0.03, 0.0, 0.04])  # 50 mm everywhere
    write_joints_csv(tmp_path / "joints.csv", ref.frames, moved)
    res = evaluate_files(tmp_path, trc)
    assert res.mean == pytest.approx(50.0, abs=1e-3) and res.offset_corrected == pytest.approx(0.0, abs=1e-3)
    bad = tmp_path / "bad.trc"
    bad.write_text(trc.read_text().replace("RHip", "Hip_R"))
    with pytest.raises(SessionError, match="Pose2Sim"):
        evaluate_files(tmp_path, bad)


def test_preflight_without_init_joints(session):
    """No init_joints.csv: the automatic start needs the subject in >= 2 cameras (named), and
    ``init.source = "file"`` refuses as before."""
    from pfmocap.tracking import preflight as pf

    bare = without_init_joints(session)
    with pytest.raises(SessionError, match="no init_joints.csv"):
        pf.preflight(bare, TrackConfig(init=InitConfig(source="file")), foreground=False)

    def fake_views(s, config, frame):
        return detected(s, seen={2}).triangulated(frame)

    orig = pf.automatic_start_views
    try:
        pf.automatic_start_views = fake_views
        with pytest.raises(SessionError, match=r"automatic start failed: frame 0: the subject is detected in "
                                               rf"1 camera\(s\) \['{session.camera_names[2]}'\]"):
            pf.preflight(bare, TrackConfig(), foreground=False)
    finally:
        pf.automatic_start_views = orig


def test_keypoint_term_costs_distance_to_the_detected_joints(session, tmp_path):
    """0 where the pose's joints project onto the detections, growing with the distance up to
    the cap; the tracker adds it to the silhouette error when keypoints.weight > 0."""
    from pfmocap.tracking.config import KeypointConfig
    from pfmocap.tracking.scoring import BodyModel, KeypointTerm

    tr = Tracker(without_init_joints(session), tmp_path / "o", TrackConfig(**SMALL),
                 joints_source=detected(session, noise_px=0.0))
    start = tr.initializer.body(0)
    tr.body = BodyModel.build(tr.skeleton, start.size)
    sil = tr.score_fn(0)
    pose = start.pose
    J = tr.body.joints(pose[None])[0]
    uv = np.stack([cam.project(J @ tr.A) for cam in session.rig])  # model -> world: J A
    conf = np.ones((len(session.rig), 15))
    term = KeypointTerm(sil, tr.cams, uv, conf, weight=1.0, cap=0.1)
    moved = pose.copy()
    moved[:3] += (0.05, 0.0, 0.0)
    far = pose.copy()
    far[:3] += (2.0, 0.0, 0.0)
    p = term.penalty(np.stack([pose, moved, far]))
    fg = float(np.sum(sil.obs.count_fb))
    assert p[0] == pytest.approx(0.0, abs=1e-6 * fg)
    assert 0.0 < p[1] < p[2] <= 0.1 * fg + 1e-6  # capped: at most cap x weight x foreground
    np.testing.assert_allclose(term(pose[None]), sil(pose[None]))
    # the head (extrapolated head top) counts only with head=True: a head-only miss
    uv_head = uv.copy()
    uv_head[:, JOINT_NAMES.index("head")] += 40.0
    assert KeypointTerm(sil, tr.cams, uv_head, conf, weight=1.0).penalty(pose[None])[0] == pytest.approx(0.0, abs=1e-6 * fg)
    assert KeypointTerm(sil, tr.cams, uv_head, conf, weight=1.0, head=True).penalty(pose[None])[0] > 1e-4 * fg
    # eq.-2 style: the two terms [e_S, keypoint distance] with term weights (1, weight)
    terms = KeypointTerm(sil, tr.cams, uv, conf, weight=0.5, combine="terms")
    assert terms.term_weights == (1.0, 0.5)
    e = terms(np.stack([pose, moved, far]))
    assert e.shape == (3, 2)
    np.testing.assert_allclose(e[:, 0], sil(np.stack([pose, moved, far])))
    np.testing.assert_allclose(e[:, 1], p / fg)  # the distance itself, not scaled by the area
    with pytest.raises(Exception, match="combine"):
        KeypointConfig(weight=1.0, combine="mul")
    cfg = TrackConfig(**{**SMALL, "keypoints": KeypointConfig(weight=2.0)})
    res = Tracker(without_init_joints(session), tmp_path / "k", cfg, frames=(0, 3),
                  joints_source=detected(session)).run(progress=False)
    gt = session.groundtruth
    assert humaneva_error(res.joints, gt.positions, res.frames, gt.frames).mean < 60.0
    cfg = TrackConfig(**{**SMALL, "keypoints": KeypointConfig(weight=0.5, combine="terms", head=True)})
    res = Tracker(without_init_joints(session), tmp_path / "t", cfg, frames=(0, 3),
                  joints_source=detected(session)).run(progress=False)
    assert humaneva_error(res.joints, gt.positions, res.frames, gt.frames).mean < 60.0


def test_eval_compares_pose2sims_neck_with_the_models_neck_top(session, tmp_path, caplog):
    """Pose2Sim's Neck (BODY_25B's upper neck) is compared with the tracked model's neck top
    (the head bone's origin, read back from OUT), not with its thorax (the neck base)."""
    from pfmocap.body.skeleton import make_skeleton
    from pfmocap.evaluate import evaluate_files
    from pfmocap.io.trc import POSE2SIM_JOINT_MAP, TrcData, axis_matrix, write_trc
    from pfmocap.tracking.output import OutputFolder, read_neck_top

    cfg = TrackConfig(**SMALL)
    out = tmp_path / "out"
    Tracker(session, out, cfg, frames=(0, 2)).run(progress=False)
    frames, top = read_neck_top(out)
    joints = read_joints_csv(out / "joints.csv")
    np.testing.assert_array_equal(frames, joints.frames)
    thorax = joints.positions[:, JOINT_NAMES.index("thorax")]
    size = OutputFolder(out, cfg, {}).read_state().size()
    neck_len = np.linalg.norm(size.offsets[make_skeleton(cfg.dof).bone_index("head")])
    # the neck top is one neck length from the neck base, above it (an upright walker)
    np.testing.assert_allclose(np.linalg.norm(top - thorax, axis=1), neck_len, atol=2e-3)
    assert np.all(top[:, 2] > thorax[:, 2] + 0.5 * neck_len)

    # a Pose2Sim file holding exactly the model's points: Neck = the neck top
    markers = sorted({m for ms in POSE2SIM_JOINT_MAP.values() for m in ms})
    world = np.zeros((len(frames), len(markers), 3))
    for j, name in enumerate(JOINT_NAMES):
        src = POSE2SIM_JOINT_MAP[name]
        if len(src) == 1:
            world[:, markers.index(src[0])] = top if src[0] == "Neck" else joints.positions[:, j]
    trc = tmp_path / "ref.trc"
    write_trc(trc, TrcData(tuple(markers), frames + 1, frames / 30.0, world @ axis_matrix(("y", "z", "x")).T,
                           30.0))
    res = evaluate_files(out, trc)
    assert res.mean == pytest.approx(0.0, abs=1.0) and "neck_top" in res.joint_names and "Neck" in res.note

    # a run.toml of another pfmocap version (a key this one does not know): the neck top needs only
    # its body model; a warning says so, the result is the same (joints.csv is still reproduced)
    run = out / "run.toml"
    run.write_text(run.read_text().replace("[config]\n", "[config]\nfuture_option = 1\n", 1))
    with caplog.at_level("WARNING", logger="pfmocap.tracking.output"):
        again = evaluate_files(out, trc)
    assert again.mean == pytest.approx(res.mean)
    assert any("future_option" in r.getMessage() and "only its body model" in r.getMessage() for r in caplog.records)
    from pfmocap.errors import ConfigError
    from pfmocap.tracking.output import read_tracked_run

    with pytest.raises(ConfigError, match="future_option"):
        read_tracked_run(out)  # a reader that needs the whole configuration still refuses it
    old = evaluate_files(out, trc, neck="thorax")
    assert old.joint_names == tuple(JOINT_NAMES) and old.note == ""
    assert old.mean == pytest.approx(1e3 * neck_len / 15, abs=1.0)
    with pytest.raises(OutputError, match="not a pfmocap track output"):
        read_neck_top(tmp_path)
    # an OUT whose poses do not give its joints (another body model): the thorax, said so
    from pfmocap.io.joints import write_joints_csv

    write_joints_csv(out / "joints.csv", joints.frames, joints.positions + 0.05)
    with pytest.raises(OutputError, match="does not reproduce"):
        read_neck_top(out)
    res = evaluate_files(out, trc)
    assert res.joint_names == tuple(JOINT_NAMES) and "thorax" in res.note


class Bystander(FakeDetector):
    """The subject in every view, but from frame ``since`` on cameras ``views`` follow another
    person standing ``offset`` pixels away (a single-person detector picking a bystander)."""

    def __init__(self, session, views=(1, 2), since=2, offset=(45.0, 0.0), **kw):
        super().__init__(session, **kw)
        self.views, self.since, self.offset = views, since, np.asarray(offset)

    def __call__(self, frames):
        uv, vis = super().__call__(frames)
        for k, f in enumerate(frames):
            if int(f) >= self.since:
                for c in self.views:
                    uv[c, k] += self.offset
        return uv, vis


def test_detections_of_another_person_are_not_the_subject(session, tmp_path, caplog):
    """Two of four views follow a bystander from frame 2 on: while the silhouettes agree with
    the estimate those views are left out (no lost frame, no re-initialization onto the
    bystander, the keypoint term not pulled); with the gate off the frames are judged lost."""
    from pfmocap.tracking.config import KeypointConfig
    from pfmocap.tracking.health import other_person_views, view_residuals

    gt = session.groundtruth
    det = Bystander(session, noise_px=0.0)
    uv, vis = det([3])
    rel = view_residuals(session.rig, gt.positions[3], uv[:, 0], vis[:, 0])
    assert rel[[0, 3]].max() < 0.01 and rel[[1, 2]].min() > 0.25
    np.testing.assert_array_equal(other_person_views(session.rig, gt.positions[3], uv[:, 0], vis[:, 0], 0.25),
                                  [False, True, True, False])
    assert not other_person_views(session.rig, gt.positions[3], uv[:, 0], vis[:, 0], 0.0).any()

    def run(name, ratio, since=2):
        cfg = TrackConfig(**{**SMALL, "health": HealthConfig(landmarks="on", other_person_ratio=ratio),
                             "keypoints": KeypointConfig(weight=2.0)})
        source = DetectedJoints(session, world_to_model(session.up), detect=Bystander(session, since=since),
                                layout=HUMANEVA_JOINTS)
        res = Tracker(without_init_joints(session), tmp_path / name, cfg, frames=(0, 5),
                      joints_source=source).run(progress=False)
        head, *rows = (tmp_path / name / "diagnostics.csv").read_text().splitlines()
        status = [r.split(",")[head.split(",").index("status")] for r in rows]
        return humaneva_error(res.joints, gt.positions, res.frames, gt.frames).mean, status

    with caplog.at_level("INFO", logger="pfmocap.tracking.frames"):
        gated_mm, gated = run("gated", 0.25)
    assert gated == ["ok"] * 5, gated
    said = [r.getMessage() for r in caplog.records if "not the tracked subject" in r.getMessage()]
    assert len(said) == 2 and all("frame 2" in m for m in said), said  # once per camera, when it starts
    _, opened = run("open", 0.0)
    assert {"lost", "reinit"} & set(opened[2:]), opened
    clean_mm, clean = run("clean", 0.25, since=99)  # no bystander at all
    assert clean == ["ok"] * 5 and gated_mm < clean_mm + 5.0, (gated_mm, clean_mm)


def test_a_views_left_right_exchange_is_undone(session, tmp_path):
    """A detector that exchanges left and right in one view (arms, legs or both): the view's 2D
    joints are repaired against the estimate before the keypoint term and the landmark measure
    use them (the real recording's cam02 does this on frames 41-67)."""
    from pfmocap.io.joints import JOINT_NAMES
    from pfmocap.tracking.health import repair_left_right

    gt = session.groundtruth.positions
    uv = np.stack([cam.project(gt[3]) for cam in session.rig])
    conf = np.full(uv.shape[:2], 0.9)
    bad = uv.copy()
    arms = [JOINT_NAMES.index(f"{s}_{j}") for s in "lr" for j in ("shoulder", "elbow", "wrist")]
    legs = [JOINT_NAMES.index(f"{s}_{j}") for s in "lr" for j in ("hip", "knee", "ankle")]
    bad[1, arms] = uv[1, arms[3:] + arms[:3]]  # view 1: arms exchanged
    bad[2, legs] = uv[2, legs[3:] + legs[:3]]  # view 2: legs exchanged
    fixed, fixed_conf, swapped = repair_left_right(session.rig, gt[3], bad, conf)
    np.testing.assert_allclose(fixed, uv)
    np.testing.assert_array_equal(fixed_conf, conf)
    np.testing.assert_array_equal(swapped, [[False, False], [True, False], [False, True], [False, False]])
    _, _, none = repair_left_right(session.rig, gt[3], uv, conf)
    assert not none.any()  # a correct detection is kept as it is
    # through the tracker's observation: the frame's keypoints come repaired
    tr = Tracker(without_init_joints(session), tmp_path / "o", TrackConfig(**SMALL),
                 joints_source=detected(session, noise_px=0.0, swap_view=(1, 3)))
    tr.source.subject_joints = gt[2]  # the previous frame's estimate
    got, _ = tr.source.keypoints(3)
    np.testing.assert_allclose(got, uv, atol=1e-6)
    raw, _ = tr.source.keypoints(3, reference=None)  # as detected
    assert np.abs(raw[1] - uv[1]).max() > 5.0


def test_keypoint_weight_auto_follows_the_start(session, tmp_path):
    """keypoints.weight = "auto" (the default): AUTO_KEYPOINT_WEIGHT when the person detector gives
    the start, 0 when init_joints.csv does; resolved when the tracker starts, run.toml records the
    number, and a resumed run with "auto" again is the same configuration."""
    from pfmocap._config import from_dict, load_toml
    from pfmocap.errors import ConfigError
    from pfmocap.tracking.config import AUTO_KEYPOINT_WEIGHT, KeypointConfig
    from pfmocap.tracking.scoring import make_score

    assert KeypointConfig().weight == "auto" and AUTO_KEYPOINT_WEIGHT > 0
    assert KeypointConfig().resolved(detector_start=True).weight == AUTO_KEYPOINT_WEIGHT
    assert KeypointConfig().resolved(detector_start=False).weight == 0.0
    assert KeypointConfig(weight=2.5).resolved(detector_start=True).weight == 2.5  # a given number is kept
    assert KeypointConfig(weight=0).resolved(detector_start=True).weight == 0
    for bad in (-1.0, "strong", True):
        with pytest.raises(ConfigError, match="keypoints.weight"):
            KeypointConfig(weight=bad)
    assert from_dict(TrackConfig, {"keypoints": {"weight": "auto"}}).keypoints.weight == "auto"
    assert from_dict(TrackConfig, {"keypoints": {"weight": 10}}).keypoints.weight == 10.0

    cfg = TrackConfig(**SMALL)
    given = Tracker(session, tmp_path / "given", cfg, frames=(0, 1))
    assert isinstance(given.initializer.source, InitJointsFile)
    assert given.config.keypoints.weight == 0.0 and given.detections is None  # silhouettes alone
    auto = Tracker(without_init_joints(session), tmp_path / "auto", cfg, frames=(0, 1),
                   joints_source=detected(session))
    assert auto.config.keypoints.weight == AUTO_KEYPOINT_WEIGHT and auto.detections is not None
    auto.run(progress=False)
    assert load_toml(tmp_path / "auto" / "run.toml")["config"]["keypoints"]["weight"] == AUTO_KEYPOINT_WEIGHT
    more = Tracker(without_init_joints(session), tmp_path / "auto", cfg, frames=(0, 2),
                   joints_source=detected(session)).run(progress=False)  # resumes: the same config
    assert more.resumed_from == 1 and more.frames.tolist() == [0, 1]
    # the score is built from the resolved config only
    with pytest.raises(ConfigError, match="keypoints.weight"):
        make_score(auto.body, auto.cams, auto.observation(0), cfg)


def test_the_start_chooses_the_subject_among_several_people(session, caplog):
    """The tracking detector follows a bystander in two of four views from the first frame on:
    the start frame's people (every camera's candidates) are associated across the views, the
    one nearest the cameras' view centre is the subject, and the size frames leave out the
    views that still show the bystander."""
    gt = session.groundtruth.positions
    rig = session.rig
    shift = np.array([1.6, -1.2, 0.0])  # the bystander stands 2 m from the subject

    def people(frame, max_people):
        uv = np.full((len(rig), 2, 15, 2), np.nan)
        vis = np.zeros((len(rig), 2, 15))
        for c, cam in enumerate(rig):
            order = [gt[frame] + shift, gt[frame]] if c in (1, 2) else [gt[frame]]
            for k, X in enumerate(order):
                uv[c, k], vis[c, k] = cam.project(X), 0.9
        return uv, vis

    class Following(FakeDetector):  # views 1 and 2 on the bystander in every frame
        def __call__(self, frames):
            uv, vis = super().__call__(frames)
            for k, f in enumerate(frames):
                for c in (1, 2):
                    uv[c, k] = rig[c].project(gt[int(f)] + shift)
            return uv, vis

    def source(with_people):
        return DetectedJoints(session, world_to_model(session.up), detect=Following(session, noise_px=0.0),
                              layout=HUMANEVA_JOINTS, people=people if with_people else None)

    plain = source(False)
    assert plain.choose_subject(0) == []  # another detector and no people: nothing changes
    wrong = plain.triangulated(0).joints
    assert np.linalg.norm(wrong[0] - gt[0]) > 0.5  # views 1+2 agree on the bystander
    chosen = source(True)
    with caplog.at_level("INFO", logger="pfmocap.tracking.initialize"):
        found = chosen.choose_subject(0)
    assert len(found) == 2 and np.linalg.norm(found[0].joints[0] - gt[0, 0]) < 0.01
    assert any("2 people in view" in r.getMessage() for r in caplog.records)
    np.testing.assert_allclose(chosen.triangulated(0).joints, gt[0], atol=0.01)
    np.testing.assert_allclose(chosen.subject_world, gt[0], atol=0.01)
    many = chosen.joints_many([0, 2, 4]) @ world_to_model(session.up)  # model -> world
    np.testing.assert_allclose(many, gt[[0, 2, 4]], atol=0.01)
