"""Fake YDLIDAR (X2, X4, G4, TG15, TG30): commands, replies and the AA 55 packet stream.

Byte-exact to the vendor protocol: ``A5 cmd`` commands; device info (0x90)
and health (both 0x91, the manuals' opcode, and 0x92, the SDK's) answered
with RPLIDAR-style descriptors; SCAN/FORCE_SCAN answered with
``A5 5A 05 00 00 40 81`` and then scan packets: a zero packet (LSN 1, CT
bit 0, the last revolution's frequency) at the start of every revolution,
then packets of up to 40 samples with the XOR check. Triangulation models
(X2, X4, G4) send mm·4 and measure at the angle a decoder computes after
the distance-dependent correction; TOF models (TG) send mm and precede each
zero packet with an ``AA 66`` device-time packet. While scanning only STOP
(0x65, or 0x00) and RESET are obeyed.

X2 is one-way: it streams from power-up (descriptor first) and ignores
commands. X4's motor is enabled by DTR on a unit; a pty has no modem lines,
so the fake spins unless ``--motor off``. Knobs as for the fake RPLIDAR.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field

import numpy as np

from ranger_driver.devices import ydlidar_protocol as yp
from ranger_driver.devices.rplidar_protocol import encode_descriptor
from ranger_driver.devices.ydlidar import TOF_FREQUENCY_OFFSET
from ranger_driver.devices.ydlidar_models import MODELS, YdlidarModel, find_model
from ranger_driver.fakes.faults import FaultConfig, fault_config_from_args
from ranger_driver.fakes.spinning import (
    HEALTH_STATES,
    FaultPlumbing,
    SceneSampler,
    Spinner,
    add_spinning_arguments,
)

REPLY_LATENCY = 0.001
RESET_BUSY = 0.2
MIN_CHUNK = 0.004
FAST_BATCH = 4096


@dataclass
class _Stream:
    t_next: float
    zero_sent_for: int = -(1 << 60)  # revolution whose zero packet went out
    pending_raw: list = field(default_factory=list)  # (turns, rev) of measured samples


class YdlidarFake:
    """Sans-I/O fake YDLIDAR; see the module docstring."""

    def __init__(
        self,
        model: YdlidarModel | str = "X4",
        *,
        seed: int = 0,
        motor: bool = True,
        health: str = "good",
        error_code: int = 0x0005,
        jitter: bool = True,
        faults: FaultConfig | None = None,
    ) -> None:
        self.model = find_model(model) if isinstance(model, str) else model
        if health not in HEALTH_STATES:
            raise ValueError(f"health {health!r}: expected one of {', '.join(HEALTH_STATES)}")
        self.seed = seed
        self.health = health
        self.error_code = error_code
        self.jitter = jitter
        self.motor_on = motor
        self.scene = SceneSampler(
            round(self.model.min_range * 1000),
            round(self.model.max_range * 1000),
            self.model.scan_rate,
            seed,
        )
        self.faults = FaultPlumbing(faults)
        self._started = False
        self._t_boot = 0.0
        self._inbuf = bytearray()
        self._backlog = bytearray()  # stream measured before a command changed the state
        self._replies: list[tuple[float, bytes]] = []
        self._stream: _Stream | None = None
        self._busy_until = 0.0
        self._last_out = -math.inf
        self._last_turns: float | None = None
        self._rev_start_time: dict[int, float] = {}
        self.spinner: Spinner | None = None
        self.revolutions = 0
        self.packets = 0
        self.replies_sent = 0
        self.resets = 0
        self.requests_ignored = 0

    # --- helpers -------------------------------------------------------------------------
    def _ensure(self, now: float) -> None:
        if self._started:
            return
        self._started = True
        self._t_boot = now
        self.faults.start(now)
        self.spinner = Spinner(self._rate(), now, jitter=self.jitter, seed=self.seed)
        if self.model.one_way:
            self._start_stream(now)

    def _rate(self) -> float:
        if not self.motor_on:
            return 0.0
        if self.model.motor == "command" and self._stream is None:
            return 0.0
        return self.model.scan_rate

    def set_motor(self, on: bool, now: float) -> None:
        """The fake's own motor switch (a pty cannot carry DTR)."""
        self._ensure(now)
        self._backlog += self._advance(now)
        self.motor_on = on
        self.spinner.set_rate(now, self._rate())

    def _reply(self, now: float, data: bytes) -> None:
        self._replies.append((now + REPLY_LATENCY, data))
        self.replies_sent += 1

    def _health_status(self) -> int:
        return {"good": 0, "warning": 1}.get(self.health, 2)

    # --- FakeDevice ----------------------------------------------------------------------
    def receive(self, data: bytes, now: float) -> None:
        self._ensure(now)
        if self.faults.injector.force_garbage or self.model.one_way:
            return
        self._backlog += self._advance(now)
        self._inbuf += data
        for cmd in yp.parse_commands(self._inbuf):
            self._handle(cmd, now)

    def _handle(self, cmd: int, now: float) -> None:
        if now < self._busy_until:
            self.requests_ignored += 1
            return
        if cmd in (yp.CMD_STOP, yp.CMD_FORCE_STOP):
            self._stream = None
            self.spinner.set_rate(now, self._rate())
            return
        if cmd in (yp.CMD_RESET, 0x40):
            self._stream = None
            self.spinner.set_rate(now, self._rate())
            self.resets += 1
            self._busy_until = now + RESET_BUSY
            if self.health == "error":
                self.health = "good"
            return
        if self._stream is not None:
            self.requests_ignored += 1
            return
        if cmd in (yp.CMD_SCAN, yp.CMD_FORCE_SCAN):
            if self._health_status() < 2 or cmd == yp.CMD_FORCE_SCAN:
                self._reply(now, yp.SCAN_DESCRIPTOR)
                self._start_stream(now)
            return
        if cmd == yp.CMD_INFO:
            rng = np.random.default_rng([self.seed, self.model.model_byte, 0x5E7])
            serial = bytes(rng.integers(0, 10, size=16, dtype=np.uint8))
            info = yp.Info(self.model.model_byte, self.model.firmware, self.model.hardware, serial)
            self._reply(now, encode_descriptor(20, yp.ANS_INFO) + yp.encode_info(info))
        elif cmd in (yp.CMD_HEALTH, yp.CMD_HEALTH_MANUAL):
            code = self.error_code if self._health_status() else 0
            payload = yp.encode_health(self._health_status(), code)
            self._reply(now, encode_descriptor(3, yp.ANS_HEALTH) + payload)
        else:
            self.requests_ignored += 1

    def _start_stream(self, now: float) -> None:
        if self.model.one_way:
            self._replies.append((now + REPLY_LATENCY, yp.SCAN_DESCRIPTOR))
        self._stream = _Stream(now + REPLY_LATENCY + 0.002)
        self.spinner.set_rate(now, self._rate())

    # --- the stream --------------------------------------------------------------------------
    def _advance(self, now: float) -> bytes:
        s = self._stream
        if s is None or self.spinner is None:
            return b""
        if self.spinner.rate <= 0:
            s.t_next = max(s.t_next, now)
            return b""
        period = 1.0 / self.model.sample_rate
        n = int((now - s.t_next) / period)
        if n <= 0:
            return b""
        n = min(n, FAST_BATCH)
        t = s.t_next + period * np.arange(n)
        s.t_next += period * n
        turns = np.asarray(self.spinner.turns(t), dtype=np.float64)
        if s.pending_raw:
            turns = np.concatenate([np.asarray(s.pending_raw), turns])
        return self._packets(s, turns, t)

    def _packets(self, s: _Stream, turns: np.ndarray, t_new: np.ndarray) -> bytes:
        """Packetise measured samples; a revolution's last packet waits for the next one."""
        revs = np.floor(turns).astype(np.int64)
        out = bytearray()
        i = 0
        n = turns.size
        lsn_max = self.model.max_lsn
        while i < n:
            rev = int(revs[i])
            if rev != s.zero_sent_for:
                out += self._zero_packet(turns[i], rev)
                s.zero_sent_for = rev
                i += 1
                continue
            j = i
            limit = min(n, i + lsn_max)
            while j < limit and revs[j] == rev:
                j += 1
            if j - i < lsn_max and j == n:
                break  # the packet is not complete yet
            out += self._scan_packet(turns[i:j], rev)
            i = j
        s.pending_raw = list(turns[i:])
        return bytes(out)

    def _quantised(self, turns: np.ndarray) -> np.ndarray:
        return np.round((turns % 1.0) * 360.0 * 64).astype(np.int64) % (360 * 64) / 64.0

    def _measure(self, raw: np.ndarray, rev: int) -> np.ndarray:
        revs = np.full(raw.size, rev, dtype=np.int64)
        if self.model.tof:
            mm, _ = self.scene.sample(np.mod(raw, 360.0), revs)
        else:
            mm, _ = self.scene.sample_corrected(raw, revs, yp.triangulation_correction)
        return mm

    def _raw_word(self, mm: np.ndarray) -> np.ndarray:
        return mm if self.model.tof else np.minimum(mm, 16383) * 4

    def _zero_packet(self, turns: float, rev: int) -> bytes:
        fsa = self._quantised(np.array([turns]))
        mm = self._measure(fsa, rev)
        # the rate of the revolution that just ended, as a unit measures it
        t1, t0 = self.spinner.time_of(float(rev)), self.spinner.time_of(float(rev - 1))
        freq = 1.0 / (t1 - t0) if t0 is not None and t1 is not None and t1 > t0 else 0.0
        if self.model.tof:
            freq = max(0.0, freq - TOF_FREQUENCY_OFFSET)
        packet = yp.encode_packet(
            fsa[0], fsa[0], self._raw_word(mm), zero=True, frequency=min(freq, 12.7)
        )
        self.revolutions += 1
        self.packets += 1
        if self.model.timestamps:
            when = self.spinner.time_of(turns) or self._t_boot
            packet = yp.encode_time_packet(round((when - self._t_boot) * 1000)) + packet
        return packet

    def _scan_packet(self, turns: np.ndarray, rev: int) -> bytes:
        q = self._quantised(turns)
        fsa, lsa = q[0], q[-1]
        span = (lsa - fsa) % 360.0
        k = turns.size
        raw = fsa + span * np.arange(k) / max(k - 1, 1)
        mm = self._measure(raw, rev)
        self.packets += 1
        packet = bytearray(yp.encode_packet(fsa, lsa, self._raw_word(mm)))
        self.faults.corrupt_packets(packet, len(packet), 2)
        return bytes(packet)

    def output(self, now: float) -> bytes:
        self._ensure(now)
        if self.faults.injector.due_reboot(now):
            self._power_cycle(now)
        out = bytearray()
        if self._backlog:  # measured before the command that came since: it left first
            out += self.faults.apply(bytes(self._backlog), now)
            self._backlog.clear()
        stream = self._advance(now)
        due = [r for r in self._replies if r[0] <= now]
        self._replies = [r for r in self._replies if r[0] > now]
        for _, data in due:
            out += self.faults.apply(data, now)
        if stream:
            out += self.faults.apply(stream, now)
        if out:
            self._last_out = now
        return bytes(out)

    def next_deadline(self) -> float | None:
        times = [r[0] for r in self._replies]
        if self._backlog:
            times.append(self._last_out + MIN_CHUNK)
        s = self._stream
        if s is not None and self.spinner is not None and self.spinner.rate > 0:
            period = 1.0 / self.model.sample_rate
            times.append(max(s.t_next + period, self._last_out + MIN_CHUNK))
        for t in (self.faults.injector.next_timer(), self.faults.injector.next_disconnect()):
            if t is not None:
                times.append(t)
        return min(times) if times else None

    def _power_cycle(self, now: float) -> None:
        self._stream = None
        self._replies.clear()
        self._inbuf.clear()
        self._t_boot = now
        self.resets += 1
        self.spinner.set_rate(now, self._rate())
        if self.model.one_way:
            self._start_stream(now)

    # --- optional host hooks ---------------------------------------------------------------
    def line_speed(self, baud: int) -> None:
        self.faults.injector.force_garbage = baud != self.model.baud

    def wants_disconnect(self, now: float) -> float | None:
        self._ensure(now)
        return self.faults.injector.due_disconnect(now)

    def link_down(self, now: float) -> None:
        self._ensure(now)
        self._advance(now)
        self._replies.clear()
        self._inbuf.clear()
        self._backlog.clear()

    def link_up(self, now: float) -> None:
        self._ensure(now)
        self._advance(now)  # measured while the link was down: lost

    def counters(self) -> dict[str, int]:
        return {
            "revolutions": self.revolutions,
            "packets": self.packets,
            "replies": self.replies_sent,
            "resets": self.resets,
            "ignored": self.requests_ignored,
            **self.faults.counters(),
        }


def add_fake_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``ranger-driver fake ydlidar`` (also the ``fake://ydlidar?`` keys)."""
    add_spinning_arguments(parser, tuple(MODELS), "X4")


def make_device(args: argparse.Namespace) -> YdlidarFake:
    try:
        model = find_model(args.model)
    except KeyError as exc:
        raise ValueError(exc.args[0]) from None
    return YdlidarFake(
        model,
        seed=args.seed,
        motor=args.motor,
        health=args.health,
        error_code=args.error_code,
        jitter=not args.no_jitter,
        faults=fault_config_from_args(args),
    )
