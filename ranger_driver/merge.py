"""One log for several devices: every device's scans merged into one writer in stamp order.

Each device's ``ScanPipeline`` writes to its own :class:`DeviceView` of one
:class:`MergedLog`. A view holds each scan (with its device's 4:1/4:5 lines when they
are new) together with the recorded arrival time of the read that brought it; the
merged log hands held scans to the one underlying writer (``LogWriter`` or
``RotatingLog``, switched to the scan's device index with ``use_index``).

The release rule depends only on the inputs and their recorded times, so a replay of
the run's capture writes the same bytes:

- the merge clock ``T`` is the latest recorded arrival fed by any device (or a recorded
  release tick: :meth:`MergedLog.advance`);
- while a held scan has ``arrival + hold <= T``, the held scan with the smallest key is
  written. The key is the scan's stamp made monotonic per device (a device's own scans
  are never reordered), ties broken by device index, then by order of arrival;
- :meth:`MergedLog.finish` writes whatever is still held, in key order.

Every device's 4:1 and 4:5 come first: at the start of the log nothing is written until
every device has a scan held, for at most ``START_HOLD`` seconds of merge clock after the
first scan; then the first scan written brings out the first header records of every
device that has a scan held (stamped as that scan, so no line is older than the one
before it). A device whose first scan comes later still than that has its header
records just before its first scan (and a rotated part repeats every device's).

A device whose scans come later than the hold is not dropped: its scans are written
older than the line before them, and :attr:`MergedLog.late` counts those (beyond 1 ms).
"""

from __future__ import annotations

import heapq
import itertools
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from ranger_driver.model import Geometry, RangerConfig, Scan

#: how long a scan is held to be ordered among the other devices' scans (seconds)
HOLD = 0.2
#: at the start of a log, how long (merge clock, from the first scan) the scans wait for every
#: device's first scan, so that every device's 4:1/4:5 come first (an RPLIDAR spins its
#: motor up for about a second; a SICK may hunt its bit rate for longer)
START_HOLD = 3.0
#: a written line older than the one before it by more than this counts as late
LATE_SLACK = 0.001
#: the capture event of a live tick that released held scans (every device silent)
RELEASE_EVENT = json.dumps({"event": "release"}).encode()


@dataclass(order=True)
class _Held:
    key: float
    device: int
    seq: int
    arrival: float = field(compare=False)
    scan: Scan = field(compare=False)
    records: str = field(compare=False)
    geometry: Geometry = field(compare=False)
    config: RangerConfig = field(compare=False)
    #: (timestamp, Geometry) and (timestamp, RangerConfig) to write before the scan
    head: list[tuple[str, float, Any]] = field(compare=False, default_factory=list)
    written: bool = field(compare=False, default=False)


def scan_lines(scan: Scan, records: str) -> int:
    """How many lines ``LogWriter.write_scan`` writes for ``scan``."""
    return (1 + scan.has_intensities) * (2 if records == "both" else 1)


class MergedLog:
    """The one writer of a multi-device run; :meth:`view` gives each device its writer.

    ``writer`` is a ``LogWriter`` or ``RotatingLog`` (anything with ``use_index`` and the
    ``ScanWriter`` calls); ``on_late(message)`` is called once, at the first late scan.
    """

    def __init__(
        self,
        writer: Any,
        *,
        hold: float = HOLD,
        start_hold: float = START_HOLD,
        on_late: Callable[[str], None] | None = None,
    ) -> None:
        self.writer = writer
        self.hold = hold
        self.start_hold = start_hold
        #: until every device has a scan or the start hold is over, nothing is written
        self._starting = True
        self._first_arrival = math.inf
        self._seen: set[int] = set()
        self.on_late = on_late
        self.clock = -math.inf
        #: scans written older than the line before them by more than LATE_SLACK
        self.late = 0
        self.written = 0
        self._heap: list[_Held] = []  # by key: the write order
        #: (arrival, seq, held) of the scans held, oldest arrival first (written ones are
        #: dropped lazily): what is due is found without a look at every held scan
        self._by_arrival: list[tuple[float, int, _Held]] = []
        self._seq = itertools.count()
        self._last_stamp = -math.inf
        self._views: dict[int, DeviceView] = {}
        #: devices with a scan held whose first 4:1/4:5 are not written yet
        self._fresh: set[int] = set()

    def view(self, index: int) -> DeviceView:
        """The ScanWriter of device ``index`` (one per index)."""
        if index in self._views:
            raise ValueError(f"device index {index} has a view already")
        view = self._views[index] = DeviceView(self, index)
        return view

    @property
    def held(self) -> int:
        """How many scans are waiting to be written."""
        return len(self._heap)

    def _started(self, now: float) -> bool:
        """Whether the log's start is over: every device gave a scan, or the start hold
        passed (a device that starts later has its 4:1/4:5 just before its first scan)."""
        if self._starting and (
            len(self._seen & self._views.keys()) >= len(self._views)
            or now >= self._first_arrival + self.start_hold
        ):
            self._starting = False
        return not self._starting

    def due(self, now: float) -> bool:
        """Whether a merge clock of ``now`` would release a held scan (a live tick asks)."""
        if not self._started(max(now, self.clock)):
            return False
        arrivals = self._by_arrival
        while arrivals and arrivals[0][2].written:
            heapq.heappop(arrivals)
        return bool(arrivals) and arrivals[0][0] + self.hold <= now

    def advance(self, now: float) -> None:
        """Move the merge clock to ``now`` (if later) and write every scan now due."""
        if now > self.clock:
            self.clock = now
        if not self._started(self.clock):
            return
        heap = self._heap
        limit = self.clock - self.hold
        # the smallest key goes first while ANY held scan is due: a due scan waits for no
        # one, and the scans before it in stamp order go before it
        arrivals = self._by_arrival
        due = 0
        while arrivals and arrivals[0][0] <= limit:
            due += not heapq.heappop(arrivals)[2].written
        if not due:
            return
        # the scans released together go out in one write
        self.writer.hold()
        try:
            while due:
                held = heapq.heappop(heap)
                due -= held.arrival <= limit
                self._write(held)
        finally:
            self.writer.release()

    def finish(self) -> None:
        """Write every held scan in key order (the end of the run)."""
        heap = self._heap
        if not heap:
            return
        self.writer.hold()
        try:
            while heap:
                self._write(heapq.heappop(heap))
        finally:
            self.writer.release()
        self._by_arrival.clear()

    def _push(self, held: _Held, first: bool) -> None:
        if first:
            self._fresh.add(held.device)
            self._seen.add(held.device)
            self._first_arrival = min(self._first_arrival, held.arrival)
        heapq.heappush(self._heap, held)
        heapq.heappush(self._by_arrival, (held.arrival, held.seq, held))

    def _write_head(self, held: _Held, stamp: float | None = None) -> None:
        writer = self.writer
        writer.use_index(held.device)
        for kind, when, value in held.head:
            when = when if stamp is None else stamp
            if kind == "geometry":
                writer.write_geometry(when, value)
            else:
                writer.write_config(when, value)
        held.head = []

    def _write(self, held: _Held) -> None:
        held.written = True
        writer = self.writer
        if self._fresh:
            # every held device's first header records before the first of their scans
            fresh = [h for h in [held, *self._heap] if h.device in self._fresh and h.head]
            self._fresh.clear()
            for first in sorted(fresh, key=lambda h: h.device):
                self._write_head(first, held.scan.timestamp)
        self._write_head(held)
        writer.use_index(held.device)
        writer.write_scan(held.scan, held.records, held.geometry, held.config)
        stamp = held.scan.timestamp
        if stamp < self._last_stamp - LATE_SLACK:
            self.late += 1
            if self.late == 1 and self.on_late is not None:
                self.on_late(
                    f"device {held.device}: a scan came {self._last_stamp - stamp:.3f} s older"
                    f" than the line before it (its latency exceeds the {self.hold} s hold);"
                    " such scans are written out of order, counted at the end"
                )
        self._last_stamp = max(self._last_stamp, stamp)
        self.written += 1

    # -- what the log command calls on the run's writer ----------------------------------

    def write_comment(self, text: str) -> None:
        """A comment after every held scan (the run's closing comments)."""
        self.finish()
        self.writer.write_comment(text)

    def flush(self) -> None:
        self.writer.flush()

    def close(self) -> None:
        """Write what is held, then close the underlying writer."""
        try:
            self.finish()
        finally:
            self.writer.close()


class DeviceView:
    """One device's ScanWriter: holds its scans in the merged log until they are due.

    :meth:`arrived` is called with the recorded time of each read of this device before
    its bytes are decoded: it moves the merge clock (writing what is due) and stamps the
    scans that read brings.
    """

    def __init__(self, merged: MergedLog, index: int) -> None:
        self.merged = merged
        self.index = index
        self.arrival = -math.inf
        self._key = -math.inf
        self._head: list[tuple[str, float, Any]] = []
        #: the indexes this device has written a scan as (``use_index``: ``--echo all``)
        self._begun: set[int] = set()

    def use_index(self, index: int) -> None:
        """Hold the scans that follow as device ``index`` (``--echo all``: echo k of this
        device as its index + k; ``runsetup`` keeps those free of other devices')."""
        self.index = index

    def arrived(self, t: float) -> None:
        self.merged.advance(t)
        self.arrival = t

    def write_geometry(self, timestamp: float, geometry: Geometry) -> None:
        self._head.append(("geometry", timestamp, geometry))

    def write_config(self, timestamp: float, config: RangerConfig) -> None:
        self._head.append(("config", timestamp, config))

    def write_scan(self, scan: Scan, records: str, geometry: Geometry, config: RangerConfig) -> int:
        self._key = max(self._key, scan.timestamp)
        head, self._head = self._head, []
        first = self.index not in self._begun
        self._begun.add(self.index)
        self.merged._push(
            _Held(
                self._key,
                self.index,
                next(self.merged._seq),
                self.arrival,
                scan,
                records,
                geometry,
                config,
                head,
            ),
            first,
        )
        return scan_lines(scan, records)

    def hold(self) -> None:
        pass  # every scan is held anyway

    def release(self) -> None:
        pass


__all__ = ["HOLD", "RELEASE_EVENT", "START_HOLD", "DeviceView", "MergedLog", "scan_lines"]
