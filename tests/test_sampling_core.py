"""Sampling building blocks: weights, adaptive beta, resampling statistics, diffusion limits, state."""

import numpy as np
import pytest

from pfmocap.errors import ConfigError, ShapeError
from pfmocap.sampling import (
    BudgetError,
    CountingScore,
    ParticleSet,
    ScoreError,
    SearchSpace,
    adaptive_beta,
    diffuse,
    diffuse_cov,
    effective_sample_size,
    multinomial,
    normalized_errors,
    reflect_into,
    residual,
    stratified,
    systematic,
    weigh,
    weights_from_errors,
)
from pfmocap.sampling.diffusion import layer_noise, weighted_cov

RESAMPLERS = {"multinomial": multinomial, "stratified": stratified, "systematic": systematic,
              "residual": residual}


# ---------------------------------------------------------------- weights
def test_norm_maps_errors_onto_unit_interval():
    e = np.array([5.0, 3.0, 9.0, 3.0, 7.0])
    u = normalized_errors(e)
    np.testing.assert_allclose(u, (e - 3.0) / 6.0)
    w = weights_from_errors(e, 1.0)
    np.testing.assert_allclose(w, (1 - u) / (1 - u).sum())
    assert w[2] == 0.0 and w[1] == w[3] == w.max()
    # a higher beta sharpens: the best particles gain weight, ranks are kept
    w3 = weights_from_errors(e, 3.0)
    np.testing.assert_allclose(w3, (1 - u) ** 3 / ((1 - u) ** 3).sum())
    assert w3[1] > w[1] and np.array_equal(np.argsort(w3, kind="stable"), np.argsort(w, kind="stable"))


def test_equal_errors_give_uniform_weights():
    e = np.full(7, 42.0)
    np.testing.assert_array_equal(normalized_errors(e), np.zeros(7))
    np.testing.assert_allclose(weights_from_errors(e, 5.0), np.full(7, 1 / 7))
    lw = weigh(e)
    assert lw.ess == pytest.approx(7.0)


def test_norm_is_scale_and_shift_invariant():
    e = np.random.default_rng(0).random(50)
    np.testing.assert_allclose(weights_from_errors(e, 2.0), weights_from_errors(3.0 * e + 11.0, 2.0))


def test_ess():
    assert effective_sample_size(np.full(10, 0.1)) == pytest.approx(10.0)
    assert effective_sample_size(np.array([1.0, 0, 0, 0])) == pytest.approx(1.0)
    assert effective_sample_size(np.array([2.0, 2.0, 0.0])) == pytest.approx(2.0)


@pytest.mark.parametrize("target", [0.1, 0.2, 0.5, 0.8])
def test_adaptive_beta_hits_ess_target(target):
    rng = np.random.default_rng(3)
    e = rng.gamma(2.0, 100.0, size=800)
    beta = adaptive_beta(e, target)
    ess = effective_sample_size(weights_from_errors(e, beta))
    assert ess == pytest.approx(target * 800, rel=5e-3)
    lw = weigh(e, None, target)
    assert lw.beta == beta and lw.ess == pytest.approx(ess)


def test_ess_is_monotone_in_beta():
    e = np.random.default_rng(4).random(300) ** 3
    betas = np.geomspace(1e-3, 1e3, 60)
    ess = [effective_sample_size(weights_from_errors(e, b)) for b in betas]
    assert np.all(np.diff(ess) <= 1e-9)


def test_adaptive_beta_clamps():
    # two particles: the worst always gets weight 0, ESS = 1 for every beta > 0 -> beta_min
    assert adaptive_beta(np.array([0.0, 1.0]), 0.9) == pytest.approx(1e-3)
    # very flat errors except one outlier: even beta_max keeps ESS high -> beta_max
    e = np.r_[np.zeros(999), 1.0]
    assert adaptive_beta(e, 0.5) == pytest.approx(1e3)
    with pytest.raises(ValueError):
        adaptive_beta(e, 0.0)


# ---------------------------------------------------------------- resampling
@pytest.mark.parametrize("name", list(RESAMPLERS))
def test_resampler_indices_and_unbiased_counts(name):
    fn = RESAMPLERS[name]
    rng = np.random.default_rng(5)
    w = rng.random(12) ** 2
    w /= w.sum()
    n, reps = 40, 3000
    counts = np.stack([np.bincount(fn(w, n, rng), minlength=12) for _ in range(reps)])
    assert counts.shape == (reps, 12) and np.all(counts.sum(axis=1) == n)
    mean, se = counts.mean(axis=0), counts.std(axis=0) / np.sqrt(reps)
    # unbiased: each expected count n w_i, within 4.5 standard errors (+ tiny slack for zero variance)
    assert np.all(np.abs(mean - n * w) <= 4.5 * se + 1e-9)


@pytest.mark.parametrize("name", list(RESAMPLERS))
def test_resampled_weighted_mean_is_preserved(name):
    fn = RESAMPLERS[name]
    rng = np.random.default_rng(6)
    poses = rng.normal(size=(30, 4))
    w = rng.random(30)
    w /= w.sum()
    target = w @ poses
    reps, n = 2000, 30
    means = np.stack([poses[fn(w, n, rng)].mean(axis=0) for _ in range(reps)])
    se = means.std(axis=0) / np.sqrt(reps)
    assert np.all(np.abs(means.mean(axis=0) - target) <= 4.5 * se)


def test_systematic_counts_are_floor_or_ceil_and_beat_multinomial():
    rng = np.random.default_rng(7)
    w = rng.random(20)
    w /= w.sum()
    n = 57
    var = {}
    for name in ("multinomial", "systematic", "stratified", "residual"):
        c = np.stack([np.bincount(RESAMPLERS[name](w, n, rng), minlength=20) for _ in range(800)])
        var[name] = c.var(axis=0).sum()
        if name == "systematic":
            assert np.all(c >= np.floor(n * w)) and np.all(c <= np.ceil(n * w))
        if name == "residual":
            assert np.all(c >= np.floor(n * w))
    assert var["systematic"] < var["multinomial"]
    assert var["stratified"] < var["multinomial"]
    assert var["residual"] < var["multinomial"]


def test_resampling_degenerate_and_bad_weights():
    rng = np.random.default_rng(8)
    w = np.array([0.0, 0.0, 1.0, 0.0])
    for fn in RESAMPLERS.values():
        np.testing.assert_array_equal(fn(w, 9, rng), np.full(9, 2))
        with pytest.raises(ShapeError):
            fn(np.array([0.5, -0.1]), 3, rng)
        with pytest.raises(ShapeError):
            fn(np.zeros(3), 3, rng)


# ---------------------------------------------------------------- diffusion
def test_reflect_exact_values():
    lo, hi = np.zeros(1), np.ones(1)
    x = np.array([[0.3], [1.2], [-0.3], [2.5], [-1.75], [1.0], [0.0]])
    np.testing.assert_allclose(reflect_into(x, lo, hi)[:, 0], [0.3, 0.8, 0.3, 0.5, 0.25, 1.0, 0.0])
    # a frozen DOF stays at its only allowed value
    np.testing.assert_allclose(reflect_into(np.array([[3.0]]), np.ones(1), np.ones(1)), [[1.0]])


def test_diffusion_respects_limits_and_touches_only_chosen_dofs():
    rng = np.random.default_rng(9)
    d = 6
    lo, hi = -np.arange(1, d + 1) * 0.1, np.arange(1, d + 1) * 0.2
    lo[4] = hi[4] = 0.05  # frozen
    poses = rng.uniform(lo, hi, size=(500, d))
    dofs = np.array([0, 2, 4, 5])
    out = diffuse(rng, poses, np.full(4, 3.0), dofs, lo, hi)  # huge noise
    assert np.all(out >= lo) and np.all(out <= hi)
    np.testing.assert_array_equal(out[:, [1, 3]], poses[:, [1, 3]])
    np.testing.assert_array_equal(out[:, 4], 0.05)
    # reflection does not pile mass on the bounds (clipping would put ~45 % there)
    assert np.mean((out[:, 0] == lo[0]) | (out[:, 0] == hi[0])) < 0.01
    cov = np.diag([1.0, 2.0, 0.5, 4.0])
    out = diffuse_cov(rng, poses, cov, dofs, lo, hi)
    assert np.all(out >= lo) and np.all(out <= hi)
    np.testing.assert_array_equal(out[:, [1, 3]], poses[:, [1, 3]])


def test_diffusion_statistics_inside_wide_limits():
    rng = np.random.default_rng(10)
    n = 20000
    poses = np.zeros((n, 3))
    lo, hi = np.full(3, -100.0), np.full(3, 100.0)
    out = diffuse(rng, poses, np.array([0.5, 2.0]), np.array([0, 2]), lo, hi)
    np.testing.assert_allclose(out.std(axis=0), [0.5, 0.0, 2.0], rtol=0.03)
    cov = np.array([[1.0, 0.6], [0.6, 2.0]])
    out = diffuse_cov(rng, poses, cov, np.array([0, 1]), lo, hi)
    np.testing.assert_allclose(np.cov(out[:, :2].T), cov, atol=0.06)
    # a singular covariance still works (jitter) and keeps the noise on the line x0 = x1
    sing = np.ones((2, 2))
    out = diffuse_cov(rng, poses, sing, np.array([0, 1]), lo, hi)
    assert np.abs(out[:, 0] - out[:, 1]).max() < 1e-3 and out[:, 0].std() == pytest.approx(1, rel=0.05)


def test_apf_noise_variants():
    rng = np.random.default_rng(11)
    lo, hi, sigma = np.full(2, -50.0), np.full(2, 50.0), np.array([1.0, 2.0])
    src = rng.normal(size=(4000, 2)) * [3.0, 0.5]
    src[:, 1] += 0.4 * src[:, 0]
    w = np.full(4000, 1 / 4000)
    start = np.zeros((4000, 2))
    dofs = np.arange(2)
    out = layer_noise(rng, "constant", start, w, src, dofs, sigma, 3, lo, hi, 0.5, 1.0, 0.0)
    np.testing.assert_allclose(out.std(axis=0), sigma * 0.5**3, rtol=0.05)
    out = layer_noise(rng, "variance", start, w, src, dofs, sigma, 1, lo, hi, 0.5, 0.6, 0.0)
    np.testing.assert_allclose(out.std(axis=0), 0.6 * src.std(axis=0), rtol=0.05)
    out = layer_noise(rng, "covariance", start, w, src, dofs, sigma, 1, lo, hi, 0.5, 0.6, 0.0)
    np.testing.assert_allclose(np.cov(out.T), 0.36 * weighted_cov(src, w, dofs), rtol=0.1, atol=0.01)
    # the floor keeps a collapsed set moving
    out = layer_noise(rng, "variance", start, w, np.zeros((4000, 2)), dofs, sigma, 1, lo, hi, 0.5, 0.6, 0.1)
    np.testing.assert_allclose(out.std(axis=0), 0.1 * sigma, rtol=0.05)


# ---------------------------------------------------------------- state
def test_particle_set_is_normalized_and_immutable():
    ps = ParticleSet(np.zeros((3, 2)), np.array([1.0, 1.0, 2.0]))
    np.testing.assert_allclose(ps.weights, [0.25, 0.25, 0.5])
    with pytest.raises(ValueError):
        ps.poses[0, 0] = 1.0
    with pytest.raises(ShapeError):
        ParticleSet(np.zeros((3, 2)), np.ones(4))
    with pytest.raises(ShapeError):
        ParticleSet(np.zeros((3, 2)), np.array([1.0, -1.0, 1.0]))
    p = ParticleSet(np.array([[0.0], [2.0]]), np.array([1.0, 3.0]), errors=np.array([5.0, 1.0]))
    assert p.mean()[0] == pytest.approx(1.5) and p.best()[0] == 2.0 and p.ess() == pytest.approx(1.6)
    assert ParticleSet.from_pose(np.ones(4), 7).poses.shape == (7, 4)


def test_search_space_validation():
    lo, hi, sg = np.zeros(4), np.ones(4), np.full(4, 0.1)
    sp = SearchSpace(lo, hi, sg, (("a", np.array([0, 1])), ("b", np.array([3]))),
                     {"torso": ["a"], "limb_groups": [[["b"]]]})
    np.testing.assert_array_equal(sp.dofs("b", "a"), [0, 1, 3])
    assert sp.hierarchy.torso == ("a",) and sp.hierarchy.limb_groups == ((("b",),),)
    assert SearchSpace(lo, hi, sg).partition_names == ("all",)
    with pytest.raises(ConfigError, match="lower > upper"):
        SearchSpace(hi, lo - 1, sg)
    with pytest.raises(ConfigError, match="overlaps"):
        SearchSpace(lo, hi, sg, (("a", np.array([0, 1])), ("b", np.array([1]))))
    with pytest.raises(ConfigError, match="unknown partition"):
        SearchSpace(lo, hi, sg, (("a", np.array([0])),), {"torso": ["x"]})
    with pytest.raises(ConfigError, match="outside"):
        SearchSpace(lo, hi, sg, (("a", np.array([4])),))
    with pytest.raises(ShapeError):
        SearchSpace(lo, hi[:3], sg)
    with pytest.raises(ConfigError):
        sp.dofs("nope")


def test_counting_score_enforces_budget_and_checks_output():
    calls = []
    cs = CountingScore(lambda p: (calls.append(len(p)), np.abs(p).sum(axis=1))[1], dim=2, budget=10)
    cs(np.zeros((6, 2)))
    assert cs.used == 6 and cs.remaining == 4
    with pytest.raises(BudgetError):
        cs(np.zeros((5, 2)))
    assert calls == [6] and cs.used == 6  # the refused call never reached the score
    with pytest.raises(ShapeError):
        cs(np.zeros((2, 3)))
    for bad in (lambda p: -np.ones(len(p)), lambda p: np.full(len(p), np.nan), lambda p: np.ones(3)):
        with pytest.raises(ScoreError):
            CountingScore(bad, dim=2)(np.zeros((2, 2)))


def test_reflect_matches_full_fold_reference():
    rng = np.random.default_rng(12)
    lo, hi = np.array([-1.0, 0.0, 2.0, 0.5]), np.array([1.0, 0.3, 2.0, 3.0])
    x = rng.normal(size=(2000, 4)) * 4.0
    width = hi - lo
    ref = np.empty_like(x)
    for k in range(4):  # plain per-column fold of every value
        if width[k] == 0:
            ref[:, k] = lo[k]
            continue
        v = np.mod(x[:, k] - lo[k], 2 * width[k])
        ref[:, k] = lo[k] + np.minimum(v, 2 * width[k] - v)
    out = reflect_into(x, lo, hi)
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-12)
    assert np.all(out >= lo) and np.all(out <= hi)
    assert not np.shares_memory(out, x)
