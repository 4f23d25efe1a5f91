"""ASF/AMC reading into a BvhMotion."""

import numpy as np
import pytest
from conftest import shared_path

from pfmocap.body.asf import read_asf_amc
from pfmocap.body.bvh import read_bvh, write_bvh
from pfmocap.errors import SessionError

ASF = """:version 1.10
:units
  length 1
  angle deg
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name a
     direction 0 1 0
     length 2
     axis 0 0 90 XYZ
    dof rx
  end
  begin
     id 2
     name b
     direction 1 0 0
     length 1
     axis 0 0 0 XYZ
    dof rz
  end
:hierarchy
  begin
    root a
    a b
  end
"""
AMC = """:FULLY-SPECIFIED
:DEGREES
1
root 0 0 0 0 0 0
a 90
b 0
2
root 1 0 0 0 0 0
a 0
b 90
"""


def test_small_asf_amc(tmp_path):
    (tmp_path / "s.asf").write_text(ASF)
    (tmp_path / "s.amc").write_text(AMC)
    m = read_asf_amc(tmp_path / "s.asf", tmp_path / "s.amc", fps=60)
    assert m.joint_names == ("root", "a", "b", "b_end")
    P = m.global_positions()
    # frame 1: a turns 90 deg about its local x = world y: b's direction (1,0,0) -> (0,0,-1)
    np.testing.assert_allclose(P[0, 2], [0, 2, 0], atol=1e-12)
    np.testing.assert_allclose(P[0, 3], [0, 2, -1], atol=1e-12)
    # frame 2: root moved by x=1, b turns 90 deg about z
    np.testing.assert_allclose(P[1, 3], [1, 3, 0], atol=1e-12)
    write_bvh(tmp_path / "s.bvh", m)  # converts to a BVH file
    np.testing.assert_allclose(read_bvh(tmp_path / "s.bvh").global_positions(), P, atol=1e-12)


def test_bad_amc_names_line(tmp_path):
    (tmp_path / "s.asf").write_text(ASF)
    (tmp_path / "s.amc").write_text(AMC.replace("b 90", "c 90"))
    with pytest.raises(SessionError, match="line 10: unknown bone 'c'"):
        read_asf_amc(tmp_path / "s.asf", tmp_path / "s.amc")


def _direct_tips(asf_bones, frame_values, hierarchy):
    """Independent per-frame reading of the ASF formula: tip = start + R (dir * len)."""

    def euler(angles, order):
        R = np.eye(3)
        for ax, a in zip(order, np.deg2rad(angles)):
            c, s = np.cos(a), np.sin(a)
            m = {"X": [[1, 0, 0], [0, c, -s], [0, s, c]], "Y": [[c, 0, s], [0, 1, 0], [-s, 0, c]],
                 "Z": [[c, -s, 0], [s, c, 0], [0, 0, 1]]}[ax]
            R = np.array(m) @ R
        return R

    tips = {}
    rv = frame_values["root"]
    Rroot = euler(rv[3:6], "XYZ")
    stack = [("root", np.array(rv[:3]), Rroot)]
    while stack:
        name, start, R = stack.pop()
        for child in hierarchy.get(name, []):
            b = asf_bones[child]
            C = euler(b["axis"], "XYZ")
            ang = dict(zip(b["dof"], frame_values.get(child, [])))
            M = euler([ang.get("rx", 0), ang.get("ry", 0), ang.get("rz", 0)], "XYZ")
            Rc = R @ C @ M @ C.T
            tip = start + Rc @ (np.array(b["direction"]) * b["length"])
            tips[child] = tip
            stack.append((child, tip, Rc))
    return tips


def test_cmu_02_walk_matches_direct_formula():
    asf, amc = shared_path("mocap", "cmu", "02.asf"), shared_path("mocap", "cmu", "02_01.amc")
    from pfmocap.body.asf import _read_amc, _read_asf

    m = read_asf_amc(asf, amc)
    assert m.n_frames > 300 and m.fps == pytest.approx(120)
    _root, bones, hier = _read_asf(asf)
    hierarchy = {}
    for p, kids in hier:
        hierarchy.setdefault(p, []).extend(kids)
    frames = _read_amc(amc, set(bones) | {"root"})
    P = m.global_positions()
    ix = {n: i for i, n in enumerate(m.joint_names)}
    for f in (0, 150):
        tips = _direct_tips(bones, frames[f], hierarchy)
        for bone, tip in tips.items():
            kids = hierarchy.get(bone, [])
            row = ix[kids[0]] if kids else ix[f"{bone}_end"]
            np.testing.assert_allclose(P[f, row], tip, atol=1e-9)
    s = m.scaled(0.0254 / 0.45).global_positions()
    height = s[0, :, 1].max() - s[0, :, 1].min()  # Y up; head end site is below the head top
    assert 1.4 < height < 2.0
