"""Strategies: interface, determinism, budgets, and tracking a 38-DOF body-like toy problem."""

import dataclasses

import numpy as np
import pytest

from pfmocap._config import to_dict
from pfmocap.errors import ConfigError, ShapeError
from pfmocap.sampling import (
    STRATEGIES,
    ApfConfig,
    HierarchicalConfig,
    ParticleSet,
    Plan,
    SearchSpace,
    make_strategy,
)
from pfmocap.sampling.toy import make_toy_body, toy_sequence, track_toy

NAMES = sorted(STRATEGIES)
BODY = make_toy_body()


def _counting(score):
    calls = []

    def fn(poses):
        calls.append(len(poses))
        return score(poses)

    return fn, calls


def _step(name, seed, budget=600, **kw):
    strat = make_strategy(name, budget=budget, **kw)
    targets = toy_sequence(BODY, 1, np.random.default_rng(42))
    state = ParticleSet.from_pose(targets[0], 50)
    fn, calls = _counting(BODY.score_against(targets[1]))
    out, info = strat.step(np.random.default_rng(seed), state, fn, BODY.space)
    return out, info, calls


def test_make_strategy_by_name_and_config():
    assert set(NAMES) == {"sir", "apf", "ps", "hierarchical"}
    s = make_strategy("apf", {"layers": 5, "variant": "variance"})
    assert s.config == ApfConfig(layers=5, variant="variance") and s.name == "apf"
    s = make_strategy("hierarchical", HierarchicalConfig(torso_layers=3), budget=1234, variant="variance")
    assert s.budget == 1234 and s.config == HierarchicalConfig(torso_layers=3, variant="variance")
    # the budget is the strategy's argument, never a config field
    assert all("budget" not in to_dict(cfg_cls()) for _, cfg_cls in STRATEGIES.values())
    with pytest.raises(ConfigError, match="unknown key"):
        make_strategy("apf", {"budget": 100})
    # round trip through the TOML-able dict view
    assert make_strategy("hierarchical", to_dict(s.config)).config == s.config
    with pytest.raises(ConfigError, match="unknown sampling strategy"):
        make_strategy("mcmc")
    with pytest.raises(ConfigError):
        make_strategy("apf", {"layerz": 3})
    with pytest.raises(ConfigError):
        make_strategy("apf", variant="wiggly")
    with pytest.raises(ConfigError, match="below one particle per layer"):
        make_strategy("apf", budget=5, layers=10)
    with pytest.raises(ConfigError):
        make_strategy("hierarchical", pipelines=("sideways",))


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize(("key", "value"), [("target_ess", 0.0), ("target_ess", 1.5), ("beta", -1.0)])
def test_shared_config_checks_apply_to_every_strategy(name, key, value):
    cfg_cls = STRATEGIES[name][1]
    with pytest.raises(ConfigError, match=f"{cfg_cls.__name__}.{key} must be"):
        make_strategy(name, **{key: value})
    assert make_strategy(name, beta=1.0).config.beta == 1.0


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("budget", [0, -5, 2.5, True])
def test_budget_must_be_a_positive_integer(name, budget):
    with pytest.raises(ConfigError, match=f"{name}: budget must be an integer > 0"):
        make_strategy(name, budget=budget)


@pytest.mark.parametrize(("name", "key"), [("apf", "layers"), ("apf", "alpha"), ("ps", "scale"),
                                           ("ps", "layers_per_partition"), ("hierarchical", "alpha"),
                                           ("hierarchical", "layers_per_segment")])
def test_positive_config_fields(name, key):
    with pytest.raises(ConfigError, match=f"{key} must be > 0"):
        make_strategy(name, **{key: 0})


def test_strategy_specific_config_checks():
    with pytest.raises(ConfigError, match="torso_layers must be >= 0"):
        make_strategy("hierarchical", torso_layers=-1)
    with pytest.raises(ConfigError, match="below one particle per round"):
        make_strategy("sir", budget=100, rounds=101)
    with pytest.raises(ConfigError, match="rounds must be > 0"):
        make_strategy("sir", rounds=0)
    with pytest.raises(ConfigError, match="ps: budget 20 is below one particle per layer"):
        make_strategy("ps", budget=20).plan(BODY.space)
    with pytest.raises(ConfigError, match="hierarchical: budget 40 is too small"):
        make_strategy("hierarchical", budget=40).plan(BODY.space)


@pytest.mark.parametrize("name", NAMES)
def test_determinism_under_seed(name):
    a, ia, _ = _step(name, 7)
    b, ib, _ = _step(name, 7)
    c, ic, _ = _step(name, 8)
    np.testing.assert_array_equal(a.poses, b.poses)
    np.testing.assert_array_equal(a.weights, b.weights)
    np.testing.assert_array_equal(ia.estimate, ib.estimate)
    assert not np.array_equal(a.poses, c.poses)
    assert not np.array_equal(ia.estimate, ic.estimate)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("budget", [300, 1000, 2021])
def test_budget_respected_within_one_layer(name, budget):
    out, info, calls = _step(name, 0, budget=budget)
    used = sum(calls)
    assert used == info.evaluations <= budget
    assert budget - used < max(calls)  # less than one layer of particles left unused
    if name != "hierarchical":  # the last layer absorbs the remainder: exact
        assert used == budget
    assert info.budget == budget and len(info.layers) == len(calls)
    assert [layer.particles for layer in info.layers] == calls
    assert info.plan.evaluations == used and info.plan.budget == budget
    assert np.all(out.poses >= BODY.space.lower) and np.all(out.poses <= BODY.space.upper)
    assert out.weights.sum() == pytest.approx(1.0) and out.errors.shape == (len(out.poses),)
    assert info.best_error == pytest.approx(out.errors.min())
    assert info.estimate.shape == (BODY.dim,)


def test_layer_info_adaptive_ess_and_estimates():
    _, info, _ = _step("apf", 1, budget=1000)
    assert len(info.layers) == 10
    # every layer's beta was chosen so the ESS is target_ess * P
    np.testing.assert_allclose(info.ess, 0.2 * 100, rtol=0.02)
    assert np.all(info.betas > 0)
    out, info_b, _ = _step("apf", 1, budget=1000, estimate="best")
    np.testing.assert_array_equal(info_b.estimate, out.poses[np.argmin(out.errors)])
    np.testing.assert_allclose(info.estimate, out.weights @ out.poses)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("budget", [300, 2021])
def test_plan_is_what_a_step_runs(name, budget):
    """particles per layer and sequential layers: planned from the budget, reported as run."""
    kw = {"torso_min_spread": 0.0} if name == "hierarchical" else {}  # no early torso stop
    plan = make_strategy(name, budget=budget, **kw).plan(BODY.space)
    _, info, calls = _step(name, 0, budget=budget, **kw)
    assert info.plan == dataclasses.replace(plan, evaluations=sum(calls))
    assert plan.particles == budget // plan.layers
    if name == "hierarchical":  # the parallel pipelines of a group share each layer's particles
        serial = [la for la in info.layers if not la.stage.startswith("limbs")]
        longest = sum(max(sum(la.stage == f"limbs{g}:{k}" for la in info.layers) for k in
                          {la.stage.split(":")[1] for la in info.layers if la.stage.startswith(f"limbs{g}:")})
                      for g in (0, 1))
        assert len(serial) + longest == plan.layers
        assert all(la.particles == plan.particles for la in serial)
    else:  # every layer has plan.particles but the last (the remainder)
        assert len(calls) == plan.layers and calls[:-1] == [plan.particles] * (plan.layers - 1)
    assert str(plan) == (f"{name}: {plan.particles} particles x {plan.layers} layers = "
                         f"{plan.evaluations} of {budget} evaluations per frame")


def test_layer_structure_of_each_plan():
    # apf: its own `layers`; sir: `rounds`; ps: layers_per_partition x partitions (13 with free DOFs)
    assert make_strategy("apf", budget=1000, layers=4).plan(BODY.space).layers == 4
    assert make_strategy("sir", budget=1000, rounds=5).plan(BODY.space).particles == 200
    K = sum(1 for _, idx in BODY.space.partitions if np.any(BODY.space.upper[idx] > BODY.space.lower[idx]))
    ps = make_strategy("ps", budget=1000, layers_per_partition=3).plan(BODY.space)
    assert ps.layers == 3 * K and ps.particles == 1000 // (3 * K)
    assert make_strategy("ps", budget=1000, factorized_motion=False).plan(BODY.space).layers == 2 * K + 1


def test_hierarchical_plan_and_pipelines():
    strat = make_strategy("hierarchical", budget=1300)
    torso, groups, n, n_layers = strat.stages(BODY.space)
    assert strat.plan(BODY.space) == Plan("hierarchical", 1300, n, n_layers, n * n_layers)
    np.testing.assert_array_equal(torso, BODY.space.dofs("root", "upper_torso", "head"))
    assert [sorted(g) for g in groups] == [sorted(["forward", "reverse", "joint", "segments"])] * 2
    # 1 motion layer + 6 torso layers + 4 layers per limb group (2 limbs x 2 segments)
    assert n_layers == 15 and n == 1300 // 15
    assert [(lab, lay) for lab, _, lay in groups[0]["joint"]] == [("l_thigh+l_shank+r_thigh+r_shank", 4)]
    assert [lab for lab, _, _ in groups[1]["reverse"]] == ["r_upper_arm+r_forearm", "l_upper_arm+l_forearm"]
    _, info, _ = _step("hierarchical", 0, budget=1300, torso_min_spread=0.0)
    assert len(info.pipelines) == 8
    for g in (0, 1):
        pipes = [p for p in info.pipelines if p.group == g]
        assert sum(p.particles for p in pipes) == n
        assert all(p.evaluations == 4 * p.particles for p in pipes)
        # each merge reweights the union of its pipelines: their weight shares sum to 1
        assert sum(p.weight_share for p in pipes) == pytest.approx(1.0)
    # a space without hierarchy is a clear error
    flat = SearchSpace(BODY.space.lower, BODY.space.upper, BODY.space.sigma, BODY.space.partitions)
    with pytest.raises(ConfigError, match="hierarchy"):
        strat.step(np.random.default_rng(0), ParticleSet.from_pose(np.zeros(38), 5), lambda p: p[:, 0] ** 2, flat)


def test_wrong_state_dimension_is_a_shape_error():
    strat = make_strategy("apf", budget=100)
    with pytest.raises(ShapeError):
        strat.step(np.random.default_rng(0), ParticleSet.from_pose(np.zeros(5), 3), lambda p: p[:, 0] ** 2,
                   BODY.space)


@pytest.mark.parametrize("name", NAMES)
def test_every_strategy_beats_the_prior(name):
    # one frame from the true previous pose: the estimate must be closer to the new target
    # than the previous pose is (that is what the likelihood is for)
    gains = []
    for seed in range(3):
        targets = toy_sequence(BODY, 1, np.random.default_rng(200 + seed), step_factor=1.5)
        prior = BODY.point_error(targets[0], targets[1])
        err = track_toy(make_strategy(name, budget=1000), BODY, targets, np.random.default_rng(seed), 50)
        gains.append(err[0] / prior)
    assert np.mean(gains) < 0.8, gains


def test_hierarchical_beats_apf_and_ps_at_equal_budget():
    # scarce budget (400 evaluations for 38 DOFs) over a 6-frame random walk, default configs,
    # 8 seeds, paired per seed (same targets, same rng seed) to cancel the targets' difficulty.
    # Measured on 16 seeds: hierarchical 52.5 mm, apf 65.8, ps 65.7 (paired z 4.7 and 4.1), so
    # 8 seeds give z ~ 3 on average; we require 2.
    seeds = range(8)
    res = {k: [] for k in ("hierarchical", "apf", "ps")}
    for seed in seeds:
        targets = toy_sequence(BODY, 6, np.random.default_rng(100 + seed), step_factor=1.5)
        for k, errs in res.items():
            errs.append(track_toy(make_strategy(k, budget=400), BODY, targets,
                                  np.random.default_rng(seed)).mean())
    h = np.array(res["hierarchical"])
    for other in ("apf", "ps"):
        d = np.array(res[other]) - h
        # the mean paired gain exceeds 2 standard errors of the paired differences
        assert d.mean() > 2.0 * d.std(ddof=1) / np.sqrt(len(d)), (other, res)


def test_search_space_from_the_body_skeleton():
    # the tracker builds the space from the body model: its partitions and hierarchy must fit
    from pfmocap.body.skeleton import make_skeleton

    sk = make_skeleton("reduced")
    sp = SearchSpace(sk.lower, sk.upper, sk.std_per_frame(25.0), sk.partitions, sk.hierarchy)
    assert sp.hierarchy.torso[0] == sp.partition_names[0]
    strat = make_strategy("hierarchical", budget=900)
    _, groups, _, _ = strat.stages(sp)
    assert len(groups) == len(sp.hierarchy.limb_groups)
    target = np.clip(sk.default + 0.05, sk.lower, sk.upper)
    out, info = strat.step(np.random.default_rng(0), ParticleSet.from_pose(sk.default, 20),
                           lambda p: np.abs(p - target).sum(axis=1), sp)
    assert info.evaluations <= 900 and np.all(out.poses >= sp.lower) and np.all(out.poses <= sp.upper)


def test_repeated_sir_and_early_torso_stop_keep_the_budget():
    _, info, calls = _step("sir", 0, budget=1000, rounds=6)
    assert calls == [166] * 5 + [170] and info.evaluations == 1000
    assert (info.plan.particles, info.plan.layers) == (166, 6)
    # a torso threshold that always fires: one torso layer, the rest goes to all-DOF layers
    _, info, calls = _step("hierarchical", 0, budget=1500, torso_min_spread=1e9)
    stages = [layer.stage for layer in info.layers]
    assert stages.count("torso") == 1 and "leftover" in stages
    assert 1500 - max(calls) < sum(calls) <= 1500
    # the layers as run: motion + 1 torso + 4 + 4 limb layers + the leftover layers
    planned = make_strategy("hierarchical", budget=1500).plan(BODY.space)
    assert info.plan.particles == planned.particles == 1500 // 15
    assert info.plan.layers == 10 + stages.count("leftover") == planned.layers
    d = info.as_dict()
    assert d["evaluations"] == sum(calls) and len(d["estimate"]) == BODY.dim
    with pytest.raises(ValueError):
        info.estimate[0] = 1.0


def _limb_motion_spread(**kw):
    """Std over the particles of a limb partition's DOFs (in sigmas) in its first layer, from a
    state of one pose (every limb DOF equal before its partition moves)."""
    strat = make_strategy("hierarchical", budget=3000, torso_min_spread=0.0, pipelines=("forward",), **kw)
    start = np.clip(BODY.space.lower + 0.5 * (BODY.space.upper - BODY.space.lower), BODY.space.lower,
                    BODY.space.upper)
    dofs = BODY.space.dofs(BODY.space.hierarchy.limb_groups[1][0][0])
    seen = []

    def flat(poses):  # equal errors: the weights stay uniform, the spread is the diffusion's
        seen.append(poses.copy())
        return np.ones(len(poses))

    strat.step(np.random.default_rng(3), ParticleSet.from_pose(start, 40), flat, BODY.space)
    moved = [p for p in seen if np.any(p[:, dofs] != start[dofs])]
    dev = (moved[0][:, dofs] - start[dofs]) / BODY.space.sigma[dofs]
    return np.abs(dev), float(np.std(dev))


def test_motion_tail_widens_a_fraction_of_the_limb_diffusion():
    _, plain = _limb_motion_spread()
    _, wide = _limb_motion_spread(motion_tail=1.0, tail_scale=3.0)
    assert plain == pytest.approx(1.0, rel=0.15) and wide == pytest.approx(3.0, rel=0.15)
    dev, _ = _limb_motion_spread(motion_tail=0.3, tail_scale=4.0)
    far = np.mean(np.max(dev, axis=1) > 4.0)  # beyond 4 sigma: the tail (4.0/4 = 1 sd of it) only
    assert 0.1 < far < 0.35, far
    with pytest.raises(ConfigError, match="motion_tail"):
        make_strategy("hierarchical", motion_tail=1.5)
    with pytest.raises(ConfigError, match="tail_scale"):
        make_strategy("ps", tail_scale=0.0)


def test_group_particles_scale_a_limb_groups_particles_within_the_budget():
    strat = make_strategy("hierarchical", budget=1900, group_particles=(1.0, 2.0), torso_min_spread=0.0)
    plan = strat.plan(BODY.space)
    # 1 motion + 6 torso + 4 leg layers of P, 4 arm layers of 2P
    assert plan.particles == 1900 // (1 + 6 + 4 + 2 * 4) and plan.layers == 15
    assert strat.group_counts(BODY.space, plan.particles) == [plan.particles, 2 * plan.particles]
    assert plan.evaluations == plan.particles * 11 + 2 * plan.particles * 4 <= 1900
    _, info, calls = _step("hierarchical", 0, budget=1900, group_particles=(1.0, 2.0), torso_min_spread=0.0)
    arms = [p for p in info.pipelines if p.group == 1]
    assert sum(p.particles for p in arms) == 2 * plan.particles
    assert sum(calls) == info.evaluations <= 1900
    with pytest.raises(ConfigError, match="group_particles has 1"):
        make_strategy("hierarchical", group_particles=(2.0,)).plan(BODY.space)
    with pytest.raises(ConfigError, match="group_particles must be > 0"):
        make_strategy("hierarchical", group_particles=(1.0, 0.0))
