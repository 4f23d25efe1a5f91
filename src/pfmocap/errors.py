"""Typed errors raised at the boundary of pfmocap.

Every error says *what* went wrong and *where* (file, camera, frame) so that a user
never has to read a traceback from deep inside numpy.
"""

from __future__ import annotations

from pathlib import Path


class PfmocapError(Exception):
    """Base class of every error pfmocap raises on purpose."""


class SessionError(PfmocapError):
    """A session folder (or one of its files) is missing, malformed or inconsistent."""

    def __init__(self, message: str, path: str | Path | None = None):
        self.path = None if path is None else Path(path)
        super().__init__(f"{self.path}: {message}" if self.path is not None else message)


class CalibrationError(SessionError):
    """A calibration file or camera parameter is invalid."""


class ConfigError(PfmocapError):
    """A configuration file or value is invalid (unknown key, wrong type, out of range)."""


class CacheError(PfmocapError):
    """A cache folder is stale (and refused), unreadable or cannot be written."""


class OutputError(PfmocapError):
    """An output folder cannot be written or holds other work (resume refused)."""


class ShapeError(PfmocapError, ValueError):
    """An array argument has the wrong shape or dtype."""


def check_array(name: str, arr, shape: tuple, dtype_kind: str | None = None):
    """Check ``arr`` against a shape pattern and return it as an ndarray.

    ``shape`` holds ints (exact size), ``None`` (any size) or ``...`` as the first
    entry (any number of leading axes). ``dtype_kind`` is a string of allowed
    ``numpy.dtype.kind`` letters (e.g. ``"f"``, ``"iu"``, ``"b"``).
    """
    import numpy as np

    a = np.asarray(arr)
    pattern = tuple(shape)
    if pattern and pattern[0] is Ellipsis:
        tail = pattern[1:]
        ok = a.ndim >= len(tail) and all(
            s is None or s == d for s, d in zip(tail, a.shape[a.ndim - len(tail):])
        )
    else:
        ok = a.ndim == len(pattern) and all(s is None or s == d for s, d in zip(pattern, a.shape))
    if not ok:
        want = "(" + ", ".join("..." if s is Ellipsis else ("N" if s is None else str(s)) for s in pattern) + ")"
        raise ShapeError(f"{name}: expected shape {want}, got {a.shape}")
    if dtype_kind is not None and a.dtype.kind not in dtype_kind:
        raise ShapeError(f"{name}: expected dtype kind in {dtype_kind!r}, got {a.dtype}")
    return a
