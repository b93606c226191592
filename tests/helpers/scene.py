"""Matching logged Hokuyo scans with the scans the fake sent (its truth file).

A run with outages or rejected replies logs a *subsequence* of what the fake
sent, so each logged scan is looked up among the truth rows, in order, by value.
"""

from __future__ import annotations

import numpy as np

from ranger_driver.fakes.hokuyo import find_model
from ranger_driver.fakes.scene import scene_scan


def match_scene(model_name: str, rows: list[dict], ranges, intensities=None, seed: int = 0):
    """Indices into ``rows`` of the logged scans: each equals that row's scene, in order.

    Only rows no fault damaged are candidates. Every logged scan must be found,
    later than the one before it (no scan logged twice, none out of order).
    """
    model = find_model(model_name)
    by_value: dict[bytes, int] = {}
    expected = {}
    for k, row in enumerate(rows):
        if row["damaged"]:
            continue
        r, i = scene_scan(model, row["scan_index"], seed)
        sl = slice(row["first_step"], row["last_step"] + 1)
        exp_r = r[sl] / 1000.0
        by_value.setdefault(exp_r.tobytes(), k)
        expected[k] = (exp_r, i[sl].astype(float))
    found, last = [], -1
    for n, got in enumerate(ranges):
        k = by_value.get(np.asarray(got, dtype=float).tobytes())
        assert k is not None, f"logged scan {n} equals no scan the fake sent undamaged"
        assert k > last, f"logged scan {n} is out of order (row {k} after row {last})"
        if intensities is not None:
            np.testing.assert_array_equal(intensities[n], expected[k][1], err_msg=f"scan {n}")
        found.append(k)
        last = k
    return found
