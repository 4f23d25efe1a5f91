"""BVH reading, writing and export of the model's motion."""

import numpy as np
import pytest
from conftest import shared_path

from pfmocap.body import (
    forward_kinematics,
    joint_positions,
    make_skeleton,
    size_from_coefficients,
)
from pfmocap.body.bvh import motion_to_bvh, read_bvh, write_bvh
from pfmocap.body.kinematics import JOINT_NAMES
from pfmocap.errors import SessionError

SMALL = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Xrotation Zrotation Yrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
  JOINT Leg
  {
    OFFSET 3 -1 0
    CHANNELS 2 yrotation Xposition
    End Site
    {
      OFFSET 0 -8 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.04
1 2 3 0 0 0 90 0 0 0 0
0 0 0 90 0 0 0 0 0 0 0.5
"""


def test_small_file_semantics(tmp_path):
    p = tmp_path / "s.bvh"
    p.write_text(SMALL)
    m = read_bvh(p)
    assert m.joint_names == ("Hips", "Spine", "Spine_end", "Leg", "Leg_end")
    assert list(m.parents) == [-1, 0, 1, 0, 3]
    assert m.channels[3] == ("Yrotation", "Xposition")
    assert m.is_end_site.tolist() == [False, False, True, False, True]
    assert m.fps == pytest.approx(25.0) and m.motion.shape == (2, 11)
    P = m.global_positions()
    # frame 0: root at (1,2,3), Spine rotated 90 deg about X: its end site (0,5,0) -> (0,0,5)
    np.testing.assert_allclose(P[0, 0], [1, 2, 3])
    np.testing.assert_allclose(P[0, 2], [1, 12, 8], atol=1e-12)
    # frame 1: root yaw 90 deg about Z: Leg offset (3,-1,0) -> (1,3,0), plus Xposition 0.5 in the root frame
    np.testing.assert_allclose(P[1, 3], [1 + 0.0, 3 + 0.5, 0], atol=1e-12)
    np.testing.assert_allclose(m.scaled(0.01).global_positions(), P * 0.01, atol=1e-12)


def test_roundtrip_exact(tmp_path):
    p = tmp_path / "s.bvh"
    p.write_text(SMALL)
    m = read_bvh(p)
    write_bvh(tmp_path / "w.bvh", m)
    m2 = read_bvh(tmp_path / "w.bvh")
    assert m2.joint_names == m.joint_names and m2.channels == m.channels
    np.testing.assert_array_equal(m2.offsets, m.offsets)
    np.testing.assert_array_equal(m2.motion, m.motion)
    assert m2.frame_time == m.frame_time


@pytest.mark.parametrize("bad,line", [
    (SMALL.replace("OFFSET 0 10 0", "OFFSET 0 ten 0"), 8),
    (SMALL.replace("CHANNELS 2 yrotation", "CHANNELS 2 Wrotation"), 18),
    (SMALL.replace("0 0 0 90 0 0 0 0 0 0 0.5", "0 0 0 90 0 0 0 0 0 0"), 29),
    (SMALL.replace("Frames: 2", "Frames: 3"), None),
    (SMALL.replace("ROOT Hips", "ROOT"), None),
])
def test_malformed_files_name_the_line(tmp_path, bad, line):
    p = tmp_path / "bad.bvh"
    p.write_text(bad)
    with pytest.raises(SessionError) as e:
        read_bvh(p)
    assert "bad.bvh" in str(e.value)
    if line is not None:
        assert f"line {line}:" in str(e.value)


@pytest.mark.parametrize("up", ["z", "y"])
def test_model_motion_to_bvh_and_back(tmp_path, up):
    sk = make_skeleton("reduced")
    rng = np.random.default_rng(0)
    size = size_from_coefficients(rng.uniform(-1, 1, 5), 1.66)
    q = rng.uniform(sk.lower, sk.upper, (6, sk.n_dofs))
    q[:, :3] = rng.normal(0, 1, (6, 3))
    m = motion_to_bvh(sk, size, q, fps=50.0, up=up, scale=100.0)
    assert all(len([c for c in ch if c.endswith("rotation")]) == 3 for ch, e in zip(m.channels, m.is_end_site) if not e)
    write_bvh(tmp_path / "model.bvh", m)
    back = read_bvh(tmp_path / "model.bvh").scaled(0.01)
    assert back.fps == pytest.approx(50.0)
    P = back.global_positions()
    T = forward_kinematics(sk, size, q)
    C = np.eye(3) if up == "z" else np.array([[0, 1.0, 0], [0, 0, 1.0], [1.0, 0, 0]])
    J = joint_positions(sk, size, T) @ C.T
    ix = {n: i for i, n in enumerate(back.joint_names)}
    bj = {"pelvis": 0.5 * (P[:, ix["l_thigh"]] + P[:, ix["r_thigh"]]), "thorax": P[:, ix["neck"]],
          "head": P[:, ix["head_end"]]}
    for name, bone in zip(JOINT_NAMES[3:], ("l_upper_arm", "l_forearm", "l_hand", "r_upper_arm", "r_forearm",
                                              "r_hand", "l_thigh", "l_shank", "l_foot", "r_thigh", "r_shank",
                                              "r_foot")):
        bj[name] = P[:, ix[bone]]
    got = np.stack([bj[n] for n in JOINT_NAMES], axis=1)
    assert np.abs(got - J).max() < 1e-3  # < 1 mm (in fact ~1e-12)
    np.testing.assert_allclose(P[:, [ix[b] for b in sk.bone_names]], T[:, :, :3, 3] @ C.T, atol=1e-9)


def _need(name):
    return shared_path("mocap", "cmu", name)


@pytest.mark.parametrize("name,unit,up,lo,hi", [
    ("131_01.bvh", 0.0254 / 0.45, 1, 1.35, 2.0),  # CMU: Y up; head end site is below the head top
    ("iclone_002_01.bvh", 0.01, 1, 1.55, 2.0),
])
def test_real_files_parse_with_plausible_height(tmp_path, name, unit, up, lo, hi):
    m = read_bvh(_need(name))
    assert m.n_frames > 100 and len(m.joint_names) > 30
    s = m.scaled(unit)
    P = s.global_positions()
    height = P[0, :, up].max() - P[0, :, up].min()
    assert lo < height < hi
    write_bvh(tmp_path / "copy.bvh", m)
    m2 = read_bvh(tmp_path / "copy.bvh")
    np.testing.assert_array_equal(m2.motion, m.motion)
    np.testing.assert_array_equal(m2.offsets, m.offsets)
    assert m2.channels == m.channels and m2.joint_names == m.joint_names
