"""The scan model: what a ranger measured, where it sits and how it is configured.

These are the values the log writer turns into Player ranger records
(1:1..1:4, 4:1, 4:5). All are immutable; arrays are made read-only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, slots=True)
class Pose:
    """A 6-DOF pose: metres and radians."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0

    def as_tuple(self) -> tuple[float, float, float, float, float, float]:
        return (self.x, self.y, self.z, self.roll, self.pitch, self.yaw)


@dataclass(frozen=True, slots=True)
class Size:
    """A bounding box: width, length, height in metres."""

    w: float = 0.0
    l: float = 0.0  # noqa: E741 - Player's own name for length
    h: float = 0.0

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.w, self.l, self.h)


@dataclass(frozen=True, slots=True)
class Geometry:
    """Pose and size of the device and of each of its range elements (PLAYER_RANGER_REQ_GET_GEOM)."""

    pose: Pose = field(default_factory=Pose)
    size: Size = field(default_factory=Size)
    element_poses: tuple[Pose, ...] = ()
    element_sizes: tuple[Size, ...] = ()

    @classmethod
    def single_element(cls, pose: Pose | None = None, size: Size | None = None) -> Geometry:
        """A device with one range element that shares the device's pose and size."""
        pose = pose or Pose()
        size = size or Size()
        return cls(pose=pose, size=size, element_poses=(pose,), element_sizes=(size,))


@dataclass(frozen=True, slots=True)
class RangerConfig:
    """Scan configuration (PLAYER_RANGER_REQ_GET_CONFIG): radians, metres, hertz."""

    min_angle: float = 0.0
    max_angle: float = 0.0
    angular_res: float = 0.0
    min_range: float = 0.0
    max_range: float = 0.0
    range_res: float = 0.0
    frequency: float = 0.0

    def as_tuple(self) -> tuple[float, float, float, float, float, float, float]:
        return (
            self.min_angle,
            self.max_angle,
            self.angular_res,
            self.min_range,
            self.max_range,
            self.range_res,
            self.frequency,
        )


def _frozen_array(values: object, dtype: type) -> np.ndarray:
    arr = np.array(values, dtype=dtype, copy=True).reshape(-1)
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, slots=True, eq=False)
class Scan:
    """One scan as it goes into the log.

    ``timestamp`` is host wall time in seconds since the epoch (what the log
    line carries); ``ranges`` are metres as float64; ``intensities`` are the
    device's own units (or None); ``device_timestamp`` is the device's raw
    clock value (ms for a Hokuyo) when it has one; ``seq`` counts scans from 0.
    """

    timestamp: float
    ranges: np.ndarray
    intensities: np.ndarray | None = None
    device_timestamp: int | None = None
    seq: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "ranges", _frozen_array(self.ranges, np.float64))
        if self.intensities is not None:
            self._set_intensities(_frozen_array(self.intensities, np.float64))

    def _set_intensities(self, intens: np.ndarray) -> None:
        if intens.shape != self.ranges.shape:
            raise ValueError(
                f"intensities has {intens.size} values but ranges has {self.ranges.size}"
            )
        object.__setattr__(self, "intensities", intens)

    @classmethod
    def _from_owned(
        cls,
        timestamp: float,
        ranges: np.ndarray,
        intensities: np.ndarray | None,
        device_timestamp: int | None,
        seq: int,
    ) -> Scan:
        """A Scan over arrays the caller made for it and hands over (the assembler's fresh
        float64 results): they are frozen in place instead of copied. Same checks and the
        same resulting Scan as the constructor; for per-scan hot paths only."""
        owned = (ranges,) if intensities is None else (ranges, intensities)
        if any(type(a) is not np.ndarray or a.dtype != np.float64 for a in owned):
            return cls(timestamp, ranges, intensities, device_timestamp, seq)
        scan = object.__new__(cls)
        ranges = ranges.reshape(-1)
        ranges.flags.writeable = False
        object.__setattr__(scan, "timestamp", timestamp)
        object.__setattr__(scan, "ranges", ranges)
        object.__setattr__(scan, "intensities", None)
        object.__setattr__(scan, "device_timestamp", device_timestamp)
        object.__setattr__(scan, "seq", seq)
        if intensities is not None:
            intensities = intensities.reshape(-1)
            intensities.flags.writeable = False
            scan._set_intensities(intensities)
        return scan
