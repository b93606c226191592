"""The scan assembler shared by every adapter: device frames in, scans and their configuration out.

It is the one place that knows about units, angles, cropping, mounting
(``invert``), the invalid-value policy, geometry and timestamps. Adapters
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
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ranger_driver.clock import DeviceClock, step_time_offset
from ranger_driver.devices.events import DeviceFrame, SensorSpec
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
    #: time the device needs to finish the revolution (it sends a scan only once step D is done)
    latency: float | None = None

    def __post_init__(self) -> None:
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


def to_metres(raw: np.ndarray, unit: float) -> np.ndarray:
    """Raw values times ``unit``; divides by 1000 (or 100...) when unit is 1/integer.

    ``k / 1000`` is the double nearest to k mm, which the writer's millimetre
    table recognises; ``k * 0.001`` is sometimes one ulp off.
    """
    per_metre = round(1.0 / unit) if unit > 0 else 0
    if per_metre and abs(1.0 / unit - per_metre) < 1e-9:
        return raw / float(per_metre)
    return raw * unit


class ScanAssembler:
    """Turns DeviceFrames into Scans, and keeps the RangerConfig that describes them.

    ``config`` changes when the frames' layout changes (first step, count,
    cluster, skip); ``config_version`` counts those changes so the session can
    re-emit a 4:5 record.
    """

    def __init__(
        self,
        settings: AssemblySettings | None = None,
        clock_factory: Callable[[], DeviceClock] = DeviceClock,
    ) -> None:
        self.settings = settings or AssemblySettings()
        self._clock_factory = clock_factory
        self.clock: DeviceClock | None = None
        self.spec: SensorSpec | None = None
        self.config: RangerConfig | None = None
        self.config_version = 0
        self._layout: tuple[int, int, int, int] | None = None
        self._seq = 0
        self._device_origin: tuple[int, float] | None = None

    @property
    def geometry(self) -> Geometry:
        return self.settings.geometry

    def set_spec(self, spec: SensorSpec) -> None:
        """A (new) description of the sensor: the next frame recomputes the config."""
        if spec != self.spec:
            self.spec = spec
            self._layout = None
            if self.clock is None:
                self.clock = self._clock_factory()

    def _angle(self, step: float) -> float:
        spec = self.spec
        if not spec.steps_per_rev:
            return 0.0
        return (step - spec.front_step) * 2.0 * math.pi / spec.steps_per_rev

    def _make_config(self, frame: DeviceFrame, count: int) -> RangerConfig:
        spec = self.spec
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
        mode = self.settings.timestamps
        if mode == "host" or frame.device_time is None:
            return frame.arrival
        if mode == DEVICE_ONLY:
            # no host timing at all: arrival is the recording's start time for every chunk
            if self._device_origin is None:
                self._device_origin = (self.clock.unwrap(frame.device_time), frame.arrival)
            ticks, start = self._device_origin
            return start + (self.clock.unwrap(frame.device_time) - ticks) * self.clock.tick
        spec = self.spec
        t = self.clock.update(frame.device_time, frame.arrival)
        latency = self.settings.latency
        if spec.steps_per_rev and spec.scan_rate > 0:
            if latency is None:
                step_d = int(spec.extra.get("step_d", spec.last_step))
                latency = step_time_offset(step_d + 1, spec.steps_per_rev, spec.scan_rate)
            t += step_time_offset(frame.first_step, spec.steps_per_rev, spec.scan_rate)
        return t - (latency or 0.0)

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
        ranges = self._apply_policy(raw)
        intens = frame.intensities
        if self.settings.invert:
            ranges = ranges[::-1]
            intens = intens[::-1] if intens is not None else None
        if ranges is frame.values or not ranges.flags.c_contiguous:
            ranges = np.array(ranges, dtype=np.float64)  # not ours to freeze / not compact
        if intens is not None:
            # always a new array: the frame's own stays as the adapter made it
            intens = np.array(intens, dtype=np.float64).reshape(-1)
        scan = Scan._from_owned(
            self._timestamp(frame), ranges, intens, frame.device_time, self._seq
        )
        self._seq += 1
        return scan

    def _apply_policy(self, raw: np.ndarray) -> np.ndarray:
        spec = self.spec
        ranges = to_metres(raw, spec.unit)
        policy = self.settings.invalid
        if policy == "raw":
            return ranges
        valid = raw >= spec.min_value
        if policy == "zero":
            return np.where(valid, ranges, 0.0)
        if policy == "max":
            return np.where(valid, ranges, self.config.max_range)
        return fill_invalid(ranges, valid)
