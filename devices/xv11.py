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
DeviceInfo (``banner``), not rejects.

Older firmware sent one frame per turn, ``5A A5 00 C0``, u16 speed, 360 x 4 bytes. It is
not decoded: the protocol notes give only that header and size, not the readings' layout
or any check, so a decoder could neither be verified nor reject a corrupt frame. A stream
holding that header gets a warning naming it (rather than only "a wrong bit rate?").
"""

from __future__ import annotations

import re

import numpy as np

from ranger_driver.devices import accel
from ranger_driver.devices.events import DeviceInfo, DeviceWarning
from ranger_driver.devices.spinning import (
    Decoded,
    LidarModel,
    PacketFramer,
    SpinningAdapter,
    degree_table,
    degrees,
    fold_checksum,
    index_bytes,
    module_functions,
    turn_timing,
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


def checksum_rows(rows: np.ndarray) -> np.ndarray:
    """The XV-11 fold over the ten words of bytes 0..19 of every row (k x 22 bytes)."""
    return fold_checksum(np.ascontiguousarray(rows[:, :22]).view("<u2"), 10)


def checksum(packet: bytes) -> int:
    row = np.frombuffer(bytes(packet[:20]) + b"\0\0", np.uint8).reshape(1, SIZE)
    return int(checksum_rows(row)[0])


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


INDICES = index_bytes(FIRST_INDEX, PACKETS)
_ANGLES = degree_table(FIRST_INDEX, PACKETS, READINGS)
_WORD = np.arange(1 << 16)
#: per distance word (distance[7:0], flags | distance[13:8]): the distance, and whether it
#: is a range (no invalid flag, distance > 0)
_DISTANCE = _WORD & 0x3FFF
_VALID = ((_WORD & (INVALID << 8)) == 0) & (_DISTANCE > 0)


#: the compiled check (``devices/_lidarfast.c``), or None: numpy's
_native = accel.load("ranger_driver.devices._lidarfast", "fa_check")
#: translate table of the kernel's rule bits: the fold's (bit 1) as 0/1
_FOLD_BIT = bytes((b >> 1) & 1 for b in range(256))


def check_rows(rows: np.ndarray) -> np.ndarray:
    """Whether each row (k x 22 bytes) carries its own fold checksum."""
    if _native is not None and rows.flags.c_contiguous:
        return np.frombuffer(_native.fa_check(rows, SIZE).translate(_FOLD_BIT), np.bool_)
    words = rows.view("<u2")
    return fold_checksum(words, 10) == words[:, 10]


def timing_rows(rows: np.ndarray) -> tuple[float, float]:
    """(seconds per sample, turns per second) from the packets' speed fields."""
    return turn_timing(sum(rows.view("<u2")[:, 1].tolist()), rows.shape[0], 64.0)


def decode_rows(rows: np.ndarray, timing: bool = True) -> Decoded:
    """Packets (k x 22 bytes) -> their 4 k samples (invalid ones flagged).

    The row is 11 little-endian words: index, speed, 4 x (distance word, strength),
    checksum; the distance words give the distance (a mask) and the validity (a table)."""
    words = rows.view("<u2")
    # one conversion to an index array: ``take`` would convert the u16 words for each table
    dist_words = words[:, 2:10:2].astype(np.intp).reshape(-1)
    period, rate = timing_rows(rows) if timing else (0.0, 0.0)
    return Decoded(
        degrees(rows, _ANGLES),
        dist_words & 0x3FFF,
        words[:, 3:10:2].astype(np.int64).reshape(-1),
        _VALID.take(dist_words),
        period,
        rate,
        None,
    )


#: the header of the old firmware's one frame per turn (not decoded; module docstring)
OLD_FIRMWARE_HEADER = b"\x5a\xa5\x00\xc0"

#: printable text (and line ends) of a banner: runs this long are not line noise
_TEXT = re.compile(rb"[\x20-\x7e\t\r\n]{6,}")


class Xv11Adapter(SpinningAdapter):
    """XV-11 adapter: 22-byte packets, the fold checksum, invalid flags, banner skipped."""

    name = "xv11"
    family = "xv11"
    MODELS = MODELS
    speed_scale = 64.0

    def __init__(self, settings, *, passive: bool = False) -> None:
        self._banner = b""
        self._lines = 0  # banner lines seen
        self._skipped_tail = b""  # the last bytes skipped (a header split between reads)
        self._old_firmware = False
        super().__init__(settings, passive=passive)

    def make_framer(self) -> PacketFramer:
        return PacketFramer(SIZE, SYNC, INDICES, check_rows, claim=self._claim, indexed=True)

    def _claim(self, data: bytes) -> bool:
        """Boot banner text between packets: its lines become DeviceInfo. The stretch is
        not garbage when it is all text; text inside garbage still gives its lines."""
        self._spot_old_firmware(data)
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

    def _spot_old_firmware(self, data: bytes) -> None:
        seen = self._skipped_tail + data
        self._skipped_tail = seen[-(len(OLD_FIRMWARE_HEADER) - 1) :]
        if not self._old_firmware and OLD_FIRMWARE_HEADER in seen:
            self._old_firmware = True
            self._emit(
                DeviceWarning(
                    "the stream holds 5A A5 00 C0 frames: an XV-11 with the old firmware, "
                    "whose frames this driver does not decode (it reads the 22-byte FA "
                    "packets of current firmware)"
                )
            )

    def decode(self, rows: np.ndarray) -> Decoded:
        return decode_rows(rows)

    def samples(self, rows: np.ndarray) -> Decoded:
        return decode_rows(rows, timing=False)


settings_from, create, default_baud = module_functions(Xv11Adapter)
