"""The device clock's phase tracker on its own: PhaseLine (sub-tick phase of periodic events
from their quantised stamps) and PhaseFit (configured, assumed, locked or fitted phases)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ranger_driver.clock import ClockParams, PhaseFit, PhaseLine
from ranger_driver.clock.phase import _PHASE_MIN_EVENTS


def steady_stamps(n: int, period: float, start: float = 1000.3) -> list[int]:
    """Stamps (ticks) of ``n`` events ``period`` ticks apart, no jitter."""
    return [math.floor(start + k * period) for k in range(n)]


def test_phase_line_places_steady_events_within_their_tick() -> None:
    line = PhaseLine(window_ticks=20_000.0)
    period, start = 25.03, 1000.3
    keys = [(line.add(x), x) for x in steady_stamps(400, period, start)]
    assert [k for k, _ in keys] == list(range(400))
    line.fit()
    assert line.model is not None
    for k, x in keys[-50:]:
        assert line.phase(k, x) == pytest.approx(start + k * period - x, abs=0.05)


def test_phase_line_restarts_on_a_step_that_is_no_whole_number_of_periods() -> None:
    line = PhaseLine(window_ticks=20_000.0)
    for x in steady_stamps(50, 25.0):
        line.add(x)
    epoch = line.epoch
    assert line.add(steady_stamps(50, 25.0)[-1] + 37) == 0  # 1.5 periods: counted afresh
    assert line.epoch == epoch + 1


def test_phase_fit_configured_assumed_and_locked() -> None:
    fixed = PhaseFit(ClockParams(tick_phase=0.25))
    assert fixed.observe(1234) == (None, None)
    assert (fixed.current, fixed.tracked, fixed.refit()) == (0.25, False, False)
    free = PhaseFit(ClockParams())
    assert free.tick_phase == 0.5  # nothing known: the middle of the tick
    for _ in range(7):
        free.forward_step(25)
    assert free.tick_phase == 0.5  # too few steps to call it locked
    free.forward_step(50)
    assert free.tick_phase == 0.0  # every step a multiple of 25 ticks: phase locked
    free.forward_step(1)
    assert free.tick_phase == 0.5


def test_phase_fit_refits_and_names_stored_points_by_their_key() -> None:
    fit = PhaseFit(ClockParams(tick=0.001, phase_window=20.0))
    observed = [fit.observe(x) for x in steady_stamps(100, 25.03)]
    assert fit.latest is None and not fit.tracked
    assert fit.refit() and fit.tracked
    key, _ = observed[-1]
    psi = fit.phase_of(key)
    assert psi is not None and 0.0 <= psi < 1.0
    assert fit.retime(0.0, key) == pytest.approx((key[2] + psi) * 0.001)
    assert fit.retime(0.5, None) == 0.5
    fit.restart()
    assert fit.phase_of(key) is None  # a key of the line before the restart


class PlainLine(PhaseLine):
    """The phase line fitted over every stamp of its window: the reference of the hull fit."""

    _reduce = False


# One event of a stream: events passed over (1 = the next one), a step that counts no whole
# number of periods (the line starts again), or a restart of the counter.
_event = st.one_of(
    st.integers(1, 3).map(lambda m: ("step", m)),
    st.just(("odd", 0)),
    st.just(("restart", 0)),
)


def phase_stream(
    draw: st.DrawFn, longest: int, window: tuple[float, float]
) -> tuple[float, list[tuple[str, int]], list[int], int]:
    """(window in ticks, the events, their stamps, events between fits), drawn."""
    period = draw(st.floats(4.5, 120.0))
    jitter = draw(st.sampled_from([0.0, 0.05, 0.3]))
    window_events = draw(st.floats(*window))
    # the origin: up to 2**46 ticks in, where rounding stops the reduction (read every stamp)
    t = float(draw(st.sampled_from([0, 1000, 2**24 - 3000, 2**40, 2**46]))) + draw(
        st.floats(0.0, 1.0)
    )
    # mostly steady events, now and then a jump that starts the line again
    n = draw(st.integers(_PHASE_MIN_EVENTS, longest))
    kinds = draw(st.lists(st.tuples(st.integers(0, n), _event), max_size=4))
    events = [("step", 1)] * n
    for i, event in kinds:
        events[min(i, n - 1)] = event
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    stamps = []
    for kind, m in events:
        t += m * period + rng.normal(0.0, jitter) if jitter else m * period
        if kind == "odd":
            t += 0.5 * period
        stamps.append(math.floor(t))
    return window_events * period, events, stamps, draw(st.integers(20, 200))


def assert_hull_fit_is_the_plain_fit(
    window: float, events: list[tuple[str, int]], stamps: list[int], every: int
) -> None:
    reduced, plain = PhaseLine(window), PlainLine(window)
    for i, ((kind, _), x) in enumerate(zip(events, stamps, strict=True)):
        if kind == "restart":
            reduced.reset()
            plain.reset()
        k = reduced.add(x)
        assert plain.add(x) == k
        if i % every == every - 1:
            reduced.fit()
            plain.fit()
            assert reduced.model == plain.model  # bit for bit


@settings(max_examples=40)
@given(st.data())
def test_hull_fit_gives_the_plain_fit_bit_for_bit(data: st.DataObject) -> None:
    """Random stamp streams (missed events, jumps, restarts, origins from 0 to past where the
    reduction gives way): the phase line's hull fit equals the fit over every stamp."""
    assert_hull_fit_is_the_plain_fit(*data.draw(st.composite(phase_stream)(600, (100.0, 400.0))))


@pytest.mark.slow
@settings(max_examples=60)
@given(st.data())
def test_hull_fit_gives_the_plain_fit_over_long_windows(data: st.DataObject) -> None:
    """As above, with windows of up to 3000 events (60 s at 40 Hz and more)."""
    stream = st.composite(phase_stream)(4000, (400.0, 3000.0))
    assert_hull_fit_is_the_plain_fit(*data.draw(stream))


def test_hull_fit_reads_few_points_and_every_stamp_at_a_tie() -> None:
    """Over 60 s of steady 40 Hz stamps the fit reads the hull points, a few hundred of the
    2400; with a period of exactly 76/3 ticks the grid's middle slope is the slope of hull
    edges with stamps left out on them (which may round below the edge's ends there): that
    row of the grid reads every stamp, and the model is the plain fit's."""
    for period, start in ((25.0312, 1000.3), (76.0 / 3.0, 1000.0)):
        line, plain = PhaseLine(100_000.0), PlainLine(100_000.0)
        for x in steady_stamps(2401, period, start):
            line.add(x)
            plain.add(x)
        k, x = line._rows.latest(len(line._items))
        support = line._support.points(k, x)
        assert support is not None and len(support.k) < len(k) / 4
        line.fit()
        plain.fit()
        assert line.model == plain.model is not None
    span = k[-1] - k[0]
    centre = (x[-1] - x[0]) / span
    assert centre in support.ties
    grid = np.linspace(centre - 2.0 / span, centre + 2.0 / span, 65)
    assert support.near(grid).nonzero()[0].tolist() == [32]
