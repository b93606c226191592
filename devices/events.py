"""Events that device adapters emit, the one vocabulary the layers above understand.

An adapter turns bytes into these. ``DeviceFrame`` carries one measurement in
raw device units; ``SampleBatch`` carries samples of a rotating lidar (the revolution
assembler bins them into scans); ``SensorSpec`` tells the scan assembler how to turn raw
units and step indices into metres and angles. Both are plain data.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np


@dataclass(frozen=True, slots=True)
class SensorSpec:
    """What the assembler needs to know about a sensor to make scans and a RangerConfig.

    ``unit`` is metres per raw value. ``min_value``/``max_value`` are the
    valid raw range (Hokuyo DMIN/DMAX); raw values below ``min_value`` are
    device error codes and go through the invalid-value policy.
    ``steps_per_rev`` (Hokuyo ARES) is None for a single-beam sensor (all
    angles 0). ``front_step`` is the step pointing straight ahead (AFRT).
    ``scan_rate`` is revolutions (or frames) per second before any skip.
    ``first_step``/``last_step`` are the usable step range (AMIN/AMAX).
    """

    model: str
    unit: float = 0.001
    min_value: int = 0
    max_value: int = 65535
    range_res: float = 0.001
    steps_per_rev: int | None = None
    front_step: int = 0
    first_step: int = 0
    last_step: int = 0
    scan_rate: float = 0.0
    extra: dict[str, str] = field(default_factory=dict)
    #: rotating lidars (``SampleBatch``): nominal samples per revolution at the default rate
    #: (the revolution assembler's default bin count rounds it up to a multiple of 360)
    samples_per_rev: float = 0.0
    #: modulus of ``SampleBatch.device_time`` when it is not a power of two (LD06: 30000 ms);
    #: 0 = the device clock's default counter width
    clock_modulus: int = 0
    #: seconds per ``SampleBatch.device_time`` tick
    clock_tick: float = 0.001


@dataclass(slots=True, eq=False)  # not frozen: frozen __init__ costs ~1.5 us more a frame
class DeviceFrame:
    """One measurement as the device sent it.

    ``values``: raw integer ranges (int64), one per returned step group.
    ``intensities``: raw integers or None. ``first_step``: the step of
    ``values[0]``; with ``cluster`` c, value i starts at step first_step + i*c.
    ``skip``: revolutions skipped between transmitted scans.
    ``device_time``: the device's raw clock (wrapped counter) or None.
    ``arrival``: host time (seconds) of the chunk that completed the frame.
    ``lead``: seconds the device reports between the event ``device_time`` stamps (the
    scan's first value) and the frame's transmission (SICK CoLa: time of transmission -
    time since power-up); None when the protocol says nothing of it and the stamp's place
    follows from the step geometry (a Hokuyo stamps step 0 and sends after the last step).
    ``echoes``: a multi-echo scan's every echo (echo x value, int64, ``NO_ECHO`` -1 where a
    step gave fewer; row 0 is ``values``), and ``echo_intensities`` theirs when the device
    sent them (whether or not intensities were asked for: ``strongest`` needs them); None
    for a single-echo scan. The assembler selects or splits them (``--echo``).
    Nothing changes a frame once it is emitted (it is not frozen only for its cost).
    """

    values: np.ndarray
    intensities: np.ndarray | None
    arrival: float
    device_time: int | None = None
    first_step: int = 0
    cluster: int = 1
    skip: int = 0
    lead: float | None = None
    echoes: np.ndarray | None = None
    echo_intensities: np.ndarray | None = None


#: ``DeviceFrame.echoes`` where a step has no echo k
NO_ECHO = -1
#: what ``--echo`` (``scan.echo``) selects of a multi-echo scan: one echo per step, or
#: ``all`` (echo k as device index base + k)
ECHO_CHOICES = ("first", "last", "strongest", "nearest", "all")
EchoChoice = Literal["first", "last", "strongest", "nearest", "all"]


@dataclass(frozen=True, slots=True, eq=False)
class SampleBatch:
    """Samples of a rotating lidar in measurement order (one packet or more).

    ``angles``: float64 degrees in the device's own convention (clockwise seen from above),
    any value (the revolution assembler wraps them to [0, 360)). ``values``: int64 raw
    distances in ``SensorSpec.unit``. ``quality``: int64 raw quality/intensity, or None
    (the adapter sends None unless intensities were asked for). ``valid``: bool per
    sample, False for an invalid return (never a range); None means ``values > 0``.
    ``arrival``: host time of the chunk that completed the batch. ``device_time``: the
    device clock (raw counter) of the first sample, when the protocol has one.
    ``wire_delay``: seconds from the first sample's measurement to ``arrival`` that the
    adapter can compute without a clock (the bytes in flight at the baud rate, the samples
    after the first at the sample period). ``revolution_start``: the protocol marks the
    first sample as the start of a revolution (RPLIDAR start flag, YDLIDAR zero packet); an
    adapter splits its batches there. Otherwise the assembler detects the wrap of the angle.
    ``sample_period``: seconds between consecutive samples as the device reports its speed
    (0: unknown). ``rev_rate``: revolutions per second the device reports (None: unknown;
    the assembler then measures it from the stamps).
    """

    angles: np.ndarray
    values: np.ndarray
    quality: np.ndarray | None
    valid: np.ndarray | None
    arrival: float
    device_time: int | None = None
    wire_delay: float = 0.0
    revolution_start: bool = False
    sample_period: float = 0.0
    rev_rate: float | None = None
    #: the adapter lost nothing between the previous batch and this one (every byte in
    #: between decoded): the head cannot have turned unseen, whatever the arrival times say
    contiguous: bool = False


@dataclass(frozen=True, slots=True)
class DeviceInfo:
    """Identification and status text from the device (Hokuyo VV/II, SICK type string...)."""

    fields: dict[str, str]
    kind: str = "version"


@dataclass(frozen=True, slots=True)
class DeviceWarning:
    """Something worth telling the user that does not stop the run (soft status codes...)."""

    message: str


@dataclass(frozen=True, slots=True)
class Rejected:
    """A reply or frame that was dropped: bad checksum, bad length, bad status...

    ``reason`` is a short stable key for counters (e.g. ``checksum``);
    ``offset`` is the byte offset in the stream fed so far, when known.
    """

    reason: str
    detail: str = ""
    offset: int | None = None


@dataclass(frozen=True, slots=True)
class DeviceFailure:
    """The adapter cannot go on (open sequence failed, device refuses to stream).

    ``runtime``: the device answered and reported a fault (e.g. an RPLIDAR health error
    that RESET did not clear): exit status 1, not the set-up diagnosis (2) that a run
    without any reply gets.
    """

    message: str
    runtime: bool = False


@dataclass(frozen=True, slots=True)
class ClockSample:
    """One answer of a clock query (Hokuyo ``TM1``): the device clock read between two host times.

    ``device_time`` is the raw clock the device returned; ``t_sent`` is the host time the
    request was written (as the capture's host->device chunk records it) and ``t_received``
    the arrival time of the chunk that completed the answer. The device read its clock
    somewhere in between; the assembler feeds these to ``DeviceClock.add_calibration``.
    ``on_tick``: the unit answers on its tick (its model table entry says so), else the
    reading counts as taken anywhere in its tick.
    """

    device_time: int
    t_sent: float
    t_received: float
    on_tick: bool = False


@dataclass(frozen=True, slots=True)
class ClockReading:
    """A coarse reading of the device clock (Hokuyo ``II`` TIME), taken no earlier than host
    time ``earliest``.

    Too loosely placed to calibrate with, it still shows a clock that restarted behind the
    stamps (a unit that lost power); the assembler feeds it to ``DeviceClock.check_reading``.
    """

    device_time: int
    earliest: float


@dataclass(frozen=True, slots=True)
class Stopped:
    """The device acknowledged the stop command (or the adapter gave up waiting for it)."""


Event = (
    SensorSpec
    | DeviceFrame
    | SampleBatch
    | DeviceInfo
    | DeviceWarning
    | Rejected
    | DeviceFailure
    | ClockSample
    | ClockReading
    | Stopped
)
