"""The bridge from poses to errors: FK -> posed mesh -> silhouette likelihood.

`sampling` sees only ``score_fn(poses (P, D)) -> errors (P,)``; this module builds that
function for one frame's observation from the body model and the cameras.

:func:`make_score` is the ONE place where a frame's score is put together (the tracker calls
it once per frame, through ``Tracker.score_factory``): to add a likelihood term (appearance,
...), give :class:`pfmocap.tracking.frames.FrameObservation` the frame data it needs and
combine the term here (or pass another factory of the same signature to the tracker).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from pfmocap.body.kinematics import forward_kinematics, joint_positions
from pfmocap.body.shape import BodySize
from pfmocap.body.skeleton import Skeleton
from pfmocap.body.surface import BodyMesh, build_mesh, posed_vertices
from pfmocap.cameras.arrays import CameraArrays
from pfmocap.errors import ConfigError, check_array
from pfmocap.observe.silhouette import (
    BaseCache,
    ObservationFrame,
    silhouette_errors,
    silhouette_errors_based,
    silhouette_errors_incremental,
)
from pfmocap.render.spans import PartTopology, render_masks

if TYPE_CHECKING:
    from pfmocap.tracking.config import TrackConfig
    from pfmocap.tracking.frames import FrameObservation


@dataclass(frozen=True, eq=False)
class BodyModel:
    """A sized body: skeleton (DOFs), segment sizes, the surface mesh built from them and the
    mesh's per-part edge topology (the fast likelihood path's fold edges)."""

    skeleton: Skeleton
    size: BodySize
    mesh: BodyMesh
    topology: PartTopology

    @classmethod
    def build(cls, skeleton: Skeleton, size: BodySize, detail: str = "full") -> BodyModel:
        """The body of ``size`` with the mesh of ``detail`` (:func:`pfmocap.body.surface.build_mesh`)."""
        mesh = build_mesh(skeleton, size, detail)
        return cls(skeleton, size, mesh,
                   PartTopology.build(mesh.triangles, mesh.part_ranges, mesh.n_vertices))

    @cached_property
    def low_detail(self) -> BodyModel:
        """The same body with the ``low`` detail mesh (same parts and bones; built once)."""
        return BodyModel.build(self.skeleton, self.size, "low")

    def transforms(self, poses: np.ndarray, partial=None) -> np.ndarray:
        """(P, D) poses -> (P, B, 4, 4) world bone transforms; ``partial = (whole (P,) bool, parts
        (M,))``: of the poses without ``whole`` only the bones that pose ``parts`` (and their
        ancestors; the other rows not written: what ``posed_vertices(partial=)`` reads)."""
        if partial is None:
            return forward_kinematics(self.skeleton, self.size, poses)
        bones = np.asarray(self.mesh.part_bone)[np.asarray(partial[1], np.int64)]
        return forward_kinematics(self.skeleton, self.size, poses, partial=(partial[0], bones))

    def vertices(self, poses: np.ndarray) -> np.ndarray:
        """(P, D) poses -> (P, V, 3) world vertices."""
        return posed_vertices(self.mesh, self.transforms(poses))

    def joints(self, poses: np.ndarray) -> np.ndarray:
        """(P, D) poses -> (P, 15, 3) evaluation joints (model frame)."""
        return joint_positions(self.skeleton, self.size, self.transforms(poses))

    @cached_property
    def dof_parts(self) -> np.ndarray:
        """(D, Q) bool: the convex parts whose world vertices depend on each active DOF (the parts
        of the DOF's bone and of every bone below it)."""
        sk = self.skeleton
        B = sk.n_bones
        below = np.eye(B, dtype=bool)  # below[a, b]: bone b is a or a descendant of a
        for b in range(B):
            a = int(sk.parents[b])
            while a >= 0:
                below[a, b] = True
                a = int(sk.parents[a])
        bone = np.asarray(sk.full_dof_bone)[np.asarray(sk.active)]
        out = below[bone][:, np.asarray(self.mesh.part_bone)]
        out.setflags(write=False)
        return out

    @cached_property
    def _splits(self) -> dict:
        return {}

    def moving_split(self, moving) -> tuple[np.ndarray, np.ndarray] | None:
        """(moving parts (M,) int64, key DOFs (k,) int64) of a batch moving the DOFs ``moving``
        (int indices): the parts whose vertices those DOFs change, and the other DOFs the
        remaining (static) parts depend on; None when every part moves. Memoized per hint
        (read-only arrays)."""
        mi = np.asarray(moving, np.int64)
        k = mi.tobytes()
        memo = self._splits
        if k not in memo:
            dp = self.dof_parts
            mv = np.zeros(dp.shape[0], bool)
            mv[mi] = True
            mparts = np.any(dp[mv], axis=0)
            if mparts.all():
                memo[k] = None
            else:
                parts = np.flatnonzero(mparts)
                key = np.flatnonzero(~mv & np.any(dp[:, ~mparts], axis=1))
                parts.setflags(write=False)
                key.setflags(write=False)
                memo[k] = (parts, key)
        return memo[k]

    @cached_property
    def _bases(self) -> dict:
        return {}

    def base_split(self, moving) -> tuple[np.ndarray, np.ndarray] | None:
        """:func:`base_parts` of this body for the DOFs ``moving`` (int indices), memoized per
        hint (read-only arrays)."""
        k = np.asarray(moving, np.int64).tobytes()
        memo = self._bases
        if k not in memo:
            bp = base_parts(self, moving)
            if bp is not None:
                for a in bp:
                    a.setflags(write=False)
            memo[k] = bp
        return memo[k]

    def masks(self, pose: np.ndarray, cams: CameraArrays) -> np.ndarray:
        """(D,) pose -> (C, H, W) bool silhouettes (the fast path's coverage rule)."""
        return render_masks(self.vertices(np.asarray(pose)[None]), self.mesh.part_ranges, cams,
                            topology=self.topology)[0]


def incremental_groups(body: BodyModel, engine, poses: np.ndarray, moving) -> tuple[np.ndarray, np.ndarray] | None:
    """(moving parts (M,), group labels (P,)) of a batch for the incremental kernels, or None
    (render everything): no ``moving`` hint, ``engine.incremental`` off, every part moves, or
    more groups than ``engine.max_group_fraction`` of the poses.

    The poses' static parts are equal where the DOFs they depend on are equal (bitwise), so
    the labels group the poses by the bits of those DOFs (:func:`row_labels`).
    """
    if moving is None or not engine.incremental:
        return None
    split = body.moving_split(moving)
    if split is None:
        return None
    mparts, key = split
    labels = row_labels(poses[:, key])
    if labels.max(initial=0) + 1 > engine.max_group_fraction * len(poses):
        return None
    return mparts, labels


def _partial_posing(grp, n: int):
    """``posed_vertices(partial=)`` (and ``BodyModel.transforms(partial=)``) of an incremental batch
    (:func:`incremental_groups`' result, None: pose everything): every vertex of each group's first
    pose (the representative whose static parts the incremental kernels render), only the moving
    parts of the others."""
    if grp is None:
        return None
    full = np.zeros(n, bool)
    full[np.unique(grp[1], return_index=True)[1]] = True
    return full, grp[0]


#: odd 64-bit multipliers of :func:`row_labels`' row hash (fixed: the labels do not depend on a seed)
_ROW_HASH = np.random.default_rng(0x5EED).integers(1, 2**62, size=64, dtype=np.int64).astype(np.uint64) * 2 + 1


def row_labels(values: np.ndarray) -> np.ndarray:
    """(P,) int64 labels 0..G-1 of the rows of ``values (P, k)`` float64: equal labels exactly
    when the rows are equal bit for bit (numbered in no particular order).

    Rows are grouped by a 64-bit hash of their bits, then every row is compared with its
    group's first row; a collision (never seen) falls back to sorting the rows' bytes.
    """
    v = np.ascontiguousarray(values, dtype=np.float64)
    P, k = v.shape
    if k == 0 or P == 0:
        return np.zeros(P, np.int64)
    bits = v.view(np.uint64)
    if k <= _ROW_HASH.size:
        h = (bits * _ROW_HASH[:k]).sum(axis=1, dtype=np.uint64)
        _, first, labels = np.unique(h, return_index=True, return_inverse=True)
        if np.array_equal(bits, bits[first[labels]]):
            return labels.astype(np.int64).reshape(P)
    rows = v.view(np.dtype((np.void, 8 * k))).ravel()
    return np.unique(rows, return_inverse=True)[1].astype(np.int64).reshape(P)


def _memo_base(score, moving) -> tuple[np.ndarray, np.ndarray] | None:
    """:func:`base_parts` of ``score.body`` for this ``moving`` hint (memoized on the body:
    :meth:`BodyModel.base_split`); None with ``score.engine.base_cache`` off or no hint."""
    if not score.engine.base_cache or moving is None:
        return None
    return score.body.base_split(moving)


def _base_keys(poses: np.ndarray, labels: np.ndarray, key_dofs: np.ndarray) -> list:
    """The base key (bytes of the key DOFs' values) of every group label 0..G-1 (from its first pose)."""
    first = np.unique(labels, return_index=True)[1]
    return [r.tobytes() for r in np.ascontiguousarray(poses[first][:, key_dofs])]


def base_parts(body: BodyModel, moving) -> tuple[np.ndarray, np.ndarray] | None:
    """(base parts (A,), base key DOFs (k,)) of a batch moving the DOFs ``moving``, or None.

    When every moving DOF belongs to one limb group of the skeleton's hierarchy, the parts no DOF
    of that group moves (the torso, the other limb groups) are the base: the hierarchical
    sampler keeps their DOFs through all the group's pipelines, so their bit rows can be kept
    per distinct value of the DOFs they depend on (the key; :class:`pfmocap.observe.silhouette.
    BaseCache`). None when the moving DOFs span groups or the torso, or nothing would be left.
    """
    sk = body.skeleton
    h = getattr(sk, "hierarchy", None)
    if h is None or moving is None:
        return None
    parts = dict(sk.partitions)
    mv = np.asarray(moving, np.int64)
    dp = body.dof_parts
    for g in h.limb_groups:
        names = [s for limb in g for s in limb if s in parts]
        if not names:
            continue
        gd = np.concatenate([np.asarray(parts[s], np.int64) for s in names])
        if np.all(np.isin(mv, gd)):
            base = ~np.any(dp[gd], axis=0)
            key = np.flatnonzero(np.any(dp[:, base], axis=1))
            if not base.any() or np.isin(key, mv).any():
                return None
            return np.flatnonzero(base), key
    return None


class SilhouetteScore:
    """``score_fn`` for one frame: silhouette XOR error summed over cameras.

    Parameters
    ----------
    body : BodyModel
    cams : CameraArrays
        The C cameras at full resolution, in the model (z-up) frame.
    obs : ObservationFrame
        The frame's prepared foreground / blocking masks.
    chunk : int
        Poses per kernel call (bounds the (chunk, V, 3) vertex buffer).
    engine : EngineConfig
        Device, incremental rendering, coarse torso layers (default: ``EngineConfig()``).
    coarse_obs : ObservationFrame, optional
        The same frame downsampled further (coarse-to-fine): layers whose moving DOFs are all
        ``torso_dofs`` are scored on it. None: every layer on ``obs``.
    torso_dofs : (k,) int, optional
        The DOFs of the torso stage (:func:`torso_dofs`).
    torso_body : BodyModel, optional
        The body whose mesh scores the torso layers (``engine.torso_mesh = "low"``: the
        ``low_detail`` mesh, an approximation); None: ``body`` everywhere.

    Accepts the sampler's ``moving`` hint (:data:`pfmocap.sampling.state.ScoreFn`): when the
    moving DOFs leave some body parts in place, the poses are grouped by the values of the
    DOFs those parts depend on and the static parts are rendered once per group
    (:func:`pfmocap.observe.silhouette.silhouette_errors_incremental`, exactly the full
    render's errors); with ``engine.base_cache``, the parts outside the moving DOFs' limb group
    (:func:`base_parts`) are rendered once per distinct value of their DOFs in this score's
    lifetime (one frame) and kept (:func:`pfmocap.observe.silhouette.silhouette_errors_based`,
    exactly the same errors); layers that move only torso DOFs are scored on ``coarse_obs`` with
    ``torso_body``.
    """

    accepts_moving = True

    def __init__(self, body: BodyModel, cams: CameraArrays, obs: ObservationFrame,
                 chunk: int = 4096, near: float | None = None, engine=None,
                 coarse_obs: ObservationFrame | None = None, torso_dofs=None,
                 torso_body: BodyModel | None = None):
        from pfmocap.tracking.config import EngineConfig

        self.body = body
        self.torso_body = torso_body
        self.cams = cams
        self.obs = obs
        self.chunk = int(chunk)
        self.near = near
        self.engine = EngineConfig() if engine is None else engine
        if coarse_obs is not None and coarse_obs.scale <= obs.scale:
            coarse_obs = None
        self.coarse_obs = coarse_obs
        self.torso_dofs = None if torso_dofs is None else np.asarray(torso_dofs, np.int64)
        self.calls = 0
        self.evaluations = 0
        self.incremental_calls = 0
        #: seconds in this score: ``fk`` (FK + posed vertices), ``render`` (projection, spans, counts),
        #: the latter split into ``render_full`` (batches rendering every part: torso, all-DOF and
        #: GPU batches) and ``render_limbs`` (incremental batches: limb layers)
        self.seconds = {"fk": 0.0, "render": 0.0, "render_full": 0.0, "render_limbs": 0.0}
        self._gpu = None
        self._buffers: dict[int, np.ndarray] = {}
        self.base_cache = BaseCache()
        self._torso: dict[bytes, bool] = {}

    def is_torso_layer(self, moving) -> bool:
        """Whether a batch with this ``moving`` hint moves only torso DOFs (memoized per hint)."""
        if moving is None or self.torso_dofs is None:
            return False
        k = np.asarray(moving, np.int64).tobytes()
        t = self._torso.get(k)
        if t is None:
            t = self._torso[k] = bool(np.all(np.isin(moving, self.torso_dofs)))
        return t

    def observation_for(self, moving) -> ObservationFrame:
        """The observation a batch with this ``moving`` hint is scored on (coarse for torso layers)."""
        if self.coarse_obs is None or not self.is_torso_layer(moving):
            return self.obs
        return self.coarse_obs

    def body_for(self, moving) -> BodyModel:
        """The body (mesh) a batch with this ``moving`` hint is scored with (``torso_body`` for torso layers)."""
        if self.torso_body is None or not self.is_torso_layer(moving):
            return self.body
        return self.torso_body

    def _base(self, moving) -> tuple[np.ndarray, np.ndarray] | None:
        """:func:`base_parts` of this ``moving`` hint (memoized), None with ``engine.base_cache`` off."""
        return _memo_base(self, moving)

    def _groups(self, poses: np.ndarray, moving) -> tuple[np.ndarray, np.ndarray] | None:
        """(moving parts, group labels) for the incremental path, or None (render everything)."""
        return incremental_groups(self.body, self.engine, poses, moving)

    def per_camera(self, poses: np.ndarray, moving=None) -> np.ndarray:
        """(P, D) poses -> (P, C) int64 errors (``moving``: see the class docstring)."""
        poses = check_array("poses", poses, (None, self.body.skeleton.n_dofs), "f")
        obs = self.observation_for(moving)
        out = np.empty((poses.shape[0], self.cams.n), np.int64)
        kw = {} if self.near is None else {"near": self.near}
        body = self.body_for(moving)
        if self.engine.device == "cuda":
            t0 = time.perf_counter()
            out[:] = self._gpu_errors(poses, obs, body)
            self.seconds["render_full"] += time.perf_counter() - t0
        else:
            for s in range(0, poses.shape[0], self.chunk):
                p = poses[s:s + self.chunk]
                grp = self._groups(p, moving)
                t0 = time.perf_counter()
                # into the kept buffer; in incremental batches only the moving parts of the poses
                # that are not their group's representative (the kernels read no other rows)
                part = _partial_posing(grp, len(p))
                wv = posed_vertices(body.mesh, body.transforms(p, part), out=self._buffer(body.mesh.n_vertices, len(p)),
                                    partial=part)
                t1 = time.perf_counter()
                if grp is None:
                    out[s:s + self.chunk] = silhouette_errors(wv, body.mesh.part_ranges, self.cams, obs,
                                                              topology=body.topology, **kw)
                elif (bp := self._base(moving)) is not None:
                    self.incremental_calls += 1
                    keys = _base_keys(p, grp[1], bp[1])
                    # obs and body live as long as this score (and its cache): their ids are unique
                    sig = (tuple(bp[0].tolist()), tuple(bp[1].tolist()), id(obs), id(body))
                    out[s:s + self.chunk] = silhouette_errors_based(
                        wv, body.mesh.part_ranges, self.cams, obs, bp[0], grp[0], grp[1], keys,
                        self.base_cache, sig, topology=body.topology, **kw)
                else:
                    self.incremental_calls += 1
                    out[s:s + self.chunk] = silhouette_errors_incremental(
                        wv, body.mesh.part_ranges, self.cams, obs, grp[0], grp[1],
                        topology=body.topology, **kw)
                dt = time.perf_counter() - t1
                self.seconds["fk"] += t1 - t0
                self.seconds["render"] += dt
                self.seconds["render_full" if grp is None else "render_limbs"] += dt
        self.calls += 1
        self.evaluations += poses.shape[0]
        return out

    def _buffer(self, V: int, n: int) -> np.ndarray:
        """(n, V, 3) float64 scratch of this score for a mesh of V vertices, kept between calls
        (posing into fresh arrays costs page faults every batch; measured ~7 ms per 143-pose
        batch on the shared machine, more than the posing itself)."""
        buf = self._buffers.get(V)
        if buf is None or buf.shape[0] < n:
            buf = self._buffers[V] = np.empty((max(n, 1), V, 3))
        return buf[:n]

    def _gpu_errors(self, poses: np.ndarray, obs: ObservationFrame, body: BodyModel) -> np.ndarray:
        from pfmocap.observe.silhouette import DEFAULT_NEAR
        from pfmocap.tracking.gpu import CudaLikelihood

        key = (obs.scale, id(body))
        if self._gpu is None:
            self._gpu = {}
        g = self._gpu.get(key)
        if g is None:
            g = self._gpu[key] = CudaLikelihood(body, self.cams.scaled(obs.scale),
                                                DEFAULT_NEAR if self.near is None else self.near)
        g.set_observation(obs)
        return g.errors(poses)

    def __call__(self, poses: np.ndarray, moving=None) -> np.ndarray:
        """(P, D) poses -> (P,) float errors (pixels, summed over cameras)."""
        return self.per_camera(poses, moving).sum(axis=1).astype(np.float64)


class PostureAnchor:
    """``score_fn`` of the first frame: silhouette error + a posture prior from init_joints.csv.

    The clicked joints are an observation of the first frame, noisy by a few centimetres. Where
    the silhouettes are ambiguous (an arm in front of the torso or behind a table) they keep the
    posture: every known joint's position RELATIVE TO THE PELVIS that is more than ``free_m``
    from the clicked one costs ``weight`` x |F & B| (the frame's foreground pixels that count)
    per metre beyond. The root position stays free, so an initial pose that is off as a whole
    is still found by the silhouettes alone.

    Parameters
    ----------
    score : SilhouetteScore
    joints : (15, 3) float
        Clicked joints in the model frame; NaN rows are unknown. Needs the pelvis.
    weight : float
        Penalty per metre beyond ``free_m``, as a fraction of the frame's foreground area.
    free_m : float
    """

    def __init__(self, score: SilhouetteScore, joints: np.ndarray, weight: float, free_m: float):
        j = check_array("joints", joints, (15, 3), "f")
        if not np.all(np.isfinite(j[0])):
            raise ValueError("PostureAnchor needs the pelvis among the joints")
        self.score = score
        self.known = np.flatnonzero(np.all(np.isfinite(j), axis=1)[1:]) + 1
        self.rel = j[self.known] - j[0]
        self.free_m = float(free_m)
        self.px_per_m = float(weight) * float(np.sum(score.obs.count_fb))

    def penalty(self, poses: np.ndarray) -> np.ndarray:
        """(P, D) poses -> (P,) prior cost in pixels."""
        J = self.score.body.joints(poses)
        d = np.linalg.norm(J[:, self.known] - J[:, :1] - self.rel, axis=2)
        return self.px_per_m * np.maximum(d - self.free_m, 0.0).sum(axis=1)

    @property
    def accepts_moving(self) -> bool:
        """Whether the wrapped score takes the sampler's ``moving`` hint (passed on)."""
        return bool(getattr(self.score, "accepts_moving", False))

    @property
    def term_weights(self):
        """The wrapped score's ``term_weights`` (the prior is added to the shape term, column 0)."""
        return getattr(self.score, "term_weights", None)

    def __call__(self, poses: np.ndarray, moving=None) -> np.ndarray:
        """(P, D) poses -> (P,) float errors (pixels; the prior scaled to the observation used),
        or (P, K) terms with the prior in column 0."""
        if self.accepts_moving:
            s = self.score.observation_for(moving).scale / self.score.obs.scale
            e = np.array(self.score(poses, moving), dtype=np.float64)
        else:
            s = 1.0
            e = np.array(self.score(poses), dtype=np.float64)
        pen = self.penalty(poses) / (s * s)
        if e.ndim == 2:
            e[:, 0] += pen
            return e
        return e + pen


def torso_dofs(skeleton: Skeleton) -> np.ndarray:
    """(k,) int: the DOFs the hierarchical torso stage moves (the hierarchy's torso partitions
    and any DOF no partition covers), sorted."""
    parts = dict(skeleton.partitions)
    covered = np.zeros(skeleton.n_dofs, bool)
    for idx in parts.values():
        covered[idx] = True
    torso = [np.asarray(parts[p], np.int64) for p in skeleton.hierarchy.torso if p in parts]
    return np.union1d(np.concatenate(torso) if torso else np.zeros(0, np.int64), np.flatnonzero(~covered))


class AppearanceScore:
    """``score_fn`` for one frame with appearance: two error terms per pose (paper eq. 2).

    Column 0 is the silhouette error e_S (pixels summed over cameras), column 1 the appearance
    error ``COUNT(OR_q M_q AND F AND B) - c_A`` (person-coloured counted pixels that no
    consistent part covers), whose NORM over a particle set is ``1 - NORM(c_A)``. With
    ``term_weights = (alpha, beta)`` the sampler's weighting is exactly eq. 2,
    ``alpha (1 - NORM(e_S)) + beta NORM(c_A)`` (``pfmocap.sampling.weights.combined_fitness``).

    Accepts the sampler's ``moving`` hint as :class:`SilhouetteScore` does: when the moving DOFs
    leave some parts in place, the static parts are rendered once per group of poses
    (:func:`pfmocap.observe.appearance.appearance_errors_incremental`, exactly the full render's
    terms); with ``engine.base_cache``, the parts outside the moving DOFs' limb group
    (:func:`base_parts`) are rendered once per distinct value of their DOFs in this score's
    lifetime and kept (:func:`pfmocap.observe.appearance.appearance_errors_based`, exactly the
    same terms). Always on the frame's own scale (no coarse torso layers). ``engine.device =
    "cuda"``: the whole chain on the GPU (``pfmocap.tracking.gpu.CudaLikelihood.terms``, every
    part per pose, the same integers).

    Parameters
    ----------
    body : BodyModel; cams : CameraArrays (full resolution, model frame);
    frame : pfmocap.observe.appearance.AppearanceFrame of this frame;
    alpha, beta : the weights of the shape and the appearance term.
    engine : EngineConfig (``incremental``, ``max_group_fraction``, ``base_cache``; default
        ``EngineConfig()``).
    """

    accepts_moving = True

    def __init__(self, body: BodyModel, cams: CameraArrays, frame, alpha: float = 0.7, beta: float = 0.3,
                 chunk: int = 4096, near: float | None = None, engine=None):
        from pfmocap.tracking.config import EngineConfig

        self.body = body
        self.cams = cams
        self.frame = frame
        self.obs = frame.obs
        self.term_weights = (float(alpha), float(beta))
        self.chunk = int(chunk)
        self.near = near
        self.engine = EngineConfig() if engine is None else engine
        self.calls = 0
        self.evaluations = 0
        self.incremental_calls = 0
        #: seconds in this score: ``fk`` (FK + posed vertices), ``render`` (spans, e_S, c_A), the
        #: latter split into ``render_full`` (every part rendered) and ``render_limbs`` (incremental)
        self.seconds = {"fk": 0.0, "render": 0.0, "render_full": 0.0, "render_limbs": 0.0}
        self._buffer_wv: np.ndarray | None = None
        self.base_cache = BaseCache(planes=2)
        self._gpu = None

    def observation_for(self, moving) -> ObservationFrame:
        """The silhouette observation every batch is scored on (this score has no coarse layers)."""
        return self.obs

    def _buffer(self, n: int) -> np.ndarray:
        buf = self._buffer_wv
        if buf is None or buf.shape[0] < n:
            buf = self._buffer_wv = np.empty((max(n, 1), self.body.mesh.n_vertices, 3))
        return buf[:n]

    def terms_per_camera(self, poses: np.ndarray, moving=None) -> np.ndarray:
        """(P, D) poses -> (P, C, 2) int64 [e_S, c_A] per camera (``moving``: see the class docstring)."""
        from pfmocap.observe.appearance import (
            appearance_errors,
            appearance_errors_based,
            appearance_errors_incremental,
        )

        poses = check_array("poses", poses, (None, self.body.skeleton.n_dofs), "f")
        out = np.empty((poses.shape[0], self.cams.n, 2), np.int64)
        kw = {} if self.near is None else {"near": self.near}
        pr = self.body.mesh.part_ranges
        if self.engine.device == "cuda":
            t0 = time.perf_counter()
            out[:] = self._gpu_terms(poses)
            dt = time.perf_counter() - t0
            self.seconds["render"] += dt
            self.seconds["render_full"] += dt
            self.calls += 1
            self.evaluations += poses.shape[0]
            return out
        for s in range(0, poses.shape[0], self.chunk):
            p = poses[s:s + self.chunk]
            grp = incremental_groups(self.body, self.engine, p, moving)
            t0 = time.perf_counter()
            part = _partial_posing(grp, len(p))
            wv = posed_vertices(self.body.mesh, self.body.transforms(p, part), out=self._buffer(len(p)),
                                partial=part)
            t1 = time.perf_counter()
            if grp is None:
                out[s:s + self.chunk] = appearance_errors(wv, pr, self.cams, self.frame, topology=self.body.topology,
                                                          **kw)
            elif (bp := _memo_base(self, moving)) is not None:
                self.incremental_calls += 1
                # the frame and body live as long as this score (and its cache): their ids are unique
                sig = (tuple(bp[0].tolist()), tuple(bp[1].tolist()), id(self.frame), id(self.body))
                out[s:s + self.chunk] = appearance_errors_based(
                    wv, pr, self.cams, self.frame, bp[0], grp[0], grp[1], _base_keys(p, grp[1], bp[1]),
                    self.base_cache, sig, topology=self.body.topology, **kw)
            else:
                self.incremental_calls += 1
                out[s:s + self.chunk] = appearance_errors_incremental(wv, pr, self.cams, self.frame, grp[0], grp[1],
                                                                      topology=self.body.topology, **kw)
            dt = time.perf_counter() - t1
            self.seconds["fk"] += t1 - t0
            self.seconds["render"] += dt
            self.seconds["render_full" if grp is None else "render_limbs"] += dt
        self.calls += 1
        self.evaluations += poses.shape[0]
        return out

    def _gpu_terms(self, poses: np.ndarray) -> np.ndarray:
        """(P, C, 2) [e_S, c_A] on the CUDA device (``engine.device = "cuda"``; the whole chain,
        every part per pose: equal to the CPU kernels' terms)."""
        from pfmocap.observe.silhouette import DEFAULT_NEAR
        from pfmocap.tracking.gpu import CudaLikelihood

        if self._gpu is None:
            self._gpu = CudaLikelihood(self.body, self.cams.scaled(self.obs.scale),
                                       DEFAULT_NEAR if self.near is None else self.near)
        self._gpu.set_appearance(self.frame)
        return self._gpu.terms(poses)

    def per_camera(self, poses: np.ndarray, moving=None) -> np.ndarray:
        """(P, D) poses -> (P, C) int64 silhouette errors (as :class:`SilhouetteScore`)."""
        return self.terms_per_camera(poses, moving)[..., 0]

    def __call__(self, poses: np.ndarray, moving=None) -> np.ndarray:
        """(P, D) poses -> (P, 2) float [e_S, appearance error] summed over cameras."""
        t = self.terms_per_camera(poses, moving).sum(axis=1)
        out = np.empty((t.shape[0], 2))
        out[:, 0] = t[:, 0]
        out[:, 1] = float(self.frame.count_a.sum()) - t[:, 1]
        return out


class KeypointTerm:
    """``score_fn`` with a keypoint term: silhouette error + distance to the detector's 2D joints.

    The same 2D joints as the health measure (:meth:`pfmocap.tracking.initialize.DetectedJoints.
    joints_2d`): each pose's 15 joints are projected into every camera; per camera and
    confident joint (not the head, whose detector joint is extrapolated) the distance divided by
    the person's height in that image, truncated at ``cap`` (a wrong detection costs at most
    that), averaged; the mean costs ``weight`` x |F & B| (the frame's foreground pixels that
    count), so it is in the silhouette error's unit. ``weight = 0`` is the silhouettes alone.

    On an :class:`AppearanceScore` (terms [e_S, appearance error], ``term_weights = (alpha,
    beta)``) ``"add"`` adds the keypoint cost to e_S and keeps the weights; ``"terms"`` appends
    it as a third term weighed ``alpha x weight``.

    Parameters
    ----------
    score : SilhouetteScore or AppearanceScore
    cams : CameraArrays, model frame
    uv : (C, 15, 2) detected joints (pixels), conf : (C, 15) their confidence
    weight, cap, min_confidence : float
    combine : ``"add"`` (the term added to the silhouette error, as above) or ``"terms"``: the
        score returns the two terms [e_S, keypoint distance] (P, 2) with ``term_weights =
        (1, weight)``, weighed like the paper's eq. 2 (each term min-max normalized)
    head : whether the head joint (the detector's extrapolated head top) counts
    """

    def __init__(self, score: SilhouetteScore, cams: CameraArrays, uv: np.ndarray, conf: np.ndarray,
                 weight: float, cap: float = 0.1, min_confidence: float = 0.5, combine: str = "add",
                 head: bool = False):
        from pfmocap.io.joints import JOINT_NAMES

        self.score = score
        self.body = score.body
        self.obs = score.obs
        self.cams = cams
        uv = check_array("uv", uv, (cams.n, 15, 2), "f")
        conf = check_array("conf", conf, (cams.n, 15), "f")
        ok = (conf >= min_confidence) & np.all(np.isfinite(uv), axis=2)
        if not head:
            ok &= np.array([n != "head" for n in JOINT_NAMES])[None]
        h = np.array([np.ptp(uv[c, ok[c], 1]) if ok[c].sum() >= 4 else 0.0 for c in range(cams.n)])
        ok &= (h > 0)[:, None]
        self.ok = ok
        self.uv = np.where(ok[..., None], uv, 0.0)
        self.inv_h = np.where(h > 0, 1.0 / np.maximum(h, 1e-9), 0.0)
        self.cap = float(cap)
        self.combine = combine
        base = getattr(score, "term_weights", None)  # the appearance score's (alpha, beta)
        self.terms = base is not None
        if combine == "terms":
            self.term_weights = (*(base or (1.0,)), float(weight) * (base[0] if base else 1.0))
            self.px = 1.0
        elif combine == "add":
            self.px = float(weight) * float(np.sum(score.obs.count_fb))
            if base is not None:
                self.term_weights = tuple(base)
        else:
            raise ValueError(f"combine must be 'add' or 'terms', got {combine!r}")

    def penalty(self, poses: np.ndarray) -> np.ndarray:
        """(P, D) poses -> (P,) keypoint cost in pixels."""
        from pfmocap.render.project import project_points

        if not self.ok.any():
            return np.zeros(len(poses))
        J = self.body.joints(poses)
        proj, _ = project_points(J, self.cams)  # (P, C, 15, 2)
        d = np.linalg.norm(proj - self.uv[None], axis=3) * self.inv_h[None, :, None]
        d = np.minimum(np.nan_to_num(d, nan=self.cap), self.cap)
        return self.px * (d * self.ok[None]).sum(axis=(1, 2)) / self.ok.sum()

    accepts_moving = True

    @property
    def seconds(self) -> dict:
        """The silhouette score's stage seconds (``fk``, ``render``)."""
        return self.score.seconds

    def observation_for(self, moving):
        return self.score.observation_for(moving)

    def __call__(self, poses: np.ndarray, moving=None) -> np.ndarray:
        """(P, D) poses -> (P,) float errors (pixels; ``moving``: the sampler's hint, passed on;
        on a coarse observation the term is scaled like its pixel counts)."""
        if self.combine == "terms":
            return np.column_stack([self.score(poses, moving), self.penalty(poses)])
        s = self.score.observation_for(moving).scale / self.score.obs.scale
        e = self.score(poses, moving)
        if self.terms:  # [e_S, appearance error]: the keypoint cost joins e_S
            e = np.array(e, float)
            e[:, 0] += self.penalty(poses) / (s * s)
            return e
        return e + self.penalty(poses) / (s * s)


def make_score(body: BodyModel, cams: CameraArrays, obs: FrameObservation,
               config: TrackConfig):
    """The score of one frame: ``score_fn(poses (P, D)) -> errors (P,)`` (the tracker's likelihood).

    With an appearance layer (``config.observation`` ``appearance`` or ``full``) and a learned
    appearance model, the score returns the two terms [e_S, appearance error] with
    ``term_weights = (alpha, beta)`` (eq. 2); otherwise the silhouette error alone, on the
    frame's layered silhouette observation (``obs.silhouette``: no blocking for ``shape``).

    Parameters
    ----------
    body : BodyModel
    cams : CameraArrays, full resolution, model frame
    obs : FrameObservation, the frame's observation (built once per frame)
    config : TrackConfig (``chunk``, ``likelihood``, ``appearance``; ``engine``: incremental
        rendering and the device (both scores), the coarse torso layers at ``engine.torso_scale``
        (the silhouette score only: the two-term appearance score stays at the likelihood's
        scale); ``keypoints``)

    With ``keypoints.weight > 0`` and the frame's detector joints (``obs.keypoints``), the
    silhouette error gets the keypoint term (:class:`KeypointTerm`, also on the appearance score).
    """
    near = config.likelihood.near
    frame = obs.appearance
    kp = config.keypoints
    if kp.weight == "auto":
        raise ConfigError('keypoints.weight "auto" is resolved by the Tracker (KeypointConfig.resolved); '
                          'make_score needs a number')
    if frame is not None:
        a = config.appearance
        score = AppearanceScore(body, cams, frame, a.alpha, a.beta, config.chunk, near=near, engine=config.engine)
        found = obs.keypoints if kp.weight > 0 else None
        if found is None:
            return score
        return KeypointTerm(score, cams, found[0], found[1], kp.weight, kp.cap, config.init.min_confidence,
                            combine=kp.combine, head=kp.head)
    eng = config.engine
    coarse = obs.silhouette_at(eng.torso_scale) if eng.torso_scale > config.likelihood.scale else None
    sil = SilhouetteScore(body, cams, obs.silhouette, config.chunk, near=near,
                          engine=eng, coarse_obs=coarse, torso_dofs=torso_dofs(body.skeleton),
                          torso_body=body.low_detail if eng.torso_mesh == "low" else None)
    if kp.weight > 0:
        found = obs.keypoints
        if found is not None:
            return KeypointTerm(sil, cams, found[0], found[1], kp.weight, kp.cap, config.init.min_confidence,
                                combine=kp.combine, head=kp.head)
    return sil


#: ``factory(body, cams, obs, config) -> score_fn``: what ``Tracker(score_factory=...)`` accepts.
ScoreFactory = Callable[[BodyModel, CameraArrays, "FrameObservation", "TrackConfig"], Callable]
