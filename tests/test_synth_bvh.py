"""BVH motions (CMU and iClone rigs from ../shared/data) mapped onto the synthetic subject."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pfmocap.errors import SessionError
from pfmocap.synth import SynthConfig, plan
from pfmocap.synth.bvh_motion import _up_rotation
from pfmocap.synth.subject import JI, lowest_point

CMU = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "mocap" / "cmu"


def _need(name):
    p = CMU / name
    if not p.is_file():
        pytest.skip(f"{p} not available (shared data folder absent)")
    return p


@pytest.mark.parametrize("name,skip", [("131_01.bvh", 0), ("iclone_002_01.bvh", 1)])
def test_bvh_mapped_upright_metric_on_floor(name, skip):
    p = plan(SynthConfig(bvh=str(_need(name)), bvh_skip=skip, frames=30, fps=20.0))
    X = p.motion.joints
    e = p.joints
    assert np.all(np.isfinite(X))
    # z up and metres: head above pelvis above knees above ankles, thighs of a person
    assert np.all(e[:, 2, 2] > e[:, 0, 2]) and np.all(e[:, 0, 2] > e[:, 10, 2])
    thigh = np.linalg.norm(e[:, 9] - e[:, 10], axis=1)
    assert 0.3 < thigh.mean() < 0.55
    assert np.ptp(thigh) < 0.01   # rigid bones after resampling
    assert 1.4 < p.subject.height < 2.0
    # on the floor, never below
    low = lowest_point(p.subject, X)
    assert low.min() == pytest.approx(0.0, abs=1e-9) and np.median(low) < 0.08
    # the motion is centred in the capture area (the lab's stage centre is the origin)
    pel = X[:, JI["pelvis"], :2]
    np.testing.assert_allclose(0.5 * (pel.min(0) + pel.max(0)), [0.0, 0.0], atol=1e-9)


def test_up_rotation_is_proper():
    for v in ([0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1], [1, 0, 0], [-1, 0, 0]):
        R = _up_rotation(np.array(v, float))
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R @ np.array(v, float), [0, 0, 1], atol=1e-12)


def test_bvh_missing_joints(tmp_path):
    f = tmp_path / "tiny.bvh"
    f.write_text("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n"
                 " End Site\n {\n  OFFSET 0 1 0\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.1\n0 0 0\n0 0 0\n")
    with pytest.raises(SessionError, match="not found"):
        plan(SynthConfig(bvh=str(f), frames=2))
