"""Skeleton, sizes, forward kinematics and the convex-part surface."""

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from pfmocap.body import (
    BodySize,
    build_mesh,
    forward_kinematics,
    forward_kinematics_reference,
    joint_positions,
    make_skeleton,
    posed_vertices,
    size_from_coefficients,
)
from pfmocap.body.kinematics import JOINT_NAMES
from pfmocap.body.shape import MODE_STD, N_SIZE_COEFFS
from pfmocap.errors import ConfigError, ShapeError


def random_poses(sk, n, rng):
    q = rng.uniform(sk.lower, sk.upper, (n, sk.n_dofs))
    q[:, :3] = rng.normal(0.0, 2.0, (n, 3))
    return q


@pytest.fixture(scope="module")
def full():
    return make_skeleton("full")


@pytest.fixture(scope="module")
def reduced():
    return make_skeleton("reduced")


def test_dof_counts_and_tree(full, reduced):
    assert full.n_dofs == 51 and reduced.n_dofs == 38
    assert full.n_bones == reduced.n_bones == 21
    for b, p in enumerate(full.parents):
        assert p < b  # parents before children, root first
    assert full.parents[0] == -1 and np.sum(full.parents < 0) == 1
    assert len(set(full.dof_names)) == 51
    for name in ("l_elbow_flex", "r_knee_flex", "root_yaw", "l_hip_flex"):
        assert name in reduced.dof_names
    for name in ("lower_spine_flex", "l_wrist_flex", "r_toes_flex", "l_ankle_abd", "r_ankle_inv"):
        assert name in full.dof_names and name not in reduced.dof_names
    assert np.all(full.lower < full.upper)
    assert np.all((full.default >= full.lower) & (full.default <= full.upper))
    deg = 180 / np.pi
    assert full.upper[full.dof_index("l_knee_flex")] * deg == pytest.approx(150)
    assert full.lower[full.dof_index("l_hip_flex")] * deg == pytest.approx(-30)


@pytest.mark.parametrize("variant", ["full", "reduced"])
def test_partitions_cover_every_dof_once(variant):
    sk = make_skeleton(variant)
    idx = np.concatenate([i for _, i in sk.partitions])
    assert np.array_equal(np.sort(idx), np.arange(sk.n_dofs))
    names = [n for n, _ in sk.partitions]
    assert names[:3] == ["root", "upper_torso", "head"]
    assert list(sk.hierarchy.torso) == names[:3]
    limbs = [p for group in sk.hierarchy.limb_groups for limb in group for p in limb]
    assert sorted(limbs + names[:3]) == sorted(names)
    # every partition's dofs belong to bones of one body region; root holds the root translation
    assert {sk.dof_names[i] for i in dict(sk.partitions)["root"]} >= {"root_tx", "root_ty", "root_tz"}


def test_clip_respects_limits(full):
    rng = np.random.default_rng(1)
    q = rng.normal(0, 10, (50, full.n_dofs))
    c = full.clip(q)
    assert np.all(c >= full.lower) and np.all(c <= full.upper)
    inside = (q >= full.lower) & (q <= full.upper)
    assert np.array_equal(c[inside], q[inside])
    with pytest.raises(ShapeError):
        full.clip(np.zeros((3, 38)))


def test_std_scaling(full):
    s25 = full.std_per_frame(25)
    assert np.array_equal(s25, full.std25)
    np.testing.assert_allclose(full.std_per_frame(100), s25 * 0.5)
    np.testing.assert_allclose(full.std_per_frame(50) ** 2 * 2, s25**2)
    i, k = full.dof_index("root_tx"), full.dof_index("l_elbow_flex")
    assert 0.01 < s25[i] < 0.1 and s25[k] > s25[full.dof_index("upper_spine_flex")]
    with pytest.raises(ConfigError):
        full.std_per_frame(0)


def test_expand_reduce_roundtrip(reduced, full):
    rng = np.random.default_rng(2)
    q = random_poses(reduced, 7, rng)
    e = reduced.expand(q)
    assert e.shape == (7, 51)
    np.testing.assert_array_equal(reduced.reduce(e), q)
    frozen = np.setdiff1d(np.arange(51), reduced.active)
    np.testing.assert_array_equal(e[:, frozen], np.broadcast_to(full.default[frozen], (7, frozen.size)))


def test_fk_matches_reference(full, reduced):
    rng = np.random.default_rng(3)
    size = size_from_coefficients(rng.uniform(-2, 2, N_SIZE_COEFFS), 1.68)
    for sk in (full, reduced):
        q = random_poses(sk, 25, rng)
        T = forward_kinematics(sk, size, q)
        assert T.shape == (25, 21, 4, 4)
        np.testing.assert_allclose(T, forward_kinematics_reference(sk, size, q), atol=1e-12, rtol=0)
        R = T[:, :, :3, :3]
        np.testing.assert_allclose(R @ R.transpose(0, 1, 3, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
        np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)


def test_fk_kernel_paths_match_numpy(full):
    from pfmocap.body.kinematics import forward_kinematics_numpy

    rng = np.random.default_rng(7)
    size = BodySize.from_height(1.7)
    q = random_poses(full, 300, rng)  # >= 256: the parallel kernel
    ref = forward_kinematics_numpy(full, size, q)
    np.testing.assert_allclose(forward_kinematics(full, size, q), ref, atol=1e-12, rtol=0)
    np.testing.assert_allclose(forward_kinematics(full, size, q[:5]), ref[:5], atol=1e-12, rtol=0)  # serial
    np.testing.assert_allclose(forward_kinematics_reference(full, size, q[:5]), ref[:5], atol=1e-12, rtol=0)
    with pytest.raises(ShapeError):
        forward_kinematics(full, size, q[:, :38])


@pytest.mark.parametrize("n", [300, 20])  # the parallel and the serial kernel
def test_fk_partial_writes_the_full_transforms_bit_for_bit(full, n):
    """partial=(whole, bones): every bone of the ``whole`` poses, of the others exactly the bones
    asked for and their ancestors, each bit for bit the full computation; nothing else written."""
    from pfmocap.body.kinematics import bones_with_ancestors

    rng = np.random.default_rng(11)
    size = BodySize.from_height(1.75)
    q = random_poses(full, n, rng)
    ref = forward_kinematics(full, size, q)
    parents = np.asarray(full.parents)
    shank = full.bone_names.index("l_shank")
    need = bones_with_ancestors(full, [shank])
    chain, b = [], shank
    while b >= 0:  # the ancestors of the left shank, walked by hand
        chain.append(b)
        b = int(parents[b])
    assert np.flatnonzero(need).tolist() == sorted(chain) and len(chain) < full.n_bones
    whole = rng.random(n) < 0.3
    from pfmocap.body import _kernels

    out = np.full((n, full.n_bones, 4, 4), np.nan)
    from pfmocap.body.kinematics import _kernel_tables, _per_variant

    tabs = _per_variant(_kernel_tables, full)
    kern = _kernels.fk_partial_kernel if n >= 256 else _kernels.fk_partial_kernel_serial
    kern(np.ascontiguousarray(full.expand(q)), np.ascontiguousarray(size.offsets, dtype=np.float64), *tabs,
         np.empty((n, 3, 3)), whole, need, out)
    assert np.array_equal(out[whole], ref[whole])
    assert np.array_equal(out[~whole][:, need], ref[~whole][:, need])
    assert np.isnan(out[~whole][:, ~need]).all()  # not written
    T = forward_kinematics(full, size, q, partial=(whole, [shank]))
    assert np.array_equal(T[whole], ref[whole]) and np.array_equal(T[~whole][:, need], ref[~whole][:, need])
    with pytest.raises(ShapeError, match="bone indices"):
        forward_kinematics(full, size, q, partial=(whole, [full.n_bones]))
    with pytest.raises(ShapeError):
        forward_kinematics(full, size, q, partial=(whole[:-1], [shank]))


def test_reduced_equals_full_with_frozen_defaults(full, reduced):
    rng = np.random.default_rng(4)
    size = BodySize.from_height(1.8)
    q = random_poses(reduced, 10, rng)
    np.testing.assert_allclose(
        forward_kinematics(reduced, size, q), forward_kinematics(full, size, reduced.expand(q)), atol=1e-14
    )


def test_rest_pose_geometry_and_sign_conventions(full):
    size = BodySize.from_height(1.75)
    q = full.default.copy()[None]
    J = joint_positions(full, size, forward_kinematics(full, size, q))[0]
    j = dict(zip(JOINT_NAMES, J))
    # standing, facing +x, left = +y, floor at pelvis_z - hip height
    floor = j["l_ankle"][2] - size.ankle_height
    assert j["head"][2] - floor == pytest.approx(1.75, abs=1e-9)
    assert j["l_hip"][1] > 0 > j["r_hip"][1] and j["l_shoulder"][1] > 0
    assert np.linalg.norm(j["l_hip"] - j["r_hip"]) == pytest.approx(size.hip_width)
    assert np.linalg.norm(j["l_shoulder"] - j["r_shoulder"]) == pytest.approx(size.shoulder_width)

    def jp(**dofs):
        p = full.default.copy()
        for k, v in dofs.items():
            p[full.dof_index(k)] = v
        return dict(zip(JOINT_NAMES, joint_positions(full, size, forward_kinematics(full, size, p[None]))[0]))

    a = jp(l_knee_flex=1.0)  # knee flexion: ankle moves backward (-x)
    assert a["l_ankle"][0] < -0.1
    a = jp(l_hip_flex=1.0)  # hip flexion: knee moves forward
    assert a["l_knee"][0] > 0.1
    a = jp(l_elbow_flex=1.5)  # elbow flexion: wrist forward
    assert a["l_wrist"][0] > 0.15
    a = jp(l_shoulder_abd=1.5, r_shoulder_abd=1.5)  # abduction: arms out sideways
    assert a["l_wrist"][1] > 0.6 and a["r_wrist"][1] < -0.6
    a = jp(root_yaw=np.pi / 2)  # yaw about up: left hip now points to -x
    assert a["l_hip"][0] < -0.04 and abs(a["l_hip"][2]) < 1e-12
    a = jp(root_pitch=0.5)  # lean forward
    assert a["head"][0] > 0.3


def test_joint_names_are_the_session_format_ones():
    from pfmocap import body
    from pfmocap.body.kinematics import JOINT_BONES
    from pfmocap.io import joints

    assert JOINT_NAMES is joints.JOINT_NAMES and body.JOINT_NAMES is joints.JOINT_NAMES
    assert len(JOINT_BONES) == len(JOINT_NAMES) == joints.N_JOINTS == 15


def test_joint_definitions(full):
    rng = np.random.default_rng(5)
    size = size_from_coefficients(rng.uniform(-1, 1, N_SIZE_COEFFS), 1.7)
    q = random_poses(full, 6, rng)
    T = forward_kinematics(full, size, q)
    J = joint_positions(full, size, T)
    assert J.shape == (6, 15, 3)
    b = {n: i for i, n in enumerate(full.bone_names)}
    np.testing.assert_allclose(J[:, 0], 0.5 * (T[:, b["l_thigh"], :3, 3] + T[:, b["r_thigh"], :3, 3]))
    np.testing.assert_allclose(J[:, 1], T[:, b["neck"], :3, 3])
    head_top = T[:, b["head"]] @ np.array([size.head_front, 0, size.head_top, 1.0])
    np.testing.assert_allclose(J[:, 2], head_top[:, :3])
    for jn, bn in (("l_elbow", "l_forearm"), ("r_wrist", "r_hand"), ("l_knee", "l_shank"), ("r_ankle", "r_foot"),
                   ("l_shoulder", "l_upper_arm"), ("r_hip", "r_thigh")):
        np.testing.assert_allclose(J[:, JOINT_NAMES.index(jn)], T[:, b[bn], :3, 3])
    # segment lengths are pose invariant
    d = np.linalg.norm(J[:, JOINT_NAMES.index("l_knee")] - J[:, JOINT_NAMES.index("l_ankle")], axis=1)
    np.testing.assert_allclose(d, size.segment_length("l_foot"))
    # thorax is between the shoulders (clavicles at rest) at rest
    J0 = joint_positions(full, size, forward_kinematics(full, size, full.default[None]))[0]
    mid = 0.5 * (J0[3] + J0[6])
    assert abs(J0[1][1]) < 1e-12 and abs(mid[1]) < 1e-12 and 0 < J0[1][2] - mid[2] < 0.05


def test_size_space_bounds_and_proportions():
    s = BodySize.from_height(1.75)
    assert s.height == pytest.approx(1.75)
    assert s.segment_length("l_shank") == pytest.approx(0.235 * 1.75)  # thigh length
    assert 0.25 < s.segment_length("l_forearm") / 1.75 * 1.75 < 0.4  # upper arm ~0.33 m
    lo = size_from_coefficients(np.full(N_SIZE_COEFFS, -3.0), 1.75)
    hi = size_from_coefficients(np.full(N_SIZE_COEFFS, 3.0), 1.75)
    for z in (lo, hi):  # every mode at +-3 std at once: still a person
        assert 1.3 < z.height < 2.3 and 0.2 < z.shoulder_width < 0.65 and np.all(z.radii > 0)
    with pytest.raises(ConfigError):
        size_from_coefficients(np.full(N_SIZE_COEFFS, 3.5), 1.75)
    with pytest.raises(ConfigError):
        BodySize.from_height(4.0)
    f, m = BodySize.from_height(1.7, "female"), BodySize.from_height(1.7, "male")
    assert f.hip_width > m.hip_width and f.shoulder_width < m.shoulder_width


@pytest.mark.parametrize(("short", "long"), [("m", "male"), ("f", "female")])
def test_subject_toml_sex_spelling_is_accepted(short, long):
    # subject.toml writes sex = "m" | "f" (docs/session-format.md): same body as "male" / "female"
    a, b = BodySize.from_height(1.7, short), BodySize.from_height(1.7, long)
    assert a.sex == b.sex == long
    np.testing.assert_array_equal(a.offsets, b.offsets)
    np.testing.assert_array_equal(a.radii, b.radii)
    assert (a.hip_width, a.shoulder_width) == (b.hip_width, b.shoulder_width)
    assert a.hip_width != BodySize.from_height(1.7).hip_width
    c = size_from_coefficients(np.full(N_SIZE_COEFFS, 0.5), 1.7, short)
    assert c.sex == long and c.shoulder_width == size_from_coefficients(c.coeffs, 1.7, long).shoulder_width


@pytest.mark.parametrize("bad", ["x", "M", "", ["m"]])
def test_unknown_sex_is_a_config_error(bad):
    with pytest.raises(ConfigError, match="sex must be"):
        BodySize.from_height(1.7, bad)


@pytest.mark.parametrize("detail", ["full", "low"])
@pytest.mark.parametrize("coeffs", [np.zeros(N_SIZE_COEFFS), np.full(N_SIZE_COEFFS, 3.0), np.full(N_SIZE_COEFFS, -3.0)])
def test_mesh_parts_convex_closed_outward(full, coeffs, detail):
    size = size_from_coefficients(coeffs, 1.75)
    mesh = build_mesh(full, size, detail)
    assert len(mesh.triangles) < 2000 and mesh.n_vertices <= 900
    assert mesh.part_ranges[0, 0] == 0 and mesh.part_ranges[-1, 1] == mesh.n_vertices
    assert np.array_equal(mesh.part_ranges[1:, 0], mesh.part_ranges[:-1, 1])
    for q, ((a, b), (ta, tb)) in enumerate(zip(mesh.part_ranges, mesh.part_tri_ranges)):
        v = mesh.vertices[a:b]
        assert b - a <= 64
        assert np.all(mesh.vertex_bone[a:b] == mesh.part_bone[q])
        hull = ConvexHull(v)
        assert sorted(hull.vertices) == list(range(b - a)), mesh.part_names[q]  # convex position
        t = mesh.triangles[ta:tb]
        assert t.min() >= a and t.max() < b  # triangles inside the part
        # closed 2-manifold: every undirected edge twice, every directed edge once
        e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
        assert len({tuple(x) for x in e}) == len(e)
        assert {tuple(x) for x in e} == {tuple(x) for x in e[:, ::-1]}
        # outward winding: each face normal points away from the centroid, positive volume
        p0, p1, p2 = (mesh.vertices[t[:, k]] for k in range(3))
        n = np.cross(p1 - p0, p2 - p0)
        c = v.mean(0)
        assert np.all(np.einsum("ij,ij->i", n, (p0 + p1 + p2) / 3 - c) > 0)
        vol = np.einsum("ij,ij->i", p0 - c, np.cross(p1 - c, p2 - c)).sum() / 6
        assert vol == pytest.approx(hull.volume, rel=1e-9)


def test_low_detail_mesh_same_parts_fewer_triangles_same_sections(full):
    size = BodySize.from_height(1.75)
    hi, lo = build_mesh(full, size), build_mesh(full, size, "low")
    assert lo.part_names == hi.part_names and np.array_equal(lo.part_bone, hi.part_bone)
    assert len(lo.triangles) < 0.7 * len(hi.triangles)
    for q, name in enumerate(hi.part_names):
        a, b = (ConvexHull(m.vertices[slice(*m.part_ranges[q])]) for m in (hi, lo))
        assert b.volume == pytest.approx(a.volume, rel=0.08), name  # area-kept rings: similar volume
    with pytest.raises(ConfigError, match="detail"):
        build_mesh(full, size, "medium")


def test_posed_vertices_matches_per_vertex_transform(full, reduced):
    rng = np.random.default_rng(6)
    size = BodySize.from_height(1.6)
    mesh = build_mesh(reduced, size)
    q = random_poses(reduced, 4, rng)
    T = forward_kinematics(reduced, size, q)
    W = posed_vertices(mesh, T)
    assert W.shape == (4, mesh.n_vertices, 3)
    hom = np.concatenate([mesh.vertices, np.ones((mesh.n_vertices, 1))], 1)
    ref = np.einsum("pvij,vj->pvi", T[:, mesh.vertex_bone], hom)[..., :3]
    np.testing.assert_allclose(W, ref, atol=1e-12)
    from pfmocap.body.surface import posed_vertices_numpy

    q40 = random_poses(reduced, 40, rng)  # parallel kernel path
    T40 = forward_kinematics(reduced, size, q40)
    np.testing.assert_allclose(posed_vertices(mesh, T40), posed_vertices_numpy(mesh, T40), atol=1e-12, rtol=0)
    np.testing.assert_allclose(posed_vertices_numpy(mesh, T), ref, atol=1e-12, rtol=0)
    # bit for bit: the elementwise formula in the kernels' operation order (both kernel paths,
    # and a subset of rows out of bone order)
    Tv = T40[:, mesh.vertex_bone]  # (P, V, 4, 4)
    x, y, z = (mesh.vertices[None, :, k] for k in range(3))
    exact = np.stack([Tv[..., r, 0] * x + Tv[..., r, 1] * y + Tv[..., r, 2] * z + Tv[..., r, 3] for r in range(3)], -1)
    np.testing.assert_array_equal(posed_vertices(mesh, T40), exact)
    np.testing.assert_array_equal(posed_vertices(mesh, T40[:3]), exact[:3])
    rows = np.r_[np.arange(mesh.n_vertices - 5, mesh.n_vertices), np.arange(7)]
    np.testing.assert_array_equal(posed_vertices(mesh, T40, rows=rows), exact[:, rows])
    # rest pose: body stands on the floor and is as tall as the size says
    W0 = posed_vertices(mesh, forward_kinematics(full, size, full.default[None]))[0]
    J0 = joint_positions(full, size, forward_kinematics(full, size, full.default[None]))[0]
    assert W0[:, 2].max() == pytest.approx(J0[2, 2], abs=1e-9)
    floor = J0[11, 2] - size.ankle_height
    assert abs(W0[:, 2].min() - floor) < 0.005
    with pytest.raises(ShapeError):
        posed_vertices(mesh, T[:, :5])


def test_partial_posing_writes_the_requested_rows_bit_for_bit(reduced):
    """posed_vertices(partial=(full, parts)): the poses with ``full`` whole, the others only the
    rows of ``parts``, each equal to the elementwise formula; no other row is written."""
    rng = np.random.default_rng(8)
    size = BodySize.from_height(1.75)
    mesh = build_mesh(reduced, size)
    T = forward_kinematics(reduced, size, random_poses(reduced, 37, rng))
    Tv = T[:, mesh.vertex_bone]
    x, y, z = (mesh.vertices[None, :, k] for k in range(3))
    exact = np.stack([Tv[..., r, 0] * x + Tv[..., r, 1] * y + Tv[..., r, 2] * z + Tv[..., r, 3] for r in range(3)], -1)
    pr = mesh.part_ranges
    for parts in ([0], [3, 4, 5], list(range(len(pr))), []):
        full = rng.random(37) < 0.3
        full[0] = True
        out = np.full(exact.shape, np.nan)
        assert posed_vertices(mesh, T, out=out, partial=(full, parts)) is out
        rows = np.zeros(mesh.n_vertices, bool)
        for q in parts:
            rows[pr[q, 0]:pr[q, 1]] = True
        np.testing.assert_array_equal(out[full], exact[full])
        np.testing.assert_array_equal(out[:, rows], exact[:, rows])
        assert np.isnan(out[~full][:, ~rows]).all()
    with pytest.raises(ShapeError, match="part indices"):
        posed_vertices(mesh, T, partial=(np.ones(37, bool), [len(pr)]))
    with pytest.raises(ShapeError):
        posed_vertices(mesh, T, partial=(np.ones(5, bool), [0]))
    with pytest.raises(ShapeError, match="exclude"):
        posed_vertices(mesh, T, rows=[0, 1], partial=(np.ones(37, bool), [0]))


def test_benchmark_runs_on_a_tiny_batch():
    from pfmocap.body.benchmark import run

    res = run(n_particles=3, repeats=1)
    assert set(res) == {f"{v} {w}" for v in ("full", "reduced") for w in ("fk", "fk_numpy", "posed_vertices")}
    assert all(0 < best <= med for best, med in res.values())


def test_five_whole_body_coefficients_are_the_same_body():
    # a size stored before the per-segment modes (5 values) reads as the same body
    c5 = np.array([0.7, -1.2, 0.4, 1.1, -0.5])
    a = size_from_coefficients(c5, 1.7, "f")
    b = size_from_coefficients(np.concatenate([c5, np.zeros(N_SIZE_COEFFS - 5)]), 1.7, "f")
    np.testing.assert_array_equal(a.offsets, b.offsets)
    np.testing.assert_array_equal(a.radii, b.radii)
    assert a.coeffs.shape == (N_SIZE_COEFFS,) and a.height == b.height


@pytest.mark.parametrize(("mode", "bone"), [
    (5, "l_shank"), (6, "l_foot"), (7, "l_forearm"), (8, "l_hand"), (10, "head")])
def test_a_segment_mode_lengthens_its_segment_alone(full, mode, bone):
    base = BodySize.from_height(1.75)
    c = np.zeros(N_SIZE_COEFFS)
    c[mode] = 1.0
    s = size_from_coefficients(c, 1.75)
    assert s.segment_length(bone) == pytest.approx(base.segment_length(bone) * (1 + MODE_STD[mode]))
    changed = {b for i, b in enumerate(full.bone_names) if not np.allclose(s.offsets[i], base.offsets[i])}
    assert changed <= {bone, bone.replace("l_", "r_")}
    np.testing.assert_array_equal(s.radii, base.radii)


def test_trunk_drop_widths_and_ankle_modes(full):
    base = BodySize.from_height(1.75)
    J0 = joint_positions(full, base, forward_kinematics(full, base, full.default[None]))[0]

    def joints(mode, value=1.0):
        c = np.zeros(N_SIZE_COEFFS)
        c[mode] = value
        s = size_from_coefficients(c, 1.75)
        return s, joint_positions(full, s, forward_kinematics(full, s, full.default[None]))[0]

    s, J = joints(9)  # trunk: the thorax rises by the spine's share, the hips stay
    assert J[1, 2] - J[0, 2] == pytest.approx((J0[1, 2] - J0[0, 2]) * (1 + MODE_STD[9]))
    np.testing.assert_allclose(J[9:], J0[9:])
    s, J = joints(14)  # shoulder drop: shoulders lower below an unmoved thorax
    np.testing.assert_allclose(J[1], J0[1])
    assert J0[3, 2] - J[3, 2] == pytest.approx(0.3 * (J0[1, 2] - J0[3, 2]))
    s, J = joints(11)
    assert s.shoulder_width == pytest.approx(base.shoulder_width * (1 + MODE_STD[11]))
    s, J = joints(12)
    assert s.hip_width == pytest.approx(base.hip_width * (1 + MODE_STD[12]))
    s, J = joints(13)  # ankle height: the stature grows by it
    assert s.ankle_height == pytest.approx(base.ankle_height * 1.1)
    assert s.height - base.height == pytest.approx(s.ankle_height - base.ankle_height)
    s, J = joints(15)  # torso girth: the trunk's radii only
    trunk = [full.bone_index(b) for b in ("pelvis", "lower_spine", "upper_spine")]
    np.testing.assert_allclose(s.radii[trunk], base.radii[trunk] * (1 + MODE_STD[15]))
    others = np.setdiff1d(np.arange(full.n_bones), trunk)
    np.testing.assert_array_equal(s.radii[others], base.radii[others])


@pytest.mark.parametrize("seed", [0, 1])
def test_the_head_joint_is_the_top_of_the_head_surface(full, seed):
    rng = np.random.default_rng(seed)
    size = size_from_coefficients(rng.uniform(-2, 2, N_SIZE_COEFFS), 1.6 + 0.3 * rng.random())
    T = forward_kinematics(full, size, full.default.copy()[None])
    V = posed_vertices(build_mesh(full, size), T)[0]
    head = joint_positions(full, size, T)[0, JOINT_NAMES.index("head")]
    np.testing.assert_allclose(V[np.argmax(V[:, 2])], head, atol=1e-9)  # the highest vertex, not behind it
    assert head[0] - T[0, full.bone_index("head"), 0, 3] == pytest.approx(size.head_front)
