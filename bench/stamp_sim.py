"""Sans-I/O timestamp runs: the fake Hokuyo and the real live path in simulated time.

The fake (``fakes/hokuyo``, with its timing model ``fakes/timing.py``) is driven by the real
``LiveSession``, Hokuyo adapter, assembler and device clock through a transport whose clock
is simulated: every message is read when it is due (plus a 50 us host floor), so the figures
depend on the clock code alone, not on the load of the machine. A logger stall (SIGSTOP for
``length`` s) is a stretch in which nothing is read; what came meanwhile is read at its end.
Used by ``bench/bench_timestamps.py --table``.
"""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ranger_driver.assembler import ScanAssembler
from ranger_driver.devices.hokuyo.adapter import create
from ranger_driver.fakes.hokuyo import HokuyoFake
from ranger_driver.fakes.timing import TimingConfig
from ranger_driver.session import LiveSession, NullWriter, ScanPipeline

T0 = 1_765_000_000.0
HOST_FLOOR = 50e-6
#: the issue's stall pattern: six 0.3 s stops of the logger, one a second from 20 s
STALLS = tuple(20.0 + i for i in range(6))
STALL_FOR = 0.3
#: the issue's busy host: every delivery 0.3 s late for 2 s from 20 s, at the device's pace
BUSY = (20.0, 2.0, 0.3)
#: the fake powers up this far into a millisecond: a mirror held in host time keeps that
#: sub-ms fraction in every true time, which the log's 1 ms rounding then sees as a constant
START_PHASE = 0.37e-3


class _SimClock:
    """Simulated host time; its wall clock is never stepped."""

    step_ns = 0
    step_since_ns = 0

    def __init__(self) -> None:
        self.t = T0

    def now_ns(self) -> int:
        return round(self.t * 1e9)


class SimTransport:
    """The fake behind a port; reads happen when data is due, except while stalled."""

    url = "sim://hokuyo"
    baud = 115200

    def __init__(
        self,
        fake: HokuyoFake,
        stalls: tuple[float, ...],
        stall_for: float,
        busy: tuple[float, float, float] | None = None,
    ) -> None:
        self.fake = fake
        self.clock = _SimClock()
        self.stalls = [(T0 + s, T0 + s + stall_for) for s in stalls]
        self.busy = None if busy is None else (T0 + busy[0], T0 + busy[0] + busy[1], busy[2])
        self.last_read_ns = self.last_write_ns = self.clock.now_ns()

    def set_baud(self, baud: int) -> None:
        pass

    def _resume(self, t: float) -> float:
        for lo, hi in self.stalls:
            if lo <= t < hi:
                return hi
        return t

    def _floor(self, t: float) -> float:
        """The host's delay at ``t``: its floor, plus the busy spell's delay during it."""
        if self.busy is not None and self.busy[0] <= t < self.busy[1]:
            return HOST_FLOOR + self.busy[2]
        return HOST_FLOOR

    def read(self, timeout: float, need=None) -> tuple[bytes, float]:
        t = self.clock.t + timeout
        floor = self._floor(self.clock.t)
        event = self.fake.next_deadline()  # the fake queues a message when its event is run
        if event is not None:
            t = min(t, max(event + floor, self.clock.t))
        due = self.fake.next_output_time()
        if due is not None:
            t = min(t, max(due + floor, self.clock.t))
        self.clock.t = self._resume(max(t, self.clock.t))
        self.last_read_ns = self.clock.now_ns()
        # what was due by HOST_FLOOR ago: the host's own floor is in every arrival
        return self.fake.output(self.clock.t - self._floor(self.clock.t)), self.last_read_ns / 1e9

    def write(self, data: bytes) -> float:
        self.fake.receive(data, self.clock.t)
        self.last_write_ns = self.clock.now_ns()
        return self.last_write_ns / 1e9

    def close(self) -> None:
        pass


@dataclass
class SimRun:
    """Per logged scan: true host time of its first step, its stamp, after warm-up."""

    truth: np.ndarray
    stamps: np.ndarray
    device_ts: np.ndarray

    def errors(self, digits: int | None = 3) -> np.ndarray:
        """|stamp - truth| in s, the stamp as a log of ``digits`` decimals keeps it (3: the
        default ``%.3f``; None: unrounded)."""
        stamps = self.stamps if digits is None else np.round(self.stamps, digits)
        return np.abs(stamps - self.truth)

    def signed(self, digits: int | None = 3) -> np.ndarray:
        """stamp - truth in s (``digits`` as for :meth:`errors`)."""
        stamps = self.stamps if digits is None else np.round(self.stamps, digits)
        return stamps - self.truth


def load_clock(path: str) -> Callable[..., object]:
    """DeviceClock of another version of the clock (for the side-by-side table): a clock.py
    file, or a clock/ package folder (or its __init__.py)."""
    where = Path(path)
    if where.is_dir():
        where = where / "__init__.py"
    if where.name == "__init__.py":
        spec = importlib.util.spec_from_file_location(
            "clock_other", where, submodule_search_locations=[str(where.parent)]
        )
    else:
        spec = importlib.util.spec_from_file_location("clock_other", where)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    clock = module.DeviceClock
    if not hasattr(clock, "settle"):
        # a version that closes its blocks inside update(): nothing is ever left to settle
        clock = type("DeviceClock", (clock,), {"settle": lambda self: None})
    return clock


def told_on_tick(clock_class: Callable[..., object]) -> Callable[[], object]:
    """A clock of ``clock_class`` told that the unit answers TM1 on its tick (as a model table
    entry saying so tells it), where that version has the setting; else its default."""
    try:
        clock_class(tm_on_tick=True)
    except TypeError:
        return clock_class
    return lambda: clock_class(tm_on_tick=True)


def sim_run(
    timing: TimingConfig,
    *,
    seconds: float = 130.0,
    warmup: float = 10.0,
    clock_ppm: float = 100.0,
    latency_ms: tuple[float, float] = (0.0, 8.0),
    stalls: tuple[float, ...] = (),
    busy: tuple[float, float, float] | None = None,
    seed: int = 1,
    clock_factory: Callable[[], object] | None = None,
    model: str = "UTM-30LX",
    on_fake: Callable[[HokuyoFake], None] | None = None,
) -> SimRun:
    """One run; ``on_fake`` sees the fake before it starts (a bench reading its insides)."""
    truths: dict[int, float] = {}
    fake = HokuyoFake(
        model,
        seed=seed,
        clock_ppm=clock_ppm,
        latency_ms=latency_ms,
        start_time=T0 - 1.0 + START_PHASE,
        timing=timing,
        truth=lambda row: truths.setdefault(row.device_ts, row.t_first),
    )
    if on_fake is not None:
        on_fake(fake)
    transport = SimTransport(fake, stalls, STALL_FOR, busy)
    assembler = (
        ScanAssembler() if clock_factory is None else ScanAssembler(clock_factory=clock_factory)
    )
    got: list[tuple[int, float]] = []
    pipeline = ScanPipeline(assembler, NullWriter(), deadline=T0 + seconds, warn=lambda m: None)
    pipeline.on_scan = lambda scan: got.append((scan.device_timestamp, scan.timestamp))
    LiveSession(
        lambda: transport,
        lambda **extra: create(dict(extra), passive=False),
        pipeline,
        reconnect=False,
        warn=lambda m: None,
    ).run()
    ts = np.array([d for d, _ in got], dtype=np.int64)
    stamps = np.array([s for _, s in got])
    truth = np.array([truths[d] for d in ts.tolist()])
    keep = truth - T0 >= warmup
    return SimRun(truth[keep], stamps[keep], ts[keep])
