"""fit_to_joints recovers size and joints of synthetic bodies."""

import numpy as np
import pytest

from pfmocap.body import forward_kinematics, joint_positions, make_skeleton, size_from_coefficients
from pfmocap.body.fit import estimate_height, fit_to_joints
from pfmocap.body.shape import N_SIZE_COEFFS
from pfmocap.errors import SessionError


def synthetic(sk, rng, margin=0.15):
    c = rng.uniform(-2, 2, N_SIZE_COEFFS)
    size = size_from_coefficients(c, 1.72)
    span = sk.upper - sk.lower
    q = rng.uniform(sk.lower + margin * span, sk.upper - margin * span)
    q[:3] = rng.uniform(-3, 3, 3)
    q[3] = rng.uniform(-np.pi, np.pi)
    q[4:6] = rng.uniform(-0.3, 0.3, 2)
    J = joint_positions(sk, size, forward_kinematics(sk, size, q[None]))[0]
    return size, q, J


def model_joints(sk, r):
    return joint_positions(sk, r.size, forward_kinematics(sk, r.size, r.pose[None]))[0]


@pytest.mark.parametrize("variant,seed", [("reduced", 0), ("reduced", 1), ("full", 2)])
def test_noiseless_recovery(variant, seed):
    sk = make_skeleton(variant)
    size, _q, J = synthetic(sk, np.random.default_rng(seed))
    r = fit_to_joints(sk, J, noise_m=3e-3)  # noiseless joints: a weak size prior
    assert r.pose.shape == (sk.n_dofs,) and r.residual_m.shape == (15,)
    assert np.all(r.pose >= sk.lower) and np.all(r.pose <= sk.upper)
    err = np.linalg.norm(model_joints(sk, r) - J, axis=1)
    np.testing.assert_allclose(err, r.residual_m, atol=1e-9)
    assert err.max() < 0.01
    # the ankle height is not seen; in the full model one frame cannot tell a bent lower spine
    # from a shorter trunk
    assert r.size.height == pytest.approx(size.height, abs=0.03 if variant == "reduced" else 0.05)
    for b in ("l_shank", "r_foot", "l_forearm", "r_hand"):  # thigh, shank, upper arm, forearm lengths
        assert r.size.segment_length(b) == pytest.approx(size.segment_length(b), abs=0.01)
    size2, pose2, res2 = r  # unpacks
    assert pose2 is r.pose and res2 is r.residual_m
    assert size2 is r.size


def test_known_height_and_missing_joints():
    sk = make_skeleton("reduced")
    size, _q, J = synthetic(sk, np.random.default_rng(3))
    Jm = J.copy()
    Jm[[2, 8]] = np.nan  # head and right wrist unknown
    r = fit_to_joints(sk, Jm, height_m=size.height, noise_m=3e-3)
    assert r.coeffs[0] == 0.0
    assert np.isnan(r.residual_m[2]) and np.isnan(r.residual_m[8])
    assert np.nanmax(r.residual_m) < 0.01


def test_noisy_recovery():
    sk = make_skeleton("reduced")
    rng = np.random.default_rng(4)
    size, _q, J = synthetic(sk, rng)
    r = fit_to_joints(sk, J + rng.normal(0, 0.03, J.shape), noise_m=0.03)
    err = np.linalg.norm(model_joints(sk, r) - J, axis=1)
    assert err.mean() < 0.05 and err.max() < 0.10  # 3 cm per axis ~ 5 cm per joint of noise
    assert abs(r.size.height - size.height) < 0.08


def test_height_estimate_and_errors():
    sk = make_skeleton("full")
    size, _q, J = synthetic(sk, np.random.default_rng(5))
    assert estimate_height(J) == pytest.approx(size.height, rel=0.1)
    bad = np.full((15, 3), np.nan)
    bad[:3] = J[:3]
    with pytest.raises(SessionError):
        fit_to_joints(sk, bad)
