"""A faithful fake Hokuyo scanner (SCIP 1.1 and SCIP 2.0), sans-I/O, for tests and demos.

``HokuyoFake`` implements ``fakes.device.FakeDevice``: the host feeds it the
client's bytes and collects its output at the times they are due. It models
what real units do (../shared/docs/scip.md sections 5, 6, 11, 13):

Timing. The mirror turns continuously; revolution k has its step 0 at
``t0 + k * P`` (P = 60/SCAN s divided by the motor rate, which by default
is the clock's: motor and clock run off the same crystal; ``motor_ppm``
unlocks them). Commands are picked up at the
next revolution tick (URG-04LX 100 ms, UTM-30LX 25 ms; UST-10LX on a 1 ms
tick; TM commands inside time-adjust mode on a 1 ms tick) and answered in
order. A scan is sent when its revolution has measured its last point
(step D), i.e. at ``T_k + (D+1)/ARES * P``; its 24-bit ms timestamp is the
device clock at ``T_k`` (step 0). GD/GS/GE and SCIP 1.1 ``G`` get the first
revolution that starts at or after the tick that picked them up, and later
commands wait for their reply; MD/MS/ME acknowledge at the tick and then send
one ``99`` message per (skip+1) revolutions, remaining count N-1..00 (``00``
forever for count 00). QT at a tick stops the stream after what was already
sent. With these rules, GDs polled back-to-back return scans exactly one
revolution apart ~94 ms after each request, as the URG-04LX capture shows.

Device clock. ``dev_ms(t) = clock_start + (t - t_ref) * 1000 * (1 + ppm/1e6)``,
reported mod 2^24; RS/RT set it to 0; a reboot fault restarts it at 0.
Requests are split with ``devices.scip.CommandParser`` (LF, CR or CRLF).

Output latency. Every message is delayed by a seeded uniform draw from
``latency_ms = (lo, hi)``; order is kept (a link is FIFO).

Truth. ``truth`` (a callable, e.g. ``TruthWriter(path)``) receives one
``ScanTruth`` per scan message the device produced (also those a fault then
damaged or lost): revolution index (= the scene index:
``scene_ranges(fake.model, index, fake.seed)``), device timestamp, monotonic
times of step 0 and of the first returned step, when it was due on the link,
and whether a fault damaged it (``damaged``) or corrupted one payload
character (``corrupted``). Lost link bytes (no client, outage) are not faults
and are not flagged.

Model behaviours (``MODELS``): URG-04LX boots in SCIP 1.1 (``V``, ``G``,
``L``, ``S``, ``SCIP2.0``; anything else -> status ``E``), has no intensities
(GE/ME -> ``0E``), answers HS with ``0C`` (fw 3.1.04) and CR00 with ``03``;
URG-04LX-UG01 boots in SCIP 2.0 and answers ``SCIP2.0`` with ``0E``; UTM-30LX
has intensities, CR -> ``04``; UST-10LX as UTM plus 1 ms command tick, TM1
outside adjust mode, II TIME SCIP-encoded and SS -> ``0F`` (Ethernet).

``start_fake(query)`` serves a fake on a pty (or TCP) in-process for the
``fake://hokuyo?...`` URL; see its docstring for the query keys.
"""

from __future__ import annotations

import argparse
import math
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import IO, Any

import numpy as np

from ranger_driver.devices.scip import (
    CommandParser,
    checksum,
    encode_info_reply,
    encode_interleaved,
    encode_reply,
    encode_scan_reply,
    encode_scip1_reply,
    encode_values,
)
from ranger_driver.fakes.faults import (
    FaultConfig,
    FaultInjector,
    add_fault_arguments,
    fault_config_from_args,
)
from ranger_driver.fakes.scene import scene_scan

WRAP = 1 << 24
TAG_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789 ._+@")
SERIAL_RATES = (19200, 38400, 57600, 115200, 250000, 500000, 750000)


@dataclass(frozen=True)
class FakeModel:
    """Everything model-specific the fake reproduces (values from scip.md sections 3, 5, 8)."""

    name: str
    dmin: int
    dmax: int
    ares: int
    amin: int
    amax: int
    afrt: int
    scan_rpm: int
    step_d: int
    boots_scip1: bool
    intensities: bool
    vv: tuple[tuple[str, str], ...]
    pp_modl: str
    ii_scsp: str
    ii_sbps: str
    ii_stat: str
    ii_time_hex: bool = True
    cr_supported: bool = True
    hs_status: bytes | None = None  # fixed answer to any HS, None = supported
    tm1_outside_adjust: bool = False
    command_tick: float | None = None  # seconds; None = once per revolution
    ethernet: bool = False
    default_baud: int = 19200
    scip1_v: tuple[tuple[str, str], ...] = ()

    @property
    def period(self) -> float:
        return 60.0 / self.scan_rpm

    def pp_fields(self) -> list[tuple[str, str]]:
        return [
            ("MODL", self.pp_modl),
            ("DMIN", str(self.dmin)),
            ("DMAX", str(self.dmax)),
            ("ARES", str(self.ares)),
            ("AMIN", str(self.amin)),
            ("AMAX", str(self.amax)),
            ("AFRT", str(self.afrt)),
            ("SCAN", str(self.scan_rpm)),
        ]

    @property
    def no_return_code(self) -> int:
        return 1 if self.dmax > 20000 else 0


_HOKUYO = "Hokuyo Automatic Co.,Ltd."

MODELS: dict[str, FakeModel] = {
    "URG-04LX": FakeModel(
        name="URG-04LX",
        dmin=20,
        dmax=5600,
        ares=1024,
        amin=44,
        amax=725,
        afrt=384,
        scan_rpm=600,
        step_d=768,
        boots_scip1=True,
        intensities=False,
        vv=(
            ("VEND", _HOKUYO),
            ("PROD", "SOKUIKI Sensor URG-04LX"),
            ("FIRM", "3.1.04(02/Aug./2007)"),
            ("PROT", "SCIP 2.0"),
            ("SERI", "H0706400"),
        ),
        pp_modl=f"URG-04LX({_HOKUYO})",
        ii_scsp="Initial(600[rpm])<-Default setting by user",
        ii_sbps="19200[bps]<-Default setting by user",
        ii_stat="Sensor works well.",
        hs_status=b"0C",
        scip1_v=(
            ("VEND", _HOKUYO),
            ("PROD", "SOKUIKI Sensor URG-04LX"),
            ("FIRM", "3.1.04,07/08/02(20-4095[mm],240[deg],44-725[step],600[rpm])"),
            ("PROT", "00003,(SCIP 1.0)"),
            ("SERI", "H0706400"),
            ("STAT", "FW Normal[FinalDist with shadow  ]"),
        ),
    ),
    "URG-04LX-UG01": FakeModel(
        name="URG-04LX-UG01",
        dmin=20,
        dmax=5600,
        ares=1024,
        amin=44,
        amax=725,
        afrt=384,
        scan_rpm=600,
        step_d=768,
        boots_scip1=False,
        intensities=False,
        vv=(
            ("VEND", _HOKUYO),
            ("PROD", "SOKUIKI Sensor URG-04LX-UG01"),
            ("FIRM", "3.4.03(17/Dec./2012)"),
            ("PROT", "SCIP 2.0"),
            ("SERI", "H1312345"),
        ),
        pp_modl=f"URG-04LX-UG01({_HOKUYO})",
        ii_scsp="Initial(600[rpm])<-Default setting by user",
        ii_sbps="USB Full Speed",
        ii_stat="Sensor works well.",
    ),
    "UTM-30LX": FakeModel(
        name="UTM-30LX",
        dmin=23,
        dmax=60000,
        ares=1440,
        amin=0,
        amax=1080,
        afrt=540,
        scan_rpm=2400,
        step_d=1080,
        boots_scip1=False,
        intensities=True,
        vv=(
            ("VEND", _HOKUYO),
            ("PROD", "SOKUIKI Sensor TOP-URG UTM-30LX"),
            ("FIRM", "P.1.05(17/Apr./2009)"),
            ("PROT", "SCIP 2.0"),
            ("SERI", "00903971"),
        ),
        pp_modl=f"UTM-30LX({_HOKUYO})",
        ii_scsp="Initial(2400[rpm])<-Default setting by user",
        ii_sbps="USB Full Speed",
        ii_stat="Sensor works well.",
        cr_supported=False,
    ),
    "UST-10LX": FakeModel(
        name="UST-10LX",
        dmin=20,
        dmax=30000,
        ares=1440,
        amin=0,
        amax=1080,
        afrt=540,
        scan_rpm=2400,
        step_d=1080,
        boots_scip1=False,
        intensities=True,
        vv=(
            ("VEND", _HOKUYO),
            ("PROD", "UST-10LX"),
            ("FIRM", "1.0.1"),
            ("PROT", "SCIP 2.2"),
            ("SERI", "H1700001"),
        ),
        pp_modl="UST-10LX",
        ii_scsp="2400",
        ii_sbps="Ethernet 100 [Mbps]",
        ii_stat="sensor is working normally",
        ii_time_hex=False,
        cr_supported=False,
        tm1_outside_adjust=True,
        command_tick=0.001,
        ethernet=True,
    ),
}


def find_model(name: str) -> FakeModel:
    """Model by name (case-insensitive); ValueError listing the choices otherwise."""
    for key, model in MODELS.items():
        if key.lower() == name.strip().lower():
            return model
    raise ValueError(f"unknown Hokuyo model {name!r}: expected one of {', '.join(MODELS)}")


@dataclass(frozen=True)
class ScanTruth:
    """What the fake knows about one scan message it emitted."""

    scan_index: int  # revolution index since the fake started = scene index
    device_ts: int  # the 24-bit timestamp in the message
    t_step0: float  # monotonic s of step 0
    t_first: float  # monotonic s of the first returned step
    first_step: int
    last_step: int
    t_sent: float  # monotonic s at which the message is due on the link
    damaged: bool  # a fault changed or lost bytes of this message
    corrupted: bool  # the corrupt fault altered one payload character


class TruthWriter:
    """Writes ``ScanTruth`` records as text lines (format in ``TRUTH_HEADER``); flushed per line.

    Wall times are ``monotonic + (time.time() - time.monotonic())`` with the
    offset sampled once when the writer is created, so they are immune to
    wall-clock steps during the run.
    """

    TRUTH_HEADER = (
        "# ranger_driver fake truth v1\n"
        "# scan_index device_ts t_step0_wall t_first_wall t_step0_mono t_first_mono "
        "first_step last_step t_sent_mono damaged corrupted\n"
    )

    def __init__(self, path: str) -> None:
        self.path = path
        self.wall_offset = time.time() - time.monotonic()
        self._file: IO[str] | None = open(path, "w", encoding="ascii")  # noqa: SIM115
        self._file.write(self.TRUTH_HEADER)
        self._file.flush()

    def __call__(self, t: ScanTruth) -> None:
        if self._file is None:
            return
        w = self.wall_offset
        self._file.write(
            f"{t.scan_index} {t.device_ts} {t.t_step0 + w:.6f} {t.t_first + w:.6f} "
            f"{t.t_step0:.6f} {t.t_first:.6f} {t.first_step} {t.last_step} {t.t_sent:.6f} "
            f"{int(t.damaged)} {int(t.corrupted)}\n"
        )
        self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


def read_truth(path: str) -> list[dict[str, float]]:
    """Parse a truth file back into dicts keyed by the header's field names."""
    names = TruthWriter.TRUTH_HEADER.splitlines()[1][2:].split()
    rows = []
    with open(path, encoding="ascii") as f:
        for line in f:
            if line.startswith("#") or not line.strip():
                continue
            values = line.split()
            row = {}
            for name, value in zip(names, values, strict=True):
                row[name] = float(value) if "." in value else int(value)
            rows.append(row)
    return rows


@dataclass
class _Request:
    echo: bytes  # the command as received, without terminator
    arrived: float


@dataclass
class _Stream:
    code: str  # "MD" / "MS" / "ME"
    start: int
    end: int
    cluster: int
    skip: int
    left: int | None  # messages still to send, None = unlimited
    params: str  # start+end+cluster+skip as sent
    tag: str
    next_rev: int


@dataclass
class _Pending:
    """A deferred single-scan reply (GD/GS/GE or SCIP 1.1 G)."""

    rev: int
    echo: bytes
    code: str
    start: int
    end: int
    cluster: int


class HokuyoFake:
    """The fake scanner. Knobs (all keyword, all optional):

    model: ``MODELS`` key; seed: scene + latency + fault seed; clock_ppm: rate
    error of the device crystal (clock and motor); clock_start: device ms at
    power-up (e.g. 2**24 - 5000 to cross the wrap after 5 s); latency_ms:
    (lo, hi) uniform output delay per message; truth: callable receiving
    ``ScanTruth``; faults: ``FaultConfig``; serial_baud: emulate an RS-232
    link at this rate (None = USB/Ethernet, any rate works; at a different
    line speed output becomes garbage and input is ignored); reset_on_reconnect:
    a link outage power-cycles the unit (default: the USB-bus-powered
    URG-04LX-UG01 only); start_time: monotonic s of power-up (default: the
    first ``receive``/``output`` call); motor_ppm: rate error of the motor
    if it is not locked to the clock crystal (default: same as clock_ppm, so
    scans are exactly 60000/SCAN device ms apart; with motor_ppm=1200 and
    clock_ppm=0 a URG-04LX shows the captured mix of 100 and 99 ms steps).
    """

    def __init__(
        self,
        model: str | FakeModel = "UTM-30LX",
        *,
        seed: int = 0,
        clock_ppm: float = 0.0,
        clock_start: int = 0,
        latency_ms: tuple[float, float] = (0.0, 0.0),
        truth: Callable[[ScanTruth], None] | None = None,
        faults: FaultConfig | None = None,
        serial_baud: int | None = None,
        reset_on_reconnect: bool | None = None,
        start_time: float | None = None,
        motor_ppm: float | None = None,
    ) -> None:
        self.model = model if isinstance(model, FakeModel) else find_model(model)
        self.seed = int(seed)
        self.rate = 1.0 + float(clock_ppm) * 1e-6
        self.clock_start = int(clock_start)
        lo, hi = (float(latency_ms[0]), float(latency_ms[1]))
        if not 0 <= lo <= hi:
            raise ValueError(f"latency_ms {latency_ms}: expected 0 <= LO <= HI")
        self.latency = (lo / 1000.0, hi / 1000.0)
        self.truth = truth
        self.faults = FaultInjector(faults or FaultConfig(seed=self.seed))
        self.serial_baud = serial_baud
        self.reset_on_reconnect = (
            self.model.name == "URG-04LX-UG01" if reset_on_reconnect is None else reset_on_reconnect
        )
        self._lat_rng = np.random.default_rng([self.seed, 0x1A7])
        # The motor runs off the same crystal as the clock unless told otherwise.
        self.motor_rate = self.rate if motor_ppm is None else 1.0 + float(motor_ppm) * 1e-6
        self.period = self.model.period / self.motor_rate
        self.scan_time = (self.model.step_d + 1) / self.model.ares * self.period
        self._t0: float | None = None
        self._parser = CommandParser()  # LF/CR/CRLF; over-long lines are truncated
        self._requests: deque[_Request] = deque()
        self._out: deque[tuple[float, bytes]] = deque()
        self._last_due = -math.inf
        self._line_baud: int | None = None
        self._last_now = -math.inf
        self.scans_sent = 0
        self.replies_sent = 0
        self.reboots = 0
        self.scene_cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._chars_cache: dict[tuple[int, str, int, int, int], bytes] = {}
        if start_time is not None:
            self._boot(start_time, cold=True)

    # ----- state -------------------------------------------------------------------------------

    def _boot(self, t: float, cold: bool) -> None:
        if cold:
            self._t0 = t
            self.faults.start(t)
            self._clock_base = float(self.clock_start)
        else:
            self._clock_base = 0.0
        self._clock_ref = t
        self.scip2 = not self.model.boots_scip1
        self.laser = self.model.boots_scip1  # SCIP 1.1 units measure from power-up
        self.adjust_mode = False
        self.high_sensitivity = False
        self.motor_level = 0
        self.baud_setting = self.model.default_baud
        self._stream: _Stream | None = None
        self._pending: _Pending | None = None
        self._free_at = -math.inf  # commands after a deferred reply wait until it is sent
        self._requests.clear()
        self._parser = CommandParser()

    def _ensure(self, now: float) -> None:
        self._last_now = max(self._last_now, now)
        if self._t0 is None:
            self._boot(now, cold=True)

    def rev_time(self, k: int) -> float:
        """Monotonic time of step 0 of revolution ``k``."""
        assert self._t0 is not None
        return self._t0 + k * self.period

    def _first_rev_at(self, t: float) -> int:
        assert self._t0 is not None
        return max(0, math.ceil((t - self._t0) / self.period - 1e-9))

    def device_ms(self, t: float) -> float:
        return self._clock_base + (t - self._clock_ref) * 1000.0 * self.rate

    def device_ts(self, t: float) -> int:
        # The epsilon keeps k * period from flooring to one ms less through rounding error.
        return int(math.floor(self.device_ms(t) + 1e-6)) % WRAP

    def scene(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(ranges, intensities) of revolution ``k`` for steps 0..step D."""
        hit = self.scene_cache.get(k)
        if hit is None:
            if len(self.scene_cache) > 8:
                self.scene_cache.clear()
            hit = self.scene_cache[k] = scene_scan(self.model, k, self.seed)
        return hit

    # ----- FakeDevice ------------------------------------------------------------------------

    def receive(self, data: bytes, now: float) -> None:
        self._ensure(now)
        self._advance(now)
        if self._garbled() or self.faults.config.wrong_baud:
            return  # at a wrong bit rate the unit sees framing errors, never a command
        for command in self._parser.feed(data):
            self._requests.append(_Request(command.text.encode("latin-1"), now))

    def output(self, now: float) -> bytes:
        self._ensure(now)
        self._advance(now)
        out = bytearray()
        while self._out and self._out[0][0] <= now:
            out += self._out.popleft()[1]
        return bytes(out)

    def next_deadline(self) -> float | None:
        if self._t0 is None:
            return None
        self._prepare()  # the host calls this right before it sleeps: use the idle time
        times = [t for t in (self._next_event(), self.faults.next_timer()) if t is not None]
        cut = self.faults.next_disconnect()
        if cut is not None and cut > self._last_now:  # a past one waits for the host to ask
            times.append(cut)
        if self._out:
            times.append(self._out[0][0])
        return min(times) if times else None

    # ----- optional host hooks ---------------------------------------------------------------

    def line_speed(self, baud: int) -> None:
        self._line_baud = baud
        self.faults.force_garbage = self._garbled()

    def wants_disconnect(self, now: float) -> float | None:
        self._ensure(now)
        return self.faults.due_disconnect(now)

    def link_down(self, now: float) -> None:
        """The host dropped the link: bytes in flight are lost."""
        self._ensure(now)
        self._advance(now)
        self._out.clear()
        self._parser = CommandParser()
        self._requests.clear()
        if self.reset_on_reconnect:
            self.reboot(now)

    def link_up(self, now: float) -> None:
        self._ensure(now)
        self._advance(now)

    def reboot(self, now: float) -> None:
        """Power cycle: back to the power-up protocol, laser off, clock restarted at 0."""
        self._boot(now, cold=False)
        self.reboots += 1

    def counters(self) -> dict[str, int]:
        """What the fake sent and what its faults did (for end-of-run reports and tests)."""
        return {
            "scans": self.scans_sent,
            "replies": self.replies_sent,
            "reboots": self.reboots,
            **self.faults.counters(),
        }

    def close(self) -> None:
        close = getattr(self.truth, "close", None)
        if close is not None:
            close()

    def _garbled(self) -> bool:
        return (
            self.serial_baud is not None
            and self._line_baud is not None
            and self._line_baud != self.serial_baud
        )

    # ----- event scheduling ------------------------------------------------------------------

    def _tick_at_or_after(self, t: float) -> float:
        assert self._t0 is not None
        step = self.model.command_tick
        if step is None and self.adjust_mode:
            step = 0.001
        if step is None:
            return self.rev_time(self._first_rev_at(t))
        return self._t0 + math.ceil((t - self._t0) / step - 1e-9) * step

    def _command_time(self) -> float | None:
        if not self._requests or self._pending is not None:
            return None
        return self._tick_at_or_after(max(self._requests[0].arrived, self._free_at))

    def _next_event(self) -> float | None:
        times = []
        c = self._command_time()
        if c is not None:
            times.append(c)
        if self._pending is not None:
            times.append(self.rev_time(self._pending.rev) + self.scan_time)
        if self._stream is not None:
            times.append(self.rev_time(self._stream.next_rev) + self.scan_time)
        return min(times) if times else None

    def _advance(self, now: float) -> None:
        while True:
            timer = self.faults.next_timer()
            if timer is not None and timer <= now and self.faults.due_reboot(timer):
                self._run_until(timer)
                self.reboot(timer)
                continue
            t = self._next_event()
            if t is None or t > now:
                return
            self._run_event(t)

    def _run_until(self, limit: float) -> None:
        while True:
            t = self._next_event()
            if t is None or t > limit:
                return
            self._run_event(t)

    def _run_event(self, t: float) -> None:
        candidates: list[tuple[float, int]] = []
        if self._pending is not None:
            candidates.append((self.rev_time(self._pending.rev) + self.scan_time, 0))
        if self._stream is not None:
            candidates.append((self.rev_time(self._stream.next_rev) + self.scan_time, 1))
        c = self._command_time()
        if c is not None:
            candidates.append((c, 2))
        when, kind = min(candidates)
        if kind == 0:
            self._emit_pending(when)
        elif kind == 1:
            self._emit_stream(when)
        else:
            self._process_commands(when)

    def _process_commands(self, t: float) -> None:
        while self._requests and self._requests[0].arrived <= t + 1e-6 and self._pending is None:
            req = self._requests.popleft()
            if self.scip2:
                self._handle_scip2(req.echo, t)
            else:
                self._handle_scip1(req.echo, t)

    # ----- output ------------------------------------------------------------------------------

    def _send(
        self,
        t: float,
        message: bytes,
        payload: tuple[int, int] | None = None,
        truth: tuple | None = None,
    ) -> None:
        result = self.faults.apply(message, t, payload) if self.faults.active else None
        data = message if result is None else result.data
        lo, hi = self.latency
        delay = lo if hi <= lo else float(self._lat_rng.uniform(lo, hi))
        due = max(self._last_due, t + delay)
        self._last_due = due
        if data:
            self._out.append((due, data))
        if truth is not None:
            self.scans_sent += 1
            if self.truth is not None:
                k, ts, first, last = truth
                self.truth(
                    ScanTruth(
                        scan_index=k,
                        device_ts=ts,
                        t_step0=self.rev_time(k),
                        t_first=self.rev_time(k) + first * self.period / self.model.ares,
                        first_step=first,
                        last_step=last,
                        t_sent=due,
                        damaged=bool(result and result.damaged),
                        corrupted=bool(result and result.corrupted),
                    )
                )
        else:
            self.replies_sent += 1

    def _reply(self, t: float, echo: bytes, status: bytes, body: bytes = b"") -> None:
        self._send(t, encode_reply(echo, status, body))

    def _values(self, k: int, code: str, start: int, end: int, cluster: int) -> bytes:
        key = (k, code, start, end, cluster)
        chars = self._chars_cache.get(key)
        if chars is None:
            if len(self._chars_cache) > 4:
                self._chars_cache.clear()
            chars = self._chars_cache[key] = self._encode_values(k, code, start, end, cluster)
        return chars

    def _prepare(self) -> None:
        """Encode the next scan ahead of time, so it leaves on the dot when due."""
        s, p = self._stream, self._pending
        if s is not None:
            self._values(s.next_rev, s.code, s.start, s.end, s.cluster)
        if p is not None and p.code != "G":
            self._values(p.rev, p.code, p.start, p.end, p.cluster)

    def _encode_values(self, k: int, code: str, start: int, end: int, cluster: int) -> bytes:
        ranges, intensities = self.scene(k)
        r = ranges[start : end + 1]
        inten = intensities[start : end + 1]
        c = max(1, cluster)
        if c > 1:
            r, inten = _cluster_min(r, inten, c, self.model.dmin)
        if code[-1] == "S":
            r = np.where(r > 4095, self.model.no_return_code, r)
            return encode_values(r, 2)
        if code[-1] == "E":
            return encode_interleaved(r, inten, 3)
        return encode_values(r, 3)

    def _scan_message(
        self,
        t: float,
        k: int,
        echo: bytes,
        status: bytes,
        code: str,
        start: int,
        end: int,
        cluster: int,
    ) -> None:
        ts = self.device_ts(self.rev_time(k))
        chars = self._values(k, code, start, end, cluster)
        msg = encode_scan_reply(echo, status, ts, chars)
        payload = (len(echo) + 1 + 4, len(msg) - 1)  # from the timestamp line to the end
        self._send(t, msg, payload, truth=(k, ts, start, end))

    def _emit_pending(self, t: float) -> None:
        p = self._pending
        assert p is not None
        self._pending = None
        self._free_at = t
        if p.code == "G":
            ranges, _ = self.scene(p.rev)
            r = ranges[p.start : p.end + 1]
            if p.cluster > 1:
                r, _ = _cluster_min(r, r, p.cluster, self.model.dmin)
            r = np.where(r > 4095, self.model.no_return_code, r)
            chars = encode_values(r, 2)
            lines = [chars[i : i + 64] for i in range(0, len(chars), 64)]
            msg = encode_scip1_reply(p.echo, b"0", lines)
            ts = self.device_ts(self.rev_time(p.rev))
            self._send(t, msg, None, truth=(p.rev, ts, p.start, p.end))
            return
        self._scan_message(t, p.rev, p.echo, b"00", p.code, p.start, p.end, p.cluster)

    def _emit_stream(self, t: float) -> None:
        s = self._stream
        assert s is not None
        k = s.next_rev
        remaining = 0 if s.left is None else s.left - 1
        echo = f"{s.code}{s.params}{remaining:02d}".encode() + (
            b";" + s.tag.encode() if s.tag else b""
        )
        self._scan_message(t, k, echo, b"99", s.code, s.start, s.end, s.cluster)
        if s.left is not None:
            s.left -= 1
            if s.left == 0:
                self._stream = None
                self.laser = False
                return
        s.next_rev = k + s.skip + 1

    # ----- SCIP 2.0 ----------------------------------------------------------------------------

    def _handle_scip2(self, echo: bytes, t: float) -> None:
        text = echo.decode("latin-1")
        if text == "SCIP2.0":
            self._reply(t, echo, b"0E")
            return
        body, _, tag = text.partition(";")
        if ";" in text:
            if len(tag) > 16:
                self._reply(t, echo, b"0G")
                return
            if not set(tag) <= TAG_CHARS:
                self._reply(t, echo, b"0H")
                return
        code, params = body[:2], body[2:]
        handler = _SCIP2_HANDLERS.get(code)
        if handler is None or (code in ("GE", "ME") and not self.model.intensities):
            self._reply(t, echo, b"0E")
            return
        width = _PARAM_WIDTH[code]
        if code == "HS" and self.model.hs_status is not None:
            self._reply(t, echo, self.model.hs_status)
            return
        if len(params) < width:
            self._reply(t, echo, b"0C")
            return
        if len(params) > width:
            self._reply(t, echo, b"0D")
            return
        ust_like = self.model.tm1_outside_adjust  # QT also ends TM mode on UST/UTM-EW
        allowed = ("TM", "VV", "PP", "II", "RS", "RT") + (("QT",) if ust_like else ())
        if self.adjust_mode and code not in allowed:
            self._reply(t, echo, b"0E" if code == "QT" else b"10")
            return
        handler(self, echo, params, tag, t)

    def _vv(self, echo: bytes, params: str, tag: str, t: float) -> None:
        self._send(t, encode_info_reply(echo, list(self.model.vv)))

    def _pp(self, echo: bytes, params: str, tag: str, t: float) -> None:
        self._send(t, encode_info_reply(echo, self.model.pp_fields()))

    def _ii(self, echo: bytes, params: str, tag: str, t: float) -> None:
        m = self.model
        ms = int(self.device_ms(t)) % WRAP
        time_text = f"{ms:06X}" if m.ii_time_hex else encode_values([ms], 4).decode()
        if self._stream is not None or self.laser:
            mesm = "CLASSIC" if m.ii_time_hex else "Measuring by Sensitive Mode"
        else:
            mesm = "IDLE" if m.ii_time_hex else "Idle"
        fields = [
            ("MODL", m.pp_modl),
            ("LASR", "ON" if self.laser else "OFF"),
            ("SCSP", m.ii_scsp),
            ("MESM", mesm),
            ("SBPS", m.ii_sbps),
            ("TIME", time_text),
            ("STAT", m.ii_stat),
        ]
        self._send(t, encode_info_reply(echo, fields))

    def _bm(self, echo: bytes, params: str, tag: str, t: float) -> None:
        if self.laser:
            self._reply(t, echo, b"02")
            return
        self.laser = True
        self._reply(t, echo, b"00")

    def _qt(self, echo: bytes, params: str, tag: str, t: float) -> None:
        self._stream = None
        self.adjust_mode = False
        self.laser = False
        self._reply(t, echo, b"00")

    def _rs(self, echo: bytes, params: str, tag: str, t: float) -> None:
        self._stream = None
        self.laser = False
        self.adjust_mode = False
        self.high_sensitivity = False
        if echo[:2] == b"RS":
            self.motor_level = 0
            self.baud_setting = self.model.default_baud
        self._clock_base, self._clock_ref = 0.0, t
        self._reply(t, echo, b"00")

    def _tm(self, echo: bytes, params: str, tag: str, t: float) -> None:
        if params == "0":
            if self.adjust_mode and not self.model.tm1_outside_adjust:
                self._reply(t, echo, b"02")
                return
            self._stream = None
            self.laser = False
            self.adjust_mode = True
            self._reply(t, echo, b"00")
        elif params == "1":
            if not self.adjust_mode and not self.model.tm1_outside_adjust:
                self._reply(t, echo, b"04")
                return
            ts = encode_values([self.device_ts(t)], 4)
            self._reply(t, echo, b"00", ts + bytes([checksum(ts)]) + b"\n")
        elif params == "2":
            if not self.adjust_mode:
                self._reply(t, echo, b"03")
                return
            self.adjust_mode = False
            self._reply(t, echo, b"00")
        else:
            self._reply(t, echo, b"01")

    def _ss(self, echo: bytes, params: str, tag: str, t: float) -> None:
        if self.model.ethernet:
            self._reply(t, echo, b"0F")
            return
        if not params.isdigit():
            self._reply(t, echo, b"01")
            return
        rate = int(params)
        if rate not in SERIAL_RATES or (rate == 38400 and self.model.name.startswith("URG-04LX")):
            self._reply(t, echo, b"02")
            return
        if rate == self.baud_setting:
            self._reply(t, echo, b"03")
            return
        self._reply(t, echo, b"00")
        self.baud_setting = rate
        if self.serial_baud is not None:
            self.serial_baud = rate  # takes effect after the reply has been sent
            self.faults.force_garbage = self._garbled()

    def _cr(self, echo: bytes, params: str, tag: str, t: float) -> None:
        if not self.model.cr_supported:
            self._reply(t, echo, b"04")
            return
        if not params.isdigit():
            self._reply(t, echo, b"01")
            return
        level = int(params)
        if level == 99:
            level = 0
        if level > 10:
            self._reply(t, echo, b"02")
            return
        if level == self.motor_level:
            self._reply(t, echo, b"03")
            return
        self.motor_level = level  # recorded only: the fake keeps its nominal speed
        self._reply(t, echo, b"00")

    def _hs(self, echo: bytes, params: str, tag: str, t: float) -> None:
        if params not in ("0", "1"):
            self._reply(t, echo, b"01")
            return
        on = params == "1"
        if on == self.high_sensitivity:
            self._reply(t, echo, b"02")
            return
        self.high_sensitivity = on
        self._reply(t, echo, b"00")

    def _check_range(self, params: str) -> tuple[bytes, int, int, int]:
        start, end, cluster = params[0:4], params[4:8], params[8:10]
        if not start.isdigit():
            return b"01", 0, 0, 0
        if not end.isdigit():
            return b"02", 0, 0, 0
        if not cluster.isdigit():
            return b"03", 0, 0, 0
        s, e = int(start), int(end)
        if e > self.model.step_d:
            return b"04", 0, 0, 0
        if e < s:
            return b"05", 0, 0, 0
        return b"00", s, e, max(1, int(cluster))

    def _gd(self, echo: bytes, params: str, tag: str, t: float) -> None:
        status, s, e, c = self._check_range(params)
        if status != b"00":
            self._reply(t, echo, status)
            return
        if not self.laser:
            self._reply(t, echo, b"10")
            return
        self._pending = _Pending(self._first_rev_at(t), echo, echo[:2].decode(), s, e, c)

    def _md(self, echo: bytes, params: str, tag: str, t: float) -> None:
        status, s, e, c = self._check_range(params)
        if status == b"00" and not params[10].isdigit():
            status = b"06"
        if status == b"00" and not params[11:13].isdigit():
            status = b"07"
        if status != b"00":
            self._reply(t, echo, status)
            return
        count = int(params[11:13])
        self.laser = True
        self._stream = _Stream(
            code=echo[:2].decode(),
            start=s,
            end=e,
            cluster=c,
            skip=int(params[10]),
            left=count or None,
            params=params[:11],
            tag=tag,
            next_rev=self._first_rev_at(t),
        )
        self._reply(t, echo, b"00")

    # ----- SCIP 1.1 ----------------------------------------------------------------------------

    def _handle_scip1(self, echo: bytes, t: float) -> None:
        text = echo.decode("latin-1")
        if text == "SCIP2.0":
            self.scip2 = True
            self.laser = False
            self._send(t, encode_scip1_reply(echo, b"0"))
            return
        code, params = text[:1], text[1:]
        if code == "V" and not params:
            lines = [f"{k}:{v}".encode("latin-1") for k, v in self.model.scip1_v]
            self._send(t, encode_scip1_reply(echo, b"0", lines))
        elif code == "L" and params in ("0", "1"):
            self.laser = params == "1"
            self._send(t, encode_scip1_reply(echo, b"0"))
        elif code == "S" and len(params) == 13 and params.isdigit():
            self._send(t, encode_scip1_reply(echo, b"0"))
        elif code == "G" and len(params) == 8:
            if not params.isdigit():
                self._send(t, encode_scip1_reply(echo, b"1"))
                return
            s, e, c = int(params[0:3]), int(params[3:6]), max(1, int(params[6:8]))
            if e > self.model.step_d or e < s:
                self._send(t, encode_scip1_reply(echo, b"1"))
            elif not self.laser:
                self._send(t, encode_scip1_reply(echo, b"2"))
            else:
                self._pending = _Pending(self._first_rev_at(t), echo, "G", s, e, c)
        else:
            self._send(t, encode_scip1_reply(echo, b"E"))


_SCIP2_HANDLERS: dict[str, Callable[[HokuyoFake, bytes, str, str, float], None]] = {
    "VV": HokuyoFake._vv,
    "PP": HokuyoFake._pp,
    "II": HokuyoFake._ii,
    "BM": HokuyoFake._bm,
    "QT": HokuyoFake._qt,
    "RS": HokuyoFake._rs,
    "RT": HokuyoFake._rs,
    "TM": HokuyoFake._tm,
    "SS": HokuyoFake._ss,
    "CR": HokuyoFake._cr,
    "HS": HokuyoFake._hs,
    "GD": HokuyoFake._gd,
    "GS": HokuyoFake._gd,
    "GE": HokuyoFake._gd,
    "MD": HokuyoFake._md,
    "MS": HokuyoFake._md,
    "ME": HokuyoFake._md,
}
_PARAM_WIDTH = {
    "VV": 0,
    "PP": 0,
    "II": 0,
    "BM": 0,
    "QT": 0,
    "RS": 0,
    "RT": 0,
    "TM": 1,
    "SS": 6,
    "CR": 2,
    "HS": 1,
    "GD": 10,
    "GS": 10,
    "GE": 10,
    "MD": 13,
    "MS": 13,
    "ME": 13,
}


def _cluster_min(
    ranges: np.ndarray, intensities: np.ndarray, c: int, dmin: int
) -> tuple[np.ndarray, np.ndarray]:
    """Group ``c`` steps per value (ceil count): minimum valid range, else the first code."""
    n = math.ceil(ranges.size / c)
    pad = n * c - ranges.size
    r = np.concatenate([ranges, np.full(pad, -1, dtype=np.int64)]).reshape(n, c)
    inten = np.concatenate([intensities, np.zeros(pad, dtype=np.int64)]).reshape(n, c)
    big = np.iinfo(np.int64).max
    masked = np.where(r >= dmin, r, big)
    pick = np.argmin(masked, axis=1)
    rows = np.arange(n)
    has_valid = masked[rows, pick] != big
    out_r = np.where(has_valid, r[rows, pick], r[:, 0])
    out_i = np.where(has_valid, inten[rows, pick], inten[:, 0])
    return out_r, out_i


# ----- CLI / URL construction ---------------------------------------------------------------------


def _latency(text: str) -> tuple[float, float]:
    parts = [p for p in str(text).split(",") if p.strip()]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"latency {text!r}: expected LO,HI in ms") from None
    if len(values) == 1:
        values = [values[0], values[0]]
    if len(values) != 2 or not 0 <= values[0] <= values[1]:
        raise argparse.ArgumentTypeError(f"latency {text!r}: expected LO,HI with 0 <= LO <= HI")
    return values[0], values[1]


def add_fake_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``ranger-driver fake hokuyo`` (also the ``fake://hokuyo?`` query keys)."""
    parser.add_argument("--model", default="UTM-30LX", help=f"one of {', '.join(MODELS)}")
    parser.add_argument("--seed", type=int, default=0, help="scene, latency and fault seed")
    parser.add_argument(
        "--clock-ppm",
        type=float,
        default=0.0,
        metavar="X",
        help="device clock (and motor) rate error in ppm",
    )
    parser.add_argument(
        "--clock-start",
        type=int,
        default=0,
        metavar="MS",
        help="device clock at power-up, ms (e.g. 16772216 wraps after 5 s)",
    )
    parser.add_argument(
        "--latency-ms",
        type=_latency,
        default=(0.0, 0.0),
        metavar="LO,HI",
        help="uniform random output delay per message, ms",
    )
    parser.add_argument(
        "--motor-ppm",
        type=float,
        default=None,
        metavar="X",
        help="motor speed error in ppm when not locked to the clock (default: --clock-ppm)",
    )
    parser.add_argument(
        "--truth",
        default=None,
        metavar="FILE",
        help="write the true acquisition time of every scan to FILE",
    )
    parser.add_argument(
        "--baud",
        type=int,
        default=None,
        help="emulate an RS-232 unit at this bit rate (default: USB, any rate)",
    )
    add_fault_arguments(parser)


def make_device(args: argparse.Namespace) -> HokuyoFake:
    """A ``HokuyoFake`` from parsed ``add_fake_arguments`` options."""
    truth = TruthWriter(args.truth) if args.truth else None
    return HokuyoFake(
        find_model(args.model),
        seed=args.seed,
        clock_ppm=args.clock_ppm,
        clock_start=args.clock_start,
        latency_ms=args.latency_ms,
        truth=truth,
        faults=fault_config_from_args(args),
        serial_baud=args.baud,
        motor_ppm=args.motor_ppm,
    )


class _QueryParser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise ValueError(f"fake://hokuyo: {message}")


_ALIASES = {"ppm": "clock_ppm", "start_clock": "clock_start", "latency": "latency_ms"}


def start_fake(url_query: Mapping[str, Any]) -> Any:
    """Start a fake Hokuyo in this process for ``fake://hokuyo?KEY=VALUE&...``.

    Keys are the ``ranger-driver fake hokuyo`` flags with dashes as
    underscores: model, seed, clock_ppm (alias ppm), clock_start (alias
    start_clock), motor_ppm, latency_ms ("LO,HI"), truth, baud, noise, drop, corrupt,
    stall_every, stall_for, disconnect_every, reappear_after, reboot_after,
    wrong_baud (1/true/yes), plus host keys link (symlink path) and tcp
    (port, 0 = any: serve on 127.0.0.1 instead of a pty). Values may be
    strings or lists of strings (``urllib.parse.parse_qs``). Returns the
    started host: ``.path`` (pty path, symlink, or ``socket://127.0.0.1:PORT``),
    ``.device`` and ``.stop()``. Unknown keys raise ValueError naming the key.
    """
    from ranger_driver.fakes.pty import PtyHost, TcpHost

    parser = _QueryParser(prog="fake://hokuyo", add_help=False)
    add_fake_arguments(parser)
    known = {a.dest for a in parser._actions}
    argv: list[str] = []
    link: str | None = None
    tcp: int | None = None
    for raw_key, raw_value in url_query.items():
        key = _ALIASES.get(raw_key, raw_key.replace("-", "_"))
        value = raw_value[-1] if isinstance(raw_value, list | tuple) else raw_value
        value = str(value)
        if key == "link":
            link = value
        elif key == "tcp":
            try:
                tcp = int(value)
            except ValueError:
                raise ValueError(f"fake://hokuyo: tcp={value!r}: expected a port number") from None
        elif key not in known:
            raise ValueError(f"fake://hokuyo: unknown query key {raw_key!r}")
        elif key == "wrong_baud":
            if value.strip().lower() in ("1", "true", "yes", "on", ""):
                argv.append("--wrong-baud")
        else:
            argv += [f"--{key.replace('_', '-')}", value]
    args = parser.parse_args(argv)
    device = make_device(args)
    if tcp is not None:
        return TcpHost(device, tcp).start()
    # With disconnect faults the pty comes back under a new name: give clients a fixed one.
    return PtyHost(device, link, auto_link=args.disconnect_every is not None).start()
