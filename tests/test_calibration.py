"""Calibration formats: round trips, the real Qualisys file vs Pose2Sim's conversion, typed errors, CLI."""

from __future__ import annotations

import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from conftest import shared_path

from pfmocap.cameras import (
    Camera,
    CameraRig,
    detect_format,
    read_calibration,
    read_humaneva_cal,
    read_qualisys,
    write_calibration,
    write_calibration_toml,
    write_humaneva_cal,
)
from pfmocap.errors import CalibrationError


def make_rig(n=3, seed=0) -> CameraRig:
    rng = np.random.default_rng(seed)
    cams = []
    for i in range(n):
        K = np.array([[rng.uniform(400, 1600), 0.0, rng.uniform(300, 400)],
                      [0.0, rng.uniform(400, 1600), rng.uniform(200, 300)], [0.0, 0.0, 1.0]])
        dist = rng.normal(scale=[0.1, 0.05, 0.001, 0.001, 0.01])
        cams.append(Camera.from_rvec(f"cam{i}", (656, 490), K, dist, rng.normal(size=3), rng.normal(size=3)))
    return CameraRig(tuple(cams))


def assert_rig_close(a: CameraRig, b: CameraRig, atol=1e-12):
    assert a.names == b.names
    for ca, cb in zip(a, b):
        assert ca.size == cb.size
        for k in ("K", "dist", "R", "t"):
            np.testing.assert_allclose(getattr(ca, k), getattr(cb, k), rtol=0, atol=atol, err_msg=f"{ca.name}.{k}")


# ------------------------------------------------------------------ round trips
def test_toml_round_trip(tmp_path):
    rig = make_rig()
    p = write_calibration_toml(tmp_path / "calibration.toml", rig)
    doc = tomllib.loads(p.read_text())
    assert list(doc) == ["cam_0", "cam_1", "cam_2", "metadata"]
    assert doc["cam_1"]["size"] == [656, 490] and doc["cam_1"]["fisheye"] is False
    back = read_calibration(p)
    assert_rig_close(back, rig)
    # the toml is exact: writing the read rig again gives the same file
    p2 = write_calibration_toml(tmp_path / "again.toml", back)
    assert_rig_close(read_calibration(p2), back, atol=1e-15)


def test_toml_key_padding_keeps_order(tmp_path):
    rig = make_rig(11)
    doc = tomllib.loads(write_calibration_toml(tmp_path / "c.toml", rig).read_text())
    keys = [k for k in doc if k != "metadata"]
    assert keys == sorted(keys) and keys[0] == "cam_00"


def test_humaneva_round_trip(tmp_path):
    rig = make_rig()
    paths = write_calibration(tmp_path / "cal", rig, format="humaneva")
    assert [p.name for p in paths] == ["cam0.cal", "cam1.cal", "cam2.cal"]
    assert len(paths[0].read_text().split()) == 22
    back = read_calibration(tmp_path / "cal")
    assert detect_format(tmp_path / "cal") == "humaneva"
    assert_rig_close(back, rig, atol=1e-12)
    one = read_calibration(paths[1], size=(1000, 1000))
    assert one.names == ("cam1",) and one[0].size == (1000, 1000)


def test_humaneva_layout(tmp_path):
    """Bouguet order: fc cc alpha kc R(row-major) T(mm); K[0,1] = alpha * fc1."""
    R = cv2.Rodrigues(np.array([0.1, -0.2, 0.3]))[0]
    vals = [1000.0, 1010.0, 320.0, 240.0, 0.001, -0.2, 0.1, 0.001, -0.002, 0.01, *R.ravel(), 100.0, -200.0, 3000.0]
    p = tmp_path / "C1.cal"
    vals = [float(v) for v in vals]
    p.write_text(" ".join(map(repr, vals[:11])) + "\n" + "\n".join(map(repr, vals[11:])))
    cam = read_humaneva_cal(p)
    assert cam.name == "C1" and cam.size == (656, 490)
    np.testing.assert_array_equal(cam.K, [[1000.0, 1.0, 320.0], [0, 1010.0, 240.0], [0, 0, 1]])
    np.testing.assert_array_equal(cam.dist, [-0.2, 0.1, 0.001, -0.002, 0.01])
    np.testing.assert_array_equal(cam.R, R)
    np.testing.assert_allclose(cam.t, [0.1, -0.2, 3.0], rtol=1e-15)
    write_humaneva_cal(tmp_path / "out.cal", cam)
    np.testing.assert_allclose([float(x) for x in (tmp_path / "out.cal").read_text().split()], vals, rtol=1e-15)


def test_opencv_yml_round_trip(tmp_path):
    rig = make_rig()
    intri, extri = write_calibration(tmp_path / "yml", rig)
    assert (intri.name, extri.name) == ("intri.yml", "extri.yml")
    for p in (tmp_path / "yml", intri, extri):
        assert_rig_close(read_calibration(p), rig, atol=1e-15)
    # EasyMocap files carry only R_ (Rodrigues) and no image size: size= is then needed
    fs = cv2.FileStorage(str(extri), cv2.FILE_STORAGE_WRITE)
    fs.startWriteStruct("names", cv2.FileNode_SEQ)
    for c in rig:
        fs.write("", c.name)
    fs.endWriteStruct()
    for c in rig:
        fs.write(f"R_{c.name}", c.rvec.reshape(3, 1))
        fs.write(f"T_{c.name}", c.t.reshape(3, 1))
    fs.release()
    assert_rig_close(read_calibration(intri), rig, atol=1e-12)


def test_opencv_yml_needs_size(tmp_path):
    rig = make_rig(1)
    fs = cv2.FileStorage(str(tmp_path / "intri.yml"), cv2.FILE_STORAGE_WRITE)
    fs.startWriteStruct("names", cv2.FileNode_SEQ)
    fs.write("", "cam0")
    fs.endWriteStruct()
    fs.write("K_cam0", rig[0].K)
    fs.write("dist_cam0", rig[0].dist.reshape(1, 5))
    fs.release()
    fs = cv2.FileStorage(str(tmp_path / "extri.yml"), cv2.FILE_STORAGE_WRITE)
    fs.write("Rot_cam0", rig[0].R)
    fs.write("T_cam0", rig[0].t.reshape(3, 1))
    fs.release()
    with pytest.raises(CalibrationError, match="cam0.*size"):
        read_calibration(tmp_path)
    assert read_calibration(tmp_path, size=(800, 600))[0].size == (800, 600)


def test_format_conversion_chain(tmp_path):
    rig = make_rig()
    write_calibration(tmp_path / "a.toml", rig)
    r1 = read_calibration(tmp_path / "a.toml")
    write_calibration(tmp_path / "he", r1, format="humaneva")
    r2 = read_calibration(tmp_path / "he")
    write_calibration(tmp_path / "cv", r2, format="opencv")
    assert_rig_close(read_calibration(tmp_path / "cv"), rig, atol=1e-12)


# ------------------------------------------------------------------ Pose2Sim / anipose toml reading
def test_pose2sim_style_toml(tmp_path):
    p = tmp_path / "Calib.toml"
    p.write_text(
        '[int_cam02_img]\nname = "int_cam02_img"\nsize = [ 1920.0, 1080.0]\n'
        "matrix = [ [ 1000.0, 0.0, 959.5], [ 0.0, 1000.0, 539.5], [ 0.0, 0.0, 1.0]]\n"
        "distortions = [ -0.01, 0.02, 0.0, 0.0]\nrotation = [ 0.0, 0.0, 0.0]\n"
        "translation = [ 0.0, 0.0, 3.0]\nfisheye = false\n\n"
        '[int_cam01_img]\nname = "int_cam01_img"\nsize = [ 1920.0, 1080.0]\n'
        "matrix = [ [ 1000.0, 0.0, 959.5], [ 0.0, 1000.0, 539.5], [ 0.0, 0.0, 1.0]]\n"
        "distortions = [ -0.01, 0.02, 0.0, 0.0]\nrotation = [ 0.0, 1.5707963267948966, 0.0]\n"
        "translation = [ 0.0, 0.0, 3.0]\nfisheye = false\n\n"
        "[metadata]\nadjusted = false\nerror = 0.0\n"
    )
    rig = read_calibration(p)
    assert rig.names == ("int_cam02_img", "int_cam01_img")  # file order kept
    assert rig[0].size == (1920, 1080) and rig[0].dist.tolist() == [-0.01, 0.02, 0.0, 0.0, 0.0]
    np.testing.assert_allclose(rig[1].R, [[0, 0, 1], [0, 1, 0], [-1, 0, 0]], atol=1e-15)


# ------------------------------------------------------------------ Qualisys (real file)
def _need_data() -> tuple[Path, Path]:
    """The shared Qualisys calibration and Pose2Sim's conversion of it (skips when absent)."""
    return (shared_path("pose2sim_demo", "Calib.qca.txt"),
            shared_path("pose2sim_demo", "Calib_qualisys_converted_by_pose2sim.toml"))


def test_qualisys_matches_pose2sim():
    QCA, P2S_TOML = _need_data()
    assert detect_format(QCA) == "qualisys"
    rig = read_calibration(QCA)
    ref = read_calibration(P2S_TOML)
    assert rig.names == ref.names == ("cam_01", "cam_02", "cam_03", "cam_04")
    for a, b in zip(rig, ref):
        assert a.size == b.size == (1088, 1920)
        np.testing.assert_allclose(a.K, b.K, rtol=1e-12, atol=0)
        np.testing.assert_allclose(a.dist, b.dist, rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(a.R, b.R, atol=1e-7)  # Pose2Sim rounds the rotation vector
        np.testing.assert_allclose(a.t, b.t, atol=1e-7)


def test_qualisys_conversion_rule():
    """The README's rule on the file's own numbers, and the raw-distortion reading."""
    QCA, _ = _need_data()
    import xml.etree.ElementTree as ET

    tag = ET.parse(QCA).getroot().find("cameras/camera")
    it, tr, fov = tag.find("intrinsic").attrib, tag.find("transform").attrib, tag.find("fov_video").attrib
    cam = read_qualisys(QCA, naming="serial")[0]
    raw = read_qualisys(QCA, divide_dist=False)[0]
    assert cam.name == tag.get("serial")
    assert cam.K[0, 0] == float(it["focalLengthU"]) / 64
    assert cam.K[1, 2] == float(it["centerPointV"]) / 64 - float(fov["top"])
    M = np.array([[float(tr[f"r{a}{b}"]) for b in "123"] for a in "123"])
    C = np.array([float(tr[k]) for k in "xyz"]) / 1000
    np.testing.assert_allclose(cam.R, np.diag([1, -1, -1]) @ M, atol=1e-15)
    np.testing.assert_allclose(cam.center, C, atol=1e-12)
    np.testing.assert_allclose(raw.dist[:4], 64 * cam.dist[:4], rtol=1e-15)
    assert raw.dist[0] == float(it["radialDistortion1"])
    # the two readings agree to < 1 px near the image centre and differ by pixels at the
    # border (measured: up to ~4 px at edge midpoints, ~9.5 px in the corners)
    u, v = np.meshgrid(np.linspace(0, 1087, 12), np.linspace(0, 1919, 20))
    uv = np.column_stack([u.ravel(), v.ravel()])
    X = cam.rays(uv)[1] * 3 + cam.center
    d = np.linalg.norm(cam.project(X) - raw.project(X), axis=1)
    r = np.hypot(*(uv - cam.K[:2, 2]).T)
    assert d[r < 300].max() < 1.0 and d.max() < 12.0 and d.max() > 1.0


# ------------------------------------------------------------------ typed errors
GOOD_TABLE = {
    "name": '"camX"', "size": "[640, 480]", "matrix": "[[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]",
    "distortions": "[0.0, 0.0, 0.0, 0.0, 0.0]", "rotation": "[0.0, 0.0, 0.0]", "translation": "[0.0, 0.0, 2.0]",
    "fisheye": "false",
}


def _toml(tmp_path, **changes) -> Path:
    tab = GOOD_TABLE | changes
    body = "".join(f"{k} = {v}\n" for k, v in tab.items() if v is not None)
    p = tmp_path / "bad.toml"
    p.write_text("[cam_0]\n" + body)
    return p


@pytest.mark.parametrize("change, match", [
    ({"matrix": "[[500.0, 0.0], [0.0, 500.0]]"}, "matrix.*shape"),
    ({"translation": "[0.0, nan, 2.0]"}, "translation.*non-finite"),
    ({"rotation": None}, "missing key 'rotation'"),
    ({"size": None}, "missing key 'size'"),
    ({"distortions": "[0.1, 0.2]"}, "distortions.*shape"),
    ({"fisheye": "true"}, "not supported"),
    ({"matrix": '"abc"'}, "matrix"),
    ({"size": "[640.5, 480]"}, "size"),
])
def test_toml_errors(tmp_path, change, match):
    p = _toml(tmp_path, **change)
    with pytest.raises(CalibrationError, match=match) as info:
        read_calibration(p)
    msg = str(info.value)
    assert "camX" in msg and "bad.toml" in msg


def test_rig_problems_name_the_file(tmp_path):
    body = "".join(f"{k} = {v}\n" for k, v in GOOD_TABLE.items())
    p = tmp_path / "dup.toml"
    p.write_text("[cam_0]\n" + body + "\n[cam_1]\n" + body)  # two cameras named camX
    with pytest.raises(CalibrationError, match="duplicate camera names") as info:
        read_calibration(p)
    assert str(info.value).startswith(str(p))
    p = tmp_path / "empty.toml"
    p.write_text("[metadata]\nadjusted = false\n")
    with pytest.raises(CalibrationError, match="no camera tables") as info:
        read_calibration(p)
    assert str(info.value).startswith(str(p))
    q = tmp_path / "Calib.qca.txt"
    q.write_text("<calibration><cameras></cameras></calibration>")
    with pytest.raises(CalibrationError, match="no <camera> elements found") as info:
        read_qualisys(q)
    assert str(info.value).startswith(str(q))


def test_non_orthonormal_rotation_errors(tmp_path):
    rig = make_rig(1)
    bad = np.array(rig[0].R)
    bad[0] *= 1.01
    vals = [1000, 1000, 320, 240, 0, 0, 0, 0, 0, 0, *bad.ravel(), 0, 0, 1000]
    p = tmp_path / "C2.cal"
    p.write_text(" ".join(map(repr, map(float, vals))))
    with pytest.raises(CalibrationError, match="C2.*orthonormal") as info:
        read_calibration(p)
    assert "C2.cal" in str(info.value)
    p.write_text(" ".join(["1.0"] * 21))
    with pytest.raises(CalibrationError, match="22 numbers"):
        read_calibration(p)
    p.write_text(" ".join(["nan"] * 22))
    with pytest.raises(CalibrationError, match="C2.*non-finite"):
        read_calibration(p)


def test_opencv_missing_key(tmp_path):
    rig = make_rig(2)
    intri, extri = write_calibration(tmp_path, rig, format="opencv")
    text = extri.read_text()
    start = text.index("T_cam1:")
    extri.write_text(text[:start])
    with pytest.raises(CalibrationError, match="cam1.*T_cam1") as info:
        read_calibration(intri)
    assert "extri.yml" in str(info.value)


def test_qualisys_missing_attribute(tmp_path):
    p = tmp_path / "Calib.qca.txt"
    p.write_text(
        '<?xml version="1.0"?><calibration><cameras><camera serial="77">'
        '<fov_video bottom="479" left="0" right="639" top="0"/>'
        '<transform r11="1" r12="0" r13="0" r21="0" r22="1" r23="0" r31="0" r32="0" r33="1" x="0" y="0" z="0"/>'
        '<intrinsic centerPointU="20000" centerPointV="15000" focalLengthU="32000" '
        'radialDistortion1="0" radialDistortion2="0" tangentalDistortion1="0" tangentalDistortion2="0"/>'
        "</camera></cameras></calibration>"
    )
    with pytest.raises(CalibrationError, match="cam_01.*serial 77.*focalLengthV") as info:
        read_calibration(p)
    assert "Calib.qca.txt" in str(info.value)


def test_unknown_format(tmp_path):
    p = tmp_path / "calib.dat"
    p.write_text("hello world")
    with pytest.raises(CalibrationError, match="unknown calibration format \\(expected one of toml"):
        read_calibration(p)
    with pytest.raises(CalibrationError, match="unknown calibration format 'bvh' \\(expected one of"):
        read_calibration(p, format="bvh")
    with pytest.raises(CalibrationError, match="unknown calibration format 'bvh'"):
        write_calibration(tmp_path / "x.toml", make_rig(1), format="bvh")
    with pytest.raises(CalibrationError, match="not found"):
        read_calibration(tmp_path / "missing.toml")
    with pytest.raises(CalibrationError, match="not supported"):
        write_calibration(tmp_path / "x.qca.txt", make_rig(1), format="qualisys")


# ------------------------------------------------------------------ CLI
def test_cli_convert_and_show(tmp_path):
    from pfmocap.cli import main

    rig = make_rig()
    write_calibration(tmp_path / "he", rig, format="humaneva")
    runner = CliRunner()
    res = runner.invoke(main, ["calib", "convert", str(tmp_path / "he"), str(tmp_path / "out.toml"),
                               "--size", "656", "490"])
    assert res.exit_code == 0, res.output
    assert_rig_close(read_calibration(tmp_path / "out.toml"), rig)
    res = runner.invoke(main, ["calib", "convert", str(tmp_path / "out.toml"), str(tmp_path / "cv"), "--to", "opencv"])
    assert res.exit_code == 0, res.output
    assert_rig_close(read_calibration(tmp_path / "cv"), rig, atol=1e-12)

    res = runner.invoke(main, ["calib", "show", str(tmp_path / "out.toml"), "--check"])
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    row = next(line for line in lines if line.startswith("cam1"))
    assert f"{rig[1].K[0, 0]:.2f}" in row and f"{rig[1].center[2]:.3f}" in row
    assert "656x490" in row

    bad = tmp_path / "bad.toml"
    bad.write_text("[cam_0]\nname = 'q'\nmatrix = [[1.0]]\nrotation = [0.0, 0.0, 0.0]\n")
    res = runner.invoke(main, ["calib", "show", str(bad)])
    assert res.exit_code != 0 and "missing key" in res.output and "'q'" in res.output
