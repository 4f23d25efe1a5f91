"""Body size from several frames: robust segment lengths beat one noisy frame; fixed-size pose fit."""

import numpy as np
import pytest

from pfmocap.body import forward_kinematics, joint_positions, make_skeleton, size_from_coefficients
from pfmocap.body.fit import fit_to_joints
from pfmocap.body.shape import N_SIZE_COEFFS
from pfmocap.body.sizing import SEGMENTS, estimate_size, segment_lengths
from pfmocap.errors import SessionError

TRUE_C = np.array([0.8, -1.0, 0.7, 0.5, 0.0])


def frames_of(sk, size, rng, F, margin=0.25):
    span = sk.upper - sk.lower
    q = rng.uniform(sk.lower + margin * span, sk.upper - margin * span, size=(F, sk.n_dofs))
    q[:, :3] = rng.uniform(-1, 1, (F, 3))
    q[:, 3] = rng.uniform(-np.pi, np.pi, F)
    q[:, 4:6] = rng.uniform(-0.2, 0.2, (F, 2))
    return q, joint_positions(sk, size, forward_kinematics(sk, size, q))


def test_segment_lengths_are_pose_independent():
    sk = make_skeleton("reduced")
    size = size_from_coefficients(TRUE_C, 1.70)
    _, J = frames_of(sk, size, np.random.default_rng(0), 6)
    L = segment_lengths(J)
    assert L.shape == (6, len(SEGMENTS))
    limbs = L[:, :9]  # limbs and hip width are rigid (clavicles, trunk and head move a little)
    np.testing.assert_allclose(limbs, np.broadcast_to(limbs[0], limbs.shape), atol=1e-9)
    J[2, 5] = np.nan
    assert np.isnan(segment_lengths(J)[2, SEGMENTS.index(("l_elbow", "l_wrist"))])


def test_noiseless_frames_recover_the_size():
    sk = make_skeleton("reduced")
    size = size_from_coefficients(TRUE_C, 1.70)
    _, J = frames_of(sk, size, np.random.default_rng(1), 5)
    est = estimate_size(sk, J, height_m=None)
    assert est.size.height == pytest.approx(size.height, abs=0.01)
    for b in ("l_shank", "r_foot", "l_forearm", "r_hand"):
        assert est.size.segment_length(b) == pytest.approx(size.segment_length(b), abs=0.004)
    assert np.nanmax(np.abs(est.residual_m[:8])) < 0.004


def test_many_noisy_frames_beat_one_and_outliers_are_dropped():
    sk = make_skeleton("reduced")
    size = size_from_coefficients(TRUE_C, 1.70)
    rng = np.random.default_rng(2)
    _, J = frames_of(sk, size, rng, 30)
    noisy = J + rng.normal(scale=0.012, size=J.shape)  # ~2 cm per joint
    noisy[3, 4:6] = noisy[3, 7:9]  # frame 3: the left arm is the right one
    noisy[11, 10] += [0.0, 0.0, 0.35]  # frame 11: a knee 35 cm off
    est = estimate_size(sk, noisy)
    bones = ("l_shank", "l_foot", "l_forearm", "l_hand")
    err_many = np.array([est.size.segment_length(b) - size.segment_length(b) for b in bones])
    singles = []
    for f in range(5):
        one = fit_to_joints(sk, noisy[f])
        singles.append([one.size.segment_length(b) - size.segment_length(b) for b in bones])
    err_one = np.abs(np.array(singles)).mean(axis=0)
    assert np.abs(err_many).max() < 0.01, err_many
    assert np.abs(err_many).mean() < 0.5 * err_one.mean(), (err_many, err_one)
    thigh = SEGMENTS.index(("l_hip", "l_knee"))
    assert not est.frames_used[11, thigh] and est.frames_used[:, thigh].sum() >= 25
    assert abs(est.size.height - size.height) < 0.03


def test_known_height_and_fixed_size_pose_fit():
    sk = make_skeleton("reduced")
    size = size_from_coefficients(TRUE_C, 1.70)
    _, J = frames_of(sk, size, np.random.default_rng(3), 8)
    est = estimate_size(sk, J, height_m=size.height)
    assert est.coeffs[0] == 0.0 and est.reference_height == size.height
    r = fit_to_joints(sk, J[0], height_m=est.reference_height, size_coeffs=est.coeffs)
    np.testing.assert_array_equal(r.coeffs, est.coeffs)  # the size is held
    assert r.size.height == pytest.approx(est.size.height)
    assert np.nanmax(r.residual_m) < 0.015
    with pytest.raises(ValueError):
        fit_to_joints(sk, J[0], size_coeffs=est.coeffs)


def test_no_limb_measured_is_an_error():
    sk = make_skeleton("reduced")
    J = np.full((4, 15, 3), np.nan)
    J[:, :3] = [0.0, 0.0, 1.0]
    with pytest.raises(SessionError, match="no limb segment"):
        estimate_size(sk, J)


def test_proportions_outside_the_whole_body_modes_are_measured():
    # a long shank on a short thigh, a short upper arm, a long trunk: what five modes cannot
    # reproduce (the synthetic subjects' signature) is measured over frames of noisy joints
    sk = make_skeleton("reduced")
    c = np.zeros(N_SIZE_COEFFS)
    c[[5, 6, 7, 9, 10]] = [-1.5, 2.0, -2.5, 1.5, 1.0]
    size = size_from_coefficients(c, 1.75)
    rng = np.random.default_rng(6)
    _, J = frames_of(sk, size, rng, 60)
    est = estimate_size(sk, J + rng.normal(scale=0.01, size=J.shape), height_m=1.75)
    for b in ("l_shank", "l_foot", "l_forearm", "l_hand"):
        assert est.size.segment_length(b) == pytest.approx(size.segment_length(b), abs=0.008), b
    assert abs(est.size.height - size.height) < 0.035  # trunk and head count less (SEGMENT_WEIGHTS)
    five = estimate_size(sk, J, height_m=1.75, modes=(1, 2, 3))  # the whole-body modes alone
    assert np.abs(five.residual_m[:8]).max() > 3 * np.abs(est.residual_m[:8]).max()
