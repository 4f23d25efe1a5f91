"""Observe stage: foreground masks, the blocking layer and the silhouette likelihood.

- ``segment``: background subtraction (+ shadow suppression, clean-up) -> foreground masks.
- ``person``: the MediaPipe person detector: 33 body landmarks + the person mask per image, cached.
- ``blocking``: occluder polygons (and later dynamic layers) -> I_B, True = pixel counts.
- ``silhouette``: e_S = sum_c COUNT((I_P XOR I_F) AND I_B), exact reference and fast numba path.
"""

from pfmocap.observe.blocking import BlockingLayer, polygon_mask
from pfmocap.observe.person import (
                                     PersonConfig,
                                     PersonDetector,
                                     PersonObservation,
                                     detect_session,
                                     landmarks_to_joints,
)
from pfmocap.observe.segment import (
                                     BackgroundModel,
                                     SegmentConfig,
                                     Segmenter,
                                     estimate_background,
                                     segment_image,
                                     segment_session,
)
from pfmocap.observe.silhouette import (
                                     LikelihoodConfig,
                                     ObservationFrame,
                                     dense_errors,
                                     downsample_mask,
                                     silhouette_errors,
                                     silhouette_errors_naive,
                                     silhouette_errors_reference,
)

__all__ = [
                                     "BackgroundModel",
                                     "BlockingLayer",
                                     "LikelihoodConfig",
                                     "ObservationFrame",
                                     "PersonConfig",
                                     "PersonDetector",
                                     "PersonObservation",
                                     "SegmentConfig",
                                     "Segmenter",
                                     "dense_errors",
                                     "detect_session",
                                     "downsample_mask",
                                     "estimate_background",
                                     "landmarks_to_joints",
                                     "polygon_mask",
                                     "segment_image",
                                     "segment_session",
                                     "silhouette_errors",
                                     "silhouette_errors_naive",
                                     "silhouette_errors_reference",
]
