"""The drift of the device clock from the envelope's block minima (ranger_driver/clock/drift.py).

The median slope of pooled minima: the pools a slow unit gets from its first eight blocks,
raised pools (a busy host) left out; then a whole clock on a mirror whose sub-tick phase
crawls through a tick in 10 s, which the phase line (60 s of stamps) places well enough for
the drift to be right by 20 s. Simulated time throughout.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers.clock_streams import simulate
from hypothesis import given, settings
from hypothesis import strategies as st

from ranger_driver.clock import DeviceClock
from ranger_driver.clock.drift import _median, _pair_slope, fit_drift, pooled_minima

SLOPE = -100e-6  # host seconds per device second, less one: a unit 100 ppm fast


def blocks(ys: list[float], points: int, seg: int = 0) -> list[tuple]:
    """One block a second, its minimum at ``ys[i]`` above the drift line, ``points`` scans."""
    return [
        (float(i + 1), seg, float(i), SLOPE * i + y, 0.0, None, points) for i, y in enumerate(ys)
    ]


@pytest.mark.parametrize(
    ("count", "points", "pools"),
    [(8, 40, 8), (8, 10, 8), (16, 10, 8), (40, 10, 10), (7, 10, 7)],
)
def test_a_slow_unit_gets_its_pools_from_eight_blocks(count: int, points: int, pools: int) -> None:
    """At 40 scans a second every block is a pool; at 10 a second the blocks pool towards 40
    scans only as they come (8 blocks: 8 pools, not 2), so the median slope starts at 8 s."""
    got = pooled_minima(blocks([0.0] * count, points), 0, SLOPE)
    assert len(got) == pools
    # each pool keeps its lowest block: here the first of each, on the line
    assert all(y == pytest.approx(SLOPE * t) for t, y in got)


def test_pools_are_of_the_segment_only() -> None:
    mixed = blocks([0.0] * 8, 40, seg=0) + blocks([0.0] * 8, 40, seg=1)
    assert len(pooled_minima(mixed, 1, SLOPE)) == 8


def staircase(count: int) -> list[float]:
    """Minima on 1 ms steps above the line (the host's bus frames of a layered floor)."""
    t = np.arange(float(count))
    return (np.ceil((SLOPE * t + 0.0004) / 0.001) * 0.001 - SLOPE * t).tolist()


def test_raised_pools_leave_the_median_where_the_rest_put_it() -> None:
    """Three pools whose every arrival was 0.3 s late (a busy host) are left out of the median
    slope, which otherwise moves by their ranks; minima a few ms up (the floor's own
    scatter) stay in."""
    ys = staircase(30)
    raised = list(ys)
    late = (24, 25, 26)
    for i in late:
        raised[i] += 0.3
    rest = [(t, y) for t, y in pooled_minima(blocks(ys, 40), 0, 0.0) if int(t) not in late]
    assert fit_drift(blocks(raised, 40), 0, 0.0) == _pair_slope(rest)
    assert _pair_slope(pooled_minima(blocks(raised, 40), 0, 0.0)) != _pair_slope(rest)
    # the staircase's own 1 ms steps, and a pool 2.5 ms up, are kept
    bumped = list(ys)
    bumped[20] += 0.0025
    assert fit_drift(blocks(bumped, 40), 0, 0.0) == _pair_slope(
        pooled_minima(blocks(bumped, 40), 0, 0.0)
    )


def test_too_few_blocks_give_no_drift() -> None:
    assert fit_drift(blocks([0.0], 40), 0, 0.0) is None
    assert fit_drift([], 0, 0.0) is None


@pytest.mark.parametrize("seed", range(3))
def test_a_slowly_crawling_phase_leaves_the_drift_right_at_20_s(seed: int) -> None:
    """A mirror held in host time against a clock 100 ppm fast: the stamps' sub-tick phase
    crawls through a tick in 10 s. Fitted over 20 s of stamps the phase line saw two wraps at
    most and the drift was 42-58 ppm off at 20-30 s (6 seeds); over 60 s, 2-13 ppm."""
    run = simulate(seconds=30.0, hz=40.0, ppm=100.0, motor_jitter=0.0, seed=seed)
    clock = DeviceClock()
    true = 1 / (1 + 100e-6) - 1
    errors = []
    for raw, arrival in zip(run.raw.tolist(), run.arrival.tolist(), strict=True):
        clock.update(raw, arrival)
        errors.append(abs(clock.envelope.s - true) * 1e6)
    assert np.array(errors)[run.rel >= 20.0].max() <= 10.0


@settings(max_examples=200)
@given(st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=1, max_size=60))
def test_median_of_a_few_values_is_numpys_bit_for_bit(values: list[float]) -> None:
    """The block close's pure-Python median (no numpy call overhead) equals ``np.median``."""
    assert _median(values) == float(np.median(np.array(values)))
