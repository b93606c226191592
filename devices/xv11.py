"""Neato XV-11 and Xiaomi LDS02RR: codec and adapter, sans-I/O.

115200 8N1, one-way on common firmware. A revolution is 90 packets of 22 bytes: ``FA``,
index ``A0``..``F9`` (packet n holds the readings of degrees 4n..4n+3), u16 speed
(rpm x 64), 4 readings of 4 bytes (distance[7:0]; bit 7 invalid, bit 6 strength warning,
bits 5..0 distance[13:8]; u16 signal strength), u16 checksum: the ten LE words of bytes
0..19 folded as ``c = (c << 1) + w``, then ``((c & 0x7FFF) + (c >> 15)) & 0x7FFF``.
An invalid reading never becomes a range (its distance bits are an error code); a strength
warning is kept as a range. Device angles are clockwise: reading i lies at i degrees.

The motor is a bare DC motor: the host must drive it (PWM, about 300 rpm) with its own
loop, e.g. on the reported speed; this driver does not, and it logs whatever speed the
motor turns at (the 4:5 frequency follows it). A unit short of power prints an ASCII boot
banner ("Piccolo Laser Distance Scanner ...") instead of data: its lines become
DeviceInfo (``banner``), not rejects. Older firmware with ``5A A5`` frames is not supported.
"""

from __future__ import annotations

import re

import numpy as np

from ranger_driver.devices.events import DeviceInfo
from ranger_driver.devices.spinning import (
    Decoded,
    LidarModel,
    PacketFramer,
    SpinningAdapter,
    degree_timing,
    indexed_header,
    module_functions,
    u16,
)

SYNC = 0xFA
FIRST_INDEX = 0xA0
PACKETS = 90
SIZE = 22
READINGS = 4
INVALID = 0x80
WEAK = 0x40

MODELS: dict[str, LidarModel] = {
    m.name: m
    for m in (
        LidarModel("XV-11", 115200, 1800.0, 5.0, 60, 5000, aliases=("XV11", "NEATO")),
        LidarModel("LDS02RR", 115200, 1800.0, 5.0, 60, 5000, aliases=("XIAOMI",)),
    )
}


_WEIGHTS = np.left_shift(1, np.arange(9, -1, -1)).astype(np.int64)


def checksum_rows(rows: np.ndarray) -> np.ndarray:
    """The XV-11 fold over the ten words of bytes 0..19 of every row: ``c = (c << 1) + w``
    for each word is the sum of the words weighted 2**9 .. 2**0 (no overflow in 64 bits)."""
    words = np.ascontiguousarray(rows[:, :20]).view("<u2").astype(np.int64)
    c = words @ _WEIGHTS
    return ((c & 0x7FFF) + (c >> 15)) & 0x7FFF


def checksum(packet: bytes) -> int:
    return int(checksum_rows(np.frombuffer(packet[:20], np.uint8).reshape(1, 20))[0])


def encode_reading(distance: int, strength: int, invalid: bool = False, weak: bool = False):
    flags = (INVALID if invalid else 0) | (WEAK if weak else 0)
    return bytes(
        [distance & 0xFF, flags | ((distance >> 8) & 0x3F), strength & 0xFF, strength >> 8]
    )


def encode_packet(index: int, speed64: int, readings) -> bytes:
    """Packet ``index`` (0..89), speed in rpm x 64, 4 readings of encode_reading bytes."""
    body = bytes([SYNC, FIRST_INDEX + index, speed64 & 0xFF, speed64 >> 8]) + b"".join(readings)
    c = checksum(body)
    return body + bytes([c & 0xFF, c >> 8])


HEADER_OK = indexed_header(SYNC, FIRST_INDEX, PACKETS)


def _check(rows: np.ndarray) -> np.ndarray:
    return checksum_rows(rows) == u16(rows, 20)


def decode_rows(rows: np.ndarray) -> Decoded:
    """Packets (k x 22 bytes) -> their 4 k samples (invalid ones flagged)."""
    k = rows.shape[0]
    angles, period, rate = degree_timing(rows, FIRST_INDEX, READINGS, u16(rows, 2) / 64.0)
    r = rows[:, 4:20].reshape(k, READINGS, 4).astype(np.int64)
    dist = (r[:, :, 0] | ((r[:, :, 1] & 0x3F) << 8)).reshape(-1)
    valid = ((r[:, :, 1] & INVALID) == 0).reshape(-1)
    strength = (r[:, :, 2] | (r[:, :, 3] << 8)).reshape(-1)
    return Decoded(angles, dist, strength, valid & (dist > 0), period, rate, None)


#: printable text (and line ends) of a banner: runs this long are not line noise
_TEXT = re.compile(rb"[\x20-\x7e\t\r\n]{6,}")


class Xv11Adapter(SpinningAdapter):
    """XV-11 adapter: 22-byte packets, the fold checksum, invalid flags, banner skipped."""

    name = "xv11"
    family = "xv11"
    MODELS = MODELS

    def __init__(self, settings, *, passive: bool = False) -> None:
        self._banner = b""
        self._lines = 0  # banner lines seen
        super().__init__(settings, passive=passive)

    def make_framer(self) -> PacketFramer:
        return PacketFramer(SIZE, SYNC, HEADER_OK, _check, claim=self._claim)

    def _claim(self, data: bytes) -> bool:
        """Boot banner text between packets: its lines become DeviceInfo. The stretch is
        not garbage when it is all text; text inside garbage still gives its lines."""
        runs = _TEXT.findall(data)
        for run in runs:
            self._banner += run
            while b"\n" in self._banner:
                line, self._banner = self._banner.split(b"\n", 1)
                text = line.decode("ascii").strip()
                if text:
                    self._lines += 1
                    self._emit(DeviceInfo({f"line {self._lines}": text}, kind="banner"))
            self._banner = self._banner[-200:]
        return len(runs) == 1 and len(runs[0]) == len(data)

    def decode(self, rows: np.ndarray) -> Decoded:
        return decode_rows(rows)


settings_from, create, default_baud = module_functions(Xv11Adapter)
