"""ROBOTIS LDS-01 (Hitachi-LG HLS-LFCD2): codec and adapter, sans-I/O.

230400 8N1. ASCII ``b`` starts the motor and the stream, ``e`` stops them. A revolution is
60 packets of 42 bytes (little-endian): ``FA``, index ``A0``..``DB`` (packet p holds the
readings of degrees 6p..6p+5), u16 speed (rpm x 10), 6 x (u16 intensity, u16 range mm,
u16 reserved), then two check bytes. Nominal 300 rpm: 5 Hz, 1800 samples/s; range 0 means
no return. Device angles are clockwise: reading i lies at i degrees.

The check bytes. No vendor document gives them, and ROBOTIS' own driver never checks them
(``hls_lfcd_lds_driver``: it takes a packet on ``FA`` and its index). Two rules are in
public code: ``0xFF - (sum of bytes 0..39 mod 256)`` in byte 40 or byte 41 (the Arduino
library NirC1/HLS-LFCD2_lidar), and the XV-11's
fold over the 20 little-endian words of bytes 0..39, ``c = (c << 1) + w`` then
``((c & 0x7FFF) + (c >> 15)) & 0x7FFF``, as u16 in bytes 40..41 (kaiaai/LDS
``LDS_HLS_LFCD2.cpp`` ``calcChecksum``, and its Python port lds2d,
``hitachi_lg_hls_lfcd2.py`` ``calc_checksum``: the one's ``uint32_t`` sum overflows over 20
words, the other's does not, and both give the same value, ``fold_checksum``). Nothing
decides between the two rules, so the adapter accepts a packet that passes either
(``RULES``) and counts which (``Lds01Adapter.rules``;
the first packet of each rule is announced as device info). If a unit's packets pass none
(60 in a row with no good one), it warns and accepts packets on their header and index
alone, as ROBOTIS' driver does. The fake writes the sum-8 rule into both check bytes, or a
fold with ``--checksum``.
"""

from __future__ import annotations

import functools
from collections import Counter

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
PACKETS = 60
SIZE = 42
READINGS = 6
#: consecutive check failures, with no good packet yet, before the adapter stops checking
UNCHECKED_AFTER = 60

MODELS: dict[str, LidarModel] = {
    "LDS-01": LidarModel(
        "LDS-01", 230400, 1800.0, 5.0, 120, 3500, commands=True, aliases=("HLS-LFCD2", "LDS01")
    ),
}

INDICES = index_bytes(FIRST_INDEX, PACKETS)
_ANGLES = degree_table(FIRST_INDEX, PACKETS, READINGS)
#: the sum-8 rule holds when bytes 0..39 and check byte 40 (column 0) or 41 (column 1) add
#: up to 0xFF modulo 256: one uint8 product (it wraps) gives both sums of every row
_SUMS = np.zeros((SIZE, 2), dtype=np.uint8)
_SUMS[:40] = 1
_SUMS[40, 0] = _SUMS[41, 1] = 1
#: the two sums of a row read as one little-endian u16 -> whether either is 0xFF
_EITHER_FF = np.zeros(1 << 16, dtype=bool)
_EITHER_FF[0xFF::256] = _EITHER_FF[0xFF00:] = True
START = b"b"
STOP = b"e"


#: the check-byte rules a packet may follow (module docstring), and where each comes from
RULES = {
    "sum-8": "0xFF - sum of bytes 0..39, in byte 40 or 41 (NirC1/HLS-LFCD2_lidar)",
    "fold": "the XV-11 fold of bytes 0..39, in bytes 40..41 (kaiaai/LDS, lds2d)",
}


def checksum(packet: bytes | bytearray) -> int:
    """The sum-8 check byte of a packet's bytes 0..39."""
    return (0xFF - sum(packet[:40])) & 0xFF


def fold(packet: bytes | bytearray) -> int:
    """The fold check word of a packet's bytes 0..39."""
    words = np.frombuffer(bytes(packet[:40]), "<u2").reshape(1, 20)
    return int(fold_checksum(words, 20)[0])


def encode_packet(index: int, rpm10: int, intensities, ranges, rule: str = "sum-8") -> bytes:
    """Packet ``index`` (0..59): speed in rpm x 10, 6 intensities and ranges (mm), check
    bytes by ``rule`` (one of ``RULES``; sum-8 goes into both bytes)."""
    body = bytearray([SYNC, FIRST_INDEX + index, rpm10 & 0xFF, rpm10 >> 8])
    for i, r in zip(intensities, ranges, strict=True):
        body += bytes([i & 0xFF, i >> 8, r & 0xFF, r >> 8, 0, 0])
    if rule == "sum-8":
        c = checksum(body)
        return bytes(body) + bytes([c, c])
    if rule not in RULES:
        raise ValueError(f"check-byte rule {rule!r}: expected one of {', '.join(RULES)}")
    return bytes(body) + fold(body).to_bytes(2, "little")


#: the compiled check (``devices/_lidarfast.c``), or None: numpy's
_native = accel.load("ranger_driver.devices._lidarfast", "fa_check")
#: translate tables of the kernel's rule bits (1 sum-8, 2 fold) to 0/1: either, each
_EITHER_BIT = bytes(int(b & 3 != 0) for b in range(256))
_RULE_BITS = {
    "sum-8": bytes(b & 1 for b in range(256)),
    "fold": bytes((b >> 1) & 1 for b in range(256)),
}


def rule_counts(rows: np.ndarray) -> tuple[np.ndarray, dict[str, int]]:
    """Whether each row (k x 42 bytes) passes one of the rules, and per rule how many of the
    rows before the first that passes none pass it."""
    if _native is not None and rows.flags.c_contiguous:
        return _flag_counts(_native.fa_check(rows, SIZE))
    masks = rule_masks(rows)
    ok = masks["sum-8"] | masks["fold"]
    good = ok.tobytes().find(b"\0")
    counts = {r: int(np.count_nonzero(m[:good] if good >= 0 else m)) for r, m in masks.items()}
    return ok, counts


@functools.lru_cache(maxsize=64)
def _flag_counts(flags: bytes) -> tuple[np.ndarray, dict[str, int]]:
    """``rule_counts`` of the kernel's rule bits per row. A unit's turns give the same few
    flag strings (every row passing the same rules), so they are worked out once each: the
    array is read-only and the dict is not to be changed."""
    either = flags.translate(_EITHER_BIT)
    good = either.find(0)
    head = flags if good < 0 else flags[:good]
    counts = {rule: head.translate(bits).count(1) for rule, bits in _RULE_BITS.items()}
    return np.frombuffer(either, np.bool_), counts


def rule_masks(rows: np.ndarray) -> dict[str, np.ndarray]:
    """Per rule of ``RULES``, whether each row (k x 42 bytes) passes it."""
    words = rows.view("<u2")
    stored = words[:, 20]
    return {"sum-8": sum8_rows(rows), "fold": fold_checksum(words, 20) == stored}


def check_rows(rows: np.ndarray) -> np.ndarray:
    """Whether each row (k x 42 bytes) passes one of the rules."""
    return rule_counts(rows)[0]


def sum8_rows(rows: np.ndarray) -> np.ndarray:
    """Whether each row (k x 42 bytes) passes the sum-8 rule with byte 40 or byte 41."""
    if rows.shape[0] <= 64:  # a live read: one small product is the fewest calls
        return _EITHER_FF.take((rows @ _SUMS).view("<u2")[:, 0])
    # a replay block: numpy's integer product has no fast loop, a row sum does
    s = np.add.reduce(rows[:, :40], axis=1, dtype=np.uint8)  # wraps modulo 256
    return ((s + rows[:, 40]) == 0xFF) | ((s + rows[:, 41]) == 0xFF)


def timing_rows(rows: np.ndarray) -> tuple[float, float]:
    """(seconds per sample, turns per second) from the packets' speed fields."""
    return turn_timing(sum(rows.view("<u2")[:, 1].tolist()), rows.shape[0], 10.0)


def decode_rows(rows: np.ndarray, timing: bool = True) -> Decoded:
    """Packets (k x 42 bytes) -> their 6 k samples.

    Every field is a little-endian u16 at an even offset, so the row is 21 words: the
    speed, then 6 x (intensity, range, reserved); one conversion gives them all, and the
    intensities and ranges are strided views of it."""
    words = rows.view("<u2")
    readings = words[:, 2:20].astype(np.int64).reshape(-1)
    period, rate = timing_rows(rows) if timing else (0.0, 0.0)
    return Decoded(degrees(rows, _ANGLES), readings[1::3], readings[0::3], None, period, rate, None)


class Lds01Adapter(SpinningAdapter):
    """LDS-01 adapter: ``b``/``e``, 42-byte packets."""

    name = "lds01"
    family = "lds01"
    MODELS = MODELS
    speed_scale = 10.0
    start_command = START
    stop_command = STOP

    def __init__(self, settings, *, passive: bool = False) -> None:
        self.checked = True
        self._failures = 0
        #: packets accepted, by the check-byte rule they passed (``RULES``; a packet may
        #: pass more than one)
        self.rules: Counter[str] = Counter()
        self._new_rules: list[str] = []  # rules first passed by rows not decoded yet
        super().__init__(settings, passive=passive)

    def make_framer(self) -> PacketFramer:
        return PacketFramer(SIZE, SYNC, INDICES, self._check, indexed=True, verify=self._verify)

    def _verify(self, rows: np.ndarray) -> np.ndarray:
        return check_rows(rows) if self.checked else np.ones(rows.shape[0], dtype=bool)

    def _check(self, rows: np.ndarray) -> np.ndarray:
        if not self.checked:
            return np.ones(rows.shape[0], dtype=bool)
        ok, counts = rule_counts(rows)
        if self.packets == 0 and not ok[0] and not ok.any():
            self._failures += rows.shape[0] if ok.size else 0
            if self._failures >= UNCHECKED_AFTER:
                self.checked = False
                self._emit(
                    DeviceWarning(
                        "LDS-01 check bytes follow none of the known rules (sum-8, the "
                        "XV-11 fold): packets are accepted on their header and index alone"
                    )
                )
        # the framer takes the rows up to the first that fails: count their rules here, once
        # (decode would check them again), and name a new rule when they are decoded
        for rule, n in counts.items():
            if n:
                if not self.rules[rule]:
                    self._new_rules.append(rule)
                self.rules[rule] += n
        return ok

    def decode(self, rows: np.ndarray) -> Decoded:
        self._name_new_rules()
        return decode_rows(rows)

    def samples(self, rows: np.ndarray) -> Decoded:
        self._name_new_rules()
        return decode_rows(rows, timing=False)

    def _name_new_rules(self) -> None:
        for rule in self._new_rules:
            self._emit(DeviceInfo({"check bytes": RULES[rule]}, kind="stream"))
        self._new_rules.clear()


settings_from, create, default_baud = module_functions(Lds01Adapter)
