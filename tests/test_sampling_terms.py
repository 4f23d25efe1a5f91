"""Several error terms (paper eq. 2: shape and appearance) in the body-agnostic sampler."""

import numpy as np
import pytest

from pfmocap.errors import ConfigError, ShapeError
from pfmocap.sampling import ParticleSet, make_strategy
from pfmocap.sampling.state import CountingScore, ScoreError, primary_errors
from pfmocap.sampling.toy import make_toy_body, toy_sequence
from pfmocap.sampling.weights import combined_fitness, normalized_errors, weigh


def _norm(x):
    x = np.asarray(x, float)
    return (x - x.min()) / (x.max() - x.min())


def test_combined_fitness_is_equation_2():
    rng = np.random.default_rng(0)
    e_s = rng.integers(100, 900, 50).astype(float)
    c_a = rng.integers(0, 400, 50).astype(float)
    terms = np.stack([e_s, 500.0 - c_a], axis=1)  # the appearance error: any offset minus c_A
    omega = 0.7 * (1 - _norm(e_s)) + 0.3 * _norm(c_a)
    assert np.allclose(combined_fitness(terms, (0.7, 0.3)), omega, rtol=0, atol=1e-12)
    # one term: the old rule; weights scale-free
    assert np.allclose(combined_fitness(e_s), 1 - normalized_errors(e_s))
    assert np.allclose(combined_fitness(terms, (7.0, 3.0)), omega, atol=1e-12)
    w = weigh(terms, 2.0, term_weights=(0.7, 0.3)).weights
    assert np.allclose(w, omega**2 / np.sum(omega**2))
    assert np.isclose(weigh(terms, None, 0.3, (0.7, 0.3)).ess, 0.3 * 50, rtol=0.02)
    with pytest.raises(ShapeError):
        combined_fitness(terms, (1.0,))
    with pytest.raises(ShapeError):
        combined_fitness(e_s, (0.7, 0.3))


class _TwoTerms:
    """A toy score with a shape-like term and an appearance-like term that disagree."""

    term_weights = (0.7, 0.3)

    def __init__(self, score):
        self.score = score

    def __call__(self, poses):
        e = self.score(poses)
        return np.stack([e, np.abs(poses[:, 0] - 0.1)], axis=1)


def test_counting_score_checks_term_shape():
    cs = CountingScore(_TwoTerms(lambda p: np.zeros(len(p))), 3, 10)
    assert cs.term_weights == (0.7, 0.3)
    assert cs(np.zeros((4, 3))).shape == (4, 2)
    bad = _TwoTerms(lambda p: np.zeros(len(p)))
    bad.term_weights = (0.7, 0.2, 0.1)
    with pytest.raises(ScoreError):
        CountingScore(bad, 3)(np.zeros((2, 3)))
    bad.term_weights = (-1.0, 0.5)
    with pytest.raises(ConfigError):
        CountingScore(bad, 3)


@pytest.mark.parametrize("name", ["sir", "apf", "ps", "hierarchical"])
def test_strategies_run_on_two_terms(name):
    body = make_toy_body()
    targets = toy_sequence(body, 1, np.random.default_rng(1))
    state = ParticleSet.from_pose(targets[0], 40)
    fn = _TwoTerms(body.score_against(targets[1]))
    out, info = make_strategy(name, budget=400).step(np.random.default_rng(2), state, fn, body.space)
    assert out.errors.shape == (out.n, 2)
    assert info.evaluations <= 400
    assert info.best_error == pytest.approx(float(primary_errors(out.errors).min()))
    assert np.all(np.isfinite(out.best()))
    # one error term (no term_weights) still gives (P,) errors
    out1, _ = make_strategy(name, budget=400).step(np.random.default_rng(2), state, fn.score, body.space)
    assert out1.errors.shape == (out1.n,)


def test_two_terms_with_no_best_particle_weigh_without_underflow():
    """Several terms: no particle need be best in all (max fitness < 1); a sharp (large or
    adaptive) beta must still give finite weights, the best combined particle the heaviest."""
    rng = np.random.default_rng(1)
    e0 = np.sort(rng.uniform(0, 1, 200))
    e0[0], e0[-1] = 0.0, 1.0
    terms = np.column_stack([e0, 1.25 - e0 + rng.uniform(0, 0.05, 200)])  # a trade-off
    u = combined_fitness(terms, (1.0, 1.0))
    assert u.max() < 0.7  # u ** 2000 (the ESS at beta = 1000) underflows to 0
    for beta, target in ((None, 0.02), (None, 0.2), (1000.0, 0.2)):  # 0.02: the sharpest beta
        lw = weigh(terms, beta, target, (1.0, 1.0))
        assert np.isfinite(lw.beta) and np.all(np.isfinite(lw.weights)) and lw.weights.sum() == pytest.approx(1.0)
        assert np.argmax(lw.weights) == np.argmax(u) and lw.ess >= 1.0
    one = weigh(terms[:, 0], 3.0)  # one term: max(u) = 1, the weights as before
    u1 = 1.0 - normalized_errors(terms[:, 0])
    np.testing.assert_array_equal(one.weights, u1**3.0 / np.sum(u1**3.0))
