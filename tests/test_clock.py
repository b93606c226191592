"""Tests for ranger_driver.clock: counter unwrapping and the passive device-to-host clock filter.

Scenarios are synthetic and seeded: a device whose millisecond counter runs ``ppm`` fast, scans
whose step 0 happens at known host times, arrivals delayed by a random latency, and optionally a
step of the host wall clock, a device clock reset, stalls or late outliers. Arrival times are on
the monotonic clock (plus an epoch), as the transport gives them; a wall clock step is seen only
in the (wall - monotonic) samples, which :class:`HostSteps` turns into the stamps' correction.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers.clock_streams import T0, WRAP, Run, abs_ms, feed, simulate, tm_burst, to_wall
from hypothesis import given, settings
from hypothesis import strategies as st

from ranger_driver.clock import DeviceClock, HostSteps, step_time_offset

# ------------------------------------------------------------------------- accuracy


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_acceptance_100ppm_40hz(seed: int) -> None:
    run = simulate(seed=seed)
    clock = DeviceClock()
    err = abs_ms(feed(clock, run) - run.truth)[run.rel >= 10.0]
    host_err = abs_ms(run.arrival - run.truth)[run.rel >= 10.0]
    assert np.percentile(err, 99) <= 1.5
    assert err.mean() <= 0.6
    # The filter is the point: arrival stamps are several times worse.
    assert np.percentile(host_err, 99) > 4 * np.percentile(err, 99)
    assert clock.reanchors == 0 and clock.resets == 0
    assert clock.rate == pytest.approx(1 / (1 + 100e-6), abs=30e-6)


@pytest.mark.parametrize("ppm", [1500.0, -1500.0])
def test_urg04lx_drift_at_10hz(ppm: float) -> None:
    run = simulate(hz=10.0, ppm=ppm, seed=3)
    clock = DeviceClock()
    err = abs_ms(feed(clock, run) - run.truth)[run.rel >= 10.0]
    assert np.percentile(err, 99) <= 1.5
    assert err.mean() <= 0.6
    assert clock.rate == pytest.approx(1 / (1 + ppm * 1e-6), abs=50e-6)


def test_constant_minimum_latency_is_in_the_stamp_until_subtracted() -> None:
    run = simulate(latency=(0.004, 0.012), seed=4)
    raw_stamps = feed(DeviceClock(), run)
    # truth includes the 4 ms floor; the event itself was 4 ms earlier
    assert np.median(raw_stamps - (run.truth - 0.004)) == pytest.approx(0.004, abs=0.0006)
    corrected = feed(DeviceClock(latency=0.004), run)
    err = abs_ms(corrected - (run.truth - 0.004))[run.rel >= 10.0]
    assert np.percentile(err, 99) <= 1.5


def test_late_outliers_do_not_pull_the_estimate() -> None:
    run = simulate(seed=5)
    rng = np.random.default_rng(55)
    late = rng.random(len(run.arrival)) < 0.05
    run.arrival[late] += rng.uniform(0.05, 0.5, late.sum())
    clock = DeviceClock()
    err = abs_ms(feed(clock, run) - run.truth)[run.rel >= 10.0]
    assert np.percentile(err, 99) <= 1.5
    assert err.mean() <= 0.6


def test_stall_then_burst_leaves_no_lasting_error() -> None:
    run = simulate(seed=6)
    # 1.5 s of scans held up in the host, then delivered back to back
    held = (run.rel >= 50.0) & (run.rel < 51.5)
    run.arrival[held] = T0 + 51.5 + np.arange(held.sum()) * 1e-4
    clock = DeviceClock()
    err = abs_ms(feed(clock, run) - run.truth)
    assert clock.reanchors == 0  # a backlog is not a step, however late
    assert err[run.rel >= 10.0].max() <= 1.5


def test_replay_reproduces_live_stamps() -> None:
    run = simulate(seed=7, step_at=40.0, step=0.07)
    assert np.array_equal(feed(DeviceClock(), run), feed(DeviceClock(), run))


def test_fallback_before_the_drift_is_known() -> None:
    clock = DeviceClock(tick_phase=0.0)
    assert clock.offset is None
    first = clock.update(1000, T0 + 0.005)
    assert first == pytest.approx(T0 + 0.005)
    # the earliest arrival relative to the device clock wins; rate stays 1 until fitted
    clock.update(1025, T0 + 0.025 + 0.001)
    clock.update(1050, T0 + 0.050 + 0.006)
    assert not clock.rate_known and clock.rate == 1.0
    assert clock.to_host(1100) == pytest.approx(T0 + 0.1 + 0.001)
    assert clock.samples == 3


# ------------------------------------------------------------------------- wrap, steps, resets


def test_wrap_is_seamless() -> None:
    run = simulate(start_ms=WRAP - 5000.0, seed=8)
    assert (np.diff(run.raw) < 0).sum() == 1  # the counter really wraps once, 5 s in
    clock = DeviceClock()
    stamps = feed(clock, run)
    assert clock.resets == 0 and clock.reanchors == 0
    # no jump: consecutive stamps are as far apart as the events (within the latency spread)
    assert np.abs(np.diff(stamps) - np.diff(run.truth)).max() < 0.002
    err = abs_ms(stamps - run.truth)[run.rel >= 10.0]
    assert np.percentile(err, 99) <= 1.5
    assert err.mean() <= 0.6


def test_wrap_during_warm_up_then_accuracy_holds() -> None:
    run = simulate(start_ms=WRAP - 3000.0, hz=10.0, ppm=1500.0, seed=9)
    err = abs_ms(feed(DeviceClock(), run) - run.truth)[run.rel >= 10.0]
    assert np.percentile(err, 99) <= 1.5


@pytest.mark.parametrize(
    ("hz", "step"),
    [(40.0, 0.07), (40.0, -0.07), (10.0, 0.07), (40.0, 0.004), (40.0, -0.003), (40.0, 5.0)],
)
def test_host_clock_step_moves_the_stamps_at_once(hz: float, step: float) -> None:
    ppm = 1500.0 if hz == 10.0 else 100.0
    run = simulate(hz=hz, ppm=ppm, step_at=60.0, step=step, seed=10)
    clock = DeviceClock()
    err = abs_ms(feed(clock, run) - run.truth)
    assert clock.reanchors == 0  # the filter never sees the step: its arrivals are monotonic
    # every stamp is in the wall time of its event, but for those within a read of the step
    # (the step is known to lie between two reads: it counts from half-way)
    near = np.abs(run.rel - 60.0) < 0.03
    assert err[(run.rel >= 10.0) & ~near].max() <= 1.5
    assert near.sum() <= 3
    assert clock.rate == pytest.approx(1 / (1 + ppm * 1e-6), abs=30e-6)


def test_host_steps_follow_only_jumps_of_more_than_a_millisecond() -> None:
    steps = HostSteps(5_000_000_000)
    assert steps.observe(5_000_900_000) == 0  # 0.9 ms: slewing or noise, not followed yet
    assert steps.observe(5_001_100_000) == 1_100_000 and steps.steps == 1
    assert steps.observe(5_001_000_000) == 1_100_000
    assert steps.observe(4_930_000_000) == -70_000_000 and steps.step_ns == -70_000_000
    # a sample read across a 5 ms preemption proves nothing within its width
    assert steps.observe(4_925_000_000, width_ns=5_000_000) == -70_000_000


@pytest.mark.parametrize(
    ("start", "length", "delay"), [(40.0, 2.0, 0.3), (40.0, 5.0, 0.010), (40.0, 1.5, 0.010)]
)
def test_a_latency_plateau_is_not_a_step(start: float, length: float, delay: float) -> None:
    """A busy host delays every delivery for a while (the issue's 0.3 s for 2 s): the stamps
    stay on the device clock; nothing is re-anchored."""
    run = simulate(seed=20)
    clean = feed(DeviceClock(), run)
    plateau = (run.rel >= start) & (run.rel < start + length)
    run.arrival[plateau] += delay
    clock = DeviceClock()
    stamps = feed(clock, run)
    assert clock.reanchors == 0
    assert abs_ms(stamps - clean).max() <= 1.0
    assert abs_ms(stamps - run.truth)[run.rel >= 10.0].max() <= 1.5


def stall_arrivals(arrival: np.ndarray, starts: list[float], length: float) -> np.ndarray:
    """The logger stopped (SIGSTOP) from each start for ``length`` s: what arrived meanwhile is
    read when it runs again, back to back."""
    out = arrival.copy()
    for t in starts:
        held = (out >= T0 + t) & (out < T0 + t + length)
        out[held] = T0 + t + length + np.arange(held.sum()) * 2e-5
    return out


def test_six_stalls_of_the_logger_move_no_stamp() -> None:
    run = simulate(seed=21)
    clean = feed(DeviceClock(), run)
    run.arrival = stall_arrivals(run.arrival, [20.0 + 0.6 * i for i in range(6)], 0.3)
    clock = DeviceClock()
    stamps = feed(clock, run)
    assert clock.reanchors == 0
    assert abs_ms(stamps - clean).max() <= 1.0


def test_device_reset_re_anchors_without_a_jump() -> None:
    run = simulate(reset_at=60.0, seed=12)
    clock = DeviceClock()
    stamps = feed(clock, run)
    assert clock.resets == 1 and clock.last_discontinuity == "device reset"
    err = abs_ms(stamps - run.truth)
    assert err[run.rel >= 10.0].max() <= 10.0  # never a wild stamp, even at the reset
    assert err[run.rel >= 63.0].max() <= 1.5


def test_announced_reset() -> None:
    run = simulate(seconds=60.0, seed=13)
    clock = DeviceClock()
    feed(clock, run)
    clock.reset()
    assert clock.resets == 1
    # the device counts again from 0 after RS; the drift estimate is kept
    rate = clock.rate
    later = simulate(seconds=20.0, start_ms=40.0, seed=14)
    later.arrival += 70.0
    later.truth += 70.0
    err = abs_ms(feed(clock, later) - later.truth)
    assert clock.resets == 1
    assert clock.rate == pytest.approx(rate, abs=30e-6)
    assert err[later.rel >= 3.0].max() <= 1.5


def test_phase_locked_stamps_are_recognised() -> None:
    run = simulate(locked=True, seed=15)
    clock = DeviceClock()
    err = abs_ms(feed(clock, run) - run.truth)[run.rel >= 10.0]
    assert clock.tick_phase == 0.0
    assert err.mean() <= 0.2
    # 100 ppm at 25 ms per scan moves the phase by 1/400 tick per scan: a wrap of the phase
    # (a 24 or 26 ms step) shows within 10 s
    unlocked = DeviceClock()
    feed(unlocked, simulate(seconds=20.0, seed=15))
    assert unlocked.tick_phase == 0.5


# ------------------------------------------------------------------------- unwrap


def test_unwrap_rules() -> None:
    clock = DeviceClock()
    assert clock.unwrap(WRAP - 2) == WRAP - 2
    assert clock.unwrap(3) == WRAP + 3  # forward across the wrap
    assert clock.unwrap(WRAP - 1) == WRAP - 1  # 4 ticks back, across the wrap: jitter
    assert clock.unwrap(10) == WRAP + 10
    assert clock.resets == 0
    assert clock.unwrap(5_000_000) == WRAP + 5_000_000  # forward gap without a wrap is kept
    assert clock.unwrap(4_000_000) == 4_000_000  # far back: a reset
    assert clock.resets == 1
    assert clock.unwrap(12_000_000) == 12_000_000
    # a "wrap" after 79 minutes is a counter restarting from 0
    assert clock.unwrap(50) == 50
    assert clock.resets == 2


@settings(max_examples=100, deadline=None)
@given(
    start=st.integers(0, WRAP - 1),
    steps=st.lists(st.integers(-1000, 60_000), min_size=1, max_size=300),
)
def test_unwrap_recovers_the_true_count(start: int, steps: list[int]) -> None:
    clock = DeviceClock()
    base = clock.unwrap(start)
    true = start
    for step in steps:
        true += step
        if true < 0:  # a counter never goes below zero
            true -= step
            continue
        assert clock.unwrap(true % WRAP) - base == true - start
    assert clock.resets == 0


@settings(max_examples=100, deadline=None)
@given(
    start=st.integers(0, 255),
    steps=st.lists(st.integers(-9, 100), min_size=1, max_size=200),
)
def test_unwrap_small_counter_many_wraps(start: int, steps: list[int]) -> None:
    clock = DeviceClock(tick=1.0, wrap_bits=8, max_gap=100.0, max_backward=9.0)
    base = clock.unwrap(start)
    true = start
    for step in steps:
        if true + step < 0:
            continue
        true += step
        assert clock.unwrap(true % 256) - base == true - start


def test_bad_counter_values() -> None:
    clock = DeviceClock()
    for bad in (-1, WRAP, 2.5, "12", None):
        with pytest.raises(ValueError):
            clock.update(bad, T0)  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        clock.unwrap(WRAP)


# ------------------------------------------------------------------------- garbage


def _valid(raw: int, arrival: float) -> bool:
    return 0 <= raw < WRAP and math.isfinite(arrival) and abs(arrival) <= 1e12


@settings(max_examples=150, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.one_of(st.integers(0, WRAP - 1), st.integers(-(2**70), 2**70)),
            st.one_of(
                st.floats(T0 - 10.0, T0 + 10.0),
                st.floats(allow_nan=True, allow_infinity=True),
            ),
        ),
        max_size=80,
    )
)
def test_garbage_never_crashes(pairs: list[tuple[int, float]]) -> None:
    clock = DeviceClock()
    for raw, arrival in pairs:
        if _valid(raw, arrival):
            assert math.isfinite(clock.update(raw, arrival))
            assert math.isfinite(clock.to_host(raw))
        else:
            with pytest.raises(ValueError):
                clock.update(raw, arrival)
    assert clock.samples == sum(_valid(r, a) for r, a in pairs)


@settings(max_examples=100, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.integers(0, WRAP - 1),
            st.floats(T0 - 1e4, T0 + 1e4),
            st.floats(0.0, 0.5),
            st.booleans(),
        ),
        max_size=60,
    )
)
def test_garbage_with_calibration_and_resets(pairs: list[tuple[int, float, float, bool]]) -> None:
    clock = DeviceClock()
    for raw, arrival, rtt, calibrate in pairs:
        if calibrate:
            clock.add_calibration(raw, arrival, arrival + rtt)
        else:
            assert math.isfinite(clock.update(raw, arrival))
        latency = clock.calibrated_latency
        assert latency is None or math.isfinite(latency)
        assert clock.path_latency is None or math.isfinite(clock.path_latency)
        assert clock.offset is None or math.isfinite(clock.offset)


def test_non_finite_arrival_is_a_value_error() -> None:
    clock = DeviceClock()
    for bad in (math.nan, math.inf, -math.inf, 1e300, "soon"):
        with pytest.raises(ValueError):
            clock.update(1, bad)  # type: ignore[arg-type]
    assert clock.samples == 0


# ------------------------------------------------------------------------- to_host, calibration


def test_to_host_does_not_update() -> None:
    clock = DeviceClock()
    with pytest.raises(ValueError):
        clock.to_host(5)
    run = simulate(seconds=20.0, seed=16)
    stamps = feed(clock, run)
    state = (clock.samples, clock.offset, clock.rate, clock.resets)
    assert clock.to_host(int(run.raw[-1])) == stamps[-1]
    ahead = clock.to_host(int(run.raw[-1]) + 1000)
    assert ahead - stamps[-1] == pytest.approx(1.0 * clock.rate)
    assert (clock.samples, clock.offset, clock.rate, clock.resets) == state
    with pytest.raises(ValueError):
        clock.to_host(0)  # would be a reset


def test_offset_and_rate_describe_the_mapping() -> None:
    clock = DeviceClock()
    run = simulate(seconds=30.0, seed=17)
    stamps = feed(clock, run)
    assert clock.offset is not None
    t = clock.unwrap(int(run.raw[-1])) * clock.tick
    assert clock.offset + clock.rate * t == pytest.approx(stamps[-1], abs=1e-6)


def test_tm_calibration_measures_the_minimum_latency() -> None:
    rng = np.random.default_rng(18)
    clock = DeviceClock()
    assert clock.calibrated_latency is None
    start_ms, ppm = 500_000.25, 100.0
    # TM1 burst before scanning: each answer read somewhere inside a 1-2 ms round trip
    for i in range(10):
        t_sent = T0 - 1.0 + 0.01 * i
        rtt = rng.uniform(0.001, 0.002)
        t_read = t_sent + rng.uniform(0.3, 0.7) * rtt
        dev = math.floor(start_ms + (t_read - T0) * 1000 * (1 + ppm * 1e-6))
        clock.add_calibration(dev, t_sent, t_sent + rtt)
    assert clock.calibrated_latency is None  # no scans yet
    # before any scan, mapping comes from the calibration: the true time
    dev0 = math.floor(start_ms)
    assert clock.to_host(dev0) == pytest.approx(T0, abs=0.0015)
    run = simulate(seconds=30.0, latency=(0.005, 0.013), start_ms=start_ms, ppm=ppm, seed=19)
    feed(clock, run)
    latency = clock.calibrated_latency
    assert latency == pytest.approx(0.005, abs=0.001)
    clock.latency = latency
    err = abs_ms(clock.to_host(int(run.raw[-1])) - (run.truth[-1] - 0.005))
    assert err <= 1.5
    clock.reset()
    assert clock.calibrated_latency is None  # calibration belonged to the old epoch


def test_calibration_input_checks() -> None:
    clock = DeviceClock()
    with pytest.raises(ValueError):
        clock.add_calibration(5, T0 + 1.0, T0)
    with pytest.raises(ValueError):
        clock.add_calibration(5, math.nan, T0)
    with pytest.raises(ValueError):
        clock.add_calibration(WRAP, T0, T0)


@pytest.mark.parametrize("on_tick", [True, False], ids=["read-on-tick", "read-anywhere"])
def test_tm_burst_measures_the_path_latency(on_tick: bool) -> None:
    clock = DeviceClock()
    # A unit that reads its clock anywhere in the tick is told from one that reads it on the
    # tick only by answers quicker than a tick (otherwise both fit the answers equally well).
    tm_burst(clock, on_tick=on_tick, seed=21, answer=(0.0002, 0.002) if on_tick else (0, 3e-4))
    assert clock.path_latency is None  # no scan yet
    run = simulate(seconds=40.0, latency=(0.004, 0.012), seed=22)
    feed(clock, run)
    # the path's least delay is 4 ms; the TM bounds pin the true time to a fraction of a tick
    assert clock.path_latency == pytest.approx(0.004, abs=0.0004 if on_tick else 0.0006)


def test_path_latency_removes_the_floor_from_the_stamps() -> None:
    run = simulate(seconds=60.0, latency=(0.004, 0.012), seed=23)
    calibrated = DeviceClock()
    tm_burst(calibrated, seed=24)
    stamps = []
    for raw, arrival in zip(run.raw.tolist(), run.arrival.tolist(), strict=True):
        host = calibrated.update(raw, arrival)
        stamps.append(host - calibrated.path_latency)
    event = run.truth - 0.004  # the host time of the event itself
    err = abs_ms(np.array(stamps) - event)[run.rel >= 10.0]
    assert np.percentile(err, 99) <= 1.5
    assert err.mean() <= 0.6
    # without calibration the whole 4 ms floor stays in the stamps
    plain = abs_ms(feed(DeviceClock(), run) - event)[run.rel >= 10.0]
    assert plain.mean() > 3.0


def test_a_host_clock_step_leaves_the_calibration_alone() -> None:
    run = simulate(seconds=60.0, latency=(0.004, 0.012), step_at=30.0, step=0.07, seed=25)
    clock = DeviceClock()
    tm_burst(clock, seed=26)
    before = None
    stamps = []
    for rel, raw, arrival in zip(run.rel, run.raw.tolist(), run.arrival.tolist(), strict=True):
        host = clock.update(raw, arrival)
        stamps.append(host - clock.path_latency)
        if before is None and rel >= 29.0:
            before = clock.path_latency
    stamps = to_wall(np.array(stamps), run, seed=98)
    assert clock.reanchors == 0
    assert before == pytest.approx(0.004, abs=0.0004)
    # (measured against the envelope for 60 s after the burst, it moves with the drift)
    assert clock.path_latency == pytest.approx(0.004, abs=0.0004)
    # the stamps are as good after the step as before it (from 20 s: until the sub-tick
    # phase model has a window of scans the estimate moves)
    err = abs_ms(np.array(stamps) - (run.truth - 0.004))
    for window in ((run.rel >= 20.0) & (run.rel < 29.97), run.rel >= 30.03):
        assert np.percentile(err[window], 99) <= 1.5
        assert err[window].mean() <= 0.6


def test_a_new_burst_measures_afresh_and_a_reset_keeps_the_value() -> None:
    clock = DeviceClock()
    tm_burst(clock, seed=27)
    feed(clock, simulate(seconds=40.0, latency=(0.004, 0.012), seed=28))
    first = clock.path_latency
    assert first == pytest.approx(0.004, abs=0.0004)
    clock.reset()  # the device clock restarts: the path is the same
    assert clock.path_latency == first
    later = DeviceClock()
    tm_burst(later, seed=29)
    feed(later, simulate(seconds=40.0, latency=(0.002, 0.010), seed=30))
    assert later.path_latency == pytest.approx(0.002, abs=0.0004)
    # a restarted stream: a new burst 45 s on, then scans over a slower path
    restart_ms = 500_000.25 + 45_000.0 * (1 + 100e-6)
    tm_burst(later, start_ms=restart_ms, seed=31, at=T0 + 45.0)
    assert later.path_latency == pytest.approx(0.002, abs=0.0004)  # the old value stands
    run = simulate(seconds=40.0, latency=(0.006, 0.014), start_ms=restart_ms, seed=32)
    run.arrival += 45.0
    feed(later, run)
    assert later.path_latency == pytest.approx(0.006, abs=0.0004)


# ------------------------------------------------------------------------- helpers, config


def test_step_time_offset() -> None:
    # URG-04LX: ARES 1024, 600 rpm; first returned step 44 (AMIN)
    assert step_time_offset(44, 1024, 10.0) == pytest.approx(44 / 10240)
    # UTM-30LX: ARES 1440, 2400 rpm
    assert step_time_offset(540, 1440, 40.0) == pytest.approx(0.009375)
    assert step_time_offset(0, 1440, 40.0) == 0.0
    for args in ((-1, 1024, 10.0), (44, 0, 10.0), (44, 1024, 0.0), (44, 1024, math.nan)):
        with pytest.raises(ValueError):
            step_time_offset(*args)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"tick": 0.0},
        {"wrap_bits": 1},
        {"window": -1.0},
        {"tick_phase": 2.0},
        {"latency": math.nan},
        {"offset_window": 0.0},
        {"max_gap": 1e9},
        {"calibration_span": 0.0},
        {"tm_on_tick": 1},
    ],
)
def test_bad_configuration(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        DeviceClock(**kwargs)


# ------------------------------------------------------------------------- sub-tick phase


def _circular_ticks(a: float, b: float) -> float:
    d = (a - b) % 1.0
    return min(d, 1.0 - d)


@pytest.mark.parametrize(
    ("ppm", "hz", "mean_ms", "p99_ms"),
    [(100.0, 40.0, 0.1, 0.35), (-1100.0, 40.0, 0.1, 0.35), (1500.0, 10.0, 0.15, 0.6)],
)
def test_sub_tick_phase_of_a_steady_motor_is_tracked(
    ppm: float, hz: float, mean_ms: float, p99_ms: float
) -> None:
    # 100 ppm at 40 Hz: the phase crawls through a tick in 10 s (the slow case); -1100 ppm: in
    # under a second; 1500 ppm at 10 Hz: the URG-04LX's 100/99 ms steps
    run = simulate(seconds=60.0, hz=hz, ppm=ppm, motor_jitter=0.0, seed=21)
    clock = DeviceClock()
    # from 20 s: until then the drift (fitted on a short span) still moves the intercept
    err = abs_ms(feed(clock, run) - run.truth)[run.rel >= 20.0]
    assert clock.phase_tracked
    # Half a tick of quantisation would be a mean of 0.25 ms: tracking does better. At 10 Hz
    # the drift (median slope of pooled minima, for layered floors) leaves 0.08 ms, p99 0.52
    # (the lower hull, which a layered floor misleads, kept them under 0.1 and 0.35; see
    # bench_timestamps --table for the layered floors)
    assert err.mean() <= mean_ms
    assert np.percentile(err, 99) <= p99_ms
    true_phase = (500_000.25 + run.rel[-1] * 1000.0 * (1 + ppm * 1e-6)) % 1.0
    assert _circular_ticks(clock.current_phase, true_phase) <= 0.1


def test_motor_jitter_still_tracked() -> None:
    run = simulate(seconds=60.0, motor_jitter=50e-6, seed=22)
    clock = DeviceClock()
    err = abs_ms(feed(clock, run) - run.truth)[run.rel >= 10.0]
    assert clock.phase_tracked
    assert err.mean() <= 0.15


def test_irregular_events_fall_back_to_half_a_tick() -> None:
    run = simulate(seconds=60.0, seed=23)
    rng = np.random.default_rng(23)
    # events at random device times: no period to count them by
    dev_ms = 500_000.25 + np.cumsum(rng.uniform(5.0, 45.0, run.rel.size))
    rel = (dev_ms - 500_000.25) / 1000.0 / (1 + 100e-6)
    arrival = T0 + rel + rng.uniform(0.0, 0.008, rel.size)
    clock = DeviceClock()
    stamps = np.array(
        [
            clock.update(int(r), a)
            for r, a in zip(np.floor(dev_ms).tolist(), arrival.tolist(), strict=True)
        ]
    )
    err = abs_ms(stamps - (T0 + rel))[rel >= 10.0]
    assert not clock.phase_tracked
    assert clock.current_phase == clock.tick_phase == 0.5
    assert np.percentile(err, 99) <= 1.5
    assert err.mean() <= 0.6


def test_phase_tracking_restarts_after_a_device_reset() -> None:
    run = simulate(reset_at=30.0, motor_jitter=0.0, seed=24)
    clock = DeviceClock()
    stamps = feed(clock, run)
    assert clock.resets == 1 and clock.phase_tracked
    err = abs_ms(stamps - run.truth)
    assert err[run.rel >= 40.0].mean() <= 0.1
    assert err[run.rel >= 33.0].max() <= 1.5


def test_configured_phase_disables_tracking() -> None:
    run = simulate(seconds=30.0, motor_jitter=0.0, seed=25)
    clock = DeviceClock(tick_phase=0.5)
    feed(clock, run)
    assert not clock.phase_tracked and clock.current_phase == 0.5


# ------------------------------------------------------------------------- the parts


def test_device_clock_is_its_parts() -> None:
    clock = DeviceClock(tick_phase=0.5)
    run = simulate(seconds=20.0, seed=3)
    tm_burst(clock, seed=4)
    for raw, arrival in zip(run.raw.tolist(), run.arrival.tolist(), strict=True):
        clock.update(raw, arrival)
    assert clock.rate == 1.0 + clock.envelope.s
    assert clock.current_phase == clock.phase.current == 0.5
    assert clock.path_latency == clock.calibration.path_latency is not None
    assert clock.calibrated_latency == clock.calibration.envelope_latency(clock.envelope)
    assert clock.counter.last_x == clock.unwrap(int(run.raw[-1]))


# ------------------------------------------------------------------------- the assembler's use


def assemble_run(settings, samples: bool, run: Run):
    from ranger_driver.assembler import ScanAssembler
    from ranger_driver.devices.events import ClockSample, DeviceFrame, SensorSpec

    spec = SensorSpec(
        model="UTM-30LX", steps_per_rev=1440, front_step=540, first_step=0, last_step=1080,
        scan_rate=40.0,
    )  # fmt: skip
    assembler = ScanAssembler(settings)
    assembler.set_spec(spec)
    if samples:
        probe = DeviceClock()
        tm_burst(probe, seed=41)
        for x, sent, received in probe.calibration.burst:
            assembler.add_clock_sample(ClockSample(x % WRAP, sent, received, on_tick=True))
    values = np.full(1081, 1000, dtype=np.int64)
    stamps = []
    for raw, arrival in zip(run.raw.tolist(), run.arrival.tolist(), strict=True):
        frame = DeviceFrame(values, None, arrival, device_time=raw, first_step=100)
        stamps.append(assembler.assemble(frame).timestamp)
    return assembler, np.array(stamps)


def test_assembler_uses_the_calibrated_latency_and_an_explicit_one_wins() -> None:
    from ranger_driver.assembler import AssemblySettings

    offset = step_time_offset(100, 1440, 40.0)
    finish = step_time_offset(1081, 1440, 40.0)
    # a scan is sent once complete: it arrives the rest of the revolution plus 4-12 ms late
    floor = finish + 0.004
    run = simulate(seconds=30.0, latency=(floor, finish + 0.012), seed=42)
    calibrated, with_tm = assemble_run(AssemblySettings(), True, run)
    _, without = assemble_run(AssemblySettings(), False, run)
    latency = calibrated.clock.path_latency
    assert latency == pytest.approx(floor, abs=0.0004)
    # same filter, only the latency differs: the revolution time without calibration
    assert with_tm[-1] - without[-1] == pytest.approx(finish - latency, abs=1e-6)
    # the calibrated stamps are the event's time (+ the first step's offset in the scan)
    err = abs_ms(with_tm - (run.truth - floor + offset))[run.rel >= 10.0]
    assert err.mean() <= 0.6 and np.percentile(err, 99) <= 1.5
    _, explicit = assemble_run(AssemblySettings(latency=0.003), True, run)
    _, explicit_plain = assemble_run(AssemblySettings(latency=0.003), False, run)
    np.testing.assert_array_equal(explicit, explicit_plain)
    host, host_stamps = assemble_run(AssemblySettings(timestamps="host"), True, run)
    np.testing.assert_array_equal(host_stamps, run.arrival)
    assert host.clock.path_latency is None  # host mode does not calibrate
