"""Synthetic clock streams for the device clock's sans-I/O tests (``tests/test_clock*.py``).

A device whose millisecond counter runs ``ppm`` fast, scans whose step 0 happens at known host
times, arrivals delayed by a random latency, optionally a host clock step or a device reset
(:func:`simulate`), fed through a :class:`DeviceClock` and the session's host-step mapping
(:func:`feed`); TM1 bursts bounded by their round trips (:func:`tm_burst`); what a clock
reports (:func:`clock_report`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ranger_driver.clock import DeviceClock, HostSteps, WallMap

WRAP = 1 << 24
T0 = 1_765_000_000.0  # an epoch in December 2025


@dataclass
class Run:
    rel: np.ndarray  # true seconds since the start
    raw: np.ndarray  # 24-bit device timestamps
    arrival: np.ndarray  # host monotonic time (plus the epoch T0) of arrival
    truth: np.ndarray  # host wall time of the event + minimum latency
    wall_step: np.ndarray  # wall minus monotonic-plus-epoch at each arrival


def simulate(
    *,
    seconds: float = 120.0,
    hz: float = 40.0,
    ppm: float = 100.0,
    latency: tuple[float, float] = (0.0, 0.008),
    start_ms: float = 500_000.25,
    step_at: float | None = None,
    step: float = 0.0,
    reset_at: float | None = None,
    seed: int = 0,
    motor_jitter: float = 50e-6,
    locked: bool = False,
) -> Run:
    rng = np.random.default_rng(seed)
    n = int(seconds * hz)
    if locked:
        # Mirror on the clock's crystal: every revolution is exactly 1000/hz device ms.
        rel = np.arange(n) / hz / (1 + ppm * 1e-6)
    else:
        rel = np.arange(n) / hz + rng.normal(0.0, motor_jitter, n)
    dev_ms = start_ms + rel * 1000.0 * (1 + ppm * 1e-6)
    if reset_at is not None:
        after = rel >= reset_at
        dev_ms[after] = 30.0 + (rel[after] - reset_at) * 1000.0 * (1 + ppm * 1e-6)
    raw = np.floor(dev_ms).astype(np.int64) % WRAP
    lo, hi = latency
    arrival = T0 + rel + rng.uniform(lo, hi, n)
    wall_step = np.zeros(n)
    if step_at is not None:
        wall_step = np.where(arrival - T0 >= step_at, step, 0.0)
    # the truth is in wall time: the step applies to events after it
    truth = T0 + rel + lo + (np.where(rel >= step_at, step, 0.0) if step_at is not None else 0.0)
    return Run(rel=rel, raw=raw, arrival=arrival, truth=truth, wall_step=wall_step)


def clock_report(clock: DeviceClock) -> tuple:
    """Every figure the clock reports besides its stamps, for comparing two clocks."""
    return (
        clock.offset,
        clock.rate,
        clock.current_phase,
        clock.phase_tracked,
        clock.path_latency,
        clock.calibrated_latency,
        clock.resets,
        clock.reanchors,
    )


def feed(clock: DeviceClock, run: Run) -> np.ndarray:
    """Stamps in wall time: the filter on monotonic arrivals, plus the host clock's steps as
    sampled at each arrival (with 20 us of sampling noise)."""
    stamps = [
        clock.update(r, a) for r, a in zip(run.raw.tolist(), run.arrival.tolist(), strict=True)
    ]
    return to_wall(np.array(stamps), run, seed=99)


def to_wall(stamps: np.ndarray, run: Run, seed: int) -> np.ndarray:
    """Monotonic stamps to wall time as the session does: (wall - monotonic) sampled at each
    arrival (with 20 us of sampling noise) through HostSteps into a WallMap."""
    noise = np.random.default_rng(seed).normal(0.0, 20e-6, run.raw.size)
    samples = np.round((run.wall_step + noise) * 1e9).astype(np.int64).tolist()
    steps, wall = HostSteps(samples[0]), WallMap()
    out = []
    for t, a, w in zip(stamps.tolist(), run.arrival.tolist(), samples, strict=True):
        seen = steps.steps
        step = steps.observe(w, round(a * 1e9))
        if steps.steps != seen:
            wall.set(step / 1e9, steps.since_ns / 1e9)
        out.append(wall(t))
    return np.array(out)


def abs_ms(err: np.ndarray) -> np.ndarray:
    return np.abs(err) * 1e3


def tm_burst(
    clock: DeviceClock,
    *,
    start_ms: float = 500_000.25,
    ppm: float = 100.0,
    n: int = 16,
    seed: int = 0,
    on_tick: bool = True,
    answer: tuple[float, float] = (0.0002, 0.002),
    at: float = T0,
    told: bool = True,
) -> None:
    """TM1 round trips ending 0.2 s before ``at`` (the first scan), fed as calibration.

    The unit's clock reads ``start_ms + (h - at) * 1000 * (1 + ppm)`` at host time ``h``. A
    request arrives 0.05-0.2 ms after it was sent; ``on_tick``: the unit answers on its next
    1 ms tick (its counter just incremented), else at once (its clock anywhere in the tick);
    the answer takes ``answer`` (uniform) to arrive. ``told``: an on-tick unit's answers are
    fed as such (its model table says so); else the clock takes them as read anywhere.
    """
    tell = True if on_tick and told else None
    rng = np.random.default_rng(seed)
    scale = 1000.0 * (1 + ppm * 1e-6)
    t = at - 0.2 - n * 0.006
    for _ in range(n):
        arrived = t + rng.uniform(0.00005, 0.0002)
        dev = start_ms + (arrived - at) * scale
        if on_tick:
            dev = math.ceil(dev)
        read = at + (dev - start_ms) / scale
        received = read + rng.uniform(*answer)
        clock.add_calibration(math.floor(dev + 1e-9) % WRAP, t, received, on_tick=tell)
        t = received + rng.uniform(0.0, 0.004)
