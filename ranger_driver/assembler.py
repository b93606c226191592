"""The scan assembler shared by every adapter: device frames in, scans and their configuration out.

It is the one place that knows about units, angles, cropping, mounting
(``invert``), the invalid-value policy, geometry and timestamps.

Timestamps (mode ``device``): the host wall time of the scan's first returned step. The
device clock filter maps the device timestamp (step 0) to its earliest possible arrival;
the assembler adds the first step's offset in the revolution and subtracts the least
latency from step 0 to arrival: ``AssemblySettings.latency`` if set, else the one the TM
calibration measured (``DeviceClock.path_latency``, fed by ``ClockSample`` events through
:meth:`ScanAssembler.add_clock_sample`; kept across the filter's re-anchoring, since it
belongs to the path, not to the clock epoch), else the time the device needs to finish the
revolution (the stamp then lies later than the scan by the path's own floor). Adapters
stay in device units (mm, step indices, raw clocks); the writer only sees
metres, radians and seconds.

Angles follow the Hokuyo convention used by every adapter's SensorSpec:
``angle(step) = (step - front_step) * 2*pi / steps_per_rev``, counter-clockwise
positive, 0 straight ahead. With cluster c, value i is attributed to the
first step of its group, ``first_step + i*c``.

Invalid values are raw readings below ``SensorSpec.min_value`` (Hokuyo error
codes, adapters' own invalid markers mapped to 0). Policies:
``raw`` keep the raw value as a distance, as Player does (default);
``zero`` write 0.0; ``max`` write max_range; ``last-valid`` repeat the
nearest valid reading before it in device order (the first valid reading
after it when none precedes; 0.0 when the scan has none).

Multi-echo frames (``DeviceFrame.echoes``: a Hokuyo's ND/NE, a SICK's DIST1..n) are where
the echo selection (``AssemblySettings.echo``, ``--echo``) happens: ``first`` (echo 1, what
a single-echo scan shows), ``last`` (each step's last echo), ``nearest`` (its nearest valid
echo, else echo 1's code), ``strongest`` (its echo of the highest intensity; the adapters
ask for intensities then) make one scan of the frame; ``all`` makes one scan per echo
(:meth:`ScanAssembler.assemble_echoes`), with the same config and stamp, a step without
echo k written as no return (raw 0, then the invalid policy), which the pipeline writes as
device index base + k.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import overload

import numpy as np

from ranger_driver.clock import DeviceClock, WallMap, step_time_offset
from ranger_driver.devices.events import (
    ECHO_CHOICES,
    NO_ECHO,
    ClockReading,
    ClockSample,
    DeviceFrame,
    EchoChoice,
    SensorSpec,
)
from ranger_driver.model import Geometry, RangerConfig, Scan

INVALID_POLICIES = ("raw", "zero", "max", "last-valid")
TIMESTAMP_MODES = ("device", "host")
#: for recordings without host times (raw byte dumps): the device clock alone, from the first scan
DEVICE_ONLY = "device-only"


@dataclass(frozen=True, slots=True)
class AssemblySettings:
    """User choices that shape scans: mounting, invalid policy, timestamps, geometry, overrides."""

    invert: bool = False
    invalid: str = "raw"
    timestamps: str = "device"
    geometry: Geometry = field(default_factory=Geometry.single_element)
    min_range: float | None = None
    max_range: float | None = None
    frequency: float | None = None
    #: seconds from the device timestamp's event to the earliest possible arrival; None = the
    #: latency measured by TM calibration (``DeviceClock.path_latency``) when there is one,
    #: else the time the device needs to finish the revolution (it sends a scan only once
    #: step D is done)
    latency: float | None = None
    #: rotating lidars (ranger_driver.revolution): bins per scan (None: the model's default)
    #: and the mounting yaw in radians added to every angle
    bins: int | None = None
    zero_offset: float = 0.0
    #: which echo of a multi-echo scan (see the module docstring)
    echo: EchoChoice = "first"

    def __post_init__(self) -> None:
        if self.echo not in ECHO_CHOICES:
            raise ValueError(f"echo {self.echo!r}: expected one of {', '.join(ECHO_CHOICES)}")
        if self.bins is not None and not (isinstance(self.bins, int) and self.bins >= 1):
            raise ValueError(f"bins {self.bins!r}: expected a positive integer")
        if self.invalid not in INVALID_POLICIES:
            raise ValueError(
                f"invalid policy {self.invalid!r}: expected one of {', '.join(INVALID_POLICIES)}"
            )
        if self.timestamps not in (*TIMESTAMP_MODES, DEVICE_ONLY):
            raise ValueError(
                f"timestamps {self.timestamps!r}: expected one of {', '.join(TIMESTAMP_MODES)}"
            )


class AssemblyError(Exception):
    """A frame arrived that cannot be turned into a scan (no SensorSpec yet...)."""


def fill_invalid(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Replace invalid entries by the nearest valid one before them (after, at the start)."""
    n = values.size
    if n == 0 or valid.all():
        return values
    if not valid.any():
        return np.zeros_like(values)
    idx = np.where(valid, np.arange(n), -1)
    np.maximum.accumulate(idx, out=idx)
    first_valid = int(np.argmax(valid))
    idx[idx < 0] = first_valid
    return values[idx]


def metres_divisor(unit: float) -> float:
    """Raw values per metre when ``unit`` is 1/integer (1000 for mm), else 0.0 (multiply).

    ``k / 1000`` is the double nearest to k mm, which the writer's millimetre
    table recognises; ``k * 0.001`` is sometimes one ulp off.
    """
    per_metre = round(1.0 / unit) if unit > 0 else 0
    return float(per_metre) if per_metre and abs(1.0 / unit - per_metre) < 1e-9 else 0.0


def to_metres(raw: np.ndarray, unit: float) -> np.ndarray:
    """Raw values times ``unit``; divides by 1000 (or 100...) when unit is 1/integer."""
    divisor = metres_divisor(unit)
    return raw / divisor if divisor else raw * unit


class AssemblerState:
    """What every assembler holds (``ScanAssembler`` for frames, the revolution assembler for
    rotating lidars): the settings, the sensor's description and the device clock made for
    it, the config its data give (``config_version`` counts the changes, so the session
    re-emits a 4:5 record), and the map from stamps to wall time (the host clock's steps)."""

    def __init__(
        self,
        settings: AssemblySettings | None = None,
        clock_factory: Callable[..., DeviceClock] = DeviceClock,
    ) -> None:
        self.settings = settings or AssemblySettings()
        self._clock_factory = clock_factory
        self.spec: SensorSpec | None = None
        self.clock: DeviceClock | None = None
        self.config: RangerConfig | None = None
        self.config_version = 0
        self._seq = 0  # the scans made, each one's sequence number
        self._divisor = 0.0  # metres_divisor of the spec's unit
        #: stamps (on the monotonic arrival clock) to wall time: follows the host clock's
        #: steps (``ranger_driver.transport.HostClock``; the session sets them)
        self.wall = WallMap()

    @property
    def geometry(self) -> Geometry:
        return self.settings.geometry

    def settle_clock(self) -> None:
        """The device clock's work left by the latest stamp (:meth:`DeviceClock.settle`, a
        block close once a device second): called once the scans' lines are written."""
        if self.clock is not None:
            self.clock.settle()


class ScanAssembler(AssemblerState):
    """Turns DeviceFrames into Scans, and keeps the RangerConfig that describes them.

    ``config`` changes when the frames' layout changes (first step, count,
    cluster, skip); ``config_version`` counts those changes so the session can
    re-emit a 4:5 record.
    """

    def __init__(
        self,
        settings: AssemblySettings | None = None,
        clock_factory: Callable[..., DeviceClock] = DeviceClock,
    ) -> None:
        super().__init__(settings, clock_factory)
        self._layout: tuple[int, int, int, int] | None = None
        self._device_origin: tuple[int, float] | None = None
        #: (first step, the revolution's finish, the first step's offset) of the last frame
        self._offsets: tuple[int, float, float] | None = None

    def set_spec(self, spec: SensorSpec) -> None:
        """A (new) description of the sensor: the next frame recomputes the config."""
        if spec != self.spec:
            self.spec = spec
            self._divisor = metres_divisor(spec.unit)
            self._layout = None
            self._offsets = None
            if self.clock is None:
                self.clock = self._new_clock(spec)

    def _new_clock(self, spec: SensorSpec) -> DeviceClock:
        """The device clock for ``spec``: its tick and counter width when they are not the
        defaults (a SICK CoLa unit counts microseconds in 32 bits)."""
        if spec.clock_tick == 0.001 and not spec.clock_modulus:
            return self._clock_factory()
        modulus = spec.clock_modulus or (1 << 24)
        if modulus & (modulus - 1):
            # a counter that wraps at no power of two (an LDROBOT's 30000 ms) belongs to a
            # rotating lidar, whose revolution assembler unwraps it: no frame comes here
            return self._clock_factory(tick=spec.clock_tick)
        return self._clock_factory(tick=spec.clock_tick, wrap_bits=modulus.bit_length() - 1)

    def _known_spec(self) -> SensorSpec:
        """The sensor's description: set (``set_spec``) before its first frame."""
        assert self.spec is not None, "a frame before the sensor's description"
        return self.spec

    def _angle(self, step: float) -> float:
        spec = self._known_spec()
        if not spec.steps_per_rev:
            return 0.0
        return (step - spec.front_step) * 2.0 * math.pi / spec.steps_per_rev

    def _make_config(self, frame: DeviceFrame, count: int) -> RangerConfig:
        spec = self._known_spec()
        s = self.settings
        last = frame.first_step + max(count - 1, 0) * frame.cluster
        lo, hi = self._angle(frame.first_step), self._angle(last)
        if s.invert:
            lo, hi = -hi, -lo
        res = 2.0 * math.pi / spec.steps_per_rev * frame.cluster if spec.steps_per_rev else 0.0
        lo_range, hi_range = to_metres(np.array([spec.min_value, spec.max_value]), spec.unit)
        rate = s.frequency if s.frequency is not None else spec.scan_rate / (frame.skip + 1)
        return RangerConfig(
            min_angle=lo,
            max_angle=hi,
            angular_res=res,
            min_range=s.min_range if s.min_range is not None else float(lo_range),
            max_range=s.max_range if s.max_range is not None else float(hi_range),
            range_res=spec.range_res,
            frequency=rate,
        )

    def _timestamp(self, frame: DeviceFrame) -> float:
        return self.wall(self._device_stamp(frame))

    def _device_stamp(self, frame: DeviceFrame) -> float:
        mode = self.settings.timestamps
        if mode == "host" or frame.device_time is None:
            return frame.arrival
        clock = self.clock
        assert clock is not None  # made with the sensor's description, before any frame
        if mode == DEVICE_ONLY:
            # no host timing at all: arrival is the recording's start time for every chunk
            if self._device_origin is None:
                self._device_origin = (clock.unwrap(frame.device_time), frame.arrival)
            ticks, start = self._device_origin
            return start + (clock.unwrap(frame.device_time) - ticks) * clock.tick
        if frame.lead is not None:
            # the device stamps the scan's start and says when it sent it: the arrival less
            # that lead is a bound on the start, and the clock maps the stamp to it
            t = clock.update(frame.device_time, frame.arrival - frame.lead)
            latency = self.settings.latency
            if latency is None:
                latency = clock.path_latency
            return t - (latency or 0.0)
        spec = self._known_spec()
        t = clock.update(frame.device_time, frame.arrival)
        latency = self.settings.latency
        if latency is None:
            # measured by TM calibration: the path's whole minimum latency from the device
            # timestamp's event (step 0) to the arrival, kept across re-anchoring
            latency = clock.path_latency
        if spec.steps_per_rev and spec.scan_rate > 0:
            offsets = self._offsets  # (the same every scan: worked out once)
            if offsets is None or offsets[0] != frame.first_step:
                offsets = self._step_offsets(spec, frame.first_step)
            _, finish, offset = offsets
            if latency is None:
                latency = finish
            t += offset
        return t - (latency or 0.0)

    def _step_offsets(self, spec: SensorSpec, first_step: int) -> tuple[int, float, float]:
        """(``first_step``, when the revolution reaches the last measured step: a scan is
        sent then, when it reaches ``first_step``), in seconds from step 0; kept for the
        spec's frames of that first step."""
        steps, rate = spec.steps_per_rev or 0, spec.scan_rate  # (set: the caller checked)
        finish = step_time_offset(spec.last_step + 1, steps, rate)
        self._offsets = (first_step, finish, step_time_offset(first_step, steps, rate))
        return self._offsets

    def add_clock_sample(self, sample: ClockSample) -> None:
        """A device clock reading bounded by host send and receive times (Hokuyo TM1).

        Fed to the device clock's calibration (:meth:`DeviceClock.add_calibration`); in device
        mode with ``latency`` None the stamps then use the latency it measures. Ignored in
        host mode and for a sample the clock rejects (a receive time before the send time).
        """
        if self.settings.timestamps != "device":
            return
        if self.clock is None:
            self.clock = self._clock_factory()
        try:
            times = (sample.device_time, sample.t_sent, sample.t_received)
            if sample.on_tick:  # its model table says so; else as the clock is configured
                self.clock.add_calibration(*times, on_tick=True)
            else:
                self.clock.add_calibration(*times)
        except ValueError:
            pass  # not a usable sample (out of range, times out of order): no calibration

    def check_clock_reading(self, reading: ClockReading) -> None:
        """A coarse device clock reading (Hokuyo II TIME): re-anchors the device clock if it
        restarted behind the stamps (:meth:`DeviceClock.check_reading`). Ignored in host mode,
        before any scan or sample made a clock, and for a reading the clock rejects."""
        if self.settings.timestamps != "device" or self.clock is None:
            return
        try:
            self.clock.check_reading(reading.device_time, reading.earliest)
        except ValueError:
            pass  # not a usable reading (out of range): nothing to check

    def assemble(self, frame: DeviceFrame) -> Scan:
        """One frame -> one Scan (ranges in metres, policy applied, inverted if mounted so)."""
        spec = self.spec
        if spec is None:
            raise AssemblyError("a frame arrived before the sensor was described (no SensorSpec)")
        raw = np.asarray(frame.values, dtype=np.int64)
        layout = (frame.first_step, raw.size, frame.cluster, frame.skip)
        if layout != self._layout:
            self._layout = layout
            self.config = self._make_config(frame, raw.size)
            self.config_version += 1
        if raw.size == 1:
            return self._assemble_one(frame, int(raw[0]))
        if frame.echoes is not None and self.settings.echo not in ("first", "all"):
            frame = self.pick_echo(frame)
            raw = np.asarray(frame.values, dtype=np.int64)
        return self._assemble_many(frame, raw, self._timestamp(frame))

    def pick_echo(self, frame: DeviceFrame) -> DeviceFrame:
        """The frame with one echo per step, as ``settings.echo`` selects (``last``,
        ``nearest``, ``strongest``; ``first`` and ``all`` keep echo 1)."""
        echoes = frame.echoes
        mode = self.settings.echo
        if echoes is None or mode in ("first", "all"):
            return frame
        present = echoes != NO_ECHO
        if mode == "last":  # (a SICK may give DIST3 where DIST2 has nothing)
            pick = echoes.shape[0] - 1 - np.argmax(present[::-1], axis=0)
        elif mode == "nearest":
            floor = self.spec.min_value if self.spec is not None else 0
            valid = present & (echoes >= floor)
            pick = np.argmin(np.where(valid, echoes, np.iinfo(np.int64).max), axis=0)
        elif frame.echo_intensities is not None:  # strongest
            pick = np.argmax(np.where(present, frame.echo_intensities, -1), axis=0)
        else:  # strongest without intensities: nothing to rank by, echo 1
            return frame
        cols = np.arange(echoes.shape[1])
        inten = frame.intensities
        if inten is not None and frame.echo_intensities is not None:
            inten = frame.echo_intensities[pick, cols]
        return replace(frame, values=echoes[pick, cols], intensities=inten)

    def split_echoes(self, frame: DeviceFrame) -> list[DeviceFrame]:
        """One frame per echo of a multi-echo frame (echo k's values, raw 0 where a step has
        no echo k; its intensities, 0 there, when the frame has intensities)."""
        echoes = frame.echoes
        if echoes is None:
            return [frame]
        out = []
        for k in range(echoes.shape[0]):
            present = echoes[k] != NO_ECHO
            inten = frame.intensities
            if inten is not None and frame.echo_intensities is not None:
                inten = np.where(present, frame.echo_intensities[k], 0)
            values = np.where(present, echoes[k], 0)
            out.append(replace(frame, values=values, intensities=inten, echoes=None))
        return out

    def assemble_echoes(self, frame: DeviceFrame) -> list[Scan]:
        """A multi-echo frame -> one Scan per echo (``split_echoes``), all with the config and
        the stamp of the first (the clock sees the frame once)."""
        frames = self.split_echoes(frame)
        first = self.assemble(replace(frames[0], echoes=None))
        if len(frames) == 1 or len(first.ranges) == 1:
            return [first] + [self.assemble(f) for f in frames[1:]]
        return [first] + [
            self._assemble_many(f, np.asarray(f.values, dtype=np.int64), first.timestamp)
            for f in frames[1:]
        ]

    def _assemble_many(self, frame: DeviceFrame, raw: np.ndarray, timestamp: float) -> Scan:
        mm = self._exact_mm(raw)
        intens = frame.intensities
        counts = intens if type(intens) is np.ndarray and intens.dtype == np.int64 else None
        if mm is not None and mm.ndim == 1 and (counts is None or counts.ndim == 1):
            return self._assemble_exact(frame, mm, counts, timestamp)
        ranges = mm / 1000.0 if mm is not None else self._apply_policy(raw)
        if self.settings.invert:
            ranges = np.array(ranges[::-1], dtype=np.float64)  # compact, and ours to freeze
            intens = intens[::-1] if intens is not None else None
            mm = mm[::-1] if mm is not None else None
            counts = counts[::-1] if counts is not None else None
        if intens is not None:
            # always a new array: the frame's own stays as the adapter made it
            if type(intens) is np.ndarray and intens.ndim == 1:
                intens = intens.astype(np.float64)  # (one call: a copy, whatever its dtype)
            else:
                intens = np.array(intens, dtype=np.float64).reshape(-1)
        scan = Scan._from_owned(
            timestamp,
            ranges,
            intens,
            frame.device_time,
            self._seq,
            None if mm is None and counts is None else (mm, counts),
        )
        self._seq += 1
        return scan

    def _assemble_exact(
        self, frame: DeviceFrame, mm: np.ndarray, counts: np.ndarray | None, timestamp: float
    ) -> Scan:
        """``_assemble_many`` for whole millimetres: a Scan of the integers, whose floats are
        made only if someone reads them (``Scan._from_exact``; the log is formatted from the
        integers). The same values as the float path: ``mm / 1000`` and the counts as
        float64, reversed when inverted."""
        intens = frame.intensities if counts is None else None
        if self.settings.invert:
            mm = mm[::-1]
            counts = counts[::-1] if counts is not None else None
            intens = intens[::-1] if intens is not None else None
        if intens is not None:
            # not integers: float64 now, as the float path makes them (a copy: the frame's
            # own array stays as the adapter made it)
            intens = np.array(intens, dtype=np.float64).reshape(-1)
        scan = Scan._from_exact(timestamp, mm, counts, intens, frame.device_time, self._seq)
        self._seq += 1
        return scan

    def _assemble_one(self, frame: DeviceFrame, raw: int) -> Scan:
        """A single-beam frame: the array path's arithmetic (``to_metres``, the policy) on one
        Python float, which gives the same double; a dozen numpy calls would cost more than
        everything else a 250 Hz rangefinder's frame needs."""
        spec, config = self.spec, self.config
        assert spec is not None and config is not None  # both set before the first frame
        metres = self._metres(raw)
        policy = self.settings.invalid
        if policy != "raw" and raw < spec.min_value:
            # "last-valid" has no valid value in a one-value scan to take: 0, as fill_invalid
            metres = config.max_range if policy == "max" else 0.0
        intens = frame.intensities
        if intens is not None:
            intens = np.array(intens, dtype=np.float64).reshape(-1)
        scan = Scan._from_owned(
            self._timestamp(frame),
            np.array([metres], dtype=np.float64),
            intens,
            frame.device_time,
            self._seq,
        )
        self._seq += 1
        return scan

    def _exact_mm(self, raw: np.ndarray) -> np.ndarray | None:
        """The policy applied to whole millimetres (kept as ``Scan.exact`` so the writer can
        format them without rounding); None unless the device counts in mm and the policy
        yields whole millimetres (``max`` with a max_range that is not)."""
        if self._divisor != 1000.0:
            return None
        top = None
        if self.settings.invalid == "max":
            assert self.config is not None  # set with the scan's layout
            top = round(self.config.max_range * 1000.0)
            if top / 1000.0 != self.config.max_range:
                return None
        return self._with_policy(raw, raw, top)

    def _apply_policy(self, raw: np.ndarray) -> np.ndarray:
        assert self.config is not None  # set with the scan's layout
        return self._with_policy(self._metres(raw), raw, self.config.max_range)

    @overload
    def _metres(self, raw: np.ndarray) -> np.ndarray: ...
    @overload
    def _metres(self, raw: int) -> float: ...
    def _metres(self, raw: np.ndarray | int) -> np.ndarray | float:
        """``to_metres`` with the spec's divisor (an array, or one value as a Python float)."""
        return raw / self._divisor if self._divisor else raw * self._known_spec().unit

    def _with_policy(self, values: np.ndarray, raw: np.ndarray, top: float | None) -> np.ndarray:
        """``values`` (metres, or raw mm) with the invalid-value policy applied where ``raw``
        is below the valid range; ``top`` is what ``max`` writes, in the values' unit."""
        policy = self.settings.invalid
        if policy == "raw":
            return values
        valid = raw >= self._known_spec().min_value
        if policy == "zero":
            return np.where(valid, values, 0)
        if policy == "max":
            assert top is not None  # the caller's max_range
            return np.where(valid, values, top)
        return fill_invalid(values, valid)
