"""The score's ``moving`` hint: incremental rendering in partitioned layers gives exactly the
full render's errors; the sampler passes the hint; coarse torso layers."""

import numpy as np
import pytest

from pfmocap.body import BodySize, make_skeleton
from pfmocap.errors import ConfigError
from pfmocap.observe import ObservationFrame
from pfmocap.render.synthetic import ring_rig
from pfmocap.sampling.state import CountingScore
from pfmocap.tracking.config import EngineConfig
from pfmocap.tracking.scoring import (
    AppearanceScore,
    BodyModel,
    PostureAnchor,
    SilhouetteScore,
    base_parts,
    incremental_groups,
    row_labels,
    torso_dofs,
)


@pytest.fixture(scope="module")
def world():
    sk = make_skeleton("reduced")
    body = BodyModel.build(sk, BodySize.from_height(1.72))
    cams = ring_rig(3, size=(120, 90), focal=140.0, rng=np.random.default_rng(2))
    rng = np.random.default_rng(5)
    std = np.asarray(sk.std_per_frame(25.0))
    base = np.clip(np.array(sk.default, float) + rng.normal(0, 3 * std), sk.lower, sk.upper)
    fg = body.masks(base, cams)
    fg[:, 10:30, 10:40] ^= True
    return sk, body, cams, ObservationFrame.build(fg), base, std


def _layer(rng, sk, base, std, dofs, n_ancestors=4, n=24):
    """A partitioned layer: n poses resampled from n_ancestors, diffused on ``dofs`` only."""
    anc = np.clip(base + rng.normal(0, 3 * std, (n_ancestors, len(base))), sk.lower, sk.upper)
    poses = anc[rng.integers(0, n_ancestors, n)]
    poses[:, dofs] += rng.normal(0, 3 * std[dofs], (n, len(dofs)))
    return np.clip(poses, sk.lower, sk.upper)


def test_dof_parts_follow_the_tree(world):
    sk, body, *_ = world
    dp = body.dof_parts
    names = body.mesh.part_names
    assert dp.shape == (sk.n_dofs, len(names))
    assert dp[sk.dof_index("root_tx")].all()  # the root moves everything
    knee = next(d for d in range(sk.n_dofs) if sk.dof_names[d].startswith("l_shank") or "l_knee" in sk.dof_names[d])
    moved = {names[q] for q in np.flatnonzero(dp[knee])}
    assert moved and all(n.startswith("l_") for n in moved)
    assert not any("thigh" in n for n in moved)


def _partition(labels) -> list:
    return sorted(tuple(np.flatnonzero(labels == v).tolist()) for v in np.unique(labels))


def test_row_labels_group_rows_by_their_bits(monkeypatch):
    """Equal labels exactly for bitwise-equal rows (the byte sort's partition); 0.0 and -0.0
    differ, a NaN row equals its copy; a hash collision falls back to the byte sort."""
    from pfmocap.tracking import scoring

    rng = np.random.default_rng(3)
    for P, k, n in [(143, 33, 15), (571, 3, 40), (20, 1, 2), (7, 64, 3), (9, 70, 4), (1, 5, 1)]:
        x = rng.normal(size=(n, k))[rng.integers(0, n, P)]
        ref = np.unique(np.ascontiguousarray(x).view(np.dtype((np.void, 8 * k))).ravel(), return_inverse=True)[1]
        lab = row_labels(x)
        assert lab.dtype == np.int64 and lab.shape == (P,)
        assert sorted(np.unique(lab).tolist()) == list(range(lab.max() + 1))
        assert _partition(lab) == _partition(ref.reshape(P))
    x = np.array([[0.0, 1.0], [-0.0, 1.0], [np.nan, 2.0], [np.nan, 2.0], [0.0, 1.0]])
    assert _partition(row_labels(x)) == [(0, 4), (1,), (2, 3)]
    assert row_labels(np.zeros((5, 0))).tolist() == [0] * 5 and row_labels(np.zeros((0, 3))).shape == (0,)
    monkeypatch.setattr(scoring, "_ROW_HASH", np.zeros(64, np.uint64))  # every row collides
    y = rng.normal(size=(4, 6))[rng.integers(0, 4, 30)]
    assert _partition(row_labels(y)) == _partition(np.unique(y, axis=0, return_inverse=True)[1].reshape(30))


def test_moving_split_is_the_dof_parts_analysis(world):
    sk, body, *_ = world
    dp = body.dof_parts
    for name, dofs in sk.partitions:
        got = body.moving_split(np.asarray(dofs))
        assert body.moving_split(list(dofs)) is got  # memoized per hint
        mv = np.zeros(sk.n_dofs, bool)
        mv[list(dofs)] = True
        mparts = np.any(dp[mv], axis=0)
        if mparts.all():
            assert got is None, name
            continue
        np.testing.assert_array_equal(got[0], np.flatnonzero(mparts))
        np.testing.assert_array_equal(got[1], np.flatnonzero(~mv & np.any(dp[:, ~mparts], axis=1)))
        assert not got[0].flags.writeable and not got[1].flags.writeable
    assert body.moving_split(np.arange(sk.n_dofs)) is None


def test_incremental_groups_share_the_static_dofs(world):
    sk, body, _cams, _obs, base, std = world
    dofs = dict(sk.partitions)["l_forearm"]
    poses = _layer(np.random.default_rng(11), sk, base, std, dofs, n_ancestors=5, n=40)
    mparts, labels = incremental_groups(body, EngineConfig(), poses, dofs)
    np.testing.assert_array_equal(mparts, body.moving_split(dofs)[0])
    key = body.moving_split(dofs)[1]
    for a in range(len(poses)):
        for b in range(len(poses)):
            assert (labels[a] == labels[b]) == (poses[a, key].tobytes() == poses[b, key].tobytes())
    assert incremental_groups(body, EngineConfig(incremental=False), poses, dofs) is None
    assert incremental_groups(body, EngineConfig(max_group_fraction=0.05), poses, dofs) is None


@pytest.mark.parametrize("partition", ["l_thigh", "r_upper_arm", "l_forearm", "head", "root"])
def test_moving_hint_gives_the_full_errors(world, partition):
    sk, body, cams, obs, base, std = world
    dofs = dict(sk.partitions)[partition]
    rng = np.random.default_rng(len(partition))
    poses = _layer(rng, sk, base, std, dofs)
    score = SilhouetteScore(body, cams, obs, engine=EngineConfig(max_group_fraction=1.0))
    full = score.per_camera(poses)
    inc = score.per_camera(poses, moving=dofs)
    np.testing.assert_array_equal(inc, full)
    if partition != "root":
        assert score.incremental_calls == 1  # the incremental path actually ran
    # a false hint (moving DOFs that did not move) is still exact: grouping is by value
    np.testing.assert_array_equal(score.per_camera(poses, moving=dict(sk.partitions)["r_foot"]), full)
    off = SilhouetteScore(body, cams, obs, engine=EngineConfig(incremental=False))
    np.testing.assert_array_equal(off.per_camera(poses, moving=dofs), full)
    assert off.incremental_calls == 0


def test_base_parts_are_outside_the_moving_limb_group(world):
    sk, body, *_ = world
    parts = dict(sk.partitions)
    names = body.mesh.part_names
    base, key = base_parts(body, parts["l_shank"])
    assert {names[q] for q in base} >= {"pelvis", "head", "l_hand", "r_upper_arm"}
    assert not any("thigh" in names[q] or "foot" in names[q] for q in base)
    assert not np.isin(key, np.concatenate([parts[p] for p in ("l_thigh", "r_shank", "l_foot")])).any()
    assert np.isin(parts["root"], key).all() and np.isin(parts["r_forearm"], key).all()
    assert base_parts(body, parts["head"]) is None and base_parts(body, parts["root"]) is None
    assert base_parts(body, np.r_[parts["l_thigh"], parts["l_forearm"]]) is None  # two groups


def test_base_cache_across_the_layers_of_a_limb_group(world):
    """The limb layers of a hierarchical step (ancestors shared by every layer of a group, groups of
    several ancestors per layer): the score with the base cache gives exactly the errors without
    it, and its later layers hit the slots of the earlier ones."""
    sk, body, cams, obs, base, std = world
    rng = np.random.default_rng(9)
    parts = dict(sk.partitions)
    anc = np.clip(base + rng.normal(0, 3 * std, (5, len(base))), sk.lower, sk.upper)
    on = SilhouetteScore(body, cams, obs, engine=EngineConfig(max_group_fraction=1.0))
    off = SilhouetteScore(body, cams, obs, engine=EngineConfig(max_group_fraction=1.0, base_cache=False))
    poses = anc[rng.integers(0, 5, 30)]
    for label in ("l_thigh", "r_thigh", "l_shank", "r_foot", "l_upper_arm", "r_forearm"):
        dofs = parts[label]
        poses = poses[rng.permutation(len(poses))]
        poses[:, dofs] = np.clip(poses[:, dofs] + rng.normal(0, 3 * std[dofs], (len(poses), len(dofs))),
                                 sk.lower[dofs], sk.upper[dofs])
        np.testing.assert_array_equal(on.per_camera(poses, moving=dofs), off.per_camera(poses, moving=dofs))
        if label == "r_foot":  # the legs' layers: the torso and arms of the 5 ancestors, rendered once each
            assert on.base_cache.misses <= 5 < on.base_cache.hits
    assert off.base_cache.hits == off.base_cache.misses == 0


def test_appearance_base_cache_across_the_layers_of_a_limb_group(world):
    """As the silhouette score's test: the appearance score with the base cache gives exactly the
    terms without it (and without any incremental rendering), its later layers hit the slots."""
    from pfmocap.observe.appearance import AppearanceFrame

    sk, body, cams, obs, base, std = world
    Q = body.mesh.part_ranges.shape[0]
    rng = np.random.default_rng(19)
    pb = rng.integers(0, 2**Q, obs.fg.shape).astype(np.uint64) & rng.integers(0, 2**Q, obs.fg.shape).astype(np.uint64)
    frame = AppearanceFrame.build(obs.fg, obs.block, pb, Q)
    parts = dict(sk.partitions)
    anc = np.clip(base + rng.normal(0, 3 * std, (5, len(base))), sk.lower, sk.upper)
    on = AppearanceScore(body, cams, frame, engine=EngineConfig(max_group_fraction=1.0))
    off = AppearanceScore(body, cams, frame, engine=EngineConfig(max_group_fraction=1.0, base_cache=False))
    full = AppearanceScore(body, cams, frame, engine=EngineConfig(incremental=False))
    poses = anc[rng.integers(0, 5, 30)]
    for label in ("l_thigh", "r_thigh", "l_shank", "r_foot", "l_upper_arm", "r_forearm"):
        dofs = parts[label]
        poses = poses[rng.permutation(len(poses))]
        poses[:, dofs] = np.clip(poses[:, dofs] + rng.normal(0, 3 * std[dofs], (len(poses), len(dofs))),
                                 sk.lower[dofs], sk.upper[dofs])
        got = on.terms_per_camera(poses, moving=dofs)
        np.testing.assert_array_equal(got, off.terms_per_camera(poses, moving=dofs))
        np.testing.assert_array_equal(got, full.terms_per_camera(poses, moving=dofs))
        if label == "r_foot":  # the legs' layers: the torso and arms of the 5 ancestors, rendered once each
            assert on.base_cache.misses <= 5 < on.base_cache.hits
    assert on.incremental_calls == 6 and full.incremental_calls == 0
    assert off.base_cache.hits == off.base_cache.misses == 0


@pytest.mark.parametrize("partition", ["l_forearm", "r_thigh", "root"])
def test_appearance_score_moving_hint_gives_the_full_terms(world, partition):
    from pfmocap.observe.appearance import AppearanceFrame

    sk, body, cams, obs, base, std = world
    Q = body.mesh.part_ranges.shape[0]
    rng = np.random.default_rng(11 + len(partition))
    pb = rng.integers(0, 2**Q, obs.fg.shape).astype(np.uint64) & rng.integers(0, 2**Q, obs.fg.shape).astype(np.uint64)
    frame = AppearanceFrame.build(obs.fg, obs.block, pb, Q)
    dofs = dict(sk.partitions)[partition]
    poses = _layer(rng, sk, base, std, dofs)
    score = AppearanceScore(body, cams, frame, engine=EngineConfig(max_group_fraction=1.0))
    full = score(poses)
    np.testing.assert_array_equal(score(poses, moving=dofs), full)
    assert score.incremental_calls == (0 if partition == "root" else 1)
    np.testing.assert_array_equal(score.per_camera(poses, moving=dofs), SilhouetteScore(body, cams, obs).per_camera(poses))
    off = AppearanceScore(body, cams, frame, engine=EngineConfig(incremental=False))
    np.testing.assert_array_equal(off(poses, moving=dofs), full)
    assert off.incremental_calls == 0
    anchored = PostureAnchor(score, body.joints(base[None])[0], 0.5, 0.02)
    assert anchored.accepts_moving
    np.testing.assert_array_equal(anchored(poses, moving=dofs), anchored(poses))


def test_counting_score_passes_the_hint_only_when_accepted(world):
    sk, _body, _cams, _obs, base, _std = world
    seen = []

    def plain(p):
        return np.zeros(len(p))

    class Hinted:
        accepts_moving = True

        def __call__(self, p, moving=None):
            seen.append(moving)
            return np.zeros(len(p))

    d = np.array([3, 4])
    CountingScore(plain, sk.n_dofs)(base[None], moving=d)  # no TypeError
    CountingScore(Hinted(), sk.n_dofs)(base[None], moving=d)
    CountingScore(Hinted(), sk.n_dofs)(base[None])
    assert seen[0] is d and seen[1] is None


def test_strategies_pass_partition_dofs(world):
    from pfmocap.sampling.state import ParticleSet
    from pfmocap.sampling.strategies import make_strategy
    from pfmocap.tracking.tracker import search_space

    sk, _body, _cams, _obs, base, _std = world
    space = search_space(sk, 25.0)
    seen = []

    class Spy:
        accepts_moving = True

        def __call__(self, p, moving=None):
            seen.append(None if moving is None else tuple(np.asarray(moving).tolist()))
            return np.abs(p - base).sum(axis=1)

    state = ParticleSet.uniform(np.repeat(base[None], 40, axis=0))
    make_strategy("hierarchical", budget=1200).step(np.random.default_rng(0), state, Spy(), space)
    parts = {tuple(idx.tolist()) for _, idx in sk.partitions}
    hinted = [m for m in seen if m is not None]
    assert hinted and any(m in parts for m in hinted)
    make_strategy("apf", budget=400, layers=4).step(np.random.default_rng(0), state, Spy(), space)
    assert seen[-4:] == [None] * 4  # all-DOF layers: no hint


def test_coarse_torso_layers(world):
    sk, body, cams, obs, base, std = world
    torso = torso_dofs(sk)
    assert set(dict(sk.partitions)["root"]) <= set(torso.tolist())
    assert not set(dict(sk.partitions)["l_thigh"]) & set(torso.tolist())
    coarse_obs = ObservationFrame.build(obs.fg, scale=2)
    score = SilhouetteScore(body, cams, obs, coarse_obs=coarse_obs, torso_dofs=torso)
    assert score.observation_for(dict(sk.partitions)["root"]).scale == 2
    assert score.observation_for(dict(sk.partitions)["l_thigh"]).scale == 1
    assert score.observation_for(None).scale == 1
    rng = np.random.default_rng(0)
    poses = _layer(rng, sk, base, std, dict(sk.partitions)["root"])
    coarse = score.per_camera(poses, moving=dict(sk.partitions)["root"])
    want = SilhouetteScore(body, cams, coarse_obs).per_camera(poses)
    np.testing.assert_array_equal(coarse, want)
    anchor = PostureAnchor(score, body.joints(base[None])[0], 1.0, 0.05)
    e_c = anchor(poses, moving=dict(sk.partitions)["root"])
    assert np.allclose(e_c, coarse.sum(axis=1) + anchor.penalty(poses) / 4)


def test_low_mesh_torso_layers(world):
    sk, body, cams, obs, base, std = world
    torso = torso_dofs(sk)
    low = body.low_detail
    assert low is body.low_detail and low.mesh.n_vertices < body.mesh.n_vertices
    score = SilhouetteScore(body, cams, obs, torso_dofs=torso, torso_body=low)
    root, thigh = dict(sk.partitions)["root"], dict(sk.partitions)["l_thigh"]
    assert score.body_for(root) is low and score.body_for(thigh) is body and score.body_for(None) is body
    rng = np.random.default_rng(1)
    poses = _layer(rng, sk, base, std, root)
    np.testing.assert_array_equal(score.per_camera(poses, moving=root), SilhouetteScore(low, cams, obs).per_camera(poses))
    limb = _layer(rng, sk, base, std, thigh)
    np.testing.assert_array_equal(score.per_camera(limb, moving=thigh), SilhouetteScore(body, cams, obs).per_camera(limb))
    assert not np.array_equal(score.per_camera(poses, moving=root), score.per_camera(poses))


def test_engine_config_validation():
    with pytest.raises(ConfigError):
        EngineConfig(torso_mesh="tiny")
    with pytest.raises(ConfigError):
        EngineConfig(device="tpu")
    with pytest.raises(ConfigError):
        EngineConfig(torso_scale=3)
    with pytest.raises(ConfigError):
        EngineConfig(max_group_fraction=0)


def test_posed_vertices_rows_out_and_reused_buffers(world):
    """posed_vertices(rows=, out=) equals the full posing on those rows; the score's kept
    posing buffers give exact errors batch after batch."""
    from pfmocap.body.surface import posed_vertices
    from pfmocap.errors import ShapeError
    from pfmocap.observe.silhouette import group_representatives

    sk, body, cams, obs, base, std = world
    rng = np.random.default_rng(11)
    dofs = dict(sk.partitions)["r_upper_arm"]
    poses = _layer(rng, sk, base, std, dofs, n_ancestors=3, n=20)
    T = body.transforms(poses)
    full = posed_vertices(body.mesh, T)
    rows = np.array([5, 0, body.mesh.n_vertices - 1, 17])
    np.testing.assert_array_equal(posed_vertices(body.mesh, T, rows), full[:, rows])
    with pytest.raises(ShapeError):
        posed_vertices(body.mesh, T, [body.mesh.n_vertices])
    buf = np.full((len(poses), len(rows), 3), np.nan)
    assert posed_vertices(body.mesh, T, rows, out=buf) is buf
    np.testing.assert_array_equal(buf, full[:, rows])
    with pytest.raises(ShapeError, match="out"):
        posed_vertices(body.mesh, T, out=np.empty((len(poses), 3, 3)))
    score = SilhouetteScore(body, cams, obs, engine=EngineConfig(max_group_fraction=1.0))
    mparts, labels = score._groups(poses, dofs)
    assert len(group_representatives(labels)) < len(poses) and 0 < len(mparts) < len(body.mesh.part_ranges)
    # the score's buffers are reused between calls: a second, different batch is exact too
    other = _layer(np.random.default_rng(12), sk, base, std, dofs, n_ancestors=2, n=9)
    fresh = SilhouetteScore(body, cams, obs, engine=EngineConfig(incremental=False))
    for batch in (poses, other, poses[:5]):
        np.testing.assert_array_equal(score.per_camera(batch, moving=dofs), fresh.per_camera(batch))
        np.testing.assert_array_equal(score.per_camera(batch), fresh.per_camera(batch))
