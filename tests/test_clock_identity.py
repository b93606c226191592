"""The device clock's fast paths give the very floats of the plain algorithm, stamp by stamp.

The filter keeps its offset window as numpy columns and fits its phase line with reused
buffers, for speed on the stamp path. Here a clock whose :class:`PhaseLine` fit and whose
sliding minimum (the offset window's points lower than every later one) are computed the
plain way, point by point from deques and lists as the filter first did, is the slow
reference: both clocks are fed the same streams (periods whole and not, jitter, counter
wraps, resets announced and not, jumps of the device clock, stalls, gaps, TM bursts) and
every output must be equal, not close.

This guards speed work, not the algorithm: both clocks run the same drift fit and TM
calibration. Issue 25 changed those on purpose (the drift from the median slope of pooled
block minima over a growing baseline instead of their lower hull; the path latency measured
against the envelope's own minimum instead of a minimum over the scans 2-10 s after the
burst, which had its own numpy fast path and reference here): the path latency now has no
fast path to guard, so its reference went with the scans' columns, and the accuracy of the
new algorithm is shown against simulated truth in tests/test_clock*.py and the bench table.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from helpers.clock_streams import clock_report
from hypothesis import given, settings
from hypothesis import strategies as st

from ranger_driver.clock import ClockParams, DeviceClock, Envelope, PhaseLine
from ranger_driver.clock import phase as phase_module

T0 = 1_765_000_000.0


class _RefPhaseLine(PhaseLine):
    """The line fitted from the window's tuples, one slope at a time."""

    def fit(self) -> None:
        items = self._items
        self.model = None
        if len(items) < phase_module._PHASE_MIN_EVENTS:
            return
        arr = np.array(items, dtype=np.float64)
        k, x = arr[:, 0], arr[:, 1]
        span = k[-1] - k[0]
        if span <= 0:
            return

        def width(p: float) -> float:
            u = x - p * k
            return u.min() + 1.0 - u.max()

        centre = (x[-1] - x[0]) / span
        grid = np.linspace(centre - 2.0 / span, centre + 2.0 / span, phase_module._PHASE_GRID)
        w = np.array([width(p) for p in grid])
        w_max = float(w.max())
        if w_max < -phase_module._PHASE_SLACK:
            return
        floor = min(0.0, w_max) - phase_module._PHASE_FIT_MARGIN
        inside = [i for i in range(len(grid)) if w[i] >= floor]
        edges = []
        for i, j in ((inside[0], inside[0] - 1), (inside[-1], inside[-1] + 1)):
            if not 0 <= j < len(grid):
                edges.append(float(grid[i]))
                continue
            good, bad = float(grid[i]), float(grid[j])
            for _ in range(phase_module._PHASE_BISECTIONS):
                mid = 0.5 * (good + bad)
                if width(mid) >= floor:
                    good = mid
                else:
                    bad = mid
            edges.append(good)
        p = 0.5 * (edges[0] + edges[1])
        u = x - p * k
        self._period = p
        self.model = (0.5 * (float(u.max()) + float(u.min()) + 1.0), p)


class _RefEnvelope(Envelope):
    """The offset window as a deque of (tau, t, arrival, key), its points retimed and its
    sliding minimum rebuilt one point at a time."""

    def __init__(self, params: ClockParams, phase: phase_module.PhaseFit) -> None:
        self._ref_pts: deque[tuple[float, float, float, tuple | None]] = deque()
        super().__init__(params, phase)

    def begin_segment(self) -> None:
        super().begin_segment()
        self._ref_pts.clear()

    def new_path(self) -> None:
        super().new_path()
        self._ref_pts.clear()

    def _add_point(self, tau, t, arrival, residual, key) -> None:
        self._ref_pts.append((tau, t, arrival, key))  # before a block it closes reads it
        super()._add_point(tau, t, arrival, residual, key)

    def _expire(self) -> None:
        horizon = self._tau - self._offset_window
        pts = self._ref_pts
        while len(pts) > 1 and pts[0][0] < horizon:
            pts.popleft()
        super()._expire()

    def _rebuild_pin(self) -> None:
        self._drop_tau = None
        pin = self._pin
        pin.clear()
        if not self._ref_pts:
            return
        line = self._phase.line
        model = None if line is None else line.model
        retimed = deque()
        for tau, t, arrival, key in self._ref_pts:
            if model is not None and key is not None and key[0] == line.epoch:
                d, p = model
                t = (line.origin + d + float(key[1]) * p) * self.tick
            retimed.append((tau, t, arrival, key))
            v = arrival - self.ref - t - self.s * t
            while pin and pin[-1][1] >= v:
                pin.pop()
            pin.append((tau, v))
        self._ref_pts = retimed
        self.c = pin[0][1]


def reference_clock(params: ClockParams) -> DeviceClock:
    clock = DeviceClock(params)
    if clock.phase.line is not None:
        clock.phase.line = _RefPhaseLine(params.phase_window / params.tick)
    clock.envelope = _RefEnvelope(params, clock.phase)
    clock.envelope.defer_close = True  # as the clock's own: the close after the stamp
    return clock


# ------------------------------------------------------------------------- streams


@dataclass(frozen=True)
class Stream:
    """A scanner's stamps and arrivals: ``period`` device ticks per scan, the device clock
    ``ppm`` fast, each scan's event off its line by ``jitter`` ticks (s.d.), arrivals a
    ``floor`` plus an exponential of mean ``spread`` seconds late; ``events``: (scan index,
    what happens before it)."""

    params: ClockParams
    period: float
    ppm: float
    jitter: float
    start: int
    floor: float
    spread: float
    n: int
    events: tuple[tuple[int, str], ...]
    seed: int


EVENTS = ("reset", "announced reset", "jump", "gap", "stall", "tm", "back")


def operations(s: Stream) -> list[tuple]:
    """("scan", raw, arrival), ("tm", raw, sent, received) and ("reset",) in order."""
    rng = np.random.default_rng(s.seed)
    modulus = 1 << s.params.wrap_bits
    tick = s.params.tick
    rate = 1.0 + s.ppm * 1e-6
    ops: list[tuple] = []
    events: dict[int, list[str]] = {}
    for i, kind in s.events:
        events.setdefault(i, []).append(kind)
    t = 0.0  # host seconds after T0 of the next scan's event
    dev = float(s.start)  # device ticks at it
    stall_until = -math.inf
    last_arrival = -math.inf
    for i in range(s.n):
        for kind in events.get(i, ()):
            if kind in ("reset", "announced reset"):
                dev = float(rng.integers(0, 2000))
                if kind == "announced reset":
                    ops.append(("reset",))
            elif kind == "jump":
                dev += float(rng.integers(3, 400))
            elif kind == "back":
                dev -= float(rng.integers(1, 3))
            elif kind == "gap":
                pause = float(rng.uniform(0.2, 4.0))
                t += pause
                dev += pause / tick * rate
            elif kind == "stall":
                stall_until = t + float(rng.uniform(0.05, 1.0))
            elif kind == "tm":
                sent = t - 0.05
                for _ in range(int(rng.integers(3, 11))):
                    read = sent + float(rng.uniform(0.0, 0.002))
                    received = read + float(rng.uniform(0.0003, 0.004))
                    raw = math.floor(dev + (read - t) / tick * rate) % modulus
                    ops.append(("tm", raw, T0 + sent, T0 + received))
                    sent = received + 0.001
        x = math.floor(dev + float(rng.normal(0.0, s.jitter)) if s.jitter else dev)
        arrival = t + s.floor + float(rng.exponential(s.spread))
        arrival = max(arrival, stall_until + 1e-5 * (i % 7), last_arrival)
        last_arrival = arrival
        ops.append(("scan", x % modulus, T0 + arrival))
        t += s.period * tick / rate
        dev += s.period
    return ops


def outputs(clock: DeviceClock, ops: list[tuple]) -> list:
    """Every value the clock gives for the stream: each stamp, and what it reports after each
    operation."""
    got: list = []
    for op in ops:
        if op[0] == "scan":
            got.append(clock.update(op[1], op[2]))
            got.append(clock.to_host(op[1]))
        elif op[0] == "tm":
            clock.add_calibration(op[1], op[2], op[3])
        else:
            clock.reset()
        got.append(clock_report(clock))
    return got


def assert_identical(s: Stream) -> None:
    ops = operations(s)
    fast = outputs(DeviceClock(s.params), ops)
    slow = outputs(reference_clock(s.params), ops)
    assert len(fast) == len(slow)
    for i, (a, b) in enumerate(zip(fast, slow, strict=True)):
        assert a == b, f"output {i} differs: {a!r} != {b!r}"


# Small windows fill and slide within short streams; the defaults are the logger's own.
SMALL = ClockParams(window=4.0, offset_window=3.0, block=0.25, phase_window=2.5)
SMALL_16BIT = ClockParams(
    window=4.0, offset_window=3.0, block=0.25, phase_window=2.5, wrap_bits=16, max_gap=20.0
)
SMALL_FINE_TICK = ClockParams(
    window=4.0, offset_window=3.0, block=0.25, phase_window=2.5, tick=2.5e-4
)
SMALL_FIXED_PHASE = ClockParams(window=4.0, offset_window=3.0, block=0.25, tick_phase=0.3)


@st.composite
def streams(draw: st.DrawFn) -> Stream:
    params = draw(
        st.sampled_from(
            [SMALL, SMALL, SMALL_16BIT, SMALL_FINE_TICK, SMALL_FIXED_PHASE, ClockParams()]
        )
    )
    n = draw(st.integers(20, 1500 if params.phase_window < 10 else 2400))
    modulus = 1 << params.wrap_bits
    return Stream(
        params=params,
        period=draw(
            st.one_of(
                st.integers(4, 120).map(float),  # a mirror on the clock's crystal
                st.floats(4.0, 120.0),
                st.floats(2.0, 4.0),  # too few ticks per scan to count events
            )
        ),
        ppm=draw(st.floats(-2000.0, 2000.0)),
        jitter=draw(st.sampled_from([0.0, 0.0, 0.05, 0.4, 3.0])),
        start=draw(st.one_of(st.integers(0, modulus - 1), st.just(modulus - 3000))),
        floor=draw(st.floats(0.0, 0.02)),
        spread=draw(st.sampled_from([1e-5, 5e-4, 3e-3])),
        n=n,
        events=tuple(
            draw(st.lists(st.tuples(st.integers(0, n), st.sampled_from(EVENTS)), max_size=8))
        ),
        seed=draw(st.integers(0, 2**32 - 1)),
    )


@settings(max_examples=80, deadline=None)
@given(streams())
def test_every_output_equals_the_plain_algorithm(s: Stream) -> None:
    assert_identical(s)


def test_long_runs_with_full_windows_equal_the_plain_algorithm() -> None:
    """The logger's own settings over minutes: the phase window full and refitted every fifth
    block, the offset and drift windows sliding; a crystal mirror (whole period), one held in
    host time (the phase crawls), a jittering free one, with TM bursts, a jump and a reset."""
    for period, jitter, events in (
        (25.0, 0.0, ((10, "tm"), (3000, "tm"), (6000, "jump"))),
        (25.0 * 1.0001, 0.0, ((10, "tm"), (5000, "gap"), (7000, "announced reset"))),
        (25.0 * 0.9988, 0.05, ((10, "tm"), (4000, "stall"), (6500, "reset"))),
    ):
        assert_identical(
            Stream(ClockParams(), period, 100.0, jitter, 500_000, 0.002, 5e-4, 9000, events, 7)
        )
