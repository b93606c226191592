"""The host's wall clock against its monotonic one: its steps (:class:`HostSteps`) and the
map of stamps to wall time (:class:`WallMap`)."""

from __future__ import annotations

import math


class HostSteps:
    """Steps of the host's wall clock, from samples of (wall - monotonic) taken at each read.

    Stamps are computed on the monotonic clock (plus the wall epoch of the first sample), which
    never jumps; the log is in wall time. The difference of the two clocks moves only when
    the wall clock is set or slewed: a sample more than ``threshold_ns`` away from the
    difference in use is a step, taken at once; smaller moves (slewing, sampling noise) are
    not followed until they add up to that. :attr:`step_ns` is what to add to a monotonic
    stamp to get wall time. Pure: the samples are passed in.
    """

    def __init__(self, first_ns: int, threshold_ns: int = 1_000_000) -> None:
        self.epoch_ns = int(first_ns)
        self.threshold_ns = int(threshold_ns)
        self._used = self.epoch_ns
        self.steps = 0
        #: monotonic ns from which the latest step counts: half-way between the sample that
        #: saw it and the one before (the step happened somewhere in between)
        self.since_ns = 0
        self._last_mono: int | None = None

    def observe(
        self, wall_minus_mono_ns: int, mono_ns: int | None = None, width_ns: int = 0
    ) -> int:
        """Feed one sample of (wall - monotonic) in ns taken at ``mono_ns``; return
        :attr:`step_ns`. ``width_ns``: how far apart the two clocks were read (a sample taken
        across a preemption is off by up to that much, and proves a step only beyond it)."""
        if abs(wall_minus_mono_ns - self._used) > self.threshold_ns + max(0, width_ns):
            self._used = int(wall_minus_mono_ns)
            self.steps += 1
            if mono_ns is not None:
                last = mono_ns if self._last_mono is None else self._last_mono
                self.since_ns = (last + mono_ns) // 2
        if mono_ns is not None:
            self._last_mono = mono_ns
        return self._used - self.epoch_ns

    @property
    def step_ns(self) -> int:
        """Wall time minus (monotonic + epoch), in ns, as of the latest step."""
        return self._used - self.epoch_ns


class WallMap:
    """Stamps (monotonic seconds plus the epoch) to wall time: the host clock's latest step
    applies from the time it was seen (``since``), the one before it to earlier stamps."""

    __slots__ = ("step", "since", "before")

    def __init__(self) -> None:
        self.step = 0.0
        self.since = -math.inf
        self.before = 0.0

    def set(self, step: float, since: float) -> None:
        """A new step: wall minus stamp is ``step`` s for stamps from ``since`` on."""
        self.before, self.step, self.since = self.step, float(step), float(since)

    def __call__(self, t: float) -> float:
        return t + (self.step if t >= self.since else self.before)
