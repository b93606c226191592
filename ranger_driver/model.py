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
    arr: np.ndarray = np.array(values, dtype=dtype, copy=True).reshape(-1)
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, slots=True, eq=False)
class Scan:
    """One scan as it goes into the log.

    ``timestamp`` is host wall time in seconds since the epoch (what the log
    line carries); ``ranges`` are metres as float64; ``intensities`` are the
    device's own units (or None); ``device_timestamp`` is the device's raw
    clock value (ms for a Hokuyo) when it has one; ``seq`` counts scans from 0.

    ``exact`` (set by the assembler only, never by the constructor) holds the
    integers the values were made from when they are known exactly: ranges in
    whole millimetres (``ranges == exact[0] / 1000``) and intensities as
    integers (``intensities == exact[1]``), each a non-negative int64 array or
    None. The log writer formats those through its tables without checking
    the floats again; None means "format the floats".
    """

    timestamp: float
    ranges: np.ndarray
    intensities: np.ndarray | None = None
    device_timestamp: int | None = None
    seq: int = 0
    exact: tuple[np.ndarray | None, np.ndarray | None] | None = field(
        default=None, init=False, repr=False
    )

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
        exact: tuple[np.ndarray | None, np.ndarray | None] | None = None,
    ) -> Scan:
        """A Scan over arrays the caller made for it and hands over (the assembler's fresh
        float64 results): they are frozen in place instead of copied. Same checks and the
        same resulting Scan as the constructor; for per-scan hot paths only."""
        f64 = np.float64
        if type(ranges) is not np.ndarray or ranges.dtype != f64:
            return cls(timestamp, ranges, intensities, device_timestamp, seq)
        if intensities is not None and (
            type(intensities) is not np.ndarray or intensities.dtype != f64
        ):
            return cls(timestamp, ranges, intensities, device_timestamp, seq)
        scan = object.__new__(cls)
        if ranges.ndim != 1:
            ranges = ranges.reshape(-1)
        ranges.flags.writeable = False
        setattr_ = object.__setattr__
        setattr_(scan, "timestamp", timestamp)
        setattr_(scan, "ranges", ranges)
        setattr_(scan, "intensities", None)
        setattr_(scan, "device_timestamp", device_timestamp)
        setattr_(scan, "seq", seq)
        setattr_(scan, "exact", exact)
        if intensities is not None:
            if intensities.ndim != 1:
                intensities = intensities.reshape(-1)
            intensities.flags.writeable = False
            scan._set_intensities(intensities)
        return scan

    @classmethod
    def _from_exact(
        cls,
        timestamp: float,
        mm: np.ndarray,
        counts: np.ndarray | None,
        intensities: np.ndarray | None,
        device_timestamp: int | None,
        seq: int,
    ) -> Scan:
        """A Scan of whole millimetres ``mm`` (a 1-D int64 array) whose floats are made only
        when someone reads them (:class:`_ExactScan`): ``ranges`` as ``mm / 1000``, and
        ``intensities`` as float64 of ``counts`` (int64, as many) when given, else the
        float64 array ``intensities`` handed over (or None). The log writer formats the
        integers and never needs the floats; the same values as ``_from_owned`` of the
        floats with ``exact=(mm, counts)``. For per-scan hot paths only."""
        scan = object.__new__(_ExactScan)
        setattr_ = object.__setattr__
        setattr_(scan, "timestamp", timestamp)
        setattr_(scan, "device_timestamp", device_timestamp)
        setattr_(scan, "seq", seq)
        setattr_(scan, "exact", (mm, counts))
        if counts is None:
            if intensities is not None:
                if intensities.size != mm.size:
                    raise ValueError(
                        f"intensities has {intensities.size} values but ranges has {mm.size}"
                    )
                intensities = intensities.reshape(-1)
                intensities.flags.writeable = False
            _INTENSITIES_SLOT.__set__(scan, intensities)
        elif counts.size != mm.size:
            raise ValueError(f"intensities has {counts.size} values but ranges has {mm.size}")
        return scan

    @property
    def size(self) -> int:
        """The number of values (beams) of the scan."""
        return self.ranges.size

    @property
    def has_intensities(self) -> bool:
        """Whether the scan has intensities (without making their floats)."""
        return self.intensities is not None


# the slots' own descriptors: an _ExactScan fills them at the first read of its floats
_RANGES_SLOT = Scan.__dict__["ranges"]
_INTENSITIES_SLOT = Scan.__dict__["intensities"]


class _ExactScan(Scan):
    """A Scan made from exact integers (``Scan._from_exact``): its ``ranges`` (mm / 1000)
    and ``intensities`` (the counts as float64) are made at their first read, read-only and
    kept, so a scan that only goes into the log (formatted from ``exact``) never makes them.
    An unfilled slot is what "not made yet" means."""

    __slots__ = ()

    @property
    def ranges(self) -> np.ndarray:
        try:
            return _RANGES_SLOT.__get__(self, Scan)
        except AttributeError:
            exact = self.exact
            assert exact is not None and exact[0] is not None  # set by _from_exact
            ranges = exact[0] / 1000.0
            ranges.flags.writeable = False
            _RANGES_SLOT.__set__(self, ranges)
            return ranges

    @property
    def intensities(self) -> np.ndarray | None:
        try:
            return _INTENSITIES_SLOT.__get__(self, Scan)
        except AttributeError:
            exact = self.exact
            assert exact is not None and exact[1] is not None  # set by _from_exact
            intens = exact[1].astype(np.float64)
            intens.flags.writeable = False
            _INTENSITIES_SLOT.__set__(self, intens)
            return intens

    @property
    def size(self) -> int:
        exact = self.exact
        assert exact is not None and exact[0] is not None  # set by _from_exact
        return exact[0].size

    @property
    def has_intensities(self) -> bool:
        exact = self.exact
        assert exact is not None  # set by _from_exact
        if exact[1] is not None:
            return True
        return _INTENSITIES_SLOT.__get__(self, Scan) is not None
