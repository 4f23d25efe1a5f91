"""Synthetic sessions: folder contract, ground truth consistency, occlusion, backgrounds, CLI."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from pfmocap.errors import ConfigError
from pfmocap.io import load_session, read_joints_csv
from pfmocap.synth import SynthConfig, generate, plan, preset
from pfmocap.synth import raycast as rc
from pfmocap.synth.generate import _clearance
from pfmocap.synth.render import ViewRenderer, make_view, render_view


@pytest.fixture(scope="module")
def kitchen(tmp_path_factory):
    cfg = preset("test", frames=12, fps=10.0, seed=7)
    out = generate(tmp_path_factory.mktemp("kitchen") / "s", cfg)
    return out, cfg, plan(cfg)


@pytest.fixture(scope="module")
def ring(tmp_path_factory):
    cfg = SynthConfig(scene="lab", rig="ring6", motion="walk", frames=6, fps=15.0, scale=4.0, seed=3,
                      backgrounds=1)
    return generate(tmp_path_factory.mktemp("ring") / "s", cfg), cfg


def _occluded(plan_, f, cam, X):
    """True per point ``X (N, 3)`` where scene geometry (not the subject) lies in front of it."""
    dyn = plan_.objects([f])[0]
    prims = np.concatenate([plan_.scene.static, dyn])
    o = cam.center
    d = X - o
    dist = np.linalg.norm(d, axis=1)
    depth, _ = rc.cast(o, (d / dist[:, None])[None], prims)
    return depth[0] < dist - 1e-6


def test_folder_contract_and_loading(kitchen):
    out, cfg, _ = kitchen
    s = load_session(out)
    assert s.count == cfg.frames and s.fps == cfg.fps and s.up == "z"
    assert list(s.rig.names) == ["C1", "C2", "C3", "C4"]
    for cam in s.rig:
        img = s.read_frame(cam.name, 0)
        assert img.shape == (cam.size[1], cam.size[0], 3) and img.dtype == np.uint8
        assert len(s.read_background(cam.name)) == cfg.backgrounds
    assert (out / "groundtruth" / "joints.csv").is_file() and (out / "synth.toml").is_file()
    gt = read_joints_csv(out / "groundtruth" / "joints.csv")
    assert gt.positions.shape == (cfg.frames, 15, 3) and np.all(np.isfinite(gt.positions))
    init = read_joints_csv(out / "init_joints.csv")
    err = np.linalg.norm(init.positions[0] - gt.positions[0], axis=1)
    assert 0.005 < err.mean() < 0.1                           # a few cm off
    sub = (out / "subject.toml").read_text()
    assert "height_m" in sub and "sex" in sub
    assert len(s.occluders) == 4 and all(r.label == "table" for r in s.occluders)


def test_ground_truth_is_the_plan(kitchen):
    out, _cfg, p = kitchen
    gt = read_joints_csv(out / "groundtruth" / "joints.csv").positions
    np.testing.assert_allclose(gt, p.joints, atol=1e-5)     # CSV precision
    np.testing.assert_allclose(gt[:, 0], 0.5 * (gt[:, 9] + gt[:, 12]), atol=1e-5)   # pelvis = hip midpoint
    h = float(p.subject.height)
    assert 1.55 <= h <= 1.95


def test_joints_project_into_masks(kitchen):
    out, cfg, p = kitchen
    s = load_session(out)
    gt = read_joints_csv(out / "groundtruth" / "joints.csv").positions
    checked = 0
    for f in range(cfg.frames):
        for cam in s.rig:
            m = s.read_gt_mask(cam.name, f)
            m = cv2.dilate(m.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0    # within 2 px
            uv = cam.project(gt[f])
            occ = _occluded(p, f, cam, gt[f])
            for j in range(15):
                u, v = np.rint(uv[j]).astype(int)
                if occ[j] or not (0 <= u < cam.size[0] and 0 <= v < cam.size[1]):
                    continue
                checked += 1
                assert m[v, u], f"joint {j} frame {f} camera {cam.name} not on the mask"
    assert checked > 0.5 * cfg.frames * 4 * 15


def test_table_hides_legs_in_two_views(kitchen):
    _out, cfg, p = kitchen
    gt = p.joints
    legs = [10, 11, 13, 14]   # knees and ankles
    hidden_frames = 0
    for f in range(cfg.frames):
        views = 0
        for cam in p.rig:
            occ = _occluded(p, f, cam, gt[f, legs])
            views += occ.mean() >= 0.5
        hidden_frames += views >= 2
    assert hidden_frames >= 0.6 * cfg.frames
    # ... and the subject never enters the furniture
    gap, _ = _clearance(p.subject, p.motion.joints, p.scene.furniture)
    assert gap > 0.0


def test_door_and_object_move(kitchen):
    _out, _cfg, p = kitchen
    doors = p.objects()[:, -1]
    assert np.ptp(doors[:, 2:5], axis=0).max() > 0.05          # the door's centre swings
    full = preset("test", frames=40, fps=10.0, seed=7)
    obj = plan(full).motion.obj_pos
    assert np.linalg.norm(obj[-1] - obj[0]) > 0.1               # the object ends elsewhere


def test_frames_differ_from_background_only_where_things_move(kitchen):
    out, cfg, p = kitchen
    s = load_session(out)
    person = p.person()
    for f in (0, cfg.frames - 1):
        dyn_now = np.concatenate([person[f], p.objects([f])[0]])
        dyn_bg = p.objects(background=True)[0]
        for k, cam in enumerate(p.rig):
            view = make_view(cam)
            vr = ViewRenderer(view, p.scene.static, p.materials, p.scene.light, cfg.shadow_px / cfg.scale)
            _, mask, shadow = vr.render(dyn_now, len(person[f]), dyn_now[: len(person[f]) + 1],
                                        np.random.default_rng(0), 0.0)
            moving = np.zeros(mask.shape, bool)
            for dyn in (dyn_now, dyn_bg):
                _d, i = rc.cast(view.origin, view.dirs, np.concatenate([dyn, p.scene.static]))
                moving |= (i >= 0) & (i < len(dyn))
            moving |= shadow > 1e-4
            moving = cv2.dilate(moving.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
            frame = s.read_frame(cam.name, f).astype(int)
            bg = s.read_background(cam.name)[0].astype(int)
            diff = np.abs(frame - bg).max(axis=2)
            assert diff[~moving].max() <= 8 * cfg.noise * np.sqrt(2), (cam.name, f)
            gtm = s.read_gt_mask(cam.name, f)
            np.testing.assert_array_equal(gtm, mask)
            if gtm.sum() > 20:   # the subject stands out from the plate on most of its pixels
                assert (diff[gtm] > 3 * cfg.noise).mean() > 0.6


def test_fast_renderer_equals_reference(kitchen):
    _out, _cfg, p = kitchen
    f = 5
    person = p.person()[f]
    dyn = np.concatenate([person, p.objects([f])[0]])
    casters = dyn[: len(person) + 1]
    cam = p.rig[2]
    view = make_view(cam)
    vr = ViewRenderer(view, p.scene.static, p.materials, p.scene.light, 1.0)
    a, ma, sa = vr.render(dyn, len(person), casters, np.random.default_rng(0), 0.0)
    b, mb, sb = render_view(view, np.concatenate([dyn, p.scene.static]), p.materials, p.scene.light,
                            len(person), casters, np.random.default_rng(0), 0.0, 1.0)
    np.testing.assert_array_equal(ma, mb)
    assert ma.sum() > 50
    np.testing.assert_allclose(sa, sb, atol=1e-6)
    assert np.abs(a.astype(int) - b).max() <= 1


def test_occluder_polygons_cover_the_table(kitchen):
    out, _cfg, p = kitchen
    s = load_session(out)
    corners = np.concatenate([b.corners() for b in p.scene.tables])
    for r in s.occluders:
        cam = s.rig[r.camera]
        uv = cam.project(corners)
        w, h = cam.size
        inside = (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
        poly = r.polygon.astype(np.float32).reshape(-1, 1, 2)
        for q in uv[inside]:
            assert cv2.pointPolygonTest(poly, (float(q[0]), float(q[1])), True) >= -1e-3


def test_ring_rig_and_determinism(ring, tmp_path):
    out, cfg = ring
    s = load_session(out)
    assert len(s.rig) == 6 and s.occluders == ()
    assert s.rig[0].size == (164, 123)
    # distortion is real (and written), k1 of the lenses around -0.2
    assert all(-0.3 < c.dist[0] < -0.1 for c in s.rig)
    again = generate(tmp_path / "again", dataclasses.replace(cfg, frames=2))
    a = read_joints_csv(out / "groundtruth" / "joints.csv").positions[:2]
    np.testing.assert_array_equal(read_joints_csv(again / "groundtruth" / "joints.csv").positions, a)
    np.testing.assert_array_equal(cv2.imread(str(again / "frames" / "C1" / "000001.png")),
                                  cv2.imread(str(out / "frames" / "C1" / "000001.png")))


def test_resolved_config_round_trip(kitchen):
    from pfmocap import _config

    out, cfg, _ = kitchen
    assert _config.load_config(SynthConfig, out / "synth.toml") == cfg


def test_config_errors():
    with pytest.raises(ConfigError, match="scene"):
        SynthConfig(scene="garage")
    with pytest.raises(ConfigError, match="frames"):
        SynthConfig(frames=0)
    with pytest.raises(ConfigError, match="preset"):
        preset("nope")


def test_cli_writes_a_session(tmp_path):
    from pfmocap.cli import main

    res = CliRunner().invoke(main, ["synth", str(tmp_path / "c"), "--preset", "test", "--frames", "2",
                                    "--motion", "turn", "--scene", "lab", "--no-progress"])
    assert res.exit_code == 0, res.output
    assert "s per camera-frame" in res.output
    s = load_session(tmp_path / "c")
    assert s.count == 2
    res = CliRunner().invoke(main, ["synth", "--help"])
    assert "humaneva-walk" in res.output and "demo" in res.output


def test_custom_calibration(ring, tmp_path):
    out, _ = ring
    cfg = SynthConfig(calibration=str(Path(out) / "calibration.toml"), frames=1, scale=1.0, backgrounds=1,
                      motion="turn")
    s = load_session(generate(tmp_path / "cal", cfg))
    assert s.rig.allclose(load_session(out).rig, rtol=1e-9, atol=1e-9)
