"""Small array helpers shared by every stage (no pfmocap imports: any module may use them)."""

from __future__ import annotations

import numpy as np

__all__ = ["readonly"]


def readonly(a, dtype=None, copy: bool = True) -> np.ndarray:
    """``a`` as a read-only ndarray, so frozen records cannot be changed through their arrays.

    ``copy=True`` (default) freezes a private copy and leaves the caller's array writable;
    ``copy=False`` freezes ``a`` itself when it already is an ndarray of ``dtype`` (use it only
    for arrays nobody else holds).
    """
    out = np.array(a, dtype=dtype, copy=True if copy else None)
    out.setflags(write=False)
    return out
