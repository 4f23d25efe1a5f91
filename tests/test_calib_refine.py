"""Extrinsic refinement from 2D observations (cameras.refine) and ``pfmocap calib refine``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pfmocap.cameras import Camera, CameraRig, rodrigues, rodrigues_to_matrix
from pfmocap.cameras.refine import choose_cameras, refine_extrinsics
from pfmocap.errors import CalibrationError

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "pose2sim_demo"


def _cam(name, eye, target=(0.0, 0.0, 1.0), size=(1080, 1920), f=1500.0, dist=(0, 0, 0, 0, 0)) -> Camera:
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, (0.0, 0.0, 1.0))
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z])
    K = np.array([[f, 0, size[0] / 2], [0, f, size[1] / 2], [0, 0, 1]])
    return Camera(name, size, K, dist, R, -R @ eye)


def _rig() -> CameraRig:
    angles = np.radians([0.0, 80.0, 170.0, 265.0])
    return CameraRig(tuple(_cam(f"cam{i}", (4 * np.cos(a), 4 * np.sin(a), 1.3 + 0.2 * i),
                                dist=(-0.1 * (i % 2), 0.02, 0, 0, 0)) for i, a in enumerate(angles)))


def _points(rng, n=600):
    """A person-sized cloud of landmarks over many frames (metres, z up)."""
    return rng.uniform([-0.4, -0.4, 0.1], [0.4, 0.4, 1.8], size=(n, 3))


def _turned(cam: Camera, deg, axis=(0.3, 1.0, 0.2)) -> Camera:
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    dR = rodrigues_to_matrix(np.radians(deg) * a)
    R = dR @ cam.R
    return cam.replace(R=R, t=-R @ cam.center)  # turned about its own centre


def _panned(cam: Camera, tilt_deg=0.0, pan_deg=0.0, roll_deg=0.0) -> Camera:
    """``cam`` turned in its own frame (x: tilt, y: pan, z: roll) about its centre."""
    R = rodrigues_to_matrix(np.radians([tilt_deg, pan_deg, roll_deg])) @ cam.R
    return cam.replace(R=R, t=-R @ cam.center)


def _angle(A, B) -> float:
    return float(np.degrees(np.linalg.norm(rodrigues(A @ B.T))))


def _held_out_error(rig: CameraRig, true: CameraRig):
    """Max pixel error and max 3D error (m) of new points in the volume, refined vs true rig."""
    Xt = _points(np.random.default_rng(9), 300)
    px = np.linalg.norm(rig.project(Xt) - true.project(Xt), axis=-1).max()
    return px, np.linalg.norm(rig.triangulate(true.project(Xt)) - Xt, axis=1).max()


@pytest.fixture
def observed():
    rng = np.random.default_rng(3)
    true = _rig()
    X = _points(rng)
    uv = true.project(X) + rng.normal(scale=1.0, size=(len(true), len(X), 2))
    # 4 % gross outliers (a left/right exchange, another person): 60-150 px off
    bad = rng.random(uv.shape[:2]) < 0.04
    off = rng.uniform(60, 150, size=uv.shape) * rng.choice([-1, 1], size=uv.shape)
    uv = np.where(bad[..., None], uv + off, uv)
    uv[1, :40] = np.nan  # unseen
    return true, X, uv, bad


def test_one_turned_camera_is_found_with_the_others_fixed(observed):
    true, X, uv, bad = observed
    given = CameraRig((true[0], true[1], _turned(true[2], 1.2), true[3]))
    before = np.linalg.norm(given.project(X)[2] - uv[2], axis=-1)
    assert np.median(before) > 20  # 1.2 degrees is ~30 px at f = 1500
    res = refine_extrinsics(given, uv, fixed=("cam0", "cam1", "cam3"), roll=True)
    assert res.refined == ("cam2",)
    for c in (0, 1, 3):  # fixed cameras are exactly the given ones
        assert res.rig[c].allclose(given[c], rtol=0, atol=0)
    assert _angle(res.rig[2].R, true[2].R) < 0.1  # of 1.2 (with 1 px noise)
    assert np.linalg.norm(res.rig[2].center - true[2].center) < 0.01
    px, m = _held_out_error(res.rig, true)
    assert px < 0.5 and m < 0.001
    assert res.before_px[2] > 15 and res.after_px[2] < 2.0
    assert np.all(res.after_px < 2.0)
    assert 1.1 < res.rotation_deg[2] < 1.3 and res.rotation_deg[0] == 0
    # the outliers are not used: used observations are fewer than the valid ones
    assert res.observations[2] <= int((~bad[2]).sum())


@pytest.mark.parametrize("translation", [False, True])
def test_all_cameras_free(observed, translation):
    """Every camera turned: orientations only keep the centres exactly; with the centres free
    too, the gauge maps the refined centres onto the given ones (here the true ones)."""
    true, _, uv, _ = observed
    given = CameraRig(tuple(_turned(c, d, axis=ax) for c, d, ax in
                            zip(true, (0.6, -0.4, 1.0, 0.3), ((1, 0, 0), (0, 1, 0), (0.3, 1, 0.2), (0, 0, 1)))))
    res = refine_extrinsics(given, uv, translation=translation, roll=True)
    assert res.refined == tuple(true.names)
    assert ("similarity" in res.gauge) == translation
    for a, b, g in zip(res.rig, true, given):
        assert _angle(a.R, b.R) < 0.1
        assert np.linalg.norm(a.center - b.center) < (0.01 if translation else 1e-9)
        np.testing.assert_array_equal(a.K, g.K)
        np.testing.assert_array_equal(a.dist, g.dist)
    assert np.all(res.after_px < 2.0) and np.all(res.after_px < res.before_px)
    px, m = _held_out_error(res.rig, true)
    assert px < 1.5 and m < 0.003  # 1 px noise
    d = res.as_dict()
    assert set(d["cameras"]) == set(true.names)
    assert d["cameras"]["cam2"]["residual_before_px"] == pytest.approx(res.before_px[2], abs=1e-3)


def test_one_fixed_camera_keeps_the_scale(observed):
    true, _, uv, _ = observed
    given = CameraRig((true[0], _turned(true[1], 0.5), _turned(true[2], -0.8), true[3]))
    res = refine_extrinsics(given, uv, fixed=("cam0",), translation=True, roll=True)
    assert "scale" in res.gauge
    dist_true = [np.linalg.norm(true[c].center - true[0].center) for c in (1, 2, 3)]
    dist_ref = [np.linalg.norm(res.rig[c].center - res.rig[0].center) for c in (1, 2, 3)]
    assert np.mean(dist_ref) == pytest.approx(np.mean(dist_true), rel=1e-9)
    for c in (1, 2, 3):
        assert _angle(res.rig[c].R, true[c].R) < 0.1
    assert _held_out_error(res.rig, true)[1] < 0.002


@pytest.mark.parametrize("fixed, translation", [((), False), ((), True), (("cam0",), True),
                                                (("cam0", "cam1", "cam3"), True)])
def test_noise_free_observations_give_the_true_rig_back(observed, fixed, translation):
    """Exact observations: every turned camera turns back exactly (to the solver's tolerance)."""
    true, X, uv, _ = observed
    exact = true.project(X)
    exact[np.isnan(uv)] = np.nan
    given = CameraRig(tuple(c if c.name in fixed else _turned(c, 0.7) for c in true))
    res = refine_extrinsics(given, exact, fixed=fixed, translation=translation, roll=True)
    for a, b in zip(res.rig, true):
        assert _angle(a.R, b.R) < 1e-4
        assert np.linalg.norm(a.center - b.center) < 1e-5
    assert np.all(res.after_px < 1e-3)


def test_default_turns_pan_and_tilt_only(observed):
    """Without roll a panned and tilted camera turns back exactly; a rolled one keeps its roll."""
    true, X, _, _ = observed
    exact = true.project(X)
    given = CameraRig((true[0], true[1], _panned(true[2], tilt_deg=0.4, pan_deg=-1.1), true[3]))
    res = refine_extrinsics(given, exact, cameras=("cam2",))
    assert _angle(res.rig[2].R, true[2].R) < 1e-4 and res.after_px[2] < 1e-3
    rolled = CameraRig((true[0], true[1], _panned(true[2], pan_deg=-1.1, roll_deg=0.8), true[3]))
    res = refine_extrinsics(rolled, exact, cameras=("cam2",))
    d = np.degrees(rodrigues(res.rig[2].R @ true[2].R.T))  # what is left, in the camera frame
    assert abs(d[2] - 0.8) < 0.05 and np.hypot(d[0], d[1]) < 0.1
    res = refine_extrinsics(rolled, exact, cameras=("cam2",), roll=True)
    assert _angle(res.rig[2].R, true[2].R) < 1e-4


def test_choose_cameras_names_the_turned_camera_and_none_of_a_true_rig(observed):
    true, _, uv, _ = observed
    given = CameraRig((true[0], true[1], _turned(true[2], 1.0), true[3]))
    choice = choose_cameras(given, uv, roll=True)
    assert choice.cameras == ("cam2",)
    first = choice.steps[0]
    assert min(first, key=first.get) == "cam2" and first["cam2"] < 0.85 * choice.baseline_px
    assert len(choice.steps) == 2  # a second camera was tried and not taken
    none = choose_cameras(true, uv, roll=True)
    assert none.cameras == () and len(none.steps) == 1
    assert min(none.steps[0].values()) > 0.85 * none.baseline_px


def test_refine_refuses_unknown_and_unseen_cameras(observed):
    true, _, uv, _ = observed
    with pytest.raises(CalibrationError, match="camera 'camX' is not in the calibration"):
        refine_extrinsics(true, uv, cameras=("camX",))
    with pytest.raises(CalibrationError, match="no camera to refine"):
        refine_extrinsics(true, uv, fixed=true.names)
    uv2 = uv.copy()
    uv2[3, 5:] = np.nan
    with pytest.raises(CalibrationError, match="camera cam3: only 5 observations"):
        refine_extrinsics(true, uv2)
    w = np.ones(uv.shape[:2])
    w[2] = 0.2  # below min_confidence: cam2 sees nothing usable
    with pytest.raises(CalibrationError, match="camera cam2: only 0 observations"):
        refine_extrinsics(true, uv, w)


@pytest.mark.slow
@pytest.mark.skipif(not (DATA / "balancing").is_dir(), reason="needs ../shared/data/pose2sim_demo")
def test_calib_refine_on_the_real_recording(tmp_path):
    """The CLI on 3 frames of the real trial: residuals printed, the session's calibration
    replaced by the refined one, the original kept; --dry-run writes nothing."""
    from conftest import run_cli

    from pfmocap.cameras.calibration import read_calibration

    res = run_cli("import", "pose2sim", DATA, tmp_path / "S")
    assert res.exit_code == 0, res.output
    bal = tmp_path / "S" / "balancing"
    given = read_calibration(bal / "calibration.toml")
    dry = run_cli("calib", "refine", bal, "--cache", tmp_path / "C", "--frames", "0:3", "--dry-run")
    assert dry.exit_code == 0, dry.output
    assert "dry run: nothing written" in dry.output
    assert not (bal / "calibration.unrefined.toml").exists()
    out = run_cli("calib", "refine", bal, "--cache", tmp_path / "C", "--frames", "0:3")
    assert out.exit_code == 0, out.output
    for name in given.names:
        assert name in out.output
    # the trial's cam03 disagrees with the other views (README): it is refined first
    assert "refining cam03" in out.output and out.output.count("(fixed)") >= 2
    kept = read_calibration(bal / "calibration.unrefined.toml")
    assert kept.allclose(given)
    refined = read_calibration(bal / "calibration.toml")
    assert not refined.allclose(given, atol=1e-6)
    for a, b in zip(refined, given):
        np.testing.assert_array_equal(a.K, b.K)
        assert _angle(a.R, b.R) < 3.0  # a refinement, not a new calibration
    import tomllib

    meta = tomllib.loads((bal / "calibration.toml").read_text())["metadata"]
    assert meta["adjusted"] is True and meta["unrefined"] == "calibration.unrefined.toml"
    after = [meta["cameras"][n]["residual_after_px"] for n in given.names]
    before = [meta["cameras"][n]["residual_before_px"] for n in given.names]
    assert np.median(after) < np.median(before)
