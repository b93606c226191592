"""Timestamp truth end to end: fake with clock drift and random latency -> `log` -> stamps.

Uses the measurement of ``bench/bench_timestamps.py`` on a shorter run (the
bench runs the full two minutes). Errors include the log's 1 ms rounding.

Two runs cover both kinds of mirror and the wrap: a motor not locked to the clock (1200 ppm
fast, as real units are: the stamps' sub-ms phase moves and the filter must track it) and a
motor on the clock's crystal across a 24-bit wrap. A motor at exactly its nominal host-time
speed (motor_ppm 0) is left to the bench: all its true times share one sub-ms fraction, so
the log's rounding error is one constant per run and a mean bound would test luck.
Bounds are the issue-7 acceptance (p99 1.5 ms, mean 0.6 ms), not tighter, applied to the error
beyond the path floor: the least latency from a complete scan to its arrival over the run
(fake host, pty and logger, 0.4-0.6 ms here, see the bench). A passive filter maps a device
time to its earliest possible arrival, so that floor is in every stamp whatever the filter
does; on a busy machine it alone would take the raw mean (about 0.25 ms rounding + floor^2)
to the bound. The raw figures are in the failure message.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench" / "bench_timestamps.py"
_spec = importlib.util.spec_from_file_location("bench_timestamps", BENCH)
bench = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = bench  # its dataclass looks its module up while being defined
_spec.loader.exec_module(bench)

SECONDS, WARMUP = 22.0, 10.0


@pytest.mark.parametrize(
    ("motor_ppm", "clock_start"),
    [(1200.0, 0), (None, (1 << 24) - 5000)],
    ids=["unlocked-motor", "locked-motor-24-bit-wrap-5s-in"],
)
def test_device_stamps_are_within_the_acceptance_bounds(motor_ppm, clock_start):
    run = bench.stamp_run(
        "device",
        SECONDS,
        WARMUP,
        ppm=100.0,
        motor_ppm=motor_ppm,
        latency="0,8",
        clock_start=clock_start,
    )
    ms = run.beyond_floor() * 1000
    report = f"raw {bench.describe(run.errors)}; floor {run.floor * 1000:.3f} ms"
    assert ms.size > 300
    assert 0.0 <= run.floor < 0.005, report  # the stamps are after the scans, and not by much
    assert np.percentile(ms, 99) <= 1.5, report
    assert ms.mean() <= 0.6, report
