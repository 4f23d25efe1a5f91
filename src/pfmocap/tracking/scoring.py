"""The bridge from poses to errors: FK -> posed mesh -> silhouette likelihood.

`sampling` sees only ``score_fn(poses (P, D)) -> errors (P,)``; this module builds that
function for one frame's observation from the body model and the cameras.

:func:`make_score` is the ONE place where a frame's score is put together (the tracker calls
it once per frame, through ``Tracker.score_factory``): to add a likelihood term (appearance,
...), give :class:`pfmocap.tracking.frames.FrameObservation` the frame data it needs and
combine the term here (or pass another factory of the same signature to the tracker).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from pfmocap.body.kinematics import forward_kinematics, joint_positions
from pfmocap.body.shape import BodySize
from pfmocap.body.skeleton import Skeleton
from pfmocap.body.surface import BodyMesh, build_mesh, posed_vertices
from pfmocap.cameras.arrays import CameraArrays
from pfmocap.errors import check_array
from pfmocap.observe.silhouette import ObservationFrame, silhouette_errors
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
    def build(cls, skeleton: Skeleton, size: BodySize) -> BodyModel:
        mesh = build_mesh(skeleton, size)
        return cls(skeleton, size, mesh,
                   PartTopology.build(mesh.triangles, mesh.part_ranges, mesh.n_vertices))

    def transforms(self, poses: np.ndarray) -> np.ndarray:
        """(P, D) poses -> (P, B, 4, 4) world bone transforms."""
        return forward_kinematics(self.skeleton, self.size, poses)

    def vertices(self, poses: np.ndarray) -> np.ndarray:
        """(P, D) poses -> (P, V, 3) world vertices."""
        return posed_vertices(self.mesh, self.transforms(poses))

    def joints(self, poses: np.ndarray) -> np.ndarray:
        """(P, D) poses -> (P, 15, 3) evaluation joints (model frame)."""
        return joint_positions(self.skeleton, self.size, self.transforms(poses))

    def masks(self, pose: np.ndarray, cams: CameraArrays) -> np.ndarray:
        """(D,) pose -> (C, H, W) bool silhouettes (the fast path's coverage rule)."""
        return render_masks(self.vertices(np.asarray(pose)[None]), self.mesh.part_ranges, cams,
                            topology=self.topology)[0]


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
    """

    def __init__(self, body: BodyModel, cams: CameraArrays, obs: ObservationFrame,
                 chunk: int = 4096, near: float | None = None):
        self.body = body
        self.cams = cams
        self.obs = obs
        self.chunk = int(chunk)
        self.near = near
        self.calls = 0
        self.evaluations = 0

    def per_camera(self, poses: np.ndarray) -> np.ndarray:
        """(P, D) poses -> (P, C) int64 errors."""
        poses = check_array("poses", poses, (None, self.body.skeleton.n_dofs), "f")
        out = np.empty((poses.shape[0], self.cams.n), np.int64)
        kw = {} if self.near is None else {"near": self.near}
        for s in range(0, poses.shape[0], self.chunk):
            wv = self.body.vertices(poses[s:s + self.chunk])
            out[s:s + self.chunk] = silhouette_errors(wv, self.body.mesh.part_ranges, self.cams,
                                                      self.obs, topology=self.body.topology, **kw)
        self.calls += 1
        self.evaluations += poses.shape[0]
        return out

    def __call__(self, poses: np.ndarray) -> np.ndarray:
        """(P, D) poses -> (P,) float errors (pixels, summed over cameras)."""
        return self.per_camera(poses).sum(axis=1).astype(np.float64)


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

    def __call__(self, poses: np.ndarray) -> np.ndarray:
        """(P, D) poses -> (P,) float errors (pixels)."""
        return self.score(poses) + self.penalty(poses)


def make_score(body: BodyModel, cams: CameraArrays, obs: FrameObservation,
               config: TrackConfig) -> SilhouetteScore:
    """The score of one frame: ``score_fn(poses (P, D)) -> errors (P,)`` (the tracker's likelihood).

    Parameters
    ----------
    body : BodyModel
    cams : CameraArrays, full resolution, model frame
    obs : FrameObservation, the frame's observation (built once per frame)
    config : TrackConfig (``chunk``, ``likelihood``)
    """
    return SilhouetteScore(body, cams, obs.silhouette, config.chunk, near=config.likelihood.near)


#: ``factory(body, cams, obs, config) -> score_fn``: what ``Tracker(score_factory=...)`` accepts.
ScoreFactory = Callable[[BodyModel, CameraArrays, "FrameObservation", "TrackConfig"], Callable]
