"""Device clock -> host wall time: a passive filter over (device time, arrival time) pairs.

A scanner stamps each scan with its own tick counter (a Hokuyo: ms, 24 bits, wrapping every
4.66 h, drifting by up to ~0.15 % against the host). The host sees each scan only when its bytes
arrive, 0-10 ms (USB) or more after the fact. :class:`DeviceClock` turns the device stamp into
host time without sending anything to the device.

What the stamp means
--------------------
For a device timestamp ``n`` (the event happened during tick ``n``), :meth:`DeviceClock.update`
and :meth:`DeviceClock.to_host` return

    host time of the event + L_min - latency

``L_min`` is the *smallest* delay from a device event to its arrival time as passed in (firmware,
transfer, OS). A passive filter cannot observe it - every arrival is at least ``L_min`` late and
arrivals are all it sees - so it maps a device time to its *earliest possible arrival*.
``latency`` is a constant the caller sets to remove what it knows of ``L_min``: a measured value,
the TM estimate :attr:`DeviceClock.calibrated_latency`, or for a Hokuyo at least the revolution
time from step 0 to the last measured step (a scan is only sent once complete):
``step_time_offset(last_step + 1, ares, rps)``.

For a Hokuyo the device timestamp belongs to step 0 of the revolution (SCIP 2.0 spec; scip.md
section 10.1), not to the first returned step. The filter gives the host time of step 0; the scan
assembler adds :func:`step_time_offset` (first returned step / (ARES * revolutions per second)) to
get the time of the first returned step, which is what the log records.

Sub-tick phase: the event is taken to lie half a tick after the counter changed to ``n``, which
centres the quantisation error, unless the stamps are *phase locked*: when every counter step
between samples is a multiple of one period of two or more ticks (a mirror driven off the clock's
own crystal, so each revolution starts at the same point within a tick), the envelope already
contains that fixed fraction of a tick and nothing is added (``tick_phase`` overrides both). A real
URG-04LX is not locked: its polled scans are 100 or 99 ms apart (scip.md section 12.2).

How the filter works
--------------------
Points ``(t, y)``, ``t`` the unwrapped device time in seconds and ``y = arrival - t``, lie on or
above a line ``y = c + s*t``, the lower envelope (``1 + s`` is host seconds per device second).
Latency only ever adds, so the envelope is found from minima, which late arrivals cannot pull:

* the drift ``s``: least squares through per-block minima (a block is a second of device time)
  over a sliding ``window``, with one intercept per *segment* so that re-anchoring keeps it;
* the intercept ``c``: the minimum of ``y - s*t`` over the last ``offset_window`` seconds.

A *segment* is a stretch without discontinuities. A new one starts (a new intercept, same drift)

* when the counter jumps back (device reset, RS) or wraps after an implausibly long gap (see
  :meth:`DeviceClock.unwrap`), or :meth:`DeviceClock.reset` is called;
* at once when an arrival lies more than ``step_min`` *below* the envelope, or the envelope falls
  by that much within a block (impossible unless the host clock stepped back or the device clock
  jumped ahead);
* when ``detect_samples`` arrivals in a row, spanning ``detect_time`` or more, lie clearly
  *above* it (the host clock stepped forward, like the +70 ms step of scip.md section 12.2); the
  segment starts with the later half of them. Arrivals all far later than that (3 x) and at the
  device's pace, not bunched like a backlog after a stall, make a step after ``detect_time_large``
  already. "Clearly" is 1.5 x the median residual (at least ``step_min``): steps within the
  latency spread go undetected and are absorbed after ``offset_window`` instead, and a latency
  plateau longer than ``detect_time`` is taken for a step (and undone when it ends).

The arrival times decide which clock the stamps are in: wall time (steps of the wall clock are
followed as above) or monotonic time plus a fixed epoch (nothing to follow). Take them as close
as possible to reading the data, always at the same point of a reply.

The host clock's own rate is assumed steady over ``window``: an abrupt change (a daemon slewing
at 500 ppm) costs a few ms for some seconds until the fit catches up. Pure computation: times are
passed in, nothing here reads a clock.

TM calibration (optional): an adapter that runs TM0/TM1/TM2 may feed each TM1 answer to
:meth:`DeviceClock.add_calibration` with the host times the request was sent and the answer
received. Such samples bound the *true* host time of a device time: they map device times before
the first scan, and once scans arrive give :attr:`DeviceClock.calibrated_latency`, an estimate of
``L_min``. Without them nothing changes.
"""

from __future__ import annotations

import math
import operator
from collections import deque

# Arrival times beyond this are not epoch seconds of any plausible clock; refusing them keeps
# every difference the filter computes finite.
_ARRIVAL_LIMIT = 1e12
# Calibration samples kept; start-up bursts are about ten.
_MAX_CALIBRATION = 64
# Block-residual medians that set the step threshold.
_RESIDUAL_MEDIANS = 15
# Fewest per-segment-demeaned block minima and least sum of squares (s^2) for a drift fit.
_MIN_FIT_BLOCKS = 3
_MIN_FIT_SXX = 1.5
# Arrivals later than this many thresholds, at the device's pace, are a step after
# detect_time_large already.
_LARGE_FACTOR = 3.0
# Forward counter steps seen before a common period of >= 2 ticks counts as phase locking.
_LOCK_MIN_STEPS = 8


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


def _check_positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value}")
    return value


class DeviceClock:
    """Maps raw device timestamps (a wrapping tick counter) to host wall time, passively.

    Parameters (all keyword-only; times in seconds):

    * ``tick``: seconds per counter tick; ``wrap_bits``: counter width.
    * ``expected_rate_ppm_max``: largest drift believed; the fitted drift is clamped to it.
    * ``window``: device time over which block minima feed the drift fit.
    * ``offset_window``: device time over which the lowest point pins the intercept; a forward
      step of the host clock too small to be detected is absorbed after this long.
    * ``block``: device time per block minimum.
    * ``latency``: constant subtracted from every estimate (settable later as an attribute).
    * ``tick_phase``: fraction of a tick added to a stamp; None chooses 0.5, or 0 once the stamps
      are seen to be phase locked.
    * ``step_min``: smallest host clock step (either way) treated as one.
    * ``detect_samples`` / ``detect_time``: how many late arrivals, spanning at least how much
      device time, make a forward step of the host clock; ``detect_time_large`` is the span that
      suffices when they are all more than three thresholds late and not a backlog.
    * ``max_gap``: longest gap across a counter wrap still taken as a wrap (else a reset).
    * ``max_backward``: largest backward counter step taken as jitter (else a reset).
    """

    def __init__(
        self,
        *,
        tick: float = 0.001,
        wrap_bits: int = 24,
        expected_rate_ppm_max: float = 2000.0,
        window: float = 30.0,
        offset_window: float = 10.0,
        block: float = 1.0,
        latency: float = 0.0,
        tick_phase: float | None = None,
        step_min: float = 0.002,
        detect_samples: int = 10,
        detect_time: float = 2.0,
        detect_time_large: float = 0.25,
        max_gap: float = 60.0,
        max_backward: float = 1.0,
    ) -> None:
        self.tick = _check_positive("tick", tick)
        if not (isinstance(wrap_bits, int) and 2 <= wrap_bits <= 64):
            raise ValueError(f"wrap_bits must be an int in 2..64, got {wrap_bits!r}")
        self.wrap_bits = wrap_bits
        self._modulus = 1 << wrap_bits
        self._half = self._modulus >> 1
        self._s_max = _check_positive("expected_rate_ppm_max", expected_rate_ppm_max) * 1e-6
        self._window = _check_positive("window", window)
        self._offset_window = _check_positive("offset_window", offset_window)
        self._block = _check_positive("block", block)
        self._step_min = _check_positive("step_min", step_min)
        if not (isinstance(detect_samples, int) and detect_samples >= 1):
            raise ValueError(f"detect_samples must be an int >= 1, got {detect_samples!r}")
        self._detect_samples = detect_samples
        self._detect_time = float(detect_time)
        self._detect_time_large = float(detect_time_large)
        for name, value in (("detect_time", detect_time), ("detect_time_large", detect_time_large)):
            if not (math.isfinite(float(value)) and float(value) >= 0):
                raise ValueError(f"{name} must be >= 0, got {value}")
        if tick_phase is not None:
            tick_phase = float(tick_phase)
            if not 0.0 <= tick_phase <= 1.0:
                raise ValueError(f"tick_phase must be None or in [0, 1], got {tick_phase}")
        self._fixed_phase = tick_phase
        # Greatest common divisor of forward counter steps between samples, and how many.
        self._step_gcd = 0
        self._step_count = 0
        # Counter deltas are judged in ticks; at least one tick of slack either way.
        self._max_gap_ticks = max(1, int(_check_positive("max_gap", max_gap) / self.tick))
        self._max_back_ticks = max(
            1, int(_check_positive("max_backward", max_backward) / self.tick)
        )
        if self._max_gap_ticks >= self._half or self._max_back_ticks >= self._half:
            raise ValueError("max_gap and max_backward must be below half the counter range")
        self.latency = latency  # validated by the property setter

        # Counter unwrapping.
        self._last_raw: int | None = None
        self._last_x = 0
        self._resets = 0
        self._samples = 0
        self._reanchors = 0

        # Envelope y = c + s*t in the current segment; y = arrival - ref - t.
        self._ref: float | None = None
        self._s = 0.0
        self._rate_known = False
        self._c = 0.0
        self._seg = 0
        self._seg_points = 0
        self._seg_tau = 0.0  # tau of the segment's first point
        self._last_reason = ""
        self._tau = 0.0  # device seconds elapsed, summed over segments: never goes back
        self._last_t = 0.0
        self._seg_last_x = 0
        self._pts: deque[tuple[float, float, float]] = deque()  # (tau, t, arrival)
        self._pin: deque[tuple[float, float]] = deque()  # (tau, v): ascending v, sliding minimum
        # Consecutive clearly-late points, not yet added: (tau, t, arrival, residual).
        self._run: list[tuple[float, float, float, float]] = []
        self._drop_tau: float | None = None  # start of the latest fall of the envelope, and
        self._drop_c = 0.0  # the intercept before it
        # Current block: start tau, best (v, t, arrival), residuals; closed blocks (tau, seg, t, y).
        self._blk_start = 0.0
        self._blk_best: tuple[float, float, float] | None = None
        self._blk_resid: list[float] = []
        self._blocks: deque[tuple[float, int, float, float]] = deque()
        self._resid_medians: deque[float] = deque(maxlen=_RESIDUAL_MEDIANS)
        self._thr = self._step_min  # "clearly" off the envelope; follows the latency spread
        # TM samples: (segment, device seconds incl. phase, midpoint, half round trip).
        self._cal: deque[tuple[int, float, float, float]] = deque(maxlen=_MAX_CALIBRATION)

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
        return 1.0 + self._s

    @property
    def offset(self) -> float | None:
        """Host time of unwrapped device time 0 of the current epoch: host = offset + rate*t.

        ``t`` is the unwrapped counter in seconds (``unwrap(raw) * tick``). None before the first
        sample of the current segment.
        """
        if self._ref is None or self._seg_points == 0:
            return None
        return self._ref + self._c + (1.0 + self._s) * self.tick_phase * self.tick - self._latency

    @property
    def tick_phase(self) -> float:
        """Fraction of a tick added to a timestamp: configured, or 0 if phase locked, else 0.5."""
        if self._fixed_phase is not None:
            return self._fixed_phase
        locked = self._step_gcd >= 2 and self._step_count >= _LOCK_MIN_STEPS
        return 0.0 if locked else 0.5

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
        """Segments started because of host clock steps or device jumps seen in arrival times."""
        return self._reanchors

    @property
    def last_discontinuity(self) -> str:
        """Why the filter last re-anchored: "", "device reset", "host clock back" (or device clock
        ahead) or "host clock forward". For warnings; the filter has already dealt with it."""
        return self._last_reason

    @property
    def rate_known(self) -> bool:
        """True once the drift has been fitted (until then the rate is assumed to be 1)."""
        return self._rate_known

    @property
    def calibrated_latency(self) -> float | None:
        """``L_min`` estimated from TM samples of the current segment, None if there are none.

        Median over the narrowest round trips of (envelope - round-trip midpoint). Assign it to
        :attr:`latency` to make estimates refer to the event itself.
        """
        if self._ref is None or self._seg_points == 0:
            return None
        usable = [c for c in self._cal if c[0] == self._seg]
        if not usable:
            return None
        narrowest = min(c[3] for c in usable)
        diffs = sorted(
            self._envelope(t) - mid for _, t, mid, half in usable if half <= 1.5 * narrowest + 1e-4
        )
        return diffs[len(diffs) // 2]

    # ---------------------------------------------------------------- counter

    def _check_raw(self, raw: int) -> int:
        try:
            value = operator.index(raw)
        except TypeError:
            raise ValueError(f"device time must be an integer tick count, got {raw!r}") from None
        if not 0 <= value < self._modulus:
            raise ValueError(
                f"device time {value} outside the {self.wrap_bits}-bit counter range "
                f"0..{self._modulus - 1}"
            )
        return value

    def _unwrap_peek(self, raw: int) -> tuple[int, bool]:
        """(unwrapped ticks, discontinuity) for ``raw``, without changing state."""
        if self._last_raw is None:
            return raw, False
        delta = (raw - self._last_raw) % self._modulus
        if delta < self._half:
            crossed = raw < self._last_raw
            # A counter that restarts from 0 looks like a wrap; only a short gap can be one.
            if crossed and delta > self._max_gap_ticks:
                return raw, True
            return self._last_x + delta, False
        back = self._modulus - delta
        if back <= self._max_back_ticks:
            return self._last_x - back, False
        return raw, True

    def unwrap(self, raw: int) -> int:
        """Unwrapped tick count for a raw counter value; advances the unwrapping state.

        Half-range rule: a step of less than half the counter range forward is forward (across a
        wrap if the value fell). A step back of up to ``max_backward`` seconds is jitter and
        unwraps to a slightly smaller value. A bigger step back, or a wrap after more than
        ``max_gap`` seconds, is a device clock reset (RS, power cycle): counted in :attr:`resets`,
        the count restarts at ``raw`` and :meth:`update` re-anchors the filter.
        """
        x, _ = self._unwrap_commit(self._check_raw(raw))
        return x

    def _unwrap_commit(self, raw: int) -> tuple[int, bool]:
        x, reset = self._unwrap_peek(raw)
        if reset:
            self._resets += 1
            self._last_reason = "device reset"
            self._begin_segment()
        self._last_raw = raw
        self._last_x = x
        return x, reset

    def reset(self) -> None:
        """The device clock was reset (the adapter sent RS or reopened the device).

        Forgets the counter history and re-anchors the offset; the drift estimate is kept, since
        the oscillator is the same.
        """
        self._last_raw = None
        self._last_x = 0
        self._resets += 1
        self._last_reason = "device reset"
        self._begin_segment()

    # ---------------------------------------------------------------- filter

    def _begin_segment(self) -> None:
        """Forget the intercept; the next point anchors a new segment."""
        self._seg += 1
        self._seg_points = 0
        self._pts.clear()
        self._pin.clear()
        self._run.clear()
        self._drop_tau = None
        self._drop_c = 0.0
        self._blk_best = None
        self._blk_resid = []

    def _envelope(self, t: float) -> float:
        """Host time of the envelope at device seconds ``t`` (no phase, no latency)."""
        assert self._ref is not None
        return self._ref + self._c + (1.0 + self._s) * t

    def _update_threshold(self) -> None:
        meds = sorted(self._resid_medians)
        self._thr = max(self._step_min, 1.5 * meds[len(meds) // 2]) if meds else self._step_min

    def _add_point(self, tau: float, t: float, arrival: float, residual: float | None) -> None:
        """Put one point of the current segment into the offset and drift state."""
        assert self._ref is not None
        v = arrival - self._ref - t - self._s * t
        if self._seg_points == 0:
            self._seg_tau = tau
        self._seg_points += 1
        self._pts.append((tau, t, arrival))
        pin = self._pin
        while pin and pin[-1][1] >= v:
            pin.pop()
        pin.append((tau, v))
        self._c = pin[0][1]

        if self._blk_best is None:
            self._blk_start = tau
            self._blk_best = (v, t, arrival)
        elif v < self._blk_best[0]:
            self._blk_best = (v, t, arrival)
        if residual is not None:
            self._blk_resid.append(residual)
        if tau - self._blk_start >= self._block:
            self._close_block(tau)

    def _close_block(self, tau: float) -> None:
        assert self._blk_best is not None and self._ref is not None
        _, t, arrival = self._blk_best
        self._blocks.append((tau, self._seg, t, arrival - self._ref - t))
        if self._blk_resid:
            resid = sorted(self._blk_resid)
            self._resid_medians.append(resid[len(resid) // 2])
            self._update_threshold()
        self._blk_best = None
        self._blk_resid = []
        while self._blocks and self._blocks[0][0] < tau - self._window:
            self._blocks.popleft()
        if self._fit_drift():
            self._rebuild_pin()

    def _fit_drift(self) -> bool:
        """Least-squares slope through the window's block minima, one intercept per segment.

        Returns False (and keeps the slope) while the blocks span too little device time.
        """
        groups: dict[int, list[tuple[float, float]]] = {}
        for _, seg, t, y in self._blocks:
            groups.setdefault(seg, []).append((t, y))
        demeaned: list[tuple[float, float]] = []
        for pts in groups.values():
            if len(pts) < 2:
                continue
            mt = sum(p[0] for p in pts) / len(pts)
            my = sum(p[1] for p in pts) / len(pts)
            demeaned.extend((t - mt, y - my) for t, y in pts)
        if len(demeaned) < _MIN_FIT_BLOCKS:
            return False
        s = self._slope(demeaned)
        if s is None:
            return False
        # A block whose every arrival was late (a stall) sits above the line: refit without it.
        resid = sorted(dy - s * dx for dx, dy in demeaned)
        med = resid[len(resid) // 2]
        mad = sorted(abs(r - med) for r in resid)[len(resid) // 2]
        limit = med + 6.0 * mad + 1e-4
        kept = [(dx, dy) for dx, dy in demeaned if dy - s * dx <= limit]
        if len(kept) < len(demeaned) and len(kept) >= _MIN_FIT_BLOCKS:
            s = self._slope(kept) or s
        self._s = min(self._s_max, max(-self._s_max, s))
        self._rate_known = True
        return True

    @staticmethod
    def _slope(points: list[tuple[float, float]]) -> float | None:
        sxx = sum(dx * dx for dx, _ in points)
        if not sxx >= _MIN_FIT_SXX:
            return None
        s = sum(dx * dy for dx, dy in points) / sxx
        return s if math.isfinite(s) else None

    def _rebuild_pin(self) -> None:
        """Recompute the sliding minimum after the slope changed."""
        assert self._ref is not None
        self._drop_tau = None  # the intercept just moved: an earlier one is no reference
        pin = self._pin
        pin.clear()
        for tau, t, arrival in self._pts:
            v = arrival - self._ref - t - self._s * t
            while pin and pin[-1][1] >= v:
                pin.pop()
            pin.append((tau, v))
        if pin:
            self._c = pin[0][1]

    def _expire(self) -> None:
        horizon = self._tau - self._offset_window
        pts = self._pts
        while len(pts) > 1 and pts[0][0] < horizon:
            pts.popleft()
        pin = self._pin
        while len(pin) > 1 and pin[0][0] < horizon:
            pin.popleft()
        if pin:
            self._c = pin[0][1]

    def _check_arrival(self, value: float, name: str = "arrival") -> float:
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a number of seconds, got {value!r}") from None
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value}")
        if abs(value) > _ARRIVAL_LIMIT:
            raise ValueError(f"{name} {value} is not a plausible epoch time in seconds")
        return value

    def update(self, raw_device_time: int, arrival: float) -> float:
        """Feed one (device timestamp, host arrival time) pair; return the device time in host time.

        ``arrival`` is host wall time in seconds (epoch) at which the data carrying the
        timestamp arrived. Raises ValueError for a non-integer or out-of-range timestamp and for a
        non-finite or implausible arrival time; never for any other input.
        """
        raw = self._check_raw(raw_device_time)
        arrival = self._check_arrival(arrival)
        x, _ = self._unwrap_commit(raw)
        t = x * self.tick
        self._samples += 1
        if self._ref is None:
            self._ref = arrival

        if self._seg_points == 0:
            self._last_t = t
            self._seg_last_x = x
            self._add_point(self._tau, t, arrival, None)
            return self._host(t)

        if t > self._last_t:
            self._tau += t - self._last_t
            self._step_gcd = math.gcd(self._step_gcd, x - self._seg_last_x)
            self._step_count += 1
        self._last_t = t
        self._seg_last_x = x
        self._expire()
        residual = arrival - self._ref - t - self._s * t - self._c
        # Step rules need a few points in the segment and a first idea of the latency spread.
        settled = self._seg_points >= self._detect_samples and bool(self._resid_medians)
        mature = settled and self._rate_known and self._tau - self._seg_tau >= 2.0 * self._block

        if mature and residual < 0.0:
            # The envelope moving down by little steps adds up as well: a small step back of the
            # host clock shows as a few new minima within a block.
            if self._drop_tau is None or self._tau - self._drop_tau > self._block:
                self._drop_tau, self._drop_c = self._tau, self._c
            drop = self._drop_c - (self._c + residual)
            drop_limit = self._step_min
        else:
            # A young minimum may sit up to the latency spread above the envelope, and an unknown
            # drift may have moved the envelope since the minimum was taken.
            drop = -residual
            drop_limit = self._thr
            if not self._rate_known and self._pin:
                drop_limit += self._s_max * (self._tau - self._pin[0][0])
        if settled and drop > drop_limit:
            self._last_reason = "host clock back"
            # Earlier than the earliest possible arrival: the host clock went back, or the device
            # clock jumped ahead. Anchor afresh on this point.
            self._reanchors += 1
            self._begin_segment()
            self._add_point(self._tau, t, arrival, None)
            return self._host(t)

        threshold = self._thr
        if settled and self._rate_known and residual > threshold:
            # Held back from the drift and threshold statistics until it is clear whether the
            # host clock stepped (they belong to a new segment) or they were just late.
            run = self._run
            run.append((self._tau, t, arrival, residual))
            seed = self._step_evidence(run, threshold)
            if seed is not None:
                # Every recent arrival is late by more than the latency spread explains: the
                # host clock stepped forward. Anchor afresh on those late points.
                self._run = []
                self._last_reason = "host clock forward"
                self._reanchors += 1
                self._begin_segment()
                for tau_i, t_i, a_i, _ in seed:
                    self._add_point(tau_i, t_i, a_i, None)
            return self._host(t)
        if self._run:
            run, self._run = self._run, []
            for tau_i, t_i, a_i, r_i in run:
                self._add_point(tau_i, t_i, a_i, r_i)

        self._add_point(self._tau, t, arrival, residual)
        return self._host(t)

    def _step_evidence(
        self, run: list[tuple[float, float, float, float]], threshold: float
    ) -> list[tuple[float, float, float, float]] | None:
        """The points to anchor on if the run of late arrivals shows a forward step, else None."""
        n = self._detect_samples
        if len(run) < n:
            return None
        if run[-1][0] - run[0][0] >= self._detect_time:
            # The later half only: the first few may be late arrivals from before the step, and
            # an envelope anchored too low would stay until offset_window has passed.
            return run[len(run) // 2 :]
        # the shortest tail of the run with n points that spans detect_time_large
        last = run[-1][0]
        i = len(run) - n
        while i > 0 and last - run[i][0] < self._detect_time_large:
            i -= 1
        recent = run[i:]
        span = last - recent[0][0]
        if (
            span >= self._detect_time_large
            and min(r[3] for r in recent) > _LARGE_FACTOR * threshold
            # at the device's pace, not bunched like a backlog draining after a stall
            and recent[-1][2] - recent[0][2] >= 0.5 * span
        ):
            return recent
        return None

    def _host(self, t: float) -> float:
        return self._envelope(t + self.tick_phase * self.tick) - self._latency

    def to_host(self, raw_device_time: int) -> float:
        """Host time of a device timestamp with the current estimate; changes nothing.

        Before the first scan sample of the current segment, the best TM calibration sample of the
        segment is used if there is one (that maps to true time: no ``L_min`` in it). Raises
        ValueError if there is nothing to map with, or if ``raw_device_time`` would be a counter
        reset (feed it through :meth:`update`).
        """
        raw = self._check_raw(raw_device_time)
        if self._last_raw is None and self._seg_points == 0 and not self._cal:
            raise ValueError("no samples yet: nothing to map the device clock with")
        x, reset = self._unwrap_peek(raw)
        if reset:
            raise ValueError(f"device time {raw} is a counter reset; feed it through update()")
        t = (x + self.tick_phase) * self.tick
        if self._seg_points:
            return self._envelope(t) - self._latency
        usable = [c for c in self._cal if c[0] == self._seg]
        if not usable:
            raise ValueError(
                "no samples since the last reset: nothing to map the device clock with"
            )
        _, t_cal, mid, _ = min(usable, key=lambda c: c[3])
        return mid + (1.0 + self._s) * (t - t_cal)

    def add_calibration(self, device_time: int, t_sent: float, t_received: float) -> None:
        """Add a round-trip-bounded sample: a TM1 answer ``device_time``, requested at host time
        ``t_sent`` and received at ``t_received``.

        The device read its clock somewhere in between, so its true host time is the midpoint
        give or take half the round trip. Used for :attr:`calibrated_latency` and for mapping
        before the first scan arrives; it does not move the envelope.
        """
        raw = self._check_raw(device_time)
        t_sent = self._check_arrival(t_sent, "t_sent")
        t_received = self._check_arrival(t_received, "t_received")
        if t_received < t_sent:
            raise ValueError(f"t_received {t_received} is before t_sent {t_sent}")
        x, _ = self._unwrap_commit(raw)
        t = x * self.tick
        mid = 0.5 * (t_sent + t_received)
        # A TM1 answer is not tied to any mirror position: its phase within the tick is unknown.
        self._cal.append((self._seg, t + 0.5 * self.tick, mid, 0.5 * (t_received - t_sent)))
