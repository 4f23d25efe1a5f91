"""Blocking layer: occluder polygons unset (cv2.fillPoly), dynamic layers ANDed in."""

import cv2
import numpy as np
import pytest

from pfmocap.errors import ShapeError
from pfmocap.observe.blocking import BlockingLayer, polygon_mask


def test_static_layer_matches_fillpoly():
    sizes = [(40, 30), (50, 20)]
    tri = np.array([[2.0, 3.0], [30.0, 5.5], [12.25, 25.0]])
    box = np.array([[10, 2], [20, 2], [20, 10], [10, 10]])
    bl = BlockingLayer.static(["a", "b"], sizes, [("a", tri), (1, box), ("a", box)])
    m = bl.mask
    assert m.shape == (2, 30, 50)
    want_a = np.zeros((30, 40), np.uint8)
    cv2.fillPoly(want_a, [np.round(tri * 16).astype(np.int32), box.astype(np.int32) * 16], 1, cv2.LINE_8, shift=4)
    np.testing.assert_array_equal(m[0, :30, :40], want_a == 0)
    assert not m[0, :, 40:].any()  # padding beyond camera a's width never counts
    want_b = np.ones((20, 50), bool)
    want_b[2:11, 10:21] = False
    np.testing.assert_array_equal(m[1, :20, :50], want_b)
    np.testing.assert_array_equal(polygon_mask((40, 30), [box]), ~BlockingLayer.static(["x"], [(40, 30)], [(0, box)]).mask[0])


def test_dynamic_layers_and_without():
    bl = BlockingLayer.static(["a"], [(8, 6)], [("a", np.array([[0, 0], [3, 0], [3, 3], [0, 3]]))])
    dyn = np.ones((1, 6, 8), bool)
    dyn[0, 4:, 5:] = False
    both = bl.with_dynamic(dyn, "person")
    np.testing.assert_array_equal(both.mask, bl.mask & dyn)
    assert both.mask.sum() < bl.mask.sum()
    np.testing.assert_array_equal(both.without("person").mask, bl.mask)
    assert len(both.layers) == 2 and len(bl.layers) == 1  # immutable: a new stack each time


def test_errors():
    with pytest.raises(ShapeError, match="not in the rig"):
        BlockingLayer.static(["a"], [(8, 6)], [("zz", np.zeros((3, 2)))])
    with pytest.raises(ShapeError):
        BlockingLayer.static(["a"], [(8, 6)], [(0, np.zeros((2, 2)))])
    bl = BlockingLayer.static(["a"], [(8, 6)])
    assert bl.mask.all()
    with pytest.raises(ShapeError):
        bl.with_dynamic(np.ones((1, 5, 8), bool))
