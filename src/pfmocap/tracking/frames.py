"""Coordinate frames and per-frame observations of a session, as the tracker sees them.

The body model is z-up. A session whose world ``up`` is another axis is tracked in a
*model frame* ``X_m = A X_w`` with ``A`` a rotation taking the world up axis to +z; cameras
are re-expressed there (``R' = R A^T``) and joints are rotated back on output.
"""

from __future__ import annotations

import numpy as np

from pfmocap.errors import SessionError
from pfmocap.observe.blocking import BlockingLayer
from pfmocap.observe.segment import SegmentConfig, Segmenter
from pfmocap.render.project import CameraArrays

_UP = {"x": (0, 1.0), "y": (1, 1.0), "z": (2, 1.0), "-x": (0, -1.0), "-y": (1, -1.0), "-z": (2, -1.0)}


def world_to_model(up: str) -> np.ndarray:
    """(3, 3) rotation ``A`` with ``A @ up_world = (0, 0, 1)`` (identity for ``"z"``)."""
    if up not in _UP:
        raise SessionError(f"unknown up axis {up!r}; expected one of {sorted(_UP)}")
    axis, sign = _UP[up]
    # cyclic permutation bringing `axis` to z, then a 180 deg turn about x for negative axes
    perm = {0: [1, 2, 0], 1: [2, 0, 1], 2: [0, 1, 2]}[axis]
    A = np.eye(3)[perm]
    if sign < 0:
        A = np.diag([1.0, -1.0, -1.0]) @ A
    return A


def model_cameras(rig, A: np.ndarray) -> CameraArrays:
    """The rig's cameras as stacked arrays in the model frame (``R' = R A^T``)."""
    ca = CameraArrays.from_rig(rig)
    return CameraArrays(ca.K, ca.dist, ca.R @ A.T, ca.t, ca.size, ca.names)


class ObservationSource:
    """Foreground masks and the blocking layer of every frame of a session.

    ``masks = "segment"``: background subtraction (cached under the session's mask cache);
    ``"groundtruth"``: the session's ``groundtruth/masks`` (synthetic sessions, ablations).
    """

    def __init__(self, session, masks: str = "segment", segment: SegmentConfig | None = None):
        self.session = session
        self.kind = masks
        if masks == "groundtruth" and not session.has_gt_masks:
            raise SessionError("masks = 'groundtruth' but the session has no groundtruth/masks",
                               session.root)
        self.segmenter = Segmenter(session, segment or SegmentConfig()) if masks == "segment" else None
        sizes = np.array([session.image_size(c) for c in session.camera_names])
        regions = [(r.camera, r.polygon) for r in session.occluders]
        self.blocking = BlockingLayer.static(session.camera_names, sizes, regions)

    def foreground(self, frame: int) -> np.ndarray:
        """(C, H, W) bool foreground masks of ``frame`` (padded to the largest camera)."""
        if self.segmenter is not None:
            return self.segmenter.frame_masks(frame)
        block = self.blocking.mask
        out = np.zeros(block.shape, bool)
        for c, cam in enumerate(self.session.camera_names):
            m = self.session.read_gt_mask(cam, frame)
            if m is None:
                raise SessionError(f"camera {cam}, frame {frame}: ground-truth mask missing",
                                   self.session.root)
            out[c, :m.shape[0], :m.shape[1]] = m
        return out
