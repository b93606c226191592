"""Timestamp truth end to end: fake with clock drift and random latency -> `log` -> stamps.

Uses the measurement of ``bench/bench_timestamps.py`` on a shorter run (the
bench runs the full two minutes). Errors include the log's 1 ms rounding.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench" / "bench_timestamps.py"
_spec = importlib.util.spec_from_file_location("bench_timestamps", BENCH)
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)

SECONDS, WARMUP = 22.0, 10.0


@pytest.mark.parametrize(
    ("name", "clock_start"),
    [("drift", 0), ("24-bit wrap 5 s into the run", (1 << 24) - 5000)],
)
def test_device_stamps_are_within_the_acceptance_bounds(name, clock_start):
    errors = bench.stamp_errors(
        "device", SECONDS, WARMUP, ppm=100.0, latency="0,8", clock_start=clock_start
    )
    ms = errors * 1000
    assert ms.size > 300
    assert np.percentile(ms, 99) <= 1.5, bench.describe(errors)
    assert ms.mean() <= 0.6, bench.describe(errors)
