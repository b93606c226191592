"""The device clock filter put together (:class:`DeviceClock`), and where in a revolution a
Hokuyo stamp refers (:func:`step_time_offset`)."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

from .calibration import Calibration
from .counter import CounterUnwrap
from .envelope import Envelope
from .params import ClockParams
from .phase import PhaseFit

# Arrival times beyond this are not epoch seconds of any plausible clock; refusing them keeps
# every difference the filter computes finite.
_ARRIVAL_LIMIT = 1e12


def step_time_offset(first_step: int, steps_per_rev: int, scan_rate: float) -> float:
    """Seconds from step 0 (where a Hokuyo timestamp refers) to ``first_step`` of a revolution.

    ``steps_per_rev`` is ARES of the PP reply; ``scan_rate`` is revolutions per second (SCAN/60).
    """
    if first_step < 0:
        raise ValueError(f"first_step must be >= 0, got {first_step}")
    if steps_per_rev <= 0:
        raise ValueError(f"steps_per_rev must be > 0, got {steps_per_rev}")
    if not (math.isfinite(scan_rate) and scan_rate > 0):
        raise ValueError(f"scan_rate must be a positive number of revolutions/s, got {scan_rate}")
    return first_step / (steps_per_rev * scan_rate)


class DeviceClock:
    """Maps raw device timestamps (a wrapping tick counter) to host wall time, passively.

    Settings: a :class:`ClockParams`, or its fields as keywords (``DeviceClock(tick=...)``),
    or both (the keywords replace fields of ``params``). Composed of a :class:`CounterUnwrap`
    (:attr:`counter`), a :class:`PhaseFit` (:attr:`phase`), an :class:`Envelope`
    (:attr:`envelope`) and a :class:`Calibration` (:attr:`calibration`).
    """

    def __init__(self, params: ClockParams | None = None, **changes: Any) -> None:
        params = replace(params or ClockParams(), **changes) if changes else params or ClockParams()
        self.params = params
        self.tick = float(params.tick)
        self.wrap_bits = params.wrap_bits
        self.counter = CounterUnwrap(params)
        self.phase = PhaseFit(params)
        self.envelope = Envelope(params, self.phase)
        self.envelope.defer_close = True  # the fits run in settle(), after the stamp
        self.calibration = Calibration(params)
        self.latency = params.latency  # validated by the property setter
        self._resets = 0
        self._samples = 0
        self._reanchors = 0
        self._last_reason = ""

    # ---------------------------------------------------------------- reporting

    @property
    def latency(self) -> float:
        """Constant seconds subtracted from every estimate (``L_min`` if known)."""
        return self._latency

    @latency.setter
    def latency(self, value: float) -> None:
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f"latency must be finite, got {value}")
        self._latency = value

    @property
    def rate(self) -> float:
        """Host seconds per device second (1 - drift for a device clock running fast)."""
        self.settle()
        return 1.0 + self.envelope.s

    @property
    def offset(self) -> float | None:
        """Host time of unwrapped device time 0 of the current epoch: host = offset + rate*t.

        ``t`` is the unwrapped counter in seconds (``unwrap(raw) * tick``); the sub-tick phase of
        the latest event (:attr:`current_phase`) is included. None before the first sample of the
        current segment.
        """
        self.settle()
        env = self.envelope
        if env.ref is None or env.points == 0:
            return None
        return env.ref + env.c + (1.0 + env.s) * self.phase.current * self.tick - self._latency

    @property
    def tick_phase(self) -> float:
        """Fraction of a tick added to a stamp while the sub-tick phase is not tracked:
        configured, or 0 if phase locked, else 0.5."""
        self.settle()
        return self.phase.tick_phase

    @property
    def current_phase(self) -> float:
        """Fraction of a tick added to the latest stamp (and by :meth:`to_host`): the tracked
        sub-tick phase of the latest event when the events fit a steady period, else
        :attr:`tick_phase`."""
        self.settle()
        return self.phase.current

    @property
    def phase_tracked(self) -> bool:
        """True while the stamps fit a steady event period and their sub-tick phase is used."""
        self.settle()
        return self.phase.tracked

    @property
    def samples(self) -> int:
        """Pairs accepted by :meth:`update`."""
        return self._samples

    @property
    def resets(self) -> int:
        """Device clock resets: detected by :meth:`unwrap` or announced by :meth:`reset`."""
        return self._resets

    @property
    def reanchors(self) -> int:
        """Segments started because the device clock jumped ahead (arrivals below the envelope)."""
        return self._reanchors

    @property
    def last_discontinuity(self) -> str:
        """Why the filter last re-anchored: "", "device reset" or "device clock ahead". For
        warnings; the filter has already dealt with it."""
        return self._last_reason

    @property
    def rate_known(self) -> bool:
        """True once the drift has been fitted (until then the rate is assumed to be 1)."""
        self.settle()
        return self.envelope.rate_known

    @property
    def calibrated_latency(self) -> float | None:
        """``L_min`` estimated from TM samples of the current segment, None if there are none.

        Median over the narrowest round trips of (envelope - round-trip midpoint). Assign it to
        :attr:`latency` to make estimates refer to the event itself.
        """
        self.settle()
        if self.envelope.ref is None or self.envelope.points == 0:
            return None
        return self.calibration.envelope_latency(self.envelope)

    @property
    def path_latency(self) -> float | None:
        """``L_min`` measured by the latest TM burst; None before the burst has met a scan.

        The envelope's height above the burst's zero (:meth:`Calibration.follow`): the least
        delay from a device time to its arrival, measured on the very minimum the envelope
        rests on, for ``calibration_span`` device seconds after the burst; then it stands. It
        outlives a re-anchored segment; a later burst measures it afresh. :attr:`latency` is
        not changed. Read right after :meth:`update`, it is the value of that update's stamp
        (a block close left to :meth:`settle` has not moved it yet).
        """
        return self.calibration.path_latency

    # ---------------------------------------------------------------- counter

    def unwrap(self, raw: int) -> int:
        """Unwrapped tick count for a raw counter value; advances the unwrapping state.

        The rules are :class:`CounterUnwrap`'s; a device clock reset it finds is counted in
        :attr:`resets`, and :meth:`update` re-anchors the filter.
        """
        self.settle()
        x, _ = self._unwrap_commit(self.counter.check(raw))
        return x

    def _unwrap_commit(self, raw: int) -> tuple[int, bool]:
        x, reset = self.counter.commit(raw)
        if reset:
            self._resets += 1
            self._last_reason = "device reset"
            self.envelope.begin_segment()
            self.phase.restart()
        return x, reset

    def reset(self) -> None:
        """The device clock was reset (the adapter sent RS or reopened the device).

        Forgets the counter history and re-anchors the offset; the drift estimate is kept, since
        the oscillator is the same.
        """
        self.settle()
        self.counter.forget()
        self._resets += 1
        self._last_reason = "device reset"
        self.envelope.begin_segment()
        self.phase.restart()
        self.phase.latest = None

    # ---------------------------------------------------------------- mapping

    def update(self, raw_device_time: int, arrival: float) -> float:
        """Feed one (device timestamp, host arrival time) pair; return the device time in host time.

        ``arrival`` is host wall time in seconds (epoch) at which the data carrying the
        timestamp arrived. Raises ValueError for a non-integer or out-of-range timestamp and for a
        non-finite or implausible arrival time; never for any other input.
        """
        self.settle()  # (nothing to do once a live loop has settled)
        raw = self.counter.check(raw_device_time)
        arrival = _check_arrival(arrival)
        x, _ = self._unwrap_commit(raw)
        self._samples += 1
        # te: the event's device time with its sub-tick phase, tracked or assumed. Untracked
        # points are stored at the start of their tick, the phase added on output, so that they
        # only ever lie above the envelope of tracked points (which sit at their events): mixed
        # in a window, the tracked points set the envelope.
        key, psi = self.phase.observe(x)
        te = (x + (psi or 0.0)) * self.tick
        env = self.envelope
        if env.add(x, te, arrival, key):
            self._last_reason = "device clock ahead"
            self._reanchors += 1
        host = env.at((x + self.phase.current) * self.tick) - self._latency
        self.calibration.follow(env, self._resets)
        return host

    def settle(self) -> bool:
        """Finish what the latest :meth:`update` left: the block close it made due, once a
        ``block`` of device time (the phase line's refit, the drift fit, the intercept).

        Its stamp was made with the envelope before the close (with :attr:`path_latency` of
        the same moment); the state after the close is the same whenever it runs before the
        next sample, so a live loop calls this once the scan's lines are written (off the
        path from arrival to log), and a replay that never calls it makes the same stamps:
        every method but :attr:`path_latency` runs it first. True if a close ran.
        """
        envelope = self.envelope
        if envelope.close_due is None or not envelope.settle():
            return False  # (the check first: most scans have nothing due, a call less each)
        self.calibration.follow(self.envelope, self._resets, again=True)
        return True

    def to_host(self, raw_device_time: int) -> float:
        """Host time of a device timestamp with the current estimate; changes nothing.

        The stamp gets the sub-tick phase of the latest event (:attr:`current_phase`).

        Before the first scan sample of the current segment, the best TM calibration sample of the
        segment is used if there is one (that maps to true time: no ``L_min`` in it). Raises
        ValueError if there is nothing to map with, or if ``raw_device_time`` would be a counter
        reset (feed it through :meth:`update`).
        """
        self.settle()
        raw = self.counter.check(raw_device_time)
        env = self.envelope
        if self.counter.last_raw is None and env.points == 0 and not self.calibration:
            raise ValueError("no samples yet: nothing to map the device clock with")
        x, reset = self.counter.peek(raw)
        if reset:
            raise ValueError(f"device time {raw} is a counter reset; feed it through update()")
        t = (x + self.phase.current) * self.tick
        if env.points:
            return env.at(t) - self._latency
        return self.calibration.map(t, env.seg, env.s)

    def add_calibration(
        self, device_time: int, t_sent: float, t_received: float, on_tick: bool | None = None
    ) -> None:
        """Add a round-trip-bounded sample: a TM1 answer ``device_time``, requested at host time
        ``t_sent`` and received at ``t_received`` (``on_tick``: the unit answers on its tick,
        as its model table says; None: ``tm_on_tick``).

        The device read its clock somewhere in between, so its true host time is the midpoint
        give or take half the round trip. Used for :attr:`calibrated_latency`,
        :attr:`path_latency` and for mapping before the first scan arrives; it does not move
        the envelope, but a reading the envelope puts well before ``t_sent`` (the clock
        restarted behind it, :meth:`Envelope.behind`) re-anchors as :meth:`reset` does.
        """
        self.settle()
        raw = self.counter.check(device_time)
        t_sent = _check_arrival(t_sent, "t_sent")
        t_received = _check_arrival(t_received, "t_received")
        if t_received < t_sent:
            raise ValueError(f"t_received {t_received} is before t_sent {t_sent}")
        x = self._commit_reading(raw, t_sent)
        env = self.envelope
        if self.calibration.add(x, t_sent, t_received, env.seg, self._resets, on_tick):
            env.new_path()  # a restarted stream: its minima are measured afresh

    def check_reading(self, device_time: int, earliest: float) -> bool:
        """A coarse reading of the device clock, taken no earlier than host time ``earliest``
        (a Hokuyo's II TIME): advances the counter, and re-anchors as :meth:`reset` does if
        the envelope puts it well before ``earliest`` (:meth:`Envelope.behind`). True if so."""
        self.settle()
        raw = self.counter.check(device_time)
        resets = self._resets
        self._commit_reading(raw, _check_arrival(earliest, "earliest"))
        return self._resets != resets

    def _commit_reading(self, raw: int, earliest: float) -> int:
        x, _ = self._unwrap_commit(raw)
        if self.envelope.behind(x * self.tick, earliest):
            # true host time says the clock restarted, though the counter went on plausibly
            self.reset()
            x, _ = self._unwrap_commit(raw)
        return x


def _check_arrival(value: float, name: str = "arrival") -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number of seconds, got {value!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    if abs(value) > _ARRIVAL_LIMIT:
        raise ValueError(f"{name} {value} is not a plausible epoch time in seconds")
    return value
