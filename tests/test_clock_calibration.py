"""The device clock's TM calibration on its own: where a burst puts the clock's zero, and the
path latency measured against the envelope itself (one set of minima for both).

In simulated time: TM1 round trips (``helpers.clock_streams.tm_burst``: a request reaches the
unit 0.05-0.2 ms after its send, the unit reads its clock then or on its next tick, the
answer takes ``answer``) and scan streams with a known least latency.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers.clock_streams import T0, feed, simulate, tm_burst

from ranger_driver.clock import Calibration, ClockParams, DeviceClock, Envelope, PhaseFit

START_MS, PPM = 500_000.25, 100.0
#: host time of unwrapped device time 0 in tm_burst's streams (its default start and drift)
TRUE_ZERO = T0 - START_MS / (1000.0 * (1 + PPM * 1e-6))
RATE = 1 / (1 + PPM * 1e-6)  # host seconds per device second
#: answers that wait for a 2 ms firmware loop, as no TM round trip of such a unit is quicker
SLOW = (0.002, 0.004)


def burst_zero(on_tick: bool, told: bool, seed: int) -> float:
    clock = DeviceClock()
    tm_burst(clock, on_tick=on_tick, told=told, seed=seed, answer=SLOW)
    return clock.calibration.zero(RATE)


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("on_tick", [False, True], ids=["read-at-once", "read-on-tick-told"])
def test_the_burst_puts_the_zero_within_a_fraction_of_a_tick(on_tick: bool, seed: int) -> None:
    # 16 readings: the nearest to its bound lies a 17th of a tick from it on average (seen
    # up to 0.29 ms, seed 4), plus the request's 0.05-0.2 ms to reach the unit
    assert burst_zero(on_tick, True, seed) - TRUE_ZERO == pytest.approx(0.0, abs=0.0004)


def test_an_on_tick_unit_not_said_to_be_one_is_a_tick_early() -> None:
    """Reading at once with zero z and reading on the tick with zero z + 1 tick give the same
    readings: without its table's word the clock cannot tell, and takes it as read anywhere
    in the tick (a unit reading at once: the independent model of issue 25)."""
    for seed in range(5):
        error = burst_zero(True, False, seed) - TRUE_ZERO
        assert error == pytest.approx(-0.001, abs=0.0004)


def test_the_same_readings_taken_on_the_tick_put_the_zero_a_tick_later() -> None:
    """The data cannot show which: a unit reading at once whose clock started a tick earlier
    answers every request with the count an on-tick unit gives, so the same readings say
    zero ``z`` read anywhere and ``z + tick`` read on the tick."""
    clock = DeviceClock()
    tm_burst(clock, on_tick=False, seed=3, answer=SLOW)
    anywhere, on_tick = Calibration(ClockParams()), Calibration(ClockParams(tm_on_tick=True))
    for x, sent, received in clock.calibration.burst:
        anywhere.add(x, sent, received, seg=0, resets=0)
        on_tick.add(x, sent, received, seg=0, resets=0)
    assert on_tick.zero(RATE) - anywhere.zero(RATE) == pytest.approx(RATE * 0.001, abs=1e-6)


def test_path_latency_and_stamps_rest_on_the_envelope_s_own_minimum() -> None:
    """While the burst is young the latency is the envelope's height above the burst's zero:
    every stamp less it is the zero carried by the drift, whichever minimum the envelope
    rests on; after ``calibration_span`` the value stands and the envelope carries on."""
    clock = DeviceClock(calibration_span=20.0)
    tm_burst(clock, seed=7, answer=SLOW)
    run = simulate(seconds=40.0, latency=(0.004, 0.012), seed=8)
    held = None
    for rel, raw, arrival in zip(run.rel, run.raw.tolist(), run.arrival.tolist(), strict=True):
        host = clock.update(raw, arrival)
        env = clock.envelope
        if rel < 19.5:
            # the stamp and its latency are of the envelope as it stood: a block close the
            # update made due runs in settle(), after them
            rate, x = 1.0 + env.s, clock.counter.last_x
            carried = clock.calibration.zero(rate) + rate * ((x + clock.phase.current) * clock.tick)
            assert host - clock.path_latency == pytest.approx(carried, abs=1e-9)
            clock.settle()
            assert clock.path_latency == env.ref + env.c - clock.calibration.zero(clock.rate)
        elif rel > 20.5:
            held = clock.path_latency if held is None else held
            assert clock.path_latency == held
    assert held == pytest.approx(0.004, abs=0.0004)


def test_the_latency_outlives_a_new_segment() -> None:
    clock = DeviceClock()
    tm_burst(clock, seed=9, answer=SLOW)
    feed(clock, simulate(seconds=20.0, latency=(0.004, 0.012), seed=10))
    value = clock.path_latency
    clock.reset()  # the device clock restarts: the path is the same
    feed(clock, simulate(seconds=5.0, latency=(0.004, 0.012), start_ms=30.0, seed=11))
    assert clock.path_latency == value


def test_calibration_maps_and_starts_afresh() -> None:
    params = ClockParams(tick_phase=0.0)
    cal = Calibration(params)
    assert not cal
    # the device clock reads x ms from host time T0 + x / 1000 on (read on its tick); answers
    # take 1 ms
    for x in range(1000, 1016):
        cal.add(x, T0 + x / 1000 - 0.0001, T0 + x / 1000 + 0.001, seg=0, resets=0, on_tick=True)
    assert cal and len(cal.burst) == 16
    assert cal.map(2.0, seg=0, s=0.0) == pytest.approx(T0 + 2.0, abs=0.001)
    with pytest.raises(ValueError, match="no samples since the last reset"):
        cal.map(2.0, seg=1, s=0.0)
    envelope = Envelope(params, PhaseFit(params))
    # scans 4 ms late at their least, for 5 s after the burst
    for i in range(200):
        x = 1100 + 25 * i
        envelope.add(x, x / 1000, T0 + x / 1000 + 0.004 + (i % 5) * 0.001, None)
        cal.follow(envelope, resets=0)
    assert cal.path_latency == pytest.approx(0.004, abs=0.0002)
    value = cal.path_latency
    envelope.add(6200, 6.2, T0 + 5.0, None)  # far below: the clock jumped, a new segment
    cal.follow(envelope, resets=0)
    assert envelope.seg == 1 and cal.path_latency == value  # of another segment: kept
    cal.add(7000, T0 + 7.0, T0 + 7.001, seg=1, resets=0)  # a new burst after scans
    assert cal.burst == [(7000, T0 + 7.0, T0 + 7.001)]


def test_a_send_dated_late_is_left_out() -> None:
    cal = Calibration(ClockParams())
    # answers that came before their requests could have been read (a host stalled between
    # writing TM1 and reading its clock dates the send late)
    for i, x in enumerate(range(1000, 1010)):
        sent = T0 + x / 1000 + (0.003 if i == 4 else 0.0)
        cal.add(x, sent, sent + 0.0005, seg=0, resets=0)
    zero = cal.zero(1.0)
    assert math.isfinite(zero) and zero == pytest.approx(T0 - 0.00025, abs=0.0006)
    assert np.isclose(zero, cal.zero(1.0))
