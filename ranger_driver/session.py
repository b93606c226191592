"""The session runner: connects a transport to an adapter and the adapter's scans to a log.

It is thin on purpose. Live, it writes what the adapter wants sent, feeds
what it reads (with arrival times), ticks the adapter when nothing comes,
and reconnects when the port vanishes. Replay feeds recorded device->host
chunks with their recorded times and sends nothing. Everything after the
bytes (decoding, assembling, writing) is the same object graph in both, so
the same bytes at the same times give the same log.

Which frames are logged is decided per frame, from the frame alone:
a frame is written while fewer than ``max_scans`` were written, its arrival
is before ``deadline`` and no stop was requested before it arrived. That
rule is what makes a replay of a capture stop exactly where the live run did.
"""

from __future__ import annotations

import contextlib
import json
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, Protocol

from ranger_driver.assembler import ScanAssembler
from ranger_driver.clock import WallMap
from ranger_driver.console import warn
from ranger_driver.devices.adapter import Adapter, Restart
from ranger_driver.devices.events import (
    ClockReading,
    ClockSample,
    DeviceFailure,
    DeviceFrame,
    DeviceInfo,
    DeviceWarning,
    Rejected,
    SampleBatch,
    SensorSpec,
    Stopped,
)
from ranger_driver.logformat import READLOG_MAX_TOKENS, scan_line_tokens, too_many_tokens
from ranger_driver.model import Geometry, RangerConfig, Scan
from ranger_driver.revolution import Revolution, RevolutionAssembler
from ranger_driver.transport import TransportError

STOP_EVENT = json.dumps({"event": "stop"}).encode()


def clock_event(step_ns: int, since_ns: int) -> bytes:
    """The capture event of a host clock step: wall time minus chunk time, for times from
    ``since_ns`` on."""
    return json.dumps({"event": "clock", "step_ns": step_ns, "since_ns": since_ns}).encode()


class SessionError(Exception):
    """The run cannot go on: the device failed, or the log cannot be written.

    ``runtime``: the device itself reported the fault (``DeviceFailure.runtime``).
    """

    def __init__(self, message: str, *, runtime: bool = False) -> None:
        super().__init__(message)
        self.runtime = runtime


class HostTime(Protocol):
    """The clock a transport stamps its reads and writes with (``transport.HostClock``).

    ``now_ns`` is monotonic; ``step_ns`` is how far the wall clock has been stepped since
    the run began, counted from ``now_ns`` time ``step_since_ns`` (both 0 for a clock that
    never steps).
    """

    def now_ns(self) -> int: ...

    @property
    def step_ns(self) -> int: ...

    @property
    def step_since_ns(self) -> int: ...


class Transport(Protocol):
    """What the runner uses of a port (``transport.SerialTransport`` is one).

    ``read(timeout, need)`` returns the bytes that came (empty on timeout) and their arrival
    in seconds, with the rest of a reply begun in them that ``need(data)`` (the adapter's
    ``bytes_needed``) says is still missing, as far as it comes within the timeout; ``write(data)`` returns when it was written. ``last_read_ns``/``last_write_ns``
    are those same times as the integer nanoseconds a capture records, from ``clock``.
    ``baud``/``set_baud`` follow an adapter's ``wanted_baud``, ``dtr``/``set_dtr`` its
    ``wanted_dtr`` (a port without modem lines ignores it).
    """

    url: str
    last_read_ns: int
    last_write_ns: int

    @property
    def clock(self) -> HostTime: ...

    @property
    def baud(self) -> int: ...

    def set_baud(self, baud: int) -> None: ...

    @property
    def dtr(self) -> bool | None: ...

    def set_dtr(self, asserted: bool) -> None: ...

    def read(
        self, timeout: float, need: Callable[[bytes], int] | None = None
    ) -> tuple[bytes, float]: ...

    def write(self, data: bytes) -> float: ...

    def close(self) -> None: ...


class CaptureSink(Protocol):
    def write_chunk(self, direction: str, time_ns: int, data: bytes) -> None: ...


class ScanWriter(Protocol):
    """What the pipeline writes scans to (``logwriter.LogWriter``, ``rotation.RotatingLog``).

    ``write_scan`` returns the number of lines written. Between ``hold`` and ``release``
    the lines of several scans are gathered and handed to the OS in one write.
    """

    def write_geometry(self, timestamp: float, geometry: Geometry) -> None: ...

    def write_config(self, timestamp: float, config: RangerConfig) -> None: ...

    def write_scan(
        self, scan: Scan, records: str, geometry: Geometry, config: RangerConfig
    ) -> int: ...

    def use_index(self, index: int) -> None: ...

    def hold(self) -> None: ...

    def release(self) -> None: ...


class ScanTee:
    """A ScanWriter that hands every scan its writer took to ``sink`` as well: where a second
    consumer of the logged scans (``--foxglove``'s stream, the Python API's queue) joins the
    flow, after the log and in its order.

    ``writer`` is the log's (``LogWriter``, ``RotatingLog``; None: no log, the sink alone);
    ``sink(index, scan, geometry, config)`` is called once the writer took the scan, with
    the device index it was written as (``use_index``, as the merged log of several
    devices switches it; ``index`` before that). Scans written between ``hold`` and
    ``release`` reach the sink at ``release``, once the writer handed them to the OS.
    """

    def __init__(self, writer: Any, sink: Callable[..., None], index: int = 0) -> None:
        self.writer = writer
        self.sink = sink
        self.index = index
        self._held: list[tuple] | None = None

    def use_index(self, index: int) -> None:
        if self.writer is not None:
            self.writer.use_index(index)
        self.index = index

    def write_geometry(self, timestamp: float, geometry: Geometry) -> None:
        if self.writer is not None:
            self.writer.write_geometry(timestamp, geometry)

    def write_config(self, timestamp: float, config: RangerConfig) -> None:
        if self.writer is not None:
            self.writer.write_config(timestamp, config)

    def write_scan(self, scan: Scan, records: str, geometry: Geometry, config: RangerConfig) -> int:
        lines = 0
        if self.writer is not None:
            lines = self.writer.write_scan(scan, records, geometry, config)
        if self._held is not None:
            self._held.append((self.index, scan, geometry, config))
        else:
            self.sink(self.index, scan, geometry, config)
        return lines

    def hold(self) -> None:
        if self.writer is not None:
            self.writer.hold()
        if self._held is None:
            self._held = []

    def release(self) -> None:
        held, self._held = self._held, None
        if self.writer is not None:
            self.writer.release()
        sink = self.sink
        for item in held or ():
            sink(*item)

    def write_comment(self, text: str) -> None:
        self.writer.write_comment(text)

    def flush(self) -> None:
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()


class NullWriter:
    """A ScanWriter that writes nothing (benchmarks and tests that only look at stamps)."""

    def write_geometry(self, timestamp: float, geometry: Geometry) -> None:
        pass

    def write_config(self, timestamp: float, config: RangerConfig) -> None:
        pass

    def write_scan(self, scan: Scan, records: str, geometry: Geometry, config: RangerConfig) -> int:
        return 1

    def use_index(self, index: int) -> None:
        pass

    def hold(self) -> None:
        pass

    def release(self) -> None:
        pass


#: distinct device warnings kept (and printed) in a run; later new ones are dropped
MAX_WARNINGS = 100
#: device info fields kept (an XV-11's numbered banner lines could come for days)
MAX_INFO = 200


@dataclass
class RunReport:
    """What happened in a run, for the end-of-run summary and the log's closing comment."""

    scans: int = 0
    lines: int = 0
    frames: int = 0
    rejected: Counter = field(default_factory=Counter)
    warnings: list[str] = field(default_factory=list)  # distinct, at most MAX_WARNINGS
    reconnects: int = 0
    watchdog_restarts: int = 0
    bytes_in: int = 0
    first_time: float | None = None
    last_time: float | None = None
    longest_gap: float = 0.0
    info: dict[str, str] = field(default_factory=dict)
    #: rotating lidars: revolutions written with lost samples (empty bins)
    incomplete: int = 0
    #: "device lost at T, not back after S s" when a reconnect never succeeded
    lost: str | None = None

    def summary(self) -> str:
        first, last = self.first_time, self.last_time
        span = last - first if self.scans > 1 and first is not None and last is not None else 0.0
        bad = sum(self.rejected.values())
        reasons = ", ".join(f"{k} {v}" for k, v in sorted(self.rejected.items()))
        text = (
            f"scans {self.scans}, lines {self.lines}, bad replies {bad}"
            + (f" ({reasons})" if reasons else "")
            + f", reconnects {self.reconnects}, watchdog restarts {self.watchdog_restarts},"
            f" span {span:.3f} s, longest gap {self.longest_gap:.3f} s"
        )
        if self.incomplete:
            text += f", incomplete revolutions {self.incomplete}"
        return text + (f"; {self.lost}" if self.lost else "")


class ScanPipeline:
    """Adapter events -> assembler -> writer, with the per-frame logging rule."""

    def __init__(
        self,
        assembler: ScanAssembler,
        writer: ScanWriter,
        *,
        records: str = "plain",
        max_scans: int | None = None,
        deadline: float | None = None,
        on_scan: Callable[[Scan], None] | None = None,
        warn: Callable[[str], None] = warn,
        index: int = 0,
    ) -> None:
        self.assembler = assembler
        #: rotating lidars' SampleBatches become scans here, one per revolution
        self.revolutions = RevolutionAssembler(assembler.settings)
        self.revolutions.wall = assembler.wall
        self.writer = writer
        self.records = records
        self.max_scans = max_scans
        self.deadline = deadline
        self.stop_time: float | None = None
        self.on_scan = on_scan
        self.warn = warn
        self.report = RunReport()
        self.failure: str | None = None
        self.failure_runtime = False
        self.stopped = False
        self._config_written = 0
        #: values a scan may have before its lines pass readlog's token limit (warned once)
        self._values_fit = READLOG_MAX_TOKENS - scan_line_tokens(0, records)
        #: benchmarks only (bench/bench_live.py): called with each written frame's arrival
        #: time right after its lines were handed to the OS
        self.latency_probe: Callable[[float], None] | None = None
        self._held_arrivals: list[float] | None = None
        #: the device index scans are written as (``--echo all``: echo k as index + k, with
        #: the config version written for each k)
        self.index = index
        self._echo_config: dict[int, int] = {}

    @property
    def wall(self) -> WallMap:
        """Stamps to wall time (the host clock's steps): shared by both assemblers."""
        return self.assembler.wall

    @property
    def done(self) -> bool:
        """True once the logging rule will accept no more frames."""
        return self.max_scans is not None and self.report.scans >= self.max_scans

    def accepts(self, frame: DeviceFrame | Revolution) -> bool:
        """The logging rule for a frame (or a revolution: anything with an ``arrival``)."""
        if self.done:
            return False
        if self.deadline is not None and frame.arrival >= self.deadline:
            return False
        return self.stop_time is None or frame.arrival < self.stop_time

    def handle(self, events: Iterable) -> None:
        """Dispatch a batch of adapter events. The lines of several frames go out in one
        write (a batched fast sensor's read brings dozens); a single frame is written at once.
        """
        if not isinstance(events, list):
            events = list(events)
        if len(events) < 2:
            self._dispatch(events)
            self._settle_clocks()
            return
        self._held_arrivals = []
        self.writer.hold()
        try:
            self._dispatch(events)
        finally:
            held, self._held_arrivals = self._held_arrivals, None
            self.writer.release()
        if self.latency_probe is not None:
            for arrival in held:
                self.latency_probe(arrival)
        self._settle_clocks()

    def _settle_clocks(self) -> None:
        """The device clocks' block close, once the lines are out: it is off the path from
        a reply's arrival to its lines in the log, and a replay, which calls this at the
        same point, makes the same stamps (the state after a close does not depend on when
        it runs before the next stamp)."""
        self.assembler.settle_clock()
        self.revolutions.settle_clock()

    def _dispatch(self, events: Iterable) -> None:
        for event in events:
            if isinstance(event, DeviceFrame):
                self.report.frames += 1
                if self.accepts(event):
                    self._write(event)
            elif isinstance(event, SampleBatch):
                for rev in self.revolutions.add(event):
                    self.report.frames += 1
                    if self.accepts(rev):
                        self._write(rev, self.revolutions)
                        self.report.incomplete = self.revolutions.incomplete
            elif isinstance(event, SensorSpec):
                self.assembler.set_spec(event)
                self.revolutions.set_spec(event)
            elif isinstance(event, Rejected):
                self.report.rejected[event.reason] += 1
            elif isinstance(event, DeviceWarning):
                # each message once: a device that warns every scan for days must not
                # grow the list (nor the console); a bounded number of distinct ones
                warnings = self.report.warnings
                if event.message not in warnings and len(warnings) < MAX_WARNINGS:
                    self.warn(f"warning: {event.message}")
                    warnings.append(event.message)
            elif isinstance(event, DeviceInfo):
                info = self.report.info
                for key, value in event.fields.items():
                    if key in info or len(info) < MAX_INFO:  # banner text in line noise
                        info[key] = value
            elif isinstance(event, DeviceFailure):
                self.failure = event.message
                self.failure_runtime = event.runtime
            elif isinstance(event, ClockSample):
                self.assembler.add_clock_sample(event)
            elif isinstance(event, ClockReading):
                self.assembler.check_clock_reading(event)
            elif isinstance(event, Stopped):
                self.stopped = True

    def _warn_long_lines(self, values: int, geometry) -> None:
        elements = len(geometry.element_poses) if geometry is not None else 1
        message = too_many_tokens(values, self.records, elements)
        if message is not None:
            self.warn(f"warning: {message}")
            self._values_fit = 1 << 62  # said once

    def _write_echoes(self, frame: DeviceFrame) -> list:
        """``--echo all``: echo k of the frame as device index ``index`` + k, each index with
        its own 4:1/4:5 (the same geometry and config); the last echo's scan is returned."""
        source = self.assembler
        scans = source.assemble_echoes(frame)
        geometry, config = source.geometry, source.config
        assert config is not None  # assemble_echoes made it (or raised)
        writer = self.writer
        for k, scan in enumerate(scans):
            writer.use_index(self.index + k)
            if self._echo_config.get(k) != source.config_version:
                if k not in self._echo_config:
                    writer.write_geometry(scan.timestamp, geometry)
                writer.write_config(scan.timestamp, config)
                self._echo_config[k] = source.config_version
            self.report.lines += writer.write_scan(scan, self.records, geometry, config)
        writer.use_index(self.index)
        return scans

    def _write(self, frame, source: ScanAssembler | RevolutionAssembler | None = None) -> None:
        if source is None and frame.echoes is not None and self.assembler.settings.echo == "all":
            self._written(frame, self._write_echoes(frame)[0])
            return
        source = source or self.assembler
        scan = source.assemble(frame)
        geometry, config = source.geometry, source.config
        assert config is not None  # the assembler made it with the scan
        writer = self.writer
        if self._config_written != source.config_version:
            if self._config_written == 0:
                writer.write_geometry(scan.timestamp, geometry)
            writer.write_config(scan.timestamp, config)
            self._config_written = source.config_version
        if scan.size > self._values_fit:
            self._warn_long_lines(scan.size, geometry)
        self.report.lines += writer.write_scan(scan, self.records, geometry, config)
        self._written(frame, scan)

    def _written(self, frame, scan: Scan) -> None:
        if self._held_arrivals is not None:
            self._held_arrivals.append(frame.arrival)  # probed once really written
        elif self.latency_probe is not None:
            self.latency_probe(frame.arrival)
        rep = self.report
        if rep.last_time is not None:
            gap = scan.timestamp - rep.last_time
            if gap > rep.longest_gap:
                rep.longest_gap = gap
        else:
            rep.first_time = scan.timestamp
        rep.last_time = scan.timestamp
        rep.scans += 1
        if self.on_scan is not None:
            self.on_scan(scan)


def send_pending(
    adapter: Adapter, transport: Transport, capture: CaptureSink | None = None
) -> None:
    """Write what the adapter queued (and tell it when: ``Adapter.sent``); then follow its
    ``wanted_baud`` (SICK rate hunting)."""
    data = adapter.data_to_send()
    if data:
        transport.write(data)
        written_ns = transport.last_write_ns
        if capture is not None:
            capture.write_chunk("w", written_ns, data)
        # the very time the capture records, so that a replay times requests the same way
        adapter.sent(data, written_ns / 1e9)
    baud = adapter.wanted_baud
    if baud and transport.baud != baud:
        transport.set_baud(baud)
    dtr = adapter.wanted_dtr
    if dtr is not None and transport.dtr != dtr:
        transport.set_dtr(dtr)


class LiveSession:
    """Runs an adapter against a live transport until done, stopped, or failed.

    ``open_transport`` is called to (re)open the port; ``make_adapter`` to get
    a fresh adapter for each connection (the open sequence re-runs with the
    same settings, so capabilities such as intensities are kept), and with a
    ``Restart`` when the watchdog restarts the stream on the same link.

    In a run of several devices (one session per device, each in its own thread)
    ``lock`` is held from the capture of a read to the pipeline's handling of its
    events, so the capture's chunk order is the merged writer's input order, and
    ``on_read(t)`` is called with each read's time before its bytes are decoded.
    """

    def __init__(
        self,
        open_transport: Callable[[], Transport],
        make_adapter: Callable[..., Adapter],
        pipeline: ScanPipeline,
        *,
        capture: CaptureSink | None = None,
        reconnect: bool = True,
        backoff: tuple[float, float] = (0.1, 2.0),
        stop_timeout: float = 2.0,
        idle_timeout: float = 0.1,
        watchdog_periods: float = 3.0,
        first_scan_grace: float = 2.0,
        watchdog_floor: float = 0.5,
        warn: Callable[[str], None] = warn,
        lock: contextlib.AbstractContextManager | None = None,
        on_read: Callable[[float], None] | None = None,
        max_read_interval: float | None = None,
    ) -> None:
        #: a cap on the adapter's ``read_interval``: a run of several devices orders its
        #: lines within a hold, so a batching device must not read less often than that
        self.max_read_interval = max_read_interval
        # one device alone: a lock of its own, never contended (acquired in C, where a
        # nullcontext would cost two Python calls per read)
        self.lock = lock if lock is not None else threading.RLock()
        self.on_read = on_read
        self.open_transport = open_transport
        self.make_adapter = make_adapter
        self.pipeline = pipeline
        self.capture = capture
        self.reconnect = reconnect
        self.backoff = backoff
        self.stop_timeout = stop_timeout
        self.idle_timeout = idle_timeout
        self.watchdog_periods = watchdog_periods
        self.first_scan_grace = first_scan_grace
        self.watchdog_floor = watchdog_floor
        self._awaiting_first = True
        self.warn = warn
        self._last_frame = 0.0
        self._watchdog_level = 0
        self.stop_requested = False
        self._host_step = 0
        self.transport: Transport | None = None
        self.adapter: Adapter | None = None

    @property
    def _port(self) -> Transport:
        """The open transport (between a lost port and its reopening there is none)."""
        assert self.transport is not None, "no port open"
        return self.transport

    @property
    def _device(self) -> Adapter:
        """The adapter of the open port (made by ``_connect``)."""
        assert self.adapter is not None, "no adapter"
        return self.adapter

    def request_stop(self) -> None:
        """Ask for a clean stop (signal handlers call this)."""
        self.stop_requested = True

    def _mark_stop(self) -> float:
        """Fix the stop time (frames arriving later are not logged) and record it."""
        now_ns = self._now_ns()
        if self.pipeline.stop_time is None:
            self.pipeline.stop_time = now_ns / 1e9
            if self.capture is not None:
                self.capture.write_chunk("e", now_ns, STOP_EVENT)
        return now_ns / 1e9

    def _now_ns(self) -> int:
        # between a lost port and its reopening there is no transport clock to ask
        return time.time_ns() if self.transport is None else self.transport.clock.now_ns()

    def _now(self) -> float:
        return self._now_ns() / 1e9

    def _send_pending(self) -> None:
        send_pending(self._device, self._port, self.capture)

    def _follow_host_clock(self, transport: Transport) -> None:
        """A host clock step seen by the transport's clock: recorded (before the read's data,
        so a replay applies it at the same point) and added to the stamps from here on."""
        clock = transport.clock
        step = clock.step_ns
        if step != self._host_step:
            self._host_step = step
            since = clock.step_since_ns
            if self.capture is not None:
                event = clock_event(step, since)
                self.capture.write_chunk("e", transport.last_read_ns, event)
            self.pipeline.wall.set(step / 1e9, since / 1e9)

    def _connect(self) -> None:
        self.transport = self.open_transport()
        self._restart_adapter()

    def _read_timeout(self, adapter: Adapter) -> float:
        """How long a read may wait: until the adapter's next deadline, at most
        ``idle_timeout`` (each wake-up costs CPU)."""
        when = adapter.next_deadline()
        if when is None:
            return self.idle_timeout
        return min(max(when - self._now(), 0.001), self.idle_timeout)

    def _read_interval(self) -> float:
        interval = self._device.read_interval
        if self.max_read_interval is not None:
            return min(interval, self.max_read_interval)
        return interval

    def _pace(self) -> None:
        """For an adapter that batches (``read_interval``): let data collect until that long
        after the last read that brought some, or until the adapter's next deadline."""
        interval = self._read_interval()
        if not interval or self._last_data is None:
            return
        wake = self._last_data + interval
        when = self._device.next_deadline()
        if when is not None:
            wake = min(wake, when)
        delay = wake - self._now()
        if delay > 0:
            time.sleep(delay)  # pacing the reads

    def _restart_adapter(self, restart: Restart | None = None) -> None:
        adapter = self.make_adapter() if restart is None else self.make_adapter(restart)
        self.adapter = adapter
        self._last_data: float | None = None
        now = self._now()
        adapter.start(now)
        self._last_frame = now

    def _watchdog(self, t: float, frames_before: int) -> None:
        """No scan for ``watchdog_periods`` scan periods while streaming: restart, escalating.

        The count starts when the adapter reaches ``streaming`` (the first
        scan after a (re)start gets at least ``first_scan_grace`` seconds, as
        a unit needs a revolution or two to switch its laser on). Level 1
        re-runs the open sequence on the same port (drain, QT, ..., stream
        again); level 2 also asks the device to reset (Hokuyo RS); level 3
        reopens the port.
        """
        if self.pipeline.report.frames != frames_before:
            self._last_frame = t
            self._watchdog_level = 0
            self._awaiting_first = False
            return
        if self._device.state != "streaming":
            self._last_frame = t
            self._awaiting_first = True
            return
        spec = self.pipeline.assembler.spec
        rate = spec.scan_rate if spec is not None and spec.scan_rate > 0 else 10.0
        # a floor, so that a busy host's scheduling hiccup is not taken for a hung device
        limit = max(self.watchdog_periods / rate, self.watchdog_floor)
        # frames of an adapter that batches its reads come that far apart
        limit = max(limit, self.watchdog_periods * self._read_interval())
        if self._awaiting_first:
            limit = max(limit, self.first_scan_grace)
        if t - self._last_frame <= limit:
            return
        self._escalate(t, f"no scan for {t - self._last_frame:.2f} s")

    def _escalate(self, t: float, why: str) -> None:
        """One watchdog step: restart the stream, then with a device reset, then reopen."""
        self._watchdog_level += 1
        self.pipeline.report.watchdog_restarts += 1
        if self._watchdog_level >= 3:
            self._watchdog_level = 0
            raise TransportError(self._port.url, why)
        self.warn(
            f"{why}: restarting the stream"
            + (" with a device reset" if self._watchdog_level == 2 else "")
        )
        self._device.stop(t)
        self._send_pending()
        if self._watchdog_level == 2:
            self._restart_adapter(Restart(self._port.baud, reset=True))
        else:
            # restarting on a link that worked: stay at its bit rate, do not hunt for another
            self._restart_adapter(Restart(self._port.baud))

    def _reconnect(self, exc: TransportError) -> bool:
        """Back off and reopen until it works or the run's deadline passes."""
        self.warn(f"{exc}; reconnecting")
        if self.transport is not None:
            self.transport.close()
        self.transport = None
        delay = self.backoff[0]
        deadline = self.pipeline.deadline
        lost_at = time.time()
        while not self.stop_requested:
            if deadline is not None and time.time() >= deadline:
                gone = time.time() - lost_at
                # an outage shorter than the longest back-off is the run ending, not a loss
                if gone >= self.backoff[1]:
                    self.pipeline.report.lost = (
                        f"device lost at {lost_at:.3f} (log time), not back after {gone:.1f} s"
                    )
                return False
            time.sleep(delay)  # back-off between attempts
            try:
                self._connect()
            except TransportError:
                delay = min(delay * 2, self.backoff[1])
                continue
            self.pipeline.report.reconnects += 1
            self.warn(f"reconnected to {self._port.url}")
            return True
        return False

    def run(self) -> RunReport:
        pipeline = self.pipeline
        self._connect()
        stopping_since: float | None = None
        try:
            while True:
                try:
                    # this iteration's port and adapter (a restart or reconnect below makes
                    # new ones, then goes round again)
                    adapter, transport = self.adapter, self.transport
                    assert adapter is not None and transport is not None  # (connected)
                    if stopping_since is None and (
                        self.stop_requested or pipeline.done or pipeline.failure
                    ):
                        now = self._mark_stop()
                        adapter.stop(now)
                        stopping_since = now
                    send_pending(adapter, transport, self.capture)
                    if stopping_since is None and adapter.read_interval:
                        self._pace()
                    data, t = transport.read(self._read_timeout(adapter), adapter.bytes_needed)
                    with self.lock:
                        self._follow_host_clock(transport)
                        if data:
                            self._last_data = t
                            pipeline.report.bytes_in += len(data)
                            if self.capture is not None:
                                self.capture.write_chunk("r", transport.last_read_ns, data)
                            if self.on_read is not None:
                                self.on_read(t)
                            adapter.receive_data(data, t)
                        else:
                            adapter.tick(t)
                        frames_before = pipeline.report.frames
                        pipeline.handle(adapter.next_events())
                    if stopping_since is None and pipeline.failure and pipeline.report.frames:
                        # The device streamed in this run, so it is there: a re-open that
                        # fails (a hung unit, a stall longer than the reply timeouts) is
                        # for the watchdog to escalate, not a reason to end the run.
                        why, pipeline.failure = pipeline.failure, None
                        self._escalate(t, why)
                        continue
                    if stopping_since is None:
                        self._watchdog(t, frames_before)
                except TransportError as exc:
                    if stopping_since is not None or not self.reconnect:
                        if stopping_since is not None:
                            break
                        raise SessionError(str(exc)) from exc
                    if not self._reconnect(exc):
                        break
                    continue
                # (the adapter now: the watchdog may have restarted it)
                if self._device.state in ("stopped", "failed") or pipeline.stopped:
                    break
                if stopping_since is not None and t - stopping_since > self.stop_timeout:
                    self.warn("device did not acknowledge the stop command")
                    break
                if pipeline.deadline is not None and t >= pipeline.deadline:
                    self.stop_requested = True
        except Exception:
            # The log or the capture cannot be written (or a bug): stop the device before
            # the port closes, so it is not left streaming.
            self.emergency_stop()
            raise
        finally:
            if self.transport is not None:
                self.transport.close()
        if pipeline.failure:
            raise SessionError(pipeline.failure, runtime=pipeline.failure_runtime)
        return pipeline.report

    def emergency_stop(self) -> None:
        """Best effort: send the stop command now (used when the log cannot be written)."""
        try:
            if self.adapter is not None and self.transport is not None:
                self.adapter.stop(self._now())
                self._send_pending()
        except Exception:
            pass


def _event(data: bytes) -> dict:
    try:
        event = json.loads(data)
    except ValueError:
        return {}
    return event if isinstance(event, dict) else {}


class ReplayFeed:
    """One device's side of a replay: its recorded chunks into its passive adapter and
    pipeline, as the live run fed them (``on_read`` as in :class:`LiveSession`).

    Host->device chunks are not fed as data (the adapter is passive) but reported through
    ``Adapter.sent`` with their recorded times, as the live run did; a recorded stop
    event fixes the stop time as it was in the live run.
    """

    def __init__(
        self,
        adapter: Adapter,
        pipeline: ScanPipeline,
        on_read: Callable[[float], None] | None = None,
    ) -> None:
        self.adapter = adapter
        self.pipeline = pipeline
        self.on_read = on_read
        self._started = False

    def feed(self, chunk) -> None:
        """One chunk (an object with .direction, .time_ns, .data)."""
        adapter, pipeline = self.adapter, self.pipeline
        if chunk.direction == "e":
            event = _event(chunk.data)
            if event.get("event") == "stop" and pipeline.stop_time is None:
                pipeline.stop_time = chunk.time_ns / 1e9
            elif event.get("event") == "clock" and isinstance(event.get("step_ns"), int):
                since = event.get("since_ns", chunk.time_ns)
                pipeline.wall.set(event["step_ns"] / 1e9, since / 1e9)
            return
        if chunk.direction == "w":
            # the live run's request times (Hokuyo TM1 calibration pairs answers with them)
            adapter.sent(chunk.data, chunk.time_ns / 1e9)
            return
        if chunk.direction != "r":
            return
        t = chunk.time_ns / 1e9
        if not self._started:
            adapter.start(t)
            self._started = True
        pipeline.report.bytes_in += len(chunk.data)
        if self.on_read is not None:
            self.on_read(t)
        adapter.receive_data(chunk.data, t)
        pipeline.handle(adapter.next_events())


#: recorded seconds a replay goes on after its last scan (``max_scans``): what a live run
#: reads while it stops, before it gives up on the device's answer (LiveSession's
#: ``stop_timeout``, 2 s), with a margin
REPLAY_LINGER = 3.0


class ReplayEnd:
    """When a replay has fed enough: once every pipeline has its ``max_scans``, the
    chunks recorded up to ``linger`` seconds later (a live run's stop: its rejections
    and counts are the live run's), and no more, so that replaying the first scans of a
    long capture does not decode all of it."""

    def __init__(self, pipelines: list[ScanPipeline], linger: float = REPLAY_LINGER) -> None:
        self.pipelines = pipelines
        self.linger_ns = int(linger * 1e9)
        self.until: int | None = None

    def reached(self, time_ns: int) -> bool:
        """True when a chunk recorded at ``time_ns`` is past the end (call it after each
        chunk fed, with the next one's time)."""
        if self.until is None:
            if all(p.done for p in self.pipelines):
                self.until = time_ns + self.linger_ns
            return False
        return time_ns > self.until


def run_replay(chunks: Iterable, adapter: Adapter, pipeline: ScanPipeline) -> RunReport:
    """Feed recorded chunks (objects with .direction, .time_ns, .data) of one device, up to
    :class:`ReplayEnd`."""
    feed = ReplayFeed(adapter, pipeline).feed
    end = ReplayEnd([pipeline]) if pipeline.max_scans is not None else None
    for chunk in chunks:
        if end is not None and end.reached(chunk.time_ns):
            break
        feed(chunk)
    return pipeline.report
