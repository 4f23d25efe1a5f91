"""Names of the plausibility gates of :mod:`pfmocap.tracking.preflight` (``--accept GATE``).

Kept apart so that the command line can list them without importing the tracker.
"""

GATES: tuple[str, ...] = ("colour", "foreground", "image-size", "init-residual")

#: The smallest image side (px) the silhouette likelihood can use (gate ``image-size``).
MIN_IMAGE_PX = 16
