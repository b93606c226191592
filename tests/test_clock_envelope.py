"""The device clock's envelope on its own: the lower envelope of (device time, arrival - device
time), its drift from the median slope between block minima, its intercept, its segments.

Streams here are synthetic, in simulated time: scans 25 ms apart whose arrivals sit on a
latency floor that is either hard (the end of the revolution plus 50 us) or layered as
``fakes/timing.py`` builds it (a 2 ms firmware loop the reply waits one to two passes of, the
transfer of 3.3 kB at full-speed USB's 1216 bytes/ms, 1 ms host frames), plus 0-8 ms of
random delay. With the mirror held in host time the loop's phase crawls against the scans,
so the layered floor itself moves by a loop over tens of seconds: the block minima scatter by
0.5-3 ms.
"""

from __future__ import annotations

import numpy as np
import pytest

from ranger_driver.clock import ClockParams, Envelope, PhaseFit
from ranger_driver.clock.drift import _pair_slope

T0 = 1_765_000_000.0


def scans(
    seconds: float, ppm: float, seed: int, *, layered: bool, late: tuple | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ticks, arrival, host seconds of step 0) of a 40 Hz mirror held in host time."""
    rng = np.random.default_rng(seed)
    rate = 1 + ppm * 1e-6
    h = np.arange(int(seconds * 40)) * 0.025 + 0.00037
    done = h + 0.0188  # the revolution's measured steps are done
    if layered:
        loop = 0.002 / rate  # device time
        passes = (np.floor((done + 0.0002 - h[0]) / loop + 1e-9) + 2) * loop + h[0]
        arrival = np.ceil((passes + 3300 / 1.216e6) / 0.001 - 1e-9) * 0.001
    else:
        arrival = done + 5e-5
    arrival = arrival + rng.uniform(0.0, 0.008, h.size)
    if late is not None:  # a busy host: every arrival of a stretch late
        start, end, by = late
        arrival[(h >= start) & (h < end)] += by
    ticks = np.floor((500.0 + h * rate) * 1000 + 1e-6).astype(np.int64)
    return ticks, T0 + arrival, h


def drift_errors(seconds: float, ppm: float, seed: int, **kw) -> tuple[np.ndarray, np.ndarray]:
    """(host seconds, drift error in ppm) after each scan through an envelope."""
    envelope = Envelope(ClockParams(), PhaseFit(ClockParams(tick_phase=0.0)))
    true = 1 / (1 + ppm * 1e-6) - 1  # host seconds per device second, less one
    ticks, arrival, h = scans(seconds, ppm, seed, **kw)
    errors = []
    for x, a in zip(ticks.tolist(), arrival.tolist(), strict=True):
        envelope.add(x, x * 0.001, a, None)
        errors.append((envelope.s - true) * 1e6)
    return h, np.abs(np.array(errors))


@pytest.mark.parametrize("seed", range(3))
def test_drift_with_a_hard_floor(seed: int) -> None:
    h, err = drift_errors(90.0, 100.0, seed, layered=False)
    assert err[h >= 20.0].max() <= 15.0 and err[h >= 40.0].max() <= 7.0


@pytest.mark.parametrize("seed", range(3))
def test_drift_with_a_layered_floor(seed: int) -> None:
    """Measured (4 seeds): the drift is within 10 ppm from 40 s on, within 35 from 20 s; at
    10 s it may still be 160 ppm off, the floor having moved by most of a loop in the seconds
    seen. Drift error times the device time it is carried stays under 0.85 ms from 20 s
    (while a TM burst is young: the stamps are its zero carried by the drift)."""
    h, err = drift_errors(90.0, 100.0, seed, layered=True)
    assert err[h >= 20.0].max() <= 35.0 and err[h >= 40.0].max() <= 10.0
    assert (err * 1e-6 * h)[h >= 20.0].max() <= 0.85e-3


def test_a_busy_spell_does_not_move_the_drift() -> None:
    """Two seconds of arrivals all 0.3 s late raise two block minima: the median slope moves
    by a few ppm, nothing like the 0.3 s in a minute a fit through them would be moved by."""
    h, quiet = drift_errors(90.0, 100.0, 1, layered=True)
    _, busy = drift_errors(90.0, 100.0, 1, layered=True, late=(30.0, 32.0, 0.3))
    assert busy[h >= 40.0].max() <= 10.0
    assert np.abs(busy - quiet)[h >= 40.0].max() <= 4.0  # measured 3.1


def test_pair_slope_is_the_median_over_distant_pairs() -> None:
    points = [(float(t), 1e-4 * t) for t in range(20)]
    assert _pair_slope(points) == pytest.approx(1e-4)
    # a few raised minima (late blocks) leave it where the rest put it
    raised = [(t, y + (0.3 if 5 <= t < 8 else 0.0)) for t, y in points]
    assert _pair_slope(raised) == pytest.approx(1e-4, abs=2e-6)
    assert _pair_slope(points[:1]) is None
    assert _pair_slope([(1.0, 0.0), (1.0, 1.0)]) is None  # no time between them


def test_envelope_fits_the_drift_and_rests_on_the_fastest_arrivals() -> None:
    envelope = Envelope(ClockParams(), PhaseFit(ClockParams(tick_phase=0.0)))
    ppm, rng = 200.0, np.random.default_rng(5)
    for i in range(40 * 40):
        x = 100_000 + round(i * 25 * (1 + ppm * 1e-6))
        arrival = T0 + i * 0.025 + rng.uniform(0.001, 0.009)
        assert not envelope.add(x, x * 0.001, arrival, None)
    assert envelope.rate_known and envelope.seg == 0
    assert envelope.s == pytest.approx(-ppm * 1e-6, abs=20e-6)
    # the envelope at a device time is the earliest arrival: 1 ms after the event
    t = (100_000 + round(1599 * 25 * (1 + ppm * 1e-6))) * 0.001
    assert envelope.at(t) == pytest.approx(T0 + 1599 * 0.025 + 0.001, abs=3e-4)


def test_envelope_starts_a_segment_when_the_device_clock_jumps_ahead() -> None:
    envelope = Envelope(ClockParams(), PhaseFit(ClockParams(tick_phase=0.0)))
    rng = np.random.default_rng(6)
    x = 100_000
    for i in range(400):
        x = 100_000 + 25 * i
        envelope.add(x, x * 0.001, T0 + i * 0.025 + rng.uniform(0.001, 0.009), None)
    assert envelope.add(x + 25 + 50, (x + 75) * 0.001, T0 + 400 * 0.025 + 0.001, None)
    assert envelope.seg == 1 and envelope.points == 1
    late = T0 + 401 * 0.025 + 0.3  # a late arrival only lies above: no new segment
    assert not envelope.add(x + 100, (x + 100) * 0.001, late, None)
