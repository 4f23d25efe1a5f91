"""pfmocap._arrays.readonly: frozen copies (or frozen in place with copy=False)."""

from __future__ import annotations

import numpy as np
import pytest

from pfmocap._arrays import readonly


def test_readonly_copies_and_freezes():
    a = np.arange(4.0)
    r = readonly(a)
    assert not r.flags.writeable and a.flags.writeable
    assert not np.shares_memory(a, r)
    a[0] = 9.0
    assert r[0] == 0.0
    with pytest.raises(ValueError):
        r[1] = 1.0


def test_readonly_dtype_and_lists():
    r = readonly([[1, 2], [3, 4]], np.float64)
    assert r.dtype == np.float64 and r.shape == (2, 2) and not r.flags.writeable
    assert readonly((1, 2), np.int64).dtype == np.int64


def test_readonly_in_place():
    a = np.zeros(3)
    r = readonly(a, copy=False)
    assert r is a and not a.flags.writeable
    b = np.zeros(3, np.int32)
    c = readonly(b, np.float64, copy=False)  # a dtype change still has to copy
    assert c.dtype == np.float64 and b.flags.writeable and not c.flags.writeable
