"""Device clock -> host time: a passive filter over (device timestamp, arrival time) pairs.

A scanner stamps each scan with its own wrapping tick counter, which drifts against the host;
the host sees the scan only when its bytes arrive, some milliseconds later. :class:`DeviceClock`
maps a stamp to the host time of the scan's *earliest possible arrival* (the event plus the
path's least latency, which a passive filter cannot see; the caller subtracts what it knows of
it as ``latency``), without sending anything to the device. Each part is its own module:

* ``counter``: :class:`CounterUnwrap`, the wrapping counter made monotonic, resets told
  from wraps;
* ``phase``: :class:`PhaseFit`, where in its tick each stamp's event lies (periodic events
  fitted with a line, :class:`PhaseLine`);
* ``envelope``: :class:`Envelope`, the lower envelope of (device time, arrival - device
  time): intercept, and the jumps of the device clock that start a new segment;
* ``drift``: the drift, the slope under the envelope's block minima;
* ``calibration``: :class:`Calibration`, TM1 readings bounded by their round trip, which
  measure the least latency (:attr:`DeviceClock.path_latency`);
* ``device_clock``: :class:`DeviceClock`, the parts put together;
* ``params``: :class:`ClockParams`, the settings; ``columns``: stored rows as numpy columns.

:class:`HostSteps` and :class:`WallMap` (``host``) carry the stamps (on a clock that never
jumps) to wall time. Pure computation: times are passed in, nothing here reads a clock.
docs/timestamps.md explains the method.
"""

from .calibration import Calibration
from .counter import CounterUnwrap
from .device_clock import DeviceClock, step_time_offset
from .envelope import Envelope
from .host import HostSteps, WallMap
from .params import ClockParams
from .phase import PhaseFit, PhaseLine

__all__ = [
    "Calibration",
    "ClockParams",
    "CounterUnwrap",
    "DeviceClock",
    "Envelope",
    "HostSteps",
    "PhaseFit",
    "PhaseLine",
    "WallMap",
    "step_time_offset",
]
