"""The likelihood benchmark's moving-limb layer on a tiny rig: the paths it times agree (the
numbers themselves are printed by ``pfmocap bench likelihood``, never asserted)."""

import numpy as np

from pfmocap.bench.likelihood import run_layers


def test_moving_limb_layer_paths_agree_and_report_every_path():
    r = run_layers(particles=12, layers=1, repeats=1, size=(96, 72), threads=(1,), ancestor_fraction=0.25,
                   partition="r_forearm")
    assert r["incremental_equals_full"] and r["incremental_2_equals_full_2"] and r["based_equals_full"]
    assert 0 < r["moving_parts"] < r["parts"] and r["ancestors"] == 3
    row = r["us_per_render"]["1"]
    assert set(row) == {"full", "incremental", "coarse 1/2", "coarse 1/4", "incremental 1/2", "base cached"}
    assert all(np.isfinite(v) and v > 0 for v in row.values())
    assert r["renders"] == 12 * 1 * r["cameras"]
