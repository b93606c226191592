"""Host clock steps through the whole live path: transport clock -> session -> stamps -> capture.

A scripted transport serves the fake Hokuyo in simulated time (sans-I/O, any machine): its
clock steps the wall time by +70 ms two seconds in. The stamps follow the step at once, the
filter never re-anchors, and the capture's clock event makes the replay byte-identical.
"""

from __future__ import annotations

import io
import json

import numpy as np

from ranger_driver.assembler import ScanAssembler
from ranger_driver.capture import CaptureReader, CaptureWriter
from ranger_driver.devices.hokuyo.adapter import create
from ranger_driver.fakes.hokuyo import HokuyoFake
from ranger_driver.logwriter import LogWriter
from ranger_driver.session import LiveSession, ScanPipeline, run_replay

T0 = 1_765_000_000.0
STEP_AT, STEP_NS = 2.0, 70_000_000


class SteppedClock:
    """Simulated host time: ``now_ns`` is monotonic; the wall steps by STEP_NS at STEP_AT."""

    def __init__(self) -> None:
        self.t = T0

    def now_ns(self) -> int:
        return round(self.t * 1e9)

    @property
    def step_ns(self) -> int:
        return STEP_NS if self.t - T0 >= STEP_AT else 0

    @property
    def step_since_ns(self) -> int:
        return round((T0 + STEP_AT) * 1e9)


class ScriptedTransport:
    """The fake Hokuyo behind a port, read every 5 ms of simulated time."""

    url = "sim://hokuyo"
    baud = 115200

    def __init__(self, fake: HokuyoFake) -> None:
        self.fake = fake
        self.clock = SteppedClock()
        self.last_read_ns = self.last_write_ns = self.clock.now_ns()

    def set_baud(self, baud: int) -> None:
        pass

    def read(self, timeout: float, need=None) -> tuple[bytes, float]:
        self.clock.t += 0.005
        self.last_read_ns = self.clock.now_ns()
        return self.fake.output(self.clock.t), self.last_read_ns / 1e9

    def write(self, data: bytes) -> float:
        self.fake.receive(data, self.clock.t)
        self.last_write_ns = self.clock.now_ns()
        return self.last_write_ns / 1e9

    def close(self) -> None:
        pass


def _stamps(log: bytes) -> np.ndarray:
    return np.array([float(line.split()[0]) for line in log.splitlines() if b" ranger " in line])


def test_a_host_clock_step_moves_the_stamps_at_once_and_replays(tmp_path) -> None:
    fake = HokuyoFake("UTM-30LX", seed=2, clock_ppm=100.0, latency_ms=(0.0, 8.0), start_time=T0)
    transport = ScriptedTransport(fake)
    cap = tmp_path / "run.cap"
    out = io.BytesIO()
    pipeline = ScanPipeline(ScanAssembler(), LogWriter(out), max_scans=200, warn=print)
    with CaptureWriter(str(cap), {}) as capture:
        session = LiveSession(
            lambda: transport,
            lambda **extra: create(dict(extra), passive=False),
            pipeline,
            capture=capture,
            reconnect=False,
        )
        session.run()
    assert pipeline.assembler.clock.reanchors == 0
    stamps = _stamps(out.getvalue())
    steps = np.diff(stamps)[30:]  # the first second: the filter has its first few points
    # one jump of the period plus the step, every other step a scan period (25 ms, 1 ms log)
    jumps = np.nonzero(np.abs(steps - 0.025) > 0.0015)[0]
    assert len(jumps) == 1 and abs(steps[jumps[0]] - 0.095) <= 0.0015, steps[jumps]
    events = [json.loads(c.data) for c in CaptureReader(str(cap)) if c.direction == "e"]
    (clock,) = [e for e in events if e["event"] == "clock"]
    assert clock["step_ns"] == STEP_NS

    again = io.BytesIO()
    replayed = ScanPipeline(ScanAssembler(), LogWriter(again), max_scans=200, warn=print)
    run_replay(CaptureReader(str(cap)), create({}, passive=True), replayed)
    assert _stamps(again.getvalue()).tolist() == stamps.tolist()
