"""The revolution assembler: samples of a rotating lidar in, one fixed-size Player scan per turn out.

Every rotating-lidar adapter (LDROBOT, LDS-01, XV-11, RPLIDAR, YDLIDAR) emits ``SampleBatch``
events; this module is the one place that turns them into scans.

Revolutions start at the protocol's mark (``revolution_start``), else where the head passes
angle 0 (steps counted forward modulo 360, so lost packets across 0 still end the turn), or
after a silence long enough for the head to have passed 0 unseen. Samples before the first
start are dropped; a revolution is binned when the next one starts.

Bins: every scan has ``N`` bins over the half-open turn [-pi, pi): ``--bins``, else the samples
per turn the unit gives at the rate it turns at when the run starts (:func:`measured_bins`,
fixed by the first whole revolution, so every bin of a turn at that rate gets a sample: a
rounded-up multiple of 360 left 3 bins in 8 empty on an LD06 at 10 Hz, 450 samples a turn). Device angles are clockwise, so
``theta`` maps to ``zero_offset - theta`` (``+ theta`` with ``invert``). Per bin the nearest
valid return wins (its quality is the intensity); an empty bin goes through the ``invalid``
policy like a Hokuyo error code; a turn with lost packets is still written and counted in
:attr:`RevolutionAssembler.incomplete`. A new config (4:5) is issued when the revolution rate
drifts by more than 5 % from the last one's ``frequency``.

Timestamps are the host time of the revolution's first sample. With a device clock
(``SampleBatch.device_time``) every batch feeds a :class:`~ranger_driver.clock.DeviceClock`;
without one, each batch bounds the first sample's time from above (``arrival - wire_delay``
less the samples before it) and the least bound wins, a minimum-latency filter over the
revolution's packets. Everything is a function of the events alone: a replay of a capture
gives the same scans, bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ranger_driver.assembler import (
    DEVICE_ONLY,
    AssemblerState,
    AssemblySettings,
    fill_invalid,
    metres_divisor,
)
from ranger_driver.clock import DeviceClock
from ranger_driver.devices import accel
from ranger_driver.devices.events import SampleBatch, SensorSpec
from ranger_driver.model import RangerConfig, Scan

#: relative change of the revolution rate that makes a new 4:5 config
RATE_DRIFT = 0.05
#: a revolution longer than this many nominal turns (a stalled motor, angles stuck) is dropped
MAX_TURNS = 4.0
#: a step back between consecutive samples up to this many degrees is jitter, not a new turn
BACKWARD = 10.0
#: a step between consecutive samples this many times the revolution's median step is a loss
GAP_FACTOR = 4.0
#: width of the counter fed to the device clock once a non-power-of-two counter is unwrapped
_UNWRAPPED_BITS = 48
#: the compiled wrap scan and binning (``devices/_lidarfast.c``), or None: the numpy paths. Each numpy
#: call on a read's few hundred angles costs 15-45 us with the caches cold, as they are
#: between live reads, and the numpy path makes about fifteen a read
_native = accel.load("ranger_driver.devices._lidarfast", "wraps", "bin_nearest")


def even_count(samples: float) -> int:
    """The even bin count nearest below ``samples`` (at least 2): the grid starts at -pi,
    so with an odd count device angle 0 falls on a bin edge, and samples evenly spaced
    from it fall on edges too (rounding then puts two in one bin and none in the next)."""
    n = max(2, math.floor(samples + 0.5))
    return n - n % 2


def default_bins(samples_per_rev: float) -> int:
    """The bin count before any revolution was seen: the model's nominal samples per turn
    (:func:`even_count`; 360 when the model does not say)."""
    return even_count(samples_per_rev) if samples_per_rev > 0 else 360


def measured_bins(angles: np.ndarray, gap: bool) -> int:
    """Samples per turn at the rate a revolution turned at (:func:`even_count` of them): its
    own sample count; or a turn over its typical step between samples where that is more
    and the revolution lost samples (``gap``), or where the count falls short of it by a
    tenth (a turn cut short by an outage that its batches do not show). Angles scattered
    by a distance-dependent correction, or quantised to steps near the sample spacing, make
    the typical step a rough guess: a revolution that lost nothing keeps its count."""
    count = int(angles.size)
    if count >= 3:
        steps = np.mod(np.diff(angles), 360.0)
        steps = steps[(steps > 0) & (steps < 180.0)]
        typical = float(np.median(steps)) if steps.size else 0.0
        estimate = round(360.0 / typical) if typical > 0 else 0
        if estimate > count and (gap or count < 0.9 * estimate):
            count = estimate
    return even_count(count)


@dataclass(frozen=True, slots=True, eq=False)
class Revolution:
    """One complete turn in measurement order, as the batches brought it.

    ``arrival`` is the host time of the batch that completed it (the one that began the next
    turn): the per-frame logging rule judges a revolution by it. ``stamp`` is the host time
    of its first sample; ``rate`` revolutions per second (measured or reported).
    """

    angles: np.ndarray
    values: np.ndarray
    quality: np.ndarray | None
    valid: np.ndarray
    arrival: float
    stamp: float
    device_time: int | None
    rate: float
    #: every batch of it came contiguous (the adapter lost nothing): no gap test needed
    lossless: bool = False


class _Turn:
    """The revolution being collected."""

    __slots__ = (
        "parts", "count", "complete", "stamp", "device_time", "rates", "timed", "lossless"
    )  # fmt: skip

    def __init__(self, complete: bool) -> None:
        self.parts: list[tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]] = []
        self.count = 0
        self.complete = complete  # began at a revolution start (else: a partial first turn)
        self.stamp = math.inf
        self.device_time: int | None = None
        self.rates: list[float] = []
        self.timed = False  # the stamp comes from the device clock (fixed by the first part)
        self.lossless = True  # every part after the first came contiguous


class RevolutionAssembler(AssemblerState):
    """SampleBatches -> Revolutions -> Scans of a fixed bin count, and their RangerConfig.

    The session feeds :meth:`add` and writes what :meth:`assemble` makes of each revolution
    it returns; ``config`` changes when the spec or the bin count changes or the rate drifts,
    and ``config_version`` counts the changes so the session re-emits a 4:5 record.
    """

    def __init__(
        self,
        settings: AssemblySettings | None = None,
        clock_factory: Callable[..., DeviceClock] = DeviceClock,
    ) -> None:
        super().__init__(settings, clock_factory)
        self.bins = 0
        self._measure_bins = False  # the next revolution assembled fixes ``bins``
        #: revolutions written with lost samples (empty bins where packets went missing)
        self.incomplete = 0
        #: turns dropped: the partial first one, and any far longer than a turn
        self.dropped = 0
        #: samples fed (the batches' sizes), whether or not a revolution took them
        self.samples = 0
        self._turn = _Turn(complete=False)
        self._last_angle: float | None = None
        self._lead = 0.0  # degrees the furthest angle reached is ahead of the last one
        self._last_end: float | None = None  # host time of the previous batch's last sample
        self._marked = False
        self._config_rate = 0.0
        # device clock unwrapping (a counter whose modulus is not a power of two)
        self._raw_last: int | None = None
        self._unwrapped = 0
        self._origin: tuple[int, float] | None = None  # DEVICE_ONLY: (ticks, host time)
        self._elapsed: float | None = None  # DEVICE_ONLY without a clock: the next sample's time

    def set_spec(self, spec: SensorSpec) -> None:
        """A (new) description of the sensor: bins, ranges and clock follow it."""
        if spec == self.spec:
            return
        self.spec = spec
        self._divisor = metres_divisor(spec.unit)
        # provisional until the first whole revolution measures it (``--bins`` is final)
        self.bins = self.settings.bins or default_bins(spec.samples_per_rev)
        self._measure_bins = not self.settings.bins
        self.config = None  # the next revolution issues a config for the new spec

    # ------------------------------------------------------------ revolutions

    def add(self, batch: SampleBatch) -> list[Revolution]:
        """Feed one batch; returns the revolutions it completed (usually none, at most a few)."""
        angles = np.mod(np.asarray(batch.angles, dtype=np.float64), 360.0)
        n = angles.size
        if n == 0:
            return []
        self.samples += n
        values = np.asarray(batch.values, dtype=np.int64)
        valid = values > 0 if batch.valid is None else np.asarray(batch.valid, dtype=bool)
        quality = None if batch.quality is None else np.asarray(batch.quality, dtype=np.int64)
        if batch.revolution_start and not self._marked:
            # the protocol marks its revolutions: from now on only marks count, and the turn
            # that wrap detection began is not one the device vouches for
            self._marked = True
            self._turn.complete = False
        if self._marked:
            starts = [0] if batch.revolution_start else []
        else:
            starts = self._wraps(angles)
        base = self._batch_time(batch)
        if (not starts or starts[0] != 0) and self._turned_in_gap(batch, angles, base[0]):
            starts = [0, *starts]
        self._last_angle = float(angles[-1])
        self._last_end = base[0] + (n - 1) * batch.sample_period
        done: list[Revolution] = []
        bounds = [0, *starts, n] if not starts or starts[0] != 0 else [*starts, n]
        for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
            if lo == hi:
                continue
            if lo in starts:
                if lo == 0 and not batch.contiguous:
                    self._turn.lossless = False  # its tail may be what was lost
                t_first = base[0] + lo * batch.sample_period
                finished = self._finish(batch.arrival, t_first)
                if finished is not None:
                    done.append(finished)
                self._turn = _Turn(complete=True)
            self._append(batch, base, lo, hi, angles, values, quality, valid)
        return done

    def _wraps(self, angles: np.ndarray) -> list[int]:
        """Indices of the samples that begin a revolution: where the head, turning forward,
        passes angle 0. Each step counts forward modulo 360, so a gap of lost packets that
        spans angle 0 still ends the revolution; a step back of up to ``BACKWARD`` degrees is
        jitter, not a turn, and the head must pass its furthest angle so far before angle 0
        counts again (distance-dependent angle corrections, the LD08's, scatter the samples
        around 0 back and forth)."""
        last = self._last_angle
        if _native is not None:
            first = float(angles[0]) if last is None else last
            starts, self._lead = _native.wraps(angles, first, self._lead, BACKWARD)
            return starts
        prev = np.empty(angles.size)
        prev[0] = angles[0] if last is None else last
        prev[1:] = angles[:-1]
        step = np.mod(angles - prev, 360.0)
        step[step > 360.0 - BACKWARD] -= 360.0
        position = prev[0] + np.cumsum(step)
        ahead = prev[0] + self._lead
        furthest = np.maximum.accumulate(np.maximum(position, ahead))
        self._lead = float(furthest[-1] - position[-1])
        turns = np.floor(furthest / 360.0)
        before = np.floor(ahead / 360.0)
        if turns[-1] <= before:  # furthest never falls: no turn passed in this batch
            return []
        # (np.diff with prepend costs a concatenate and a broadcast every read)
        passed = np.empty(turns.size, dtype=bool)
        passed[0] = turns[0] > before
        np.greater(turns[1:], turns[:-1], out=passed[1:])
        return np.flatnonzero(passed).tolist()

    def _turned_in_gap(self, batch: SampleBatch, angles: np.ndarray, t_first: float) -> bool:
        """True when so much time passed since the previous batch (packets lost, the link
        silent) that the head went past angle 0 unseen, a mark with it: the angles alone
        cannot tell a gap of a turn and a bit from a bit."""
        if self._last_end is None or self._last_angle is None or batch.contiguous:
            return False
        rate = batch.rev_rate or (self.spec.scan_rate if self.spec is not None else 0.0)
        gap = t_first - self._last_end
        if rate <= 0 or gap <= 0:
            return False
        seen = (angles[0] - self._last_angle) % 360.0  # the advance the angles show
        # (more than half a turn of slack: reads under load arrive tens of ms late or early)
        return gap * rate * 360.0 - seen > 270.0  # the head turned at least once more

    def _batch_time(self, batch: SampleBatch) -> tuple[float, bool]:
        """Host time of the batch's first sample, and whether it comes from the device clock."""
        mode = self.settings.timestamps
        upper = batch.arrival - batch.wire_delay
        if mode == DEVICE_ONLY and batch.device_time is None:
            # no host times and no device clock (a raw dump of an XV-11): the samples are
            # taken to follow one another at the period the device reports
            if self._elapsed is None:
                self._elapsed = batch.arrival
            t = self._elapsed
            self._elapsed += batch.values.size * batch.sample_period
            return t, True
        if batch.device_time is None or mode == "host":
            return upper, False
        ticks = self._unwrap(batch.device_time)
        spec = self.spec
        tick = spec.clock_tick if spec is not None else 0.001
        if mode == DEVICE_ONLY:
            if self._origin is None:
                self._origin = (ticks, batch.arrival)
            return self._origin[1] + (ticks - self._origin[0]) * tick, True
        if self.clock is None:
            self.clock = self._make_clock(tick)
        return self.clock.update(ticks, upper), True

    def _make_clock(self, tick: float) -> DeviceClock:
        modulus = self.spec.clock_modulus if self.spec is not None else 0
        if modulus and modulus & (modulus - 1) == 0:
            return self._clock_factory(tick=tick, wrap_bits=modulus.bit_length() - 1)
        if modulus:
            return self._clock_factory(tick=tick, wrap_bits=_UNWRAPPED_BITS)
        return self._clock_factory(tick=tick)

    def _unwrap(self, raw: int) -> int:
        """A counter with a modulus that is not a power of two, made monotonic (the clock
        filter unwraps powers of two itself); others pass through."""
        modulus = self.spec.clock_modulus if self.spec is not None else 0
        if not modulus or modulus & (modulus - 1) == 0:
            return raw
        if self._raw_last is not None:
            self._unwrapped += (raw - self._raw_last) % modulus
        else:
            self._unwrapped = raw
        self._raw_last = raw
        return self._unwrapped % (1 << _UNWRAPPED_BITS)

    def _append(
        self,
        batch: SampleBatch,
        base: tuple[float, bool],
        lo: int,
        hi: int,
        angles: np.ndarray,
        values: np.ndarray,
        quality: np.ndarray | None,
        valid: np.ndarray,
    ) -> None:
        turn = self._turn
        t_batch, from_clock = base
        period = batch.sample_period
        if turn.count == 0:
            turn.stamp = t_batch + lo * period
            turn.timed = from_clock
            turn.device_time = batch.device_time
        elif not turn.timed and period > 0:
            # a later packet bounds the first sample's time too: minimum-latency filter
            turn.stamp = min(turn.stamp, t_batch + (lo - turn.count) * period)
        if batch.rev_rate:
            turn.rates.append(batch.rev_rate)
        if turn.parts and lo == 0 and not batch.contiguous:
            turn.lossless = False
        q = quality[lo:hi] if quality is not None else None
        turn.parts.append((angles[lo:hi], values[lo:hi], q, valid[lo:hi]))
        turn.count += hi - lo
        spec = self.spec
        nominal = spec.samples_per_rev if spec is not None and spec.samples_per_rev else 0.0
        if nominal and turn.count > MAX_TURNS * nominal:
            # no revolution start for several turns' worth of samples: not a turn at all
            self.dropped += turn.complete
            self._turn = _Turn(complete=False)

    def _finish(self, arrival: float, next_stamp: float) -> Revolution | None:
        turn = self._turn
        if not turn.complete or not turn.count:
            if turn.count:
                self.dropped += 1
            return None
        parts = turn.parts
        angles = np.concatenate([p[0] for p in parts])
        values = np.concatenate([p[1] for p in parts])
        valid = np.concatenate([p[3] for p in parts])
        quality = None if parts[0][2] is None else np.concatenate([p[2] for p in parts])
        if turn.rates:
            rate = sum(turn.rates) / len(turn.rates)
        elif next_stamp > turn.stamp:
            rate = 1.0 / (next_stamp - turn.stamp)
        else:
            rate = self.spec.scan_rate if self.spec is not None else 0.0
        return Revolution(
            angles, values, quality, valid, arrival, turn.stamp, turn.device_time, rate,
            lossless=turn.lossless,
        )  # fmt: skip

    # ------------------------------------------------------------------ scans

    def _make_config(self, rate: float) -> RangerConfig:
        spec, s = self.spec, self.settings
        assert spec is not None  # a config is made for the revolutions of a known sensor
        res = 2.0 * math.pi / self.bins
        if self._divisor:
            lo, hi = spec.min_value / self._divisor, spec.max_value / self._divisor
        else:
            lo, hi = spec.min_value * spec.unit, spec.max_value * spec.unit
        return RangerConfig(
            min_angle=-math.pi,
            max_angle=-math.pi + (self.bins - 1) * res,
            angular_res=res,
            min_range=s.min_range if s.min_range is not None else float(lo),
            max_range=s.max_range if s.max_range is not None else float(hi),
            range_res=spec.range_res,
            frequency=s.frequency if s.frequency is not None else rate,
        )

    def _update_config(self, rate: float) -> None:
        if self.config is None or (
            self.settings.frequency is None
            and rate > 0
            and abs(rate - self._config_rate) > RATE_DRIFT * self._config_rate
        ):
            self.config = self._make_config(rate)
            self._config_rate = rate
            self.config_version += 1

    def bin_index(self, angles_deg: np.ndarray) -> np.ndarray:
        """The bin of each device angle (degrees, clockwise) under the zero offset and mounting."""
        s = self.settings
        sign = 1.0 if s.invert else -1.0
        res = 2.0 * math.pi / self.bins
        phi = s.zero_offset + sign * np.deg2rad(angles_deg)
        return np.rint((phi + math.pi) / res).astype(np.int64) % self.bins

    def _has_gap(self, angles: np.ndarray) -> bool:
        """True when samples are missing: a step between consecutive samples (or across the
        turn's end) far larger than the turn's typical step."""
        if angles.size < 3:
            return True
        steps = np.mod(np.diff(angles, append=angles[0]), 360.0)
        # a step back (per-sample angle offsets: RPLIDAR ultra capsules, YDLIDAR's
        # triangulation correction) is not a loss
        steps[steps > 180.0] = 0.0
        typical = float(np.median(steps[:-1]))
        return bool(steps.max() > max(GAP_FACTOR * typical, 0.5))

    def assemble(self, rev: Revolution) -> Scan:
        """One revolution -> one Scan of ``bins`` ranges (and intensities when it has quality)."""
        if self.spec is None:
            from ranger_driver.assembler import AssemblyError

            raise AssemblyError("samples arrived before the sensor was described (no SensorSpec)")
        gap = not rev.lossless and self._has_gap(rev.angles)
        if self._measure_bins:
            self._measure_bins = False
            self.bins = measured_bins(rev.angles, gap)
            self.config = None
        self._update_config(rev.rate)
        if gap:
            self.incomplete += 1
        keep = np.flatnonzero(rev.valid)
        if _native is not None:
            raw, filled, counts = self._nearest_native(rev, keep)
        else:
            raw, filled, counts = self._nearest(rev, keep)
        mm, ranges = self._ranges(raw, filled)
        intens = counts.astype(np.float64) if counts is not None else None
        exact = None if mm is None and counts is None else (mm, counts)
        stamp = self.wall(rev.stamp)
        scan = Scan._from_owned(stamp, ranges, intens, rev.device_time, self._seq, exact)
        self._seq += 1
        return scan

    def _nearest_native(
        self, rev: Revolution, keep: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """:meth:`_nearest` in one compiled pass (the same bins and winners to the bit)."""
        assert _native is not None
        n, s = self.bins, self.settings
        raw = np.zeros(n, dtype=np.int64)
        filled = np.zeros(n, dtype=bool)
        counts = None if rev.quality is None else np.zeros(n, dtype=np.int64)
        sign = 1.0 if s.invert else -1.0
        _native.bin_nearest(
            rev.angles, rev.values, keep, rev.quality, s.zero_offset, sign,
            2.0 * math.pi / n, raw, filled, counts,
        )  # fmt: skip
        return raw, filled, counts

    def _nearest(
        self, rev: Revolution, keep: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Per bin the nearest of the kept samples' values (whole units), whether the bin got
        one, and that sample's quality (None without qualities)."""
        n = self.bins
        bins = self.bin_index(rev.angles[keep])
        vals = rev.values[keep]
        # nearest return per bin: sort by (bin, value), take each bin's first
        order = np.lexsort((vals, bins))
        sorted_bins = bins[order]
        first = np.ones(sorted_bins.size, dtype=bool)
        np.not_equal(sorted_bins[1:], sorted_bins[:-1], out=first[1:])
        win = order[first]
        raw = np.zeros(n, dtype=np.int64)
        raw[bins[win]] = vals[win]
        filled = np.zeros(n, dtype=bool)
        filled[bins[win]] = True
        counts = None
        if rev.quality is not None:
            counts = np.zeros(n, dtype=np.int64)
            counts[bins[win]] = rev.quality[keep][win]
        return raw, filled, counts

    def _ranges(self, raw: np.ndarray, filled: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
        """(whole millimetres or None, metres) with the invalid policy applied to empty bins."""
        policy, spec, config = self.settings.invalid, self.spec, self.config
        assert spec is not None and config is not None  # set before the first revolution
        top = config.max_range
        if policy == "last-valid":
            raw = fill_invalid(raw, filled)
        exact_mm = self._divisor == 1000.0
        if policy == "max":
            top_mm = round(top * 1000.0)
            if exact_mm and top_mm / 1000.0 == top:
                raw = np.where(filled, raw, top_mm)
            else:
                metres = raw / self._divisor if self._divisor else raw * spec.unit
                return None, np.where(filled, metres, top)
        if exact_mm:
            return raw, raw / 1000.0
        return None, raw / self._divisor if self._divisor else raw * spec.unit
