"""Writing mp4 videos (the one place that names the codec): :class:`VideoWriter`.

OpenCV's ``mp4v`` (MPEG-4 part 2) in an ``.mp4`` container: the codec every OpenCV wheel
writes without extra libraries, and that players (VLC, browsers via ffmpeg, QuickTime) and
``cv2.VideoCapture`` read. The file is written under a temporary name and renamed when
closed, so an interrupted run never leaves a truncated video under the final name. MPEG-4
needs even sizes: an odd width or height gets one black column / row at the right / bottom.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Self

import numpy as np

from pfmocap.errors import PfmocapError, check_array

FOURCC = "mp4v"


class VideoWriter:
    """An mp4 file written frame by frame; size from the first frame.

    Use as a context manager::

        with VideoWriter(path, fps=60.0) as vw:
            for img in images:      # (H, W, 3) uint8 BGR, all the same size
                vw.write(img)
    """

    def __init__(self, path: str | Path, fps: float):
        self.path = Path(path)
        if not fps > 0:
            raise PfmocapError(f"{self.path}: video frame rate must be > 0, got {fps!r}")
        self.fps = float(fps)
        self.frames = 0
        self.size: tuple[int, int] | None = None  # (width, height) written (even)
        self._tmp = self.path.with_name(f".{self.path.stem}.{os.getpid()}.tmp{self.path.suffix}")
        self._vw = None

    def write(self, image) -> None:
        """Append one (H, W, 3) uint8 BGR frame (every frame the size of the first)."""
        import cv2

        img = check_array("image", image, (None, None, 3), "u")
        h, w = img.shape[:2]
        if h % 2 or w % 2:  # MPEG-4 wants even sizes: pad, never crop
            img = np.pad(img, ((0, h % 2), (0, w % 2), (0, 0)))
            h, w = img.shape[:2]
        if self._vw is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._vw = cv2.VideoWriter(str(self._tmp), cv2.VideoWriter_fourcc(*FOURCC), self.fps, (w, h))
            if not self._vw.isOpened():
                self._vw = None
                raise PfmocapError(f"{self.path}: cannot write an {FOURCC} video (OpenCV without a video backend?)")
            self.size = (w, h)
        elif (w, h) != self.size:
            raise PfmocapError(f"{self.path}: frame {self.frames} is {w}x{h}, the video is "
                               f"{self.size[0]}x{self.size[1]}")
        self._vw.write(np.ascontiguousarray(img, np.uint8))
        self.frames += 1

    def close(self) -> None:
        """Finish the file and move it to its final name (nothing is written without frames)."""
        if self._vw is not None:
            self._vw.release()
            self._vw = None
            os.replace(self._tmp, self.path)

    def abort(self) -> None:
        """Drop the partial file."""
        if self._vw is not None:
            self._vw.release()
            self._vw = None
        self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


__all__ = ["FOURCC", "VideoWriter"]
