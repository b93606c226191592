"""Slamtec RPLIDAR wire protocol (A1/A2/A3, C1, S1/S2): requests, descriptors, replies, scans.

Pure encoders and an incremental decoder (``ReplyDecoder``); no clock, no port.

Requests are ``A5 cmd`` or, for commands with bit 7 set, ``A5 cmd len
payload xor`` (xor of every byte before it). Every reply starts with a
7-byte descriptor ``A5 5A`` + u32 (low 30 bits: packet size, top 2 bits:
0 single / 1 streaming) + answer type. A streaming reply then repeats
packets of that size until STOP:

- 0x81 standard node, 5 B: quality/start flags, q6 angle with a check bit,
  q2 distance (1/4 mm). The only integrity checks are the flag bits, so a
  corrupted distance cannot be detected; the decoder resyncs with the SDK's
  bit rule and, after a bad node, only accepts an alignment whose next
  ``RESYNC_NODES`` nodes also pass;
- 0x82 legacy express capsule, 84 B: 16 cabins of two mm distances with
  1/8 degree angle offsets; 0x85 dense capsule, 84 B: 40 mm distances;
  0x84 ultra capsule, 132 B: 32 cabins of three variable-scale distances;
  0x86 ultra-dense capsule, 170 B: a u32 timestamp and u16 status before the
  start angle, then 32 cabins of two 20-bit samples (2-bit scale, distance,
  quality).
  Capsules carry an 8-bit XOR checksum split over the sync nibbles, so every
  one-byte corruption is caught. A capsule's samples are spread between its
  start angle and the next capsule's, so each is decoded when the next one
  arrives.

Angles are degrees clockwise (the device's convention), distances raw:
q2 (0.25 mm) for standard nodes, mm for capsules.
"""

from __future__ import annotations

import copy
import math
import struct
from dataclasses import dataclass
from typing import Self

import numpy as np

from ranger_driver.devices import accel

SYNC = 0xA5
SYNC2 = 0x5A
DESCRIPTOR_SIZE = 7

CMD_STOP = 0x25
CMD_RESET = 0x40
CMD_SCAN = 0x20
CMD_FORCE_SCAN = 0x21
CMD_EXPRESS_SCAN = 0x82
CMD_GET_INFO = 0x50
CMD_GET_HEALTH = 0x52
CMD_GET_SAMPLERATE = 0x59
CMD_GET_LIDAR_CONF = 0x84
CMD_SET_MOTOR_PWM = 0xF0
CMD_SET_MOTOR_RPM = 0xA8
CMD_GET_ACC_BOARD_FLAG = 0xFF

ANS_INFO = 0x04
ANS_HEALTH = 0x06
ANS_SAMPLERATE = 0x15
ANS_CONF = 0x20
ANS_ACC_BOARD_FLAG = 0xFF
ANS_NODE = 0x81
ANS_CAPSULE = 0x82
ANS_ULTRA = 0x84
ANS_DENSE = 0x85
ANS_ULTRA_DENSE = 0x86

#: packet size of each streaming answer type
STREAM_SIZES = {ANS_NODE: 5, ANS_CAPSULE: 84, ANS_ULTRA: 132, ANS_DENSE: 84, ANS_ULTRA_DENSE: 170}
#: packet size of the single answers whose size is fixed
SINGLE_SIZES = {ANS_INFO: 20, ANS_HEALTH: 3, ANS_SAMPLERATE: 4, ANS_ACC_BOARD_FLAG: 4}
#: samples per capsule of each capsule type
CAPSULE_SAMPLES = {ANS_CAPSULE: 32, ANS_DENSE: 40, ANS_ULTRA: 96, ANS_ULTRA_DENSE: 64}
#: byte offset of the start-angle word where it is not 2 (ultra-dense: after timestamp, status)
START_AT = {ANS_ULTRA_DENSE: 8}

CONF_DESIRED_ROT_FREQ = 0x01  # u16 rpm, u16 pwm_ref (the factory speed)
CONF_MIN_ROT_FREQ = 0x04  # u16 rpm
CONF_MAX_ROT_FREQ = 0x05  # u16 rpm
CONF_MODE_COUNT = 0x70
CONF_US_PER_SAMPLE = 0x71
CONF_MAX_DISTANCE = 0x74
CONF_ANSWER_TYPE = 0x75
CONF_TYPICAL_MODE = 0x7C
CONF_MODE_NAME = 0x7F

#: firmware from which an A-series unit answers (Slamtec SDK ``sl_lidar_cmd.h``: GET_SAMPLERATE
#: and EXPRESS_SCAN "added in fw 1.17", answer 0x84 "added in FW ver 1.23alpha",
#: GET/SET_LIDAR_CONF "added in fw 1.24"); C and S units (major >= 4) have them all
#: (``sl_lidar_driver.cpp`` ``checkSupportConfigCommands``: ``_checkNDMagicNumber``)
FW_EXPRESS = (1, 17)
FW_ULTRA = (1, 23)
FW_CONF = (1, 24)


@dataclass(frozen=True, slots=True)
class Features:
    """What a unit of this model byte and firmware answers (see ``FW_EXPRESS`` ...)."""

    samplerate: bool  # GET_SAMPLERATE
    express: bool  # EXPRESS_SCAN, legacy capsules (0x82)
    ultra: bool  # EXPRESS_SCAN in ultra-capsule modes (0x84)
    conf: bool  # GET_LIDAR_CONF, scan modes by id

    @classmethod
    def of(cls, model_byte: int, firmware: tuple[int, int]) -> Features:
        if model_byte >> 4 >= 4:
            return cls(True, True, True, True)
        fw = tuple(firmware)
        return cls(fw >= FW_EXPRESS, fw >= FW_EXPRESS, fw >= FW_ULTRA, fw >= FW_CONF)

    def offers(self, answer_type: int) -> bool:
        """Whether a scan mode answering ``answer_type`` can be started."""
        if answer_type == ANS_NODE:
            return True
        if answer_type == ANS_ULTRA:
            return self.ultra
        if answer_type == ANS_CAPSULE:
            return self.express
        return self.conf  # dense and ultra-dense modes come with the C/S units


HEALTH_GOOD, HEALTH_WARNING, HEALTH_ERROR = 0, 1, 2
_ROTATION_KEYS = (CONF_DESIRED_ROT_FREQ, CONF_MIN_ROT_FREQ, CONF_MAX_ROT_FREQ)
HEALTH_NAMES = {0: "good", 1: "warning", 2: "error"}
RESYNC_NODES = 3  # nodes that must pass the bit checks before a new alignment is trusted
FULL_TURN_Q6 = 360 * 64


class RplidarFormatError(ValueError):
    """A reply payload that does not have the layout its answer type requires."""


def _xor(data: bytes) -> int:
    x = 0
    for b in data:
        x ^= b
    return x


def encode_request(cmd: int, payload: bytes = b"") -> bytes:
    """``A5 cmd`` or, with a payload (or a command with bit 7 set), ``A5 cmd len payload xor``."""
    if not payload and not cmd & 0x80:
        return bytes((SYNC, cmd))
    body = bytes((SYNC, cmd, len(payload))) + payload
    return body + bytes((_xor(body),))


def express_request(mode: int = 0) -> bytes:
    """EXPRESS_SCAN for scan-mode id ``mode`` (0 = legacy express capsules)."""
    return encode_request(CMD_EXPRESS_SCAN, struct.pack("<BHH", mode, 0, 0))


def conf_request(key: int, mode: int | None = None) -> bytes:
    """GET_LIDAR_CONF for ``key``; per-mode keys take the scan-mode id."""
    payload = struct.pack("<I", key) + (b"" if mode is None else struct.pack("<H", mode))
    return encode_request(CMD_GET_LIDAR_CONF, payload)


def pwm_request(duty: int) -> bytes:
    """SET_MOTOR_PWM, duty 0..1023 (0 stops the motor)."""
    return encode_request(CMD_SET_MOTOR_PWM, struct.pack("<H", duty))


def rpm_request(rpm: int) -> bytes:
    """Motor speed in rpm for the S series (0 stops the motor)."""
    return encode_request(CMD_SET_MOTOR_RPM, struct.pack("<H", rpm))


def acc_board_request() -> bytes:
    """GET_ACC_BOARD_FLAG (bit 0 of the reply: the motor takes PWM commands)."""
    return encode_request(CMD_GET_ACC_BOARD_FLAG, b"\0\0\0\0")


@dataclass(frozen=True, slots=True)
class Request:
    """One request parsed back from the host->device stream (fakes, passive replay)."""

    cmd: int
    payload: bytes = b""


def parse_requests(buf: bytearray) -> list[Request]:
    """Take every complete request from the front of ``buf`` (consumed); junk bytes are dropped.

    A payload request whose xor does not match is dropped (a unit ignores it).
    """
    out: list[Request] = []
    i = 0
    n = len(buf)
    while i < n:
        if buf[i] != SYNC:
            i += 1
            continue
        if i + 1 >= n:
            break
        cmd = buf[i + 1]
        if not cmd & 0x80:
            out.append(Request(cmd))
            i += 2
            continue
        if i + 2 >= n:
            break
        size = buf[i + 2]
        end = i + 3 + size + 1
        if end > n:
            break
        if _xor(bytes(buf[i : end - 1])) == buf[end - 1]:
            out.append(Request(cmd, bytes(buf[i + 3 : end - 1])))
            i = end
        else:
            i += 1
    del buf[:i]
    return out


@dataclass(frozen=True, slots=True)
class Descriptor:
    size: int
    streaming: bool
    answer_type: int


def encode_descriptor(size: int, answer_type: int, *, streaming: bool = False) -> bytes:
    word = (size & 0x3FFFFFFF) | ((1 if streaming else 0) << 30)
    return bytes((SYNC, SYNC2)) + struct.pack("<IB", word, answer_type)


def parse_descriptor(data: bytes) -> Descriptor:
    """The 7-byte descriptor; RplidarFormatError when it does not start ``A5 5A``."""
    if len(data) != DESCRIPTOR_SIZE or data[0] != SYNC or data[1] != SYNC2:
        raise RplidarFormatError(f"descriptor {data.hex(' ')}: expected A5 5A + 5 bytes")
    word, answer_type = struct.unpack_from("<IB", data, 2)
    return Descriptor(word & 0x3FFFFFFF, bool(word >> 30), answer_type)


def descriptor_plausible(d: Descriptor) -> bool:
    """Whether a descriptor has a size its answer type allows (wrong baud, stray bytes fail)."""
    if d.answer_type in STREAM_SIZES:
        return d.streaming and d.size == STREAM_SIZES[d.answer_type]
    if d.answer_type in SINGLE_SIZES:
        return not d.streaming and d.size == SINGLE_SIZES[d.answer_type]
    if d.answer_type == ANS_CONF:
        return not d.streaming and 4 <= d.size <= 4 + 64
    return False


# --- single replies ----------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Info:
    model: int
    firmware: tuple[int, int]  # (major, minor)
    hardware: int
    serial: bytes

    @property
    def model_name(self) -> str:
        return model_name(self.model)

    @property
    def firmware_text(self) -> str:
        return f"{self.firmware[0]}.{self.firmware[1]:02d}"


def model_name(model: int) -> str:
    """Slamtec's naming of the model byte: A-series ``A{major}M{minor}``, C ``C{major-3}``, S ``S{major-5}``."""
    major, minor = model >> 4, model & 0xF
    if major in (4, 5):
        return f"C{major - 3}"
    if major >= 6:
        return f"S{major - 5}"
    return f"A{major}M{minor}"


def encode_info(info: Info) -> bytes:
    if len(info.serial) != 16:
        raise ValueError("serial: expected 16 bytes")
    return bytes((info.model, info.firmware[1], info.firmware[0], info.hardware)) + info.serial


def decode_info(payload: bytes) -> Info:
    if len(payload) != 20:
        raise RplidarFormatError(f"GET_INFO reply: {len(payload)} bytes, expected 20")
    return Info(payload[0], (payload[2], payload[1]), payload[3], bytes(payload[4:20]))


def encode_health(status: int, error_code: int = 0) -> bytes:
    return struct.pack("<BH", status, error_code)


def decode_health(payload: bytes) -> tuple[int, int]:
    """(status 0 good / 1 warning / 2 error, error code), the code little-endian as in the SDK."""
    if len(payload) != 3:
        raise RplidarFormatError(f"GET_HEALTH reply: {len(payload)} bytes, expected 3")
    status, code = struct.unpack("<BH", payload)
    return status, code


def encode_samplerate(t_standard_us: int, t_express_us: int) -> bytes:
    return struct.pack("<HH", t_standard_us, t_express_us)


def decode_samplerate(payload: bytes) -> tuple[int, int]:
    """(µs per sample in standard scan, µs per sample in express scan)."""
    if len(payload) != 4:
        raise RplidarFormatError(f"GET_SAMPLERATE reply: {len(payload)} bytes, expected 4")
    return struct.unpack("<HH", payload)


def encode_conf(key: int, value: bytes) -> bytes:
    return struct.pack("<I", key) + value


def decode_conf(payload: bytes) -> tuple[int, bytes]:
    """(key, value bytes) of a GET_LIDAR_CONF reply."""
    if len(payload) < 4:
        raise RplidarFormatError(f"GET_LIDAR_CONF reply: {len(payload)} bytes, expected >= 4")
    return struct.unpack_from("<I", payload)[0], bytes(payload[4:])


def conf_value(key: int, value: bytes) -> int | float | str:
    """A configuration value in natural units: µs per sample, metres, ids, names."""
    try:
        # u16 values (the desired speed's rpm comes before its pwm_ref)
        if key in (CONF_MODE_COUNT, CONF_TYPICAL_MODE, *_ROTATION_KEYS):
            return struct.unpack_from("<H", value)[0]
        if key == CONF_US_PER_SAMPLE:
            return struct.unpack_from("<I", value)[0] / 256.0
        if key == CONF_MAX_DISTANCE:
            return struct.unpack_from("<I", value)[0] / 256.0
        if key == CONF_ANSWER_TYPE:
            return value[0]
    except (struct.error, IndexError):
        raise RplidarFormatError(f"conf key 0x{key:02X}: value {value.hex()} too short") from None
    if key == CONF_MODE_NAME:
        return value.split(b"\0", 1)[0].decode("ascii", "replace")
    raise RplidarFormatError(f"conf key 0x{key:02X} unknown")


# --- scan packets ----------------------------------------------------------------------


@dataclass(frozen=True, slots=True, eq=False)
class Samples:
    """Decoded samples in measurement order: angles (deg CW), raw distances, quality or None.

    ``starts``: indices where a new revolution starts (start flag or angle wrap).
    """

    angles: np.ndarray
    values: np.ndarray
    quality: np.ndarray | None
    starts: np.ndarray


def encode_nodes(
    angles_deg: np.ndarray, dist_q2: np.ndarray, quality: np.ndarray, start: np.ndarray
) -> bytes:
    """Standard 5-byte nodes; ``start`` marks the first node of each revolution."""
    q6 = np.round(np.asarray(angles_deg, dtype=np.float64) * 64.0).astype(np.int64) % FULL_TURN_Q6
    s = np.asarray(start, dtype=np.int64) & 1
    out = np.empty((q6.size, 5), dtype=np.uint8)
    out[:, 0] = ((np.asarray(quality, dtype=np.int64) & 0x3F) << 2) | ((1 - s) << 1) | s
    out[:, 1] = ((q6 & 0x7F) << 1) | 1
    out[:, 2] = q6 >> 7
    d = np.asarray(dist_q2, dtype=np.int64)
    out[:, 3] = d & 0xFF
    out[:, 4] = (d >> 8) & 0xFF
    return out.tobytes()


def _node_ok(rows: np.ndarray) -> np.ndarray:
    b0 = rows[:, 0]
    q6 = (rows[:, 1].astype(np.int64) >> 1) | (rows[:, 2].astype(np.int64) << 7)
    return (((b0 ^ (b0 >> 1)) & 1) == 1) & ((rows[:, 1] & 1) == 1) & (q6 < FULL_TURN_Q6)


def decode_nodes(rows: np.ndarray) -> Samples:
    """Decode checked node rows (n, 5) uint8."""
    return _decode_node_bytes(np.ascontiguousarray(rows, dtype=np.uint8).tobytes(), rows.shape[0])


# Node checks on the bytes themselves (translate tables: 1 = passes): byte 0 carries the
# start flag and its inverse, byte 1 the check bit, byte 2 the angle's top bits (< 180 keeps
# the angle below a full turn)
_NODE_FLAGS_OK = bytes(((b ^ (b >> 1)) & 1) for b in range(256))
_NODE_CHECK_OK = bytes(b & 1 for b in range(256))
_NODE_ANGLE_OK = bytes(1 if b < FULL_TURN_Q6 >> 7 else 0 for b in range(256))
_NODE = np.dtype([("flags", "u1"), ("angle", "<u2"), ("distance", "<u2")])
_NODE_QUALITY = np.arange(256, dtype=np.int64) >> 2
_NODE_ANGLES = (np.arange(1 << 16) >> 1) / 64.0  # degrees of an angle word (check bit 0)
#: the compiled capsule kernels (``devices/_lidarfast.c``), or None: the numpy path
_native = accel.load("ranger_driver.devices._lidarfast", "capsule_check", "capsules", "nodes")
_NO_STARTS = np.zeros(0, dtype=np.intp)
_NO_STARTS.flags.writeable = False


def _good_nodes(data: bytes, n: int) -> int:
    """How many of the ``n`` nodes at the start of ``data`` pass the bit checks in a row."""
    end = 5 * n
    good = data[0:end:5].translate(_NODE_FLAGS_OK).find(b"\0")
    good = n if good < 0 else good
    bad = data[1:end:5].translate(_NODE_CHECK_OK).find(b"\0", 0, good)
    good = good if bad < 0 else bad
    bad = data[2:end:5].translate(_NODE_ANGLE_OK).find(b"\0", 0, good)
    return good if bad < 0 else bad


def _decode_node_bytes(data: bytes, n: int, quality: bool = True) -> Samples:
    """The first ``n`` (checked) nodes of ``data`` as a record view: a handful of numpy calls
    whatever ``n``, the start flags found on the bytes; the quality only when asked (the
    decoder's ``quality``: intensities were asked for)."""
    marks = data[0 : 5 * n : 5].translate(_NODE_CHECK_OK)  # 1 at a revolution's first node
    at = marks.find(b"\1")
    if at < 0:
        starts = _NO_STARTS
    else:
        found = []
        while at >= 0:
            found.append(at)
            at = marks.find(b"\1", at + 1)
        starts = np.array(found, dtype=np.intp)
    if _native is not None:  # one call, no 64k-entry angle table touched
        angles, values = np.empty(n), np.empty(n, np.int64)
        q = np.empty(n, np.int64) if quality else None
        _native.nodes(data, n, angles, values, q)
        return Samples(angles=angles, values=values, quality=q, starts=starts)
    nodes = np.frombuffer(data, _NODE, n)
    return Samples(
        angles=_NODE_ANGLES.take(nodes["angle"]),
        values=nodes["distance"].astype(np.int64),
        quality=_NODE_QUALITY.take(nodes["flags"]) if quality else None,
        starts=starts,
    )


def capsule_checksum_ok(rows: np.ndarray) -> np.ndarray:
    """Sync nibbles 0xA/0x5 and the XOR of bytes 2.. against the split checksum, per row."""
    n, size = rows.shape
    if n < 32 or size % 4 or not rows.flags.c_contiguous:
        return _CAPSULE_WANT.take(_u16(rows, 0)) == np.bitwise_xor.reduce(rows[:, 2:], axis=1)
    # many capsules: XOR whole rows as 32-bit words (a quarter of the steps), fold the word
    # to a byte; the two sync bytes are then in it too, so the table expects them as well
    x = np.bitwise_xor.reduce(rows.view("<u4"), axis=1)
    x ^= x >> 16
    x ^= x >> 8
    return _CAPSULE_WANT_ALL.take(_u16(rows, 0)) == (x & 0xFF)


def _capsule_want() -> np.ndarray:
    """Per little-endian word of a capsule's first two bytes: the checksum its sync nibbles
    carry, or 256 (matches no XOR) when they are not 0xA / 0x5."""
    word = np.arange(1 << 16)
    b0, b1 = word & 0xFF, word >> 8
    want = np.where(((b0 >> 4) == 0xA) & ((b1 >> 4) == 0x5), (b0 & 0xF) | ((b1 & 0xF) << 4), 256)
    return want.astype(np.int16)


_CAPSULE_WANT = _capsule_want()
#: the same with the two sync bytes XORed in (for an XOR over the whole capsule)
_CAPSULE_WANT_ALL = np.where(
    _CAPSULE_WANT < 256,
    _CAPSULE_WANT ^ (np.arange(1 << 16) & 0xFF) ^ (np.arange(1 << 16) >> 8),
    256,
).astype(np.int16)


def _capsule_header(body: bytes, start_q6: int, new_scan: bool, prefix: bytes = b"") -> bytes:
    word = (start_q6 % FULL_TURN_Q6) | (0x8000 if new_scan else 0)
    rest = prefix + struct.pack("<H", word) + body
    cs = _xor(rest)
    return bytes((0xA0 | (cs & 0xF), 0x50 | (cs >> 4))) + rest


def encode_capsule(
    start_deg: float, dist_mm: np.ndarray, dtheta_q3: np.ndarray, *, new_scan: bool = False
) -> bytes:
    """Legacy express capsule: 32 mm distances (< 16384) and angle offsets 0..63 (1/8 deg)."""
    d = np.asarray(dist_mm, dtype=np.int64).reshape(16, 2)
    o = np.asarray(dtheta_q3, dtype=np.int64).reshape(16, 2)
    w = (d << 2) | ((o >> 4) & 3)
    cab = np.empty((16, 5), dtype=np.uint8)
    cab[:, 0] = w[:, 0] & 0xFF
    cab[:, 1] = w[:, 0] >> 8
    cab[:, 2] = w[:, 1] & 0xFF
    cab[:, 3] = w[:, 1] >> 8
    cab[:, 4] = (o[:, 0] & 0xF) | ((o[:, 1] & 0xF) << 4)
    return _capsule_header(cab.tobytes(), round(start_deg * 64), new_scan)


def encode_dense(start_deg: float, dist_mm: np.ndarray, *, new_scan: bool = False) -> bytes:
    """Dense capsule: 40 u16 mm distances."""
    body = np.asarray(dist_mm, dtype="<u2").reshape(40).tobytes()
    return _capsule_header(body, round(start_deg * 64), new_scan)


# Variable-bit-scale of the ultra capsule's 12-bit major distance: (code base, mm base, shift)
_VBS = ((3328, 16384, 4), (1792, 4096, 3), (1280, 2048, 2), (512, 512, 1), (0, 0, 0))
ULTRA_MAX_MM = 16384 + (4095 - 3328) * 16


def _varbit_tables() -> tuple[np.ndarray, np.ndarray]:
    code = np.arange(4096, dtype=np.int64)
    mm = np.zeros_like(code)
    shift = np.zeros_like(code)
    for cbase, mbase, s in reversed(_VBS):
        hit = code >= cbase
        mm = np.where(hit, mbase + ((code - cbase) << s), mm)
        shift = np.where(hit, s, shift)
    return mm, shift


_VBS_MM, _VBS_SHIFT = _varbit_tables()


def varbit_decode(code: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """12-bit scaled codes -> (mm, scale shift)."""
    code = np.asarray(code, dtype=np.int64) & 0xFFF
    return _VBS_MM[code], _VBS_SHIFT[code]


def varbit_encode(mm: np.ndarray) -> np.ndarray:
    """mm -> 12-bit scaled codes (rounded down to the scale's step; capped at ULTRA_MAX_MM)."""
    mm = np.minimum(np.asarray(mm, dtype=np.int64), ULTRA_MAX_MM)
    code = mm.copy()
    done = np.zeros(mm.shape, dtype=bool)
    for cbase, mbase, s in _VBS:
        hit = ~done & (mm >= mbase)
        code = np.where(hit, cbase + ((mm - mbase) >> s), code)
        done |= hit
    return code


def _ultra_offset_exact(dist_mm: np.ndarray) -> np.ndarray:
    dq2 = np.asarray(dist_mm, dtype=np.int64) * 4
    k = 98361 // np.maximum(dq2, 1)
    rad_q16 = np.trunc(math.radians(8.0) * 65536.0 - (k << 6) - (k * k * k) // 98304)
    near = math.trunc(math.radians(7.5) * 65536.0)
    return np.degrees(np.where(dq2 >= 200, rad_q16, near) / 65536.0)


_ULTRA_OFFSET = _ultra_offset_exact(np.arange(ULTRA_MAX_MM + 1 + (511 << 4)))


def ultra_angle_offset(dist_mm: np.ndarray) -> np.ndarray:
    """The ultra capsule's optical angle offset (deg, subtracted) as the Slamtec SDK computes it.

    In the SDK's fixed point: k = 98361 // dist_q2; offset = 8 deg (as rad·2^16) - 64k -
    k^3 // 98304, truncated, for distances of at least 50 mm; 7.5 deg below.
    """
    # distances outside the table (none a capsule can carry) take its ends
    return _ULTRA_OFFSET.take(np.asarray(dist_mm), mode="clip")


_VBS_MM32 = _VBS_MM.astype(np.int32)
_VBS_SHIFT32 = _VBS_SHIFT.astype(np.int32)


def _ultra_distances(cab: np.ndarray, next_first: np.ndarray) -> np.ndarray:
    """(n, 32) cabin words + (n,) next capsule's first cabin -> (n, 96) mm, 0 = invalid."""
    n = cab.shape[0]
    words = np.ascontiguousarray(cab, dtype=np.uint32)
    major_code = (words & 0xFFF).astype(np.intp)
    # the two predictions are signed 10-bit fields: shift them to the top, then back down
    p1 = (words << 10).view(np.int32) >> 22
    p2 = words.view(np.int32) >> 22
    major, s1 = _VBS_MM32.take(major_code), _VBS_SHIFT32.take(major_code)
    # the next cabin's major: this capsule's next column, the next capsule's first at the end
    last = (np.asarray(next_first, dtype=np.uint32) & 0xFFF).astype(np.intp)
    nmajor, s2 = np.empty_like(major), np.empty_like(s1)
    nmajor[:, :-1], s2[:, :-1] = major[:, 1:], s1[:, 1:]
    nmajor[:, -1], s2[:, -1] = _VBS_MM32.take(last), _VBS_SHIFT32.take(last)
    borrow = (major == 0) & (nmajor != 0)
    if borrow.any():
        base1 = np.where(borrow, nmajor, major)
        s1 = np.where(borrow, s2, s1)
    else:
        base1 = major
    out = np.empty((n, 32, 3), dtype=np.int32)  # int32 throughout, one widening at the end
    out[:, :, 0] = major
    d1 = base1 + (p1 << s1)
    d1[(p1 == 0x1FF) | (p1 == -512)] = 0
    d2 = nmajor + (p2 << s2)
    d2[(p2 == 0x1FF) | (p2 == -512)] = 0
    np.maximum(d1, 0, out=out[:, :, 1])
    np.maximum(d2, 0, out=out[:, :, 2])
    return out.reshape(n, 96).astype(np.int64)


def encode_ultra(start_deg: float, dist_mm: np.ndarray, next_first_mm: int, *, new_scan=False):
    """Ultra capsule for 96 mm distances (0 = invalid); ``next_first_mm`` is sample 0 of the next.

    Returns (bytes, the 96 distances a decoder will read). Distances are rounded to what
    the scale can carry; a prediction that does not fit 10 bits becomes invalid.
    """
    d = np.asarray(dist_mm, dtype=np.int64).reshape(32, 3)
    majors = np.concatenate([d[:, 0], [next_first_mm]])
    code = varbit_encode(majors)
    mdec, shift = varbit_decode(code)
    major, nmajor = mdec[:32], mdec[1:]
    s1, s2 = shift[:32], shift[1:]
    borrow = (major == 0) & (nmajor != 0)
    base1 = np.where(borrow, nmajor, major)
    s1 = np.where(borrow, s2, s1)

    def predict(want: np.ndarray, base: np.ndarray, s: np.ndarray) -> np.ndarray:
        p = np.floor_divide(want - base + ((1 << s) >> 1), 1 << s)
        bad = (want <= 0) | (p < -511) | (p > 510) | (base + (p << s) <= 0)
        return np.where(bad, 0x1FF, p)

    p1 = predict(d[:, 1], base1, s1)
    p2 = predict(d[:, 2], nmajor, s2)
    words = (code[:32] & 0xFFF) | ((p1 & 0x3FF) << 12) | ((p2 & 0x3FF) << 22)
    body = words.astype("<u4").tobytes()
    packet = _capsule_header(body, round(start_deg * 64), new_scan)
    decoded = _ultra_distances(words[None, :], np.array([code[32]]))[0]
    return packet, decoded


# Ultra-dense sample words: bits 1..0 the scale s; the distance field from bit 2, 10 + s bits
# wide, in steps of s + 2 mm above a base; the quality's top 8 - s bits above it.
_UD_MASK = np.array([0x3FF, 0x7FF, 0xFFF, 0x1FFF], dtype=np.int64)
_UD_STEP = np.array([2, 3, 4, 5], dtype=np.int64)
_UD_BASE = np.array([0, 2046, 8187, 24567], dtype=np.int64)
ULTRA_DENSE_MAX_MM = 24567 + 0x1FFF * 5


def ultra_dense_words(cabins: np.ndarray) -> np.ndarray:
    """(n, 160) cabin bytes -> (n, 64) 20-bit samples: each cabin is u16, u16, then a byte
    whose low nibble tops the first sample and high nibble the second."""
    c = np.ascontiguousarray(cabins, dtype=np.uint8).reshape(-1, 32, 5).astype(np.int64)
    w = np.empty((c.shape[0], 32, 2), dtype=np.int64)
    w[:, :, 0] = c[:, :, 0] | (c[:, :, 1] << 8) | ((c[:, :, 4] & 0xF) << 16)
    w[:, :, 1] = c[:, :, 2] | (c[:, :, 3] << 8) | ((c[:, :, 4] >> 4) << 16)
    return w.reshape(c.shape[0], 64)


def ultra_dense_decode(words: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """20-bit ultra-dense samples -> (mm, quality 0..255); 0 mm = no return."""
    w = np.asarray(words, dtype=np.int64)
    s = w & 3
    mm = ((w >> 2) & _UD_MASK[s]) * _UD_STEP[s] + _UD_BASE[s]
    return mm, (w >> (12 + s)) << s


def encode_ultra_dense(
    start_deg: float,
    dist_mm: np.ndarray,
    quality: np.ndarray | None = None,
    *,
    new_scan: bool = False,
    timestamp: int = 0,
    status: int = 0,
) -> tuple[bytes, np.ndarray]:
    """Ultra-dense capsule for 64 mm distances (0 = none) and qualities 0..255.

    Returns (bytes, the 64 distances a decoder will read): each is rounded to its scale's
    step (2 mm up to 2046 mm, then 3, 4, 5 mm) and capped at ULTRA_DENSE_MAX_MM.
    """
    d = np.clip(np.asarray(dist_mm, dtype=np.int64).reshape(64), 0, ULTRA_DENSE_MAX_MM)
    q = np.full(64, 0xBC) if quality is None else np.asarray(quality, dtype=np.int64)
    q = np.where(d > 0, np.clip(q, 0, 255), 0)
    s = np.searchsorted(_UD_BASE[1:], d, side="left")
    field = np.minimum((d - _UD_BASE[s] + _UD_STEP[s] // 2) // _UD_STEP[s], _UD_MASK[s])
    words = s | (field << 2) | ((q >> s) << (12 + s))
    cab = np.empty((32, 5), dtype=np.uint8)
    cab[:, 0] = words[0::2] & 0xFF
    cab[:, 1] = (words[0::2] >> 8) & 0xFF
    cab[:, 2] = words[1::2] & 0xFF
    cab[:, 3] = (words[1::2] >> 8) & 0xFF
    cab[:, 4] = (words[0::2] >> 16) | ((words[1::2] >> 16) << 4)
    prefix = struct.pack("<IH", timestamp & 0xFFFFFFFF, status & 0xFFFF)
    packet = _capsule_header(cab.tobytes(), round(start_deg * 64), new_scan, prefix)
    return packet, ultra_dense_decode(words)[0]


def _capsule_start(rows: np.ndarray, at: int = 2) -> tuple[np.ndarray, np.ndarray]:
    word = _u16(rows, at)
    return _START_ANGLE.take(word), word >= 0x8000


def _u16(rows: np.ndarray, at: int) -> np.ndarray:
    """The little-endian word at byte ``at`` of every row (a view when it can be)."""
    if rows.flags.c_contiguous and rows.shape[1] % 2 == 0 and at % 2 == 0:
        return rows.view("<u2")[:, at // 2]
    return rows[:, at].astype(np.intp) | (rows[:, at + 1].astype(np.intp) << 8)


def _words(rows: np.ndarray, at: int, count: int) -> np.ndarray:
    """``count`` little-endian words from byte ``at`` of every row: a view when it can be."""
    if rows.flags.c_contiguous and rows.shape[1] % 2 == 0 and at % 2 == 0:
        return rows.view("<u2")[:, at // 2 : at // 2 + count]
    return np.ascontiguousarray(rows[:, at : at + 2 * count]).view("<u2")


_START_ANGLE = (np.arange(1 << 16) & 0x7FFF) / 64.0  # of a start-angle word
#: translate tables: a capsule's first byte has sync nibble 0xA, its second 0x5 (-> 0)
_SYNC_A = bytes(0 if b >> 4 == 0xA else 1 for b in range(256))
_SYNC_5 = bytes(0 if b >> 4 == 0x5 else 1 for b in range(256))


def decode_capsules(
    answer_type: int, rows: np.ndarray, next_rows: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Capsules ``rows`` (n, size) with their successors ``next_rows`` -> (angles, mm), (n, k)."""
    at = START_AT.get(answer_type, 2)
    omega, _ = _capsule_start(rows, at)
    omega_next, _ = _capsule_start(next_rows, at)
    return _decode_capsules(answer_type, rows, next_rows[:, 4:8], omega, omega_next - omega)


_FRACTIONS = {k: np.arange(k) / k for k in CAPSULE_SAMPLES.values()}
#: a legacy express cabin: two distance words and their angle offsets' low nibbles
_CABIN = np.dtype([("distance", "<u2", (2,)), ("offsets", "u1")])
_CABIN_DISTANCE = np.arange(1 << 16, dtype=np.int64) >> 2
_CABIN_SLOT = np.arange(2)


def _cabin_offsets() -> np.ndarray:
    """``T[w & 3, o, s]``: the angle offset (deg) of sample ``s`` of a cabin whose distance
    word ends in ``w & 3`` (offset bits 5..4) and whose offset byte is ``o`` (low nibbles)."""
    hi = np.arange(4)[:, None, None] << 4
    o = np.arange(256)[None, :, None]
    lo = np.where(np.arange(2)[None, None, :] == 0, o & 0xF, o >> 4)
    return (hi | lo) * 0.125


_CABIN_OFFSET = _cabin_offsets()


def _decode_capsules(
    answer_type: int,
    rows: np.ndarray,
    next_first: np.ndarray,
    omega: np.ndarray,
    delta,
    raw: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The work of ``decode_capsules`` with the start angles known: ``delta`` = next start -
    this start (any sign), ``next_first`` the successors' first cabin bytes (ultra)."""
    n = rows.shape[0]
    k = CAPSULE_SAMPLES[answer_type]
    delta = np.asarray(delta) % 360.0
    if raw is None:  # the interpolated angles before the per-sample offsets
        raw = omega[:, None] + delta[:, None] * _FRACTIONS[k][None, :]
    if answer_type == ANS_CAPSULE:
        cab = np.ascontiguousarray(rows[:, 4:84]).view(_CABIN)
        w = cab["distance"]  # (n, 16, 2) words: distance << 2 | angle offset bits 5..4
        dist = _CABIN_DISTANCE.take(w).reshape(n, 32)
        offset = _CABIN_OFFSET[w & 3, cab["offsets"][:, :, None], _CABIN_SLOT]
        angles = raw - offset.reshape(n, 32)
    elif answer_type == ANS_DENSE:
        dist = _words(rows, 4, 40).astype(np.int64)
        angles = raw
    elif answer_type == ANS_ULTRA:
        cab = rows[:, 4:132].copy().view("<u4")
        first = np.ascontiguousarray(next_first).view("<u4")[:, 0]
        dist = _ultra_distances(cab, first)
        angles = raw - ultra_angle_offset(dist)
    elif answer_type == ANS_ULTRA_DENSE:
        dist, _ = ultra_dense_decode(ultra_dense_words(rows[:, 10:170]))
        angles = raw
    else:
        raise ValueError(f"answer type 0x{answer_type:02X} is not a capsule type")
    low, high = _OFFSETS.get(answer_type, (0.0, 0.0))
    if angles is raw:
        angles = raw.copy()
    return wrap_rows(angles, omega, delta, low, high), dist


#: the least and the greatest per-sample angle offset (deg, subtracted) of each capsule type
_OFFSETS = {
    ANS_CAPSULE: (0.0, 63 * 0.125),
    ANS_ULTRA: (float(_ULTRA_OFFSET.min()), float(_ULTRA_OFFSET.max())),
}


def wrap_rows(
    angles: np.ndarray, omega: np.ndarray, delta: np.ndarray, low: float, high: float
) -> np.ndarray:
    """``np.mod(angles, 360.0)`` in place, for capsule rows whose angles lie between
    ``omega - high`` and ``omega + delta - low`` (interpolated between this start and the
    next, less offsets within [low, high]): a row inside [0, 360) keeps its angles, which is
    what np.mod gives them, so only the rows that may leave it (the capsule that crosses 0,
    a bad start angle) are wrapped — one row in a few dozen instead of every sample."""
    margin = 1e-6  # rounding of the interpolation and the offsets: such rows are wrapped too
    unsafe = np.flatnonzero((omega - high < margin) | (omega + delta - low >= 360.0 - margin))
    if unsafe.size:
        angles[unsafe] = np.mod(angles[unsafe], 360.0)
    return angles


# --- the incremental decoder -------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class SingleReply:
    answer_type: int
    payload: bytes
    offset: int


@dataclass(frozen=True, slots=True)
class StreamStarted:
    """The descriptor of a multiple-response answer: the scan stream begins after it."""

    answer_type: int
    offset: int
    #: a stream's descriptor carries no payload of its own (its data follow as nodes)
    payload: bytes = b""


#: what the adapter's exchange is offered: a single answer, or the start of a stream
Answer = SingleReply | StreamStarted


@dataclass(frozen=True, slots=True)
class Skipped:
    """Bytes dropped: ``reason`` is ``sync`` (before a descriptor), ``descriptor``, ``node``,
    ``checksum`` (capsule) or ``gap`` (a capsule whose successor was lost)."""

    reason: str
    count: int
    offset: int


Item = SingleReply | StreamStarted | Samples | Skipped


class ReplyDecoder:
    """Bytes -> descriptors, single replies, decoded scan samples and skipped-byte reports.

    ``expect_reply()`` tells it a request was sent: the next descriptor begins a new reply
    (a running stream ends). Until a descriptor is found, bytes are skipped (``sync``).
    """

    def __init__(self, *, quality: bool = False) -> None:
        self.quality = quality  # also the ultra-dense capsules' quality (one more pass)
        self._buf = bytearray()
        self._offset = 0  # stream offset of _buf[0]
        self._type: int | None = None  # current answer type; None: waiting for a descriptor
        self._size = 0
        self._streaming = False
        self._prev: np.ndarray | None = None  # cached capsule row awaiting its successor
        self._prev_delta: float | None = None
        self._resyncing = False
        self._in_resync = False  # bytes dropped since the last good packet: one event
        self.resync_bytes = 0
        self._last_angle = -1.0  # last interpolated angle: revolution starts of capsule streams
        self._held = 0  # whole capsules in the buffer that ``hold`` checked
        self._held_angle = 0  # the start angle word of the last of them

    @property
    def answer_type(self) -> int | None:
        return self._type if self._streaming else None

    def expect_reply(self) -> None:
        self._held = 0
        self._type = None
        self._streaming = False
        self._prev = None
        self._prev_delta = None
        self._resyncing = False

    def discard(self) -> None:
        """Drop buffered bytes (the host flushed its input)."""
        self._offset += len(self._buf)
        self._buf.clear()
        self.expect_reply()

    def feed(self, data: bytes) -> list[Item]:
        self._buf += data
        self._held = 0
        out: list[Item] = []
        while True:
            if self._type is None:
                if not self._find_descriptor(out):
                    break
            elif not self._streaming:
                if len(self._buf) < self._size:
                    break
                out.append(SingleReply(self._type, bytes(self._buf[: self._size]), self._offset))
                self._consume(self._size)
                self._type = None
            else:
                self._stream(out)
                break
        return out

    def copy(self) -> Self:
        """An independent copy of the decoder in its present state."""
        other = copy.copy(self)
        other._buf = bytearray(self._buf)
        return other

    def hold(self, data: bytes) -> int | None:
        """Keep ``data`` undecoded when the capsule stream, with it, goes on inside a turn:
        whole capsules (and part of one more) with their sync nibbles, no new-scan flag, each
        starting further round than the one before, from the cached capsule on. Decoding
        them later gives the same samples (their checksums are left to then), and no turn
        starts in the samples they let out (a capsule's samples run to its successor's start
        angle, and the cached capsule's first sample does not begin one either). Returns how
        many samples could be decoded now, or None when ``data`` must be fed (nothing is
        kept)."""
        kind = self._type
        prev = self._prev
        if (
            not self._streaming or kind is None or kind == ANS_NODE or prev is None
            or self._in_resync
        ):  # fmt: skip
            return None
        buf = bytes(self._buf) + data if self._buf else data
        size = self._size
        k = len(buf) // size
        done = self._held  # whole capsules checked by earlier holds (none after a feed)
        if k > done:
            lo, stop = done * size, k * size
            if buf[lo:stop:size].translate(_SYNC_A).lstrip(b"\0"):
                return None
            if buf[lo + 1 : stop : size].translate(_SYNC_5).lstrip(b"\0"):
                return None
            at = START_AT.get(kind, 2)
            if done:
                last = self._held_angle
            else:
                last = int(prev[at]) | (int(prev[at + 1]) << 8)
                if self._last_angle - (last & 0x7FFF) / 64.0 > 180.0:
                    return None  # the cached capsule begins a turn (``_wraps``)
            for a, b in zip(
                buf[lo + at : stop : size], buf[lo + at + 1 : stop : size], strict=True
            ):
                angle = a | (b << 8)  # bit 15, the new-scan flag, makes it "not further"
                if angle <= last or angle >= 0x8000:
                    return None
                last = angle
            self._held, self._held_angle = k, last
        self._buf[:] = buf
        return k * CAPSULE_SAMPLES[kind]

    def _consume(self, n: int) -> None:
        del self._buf[:n]
        self._offset += n

    def _skip(self, out: list[Item], reason: str, n: int) -> None:
        """Drop ``n`` bytes; one report per resync, however many drops it takes."""
        if not self._in_resync:
            out.append(Skipped(reason, n, self._offset))
            self._in_resync = True
        self.resync_bytes += n
        self._consume(n)

    def _find_descriptor(self, out: list[Item]) -> bool:
        buf = self._buf
        while True:
            i = buf.find(b"\xa5\x5a")
            if i < 0:
                keep = 1 if buf.endswith(b"\xa5") else 0
                if len(buf) - keep:
                    out.append(Skipped("sync", len(buf) - keep, self._offset))
                    self._consume(len(buf) - keep)
                return False
            if i:
                out.append(Skipped("sync", i, self._offset))
                self._consume(i)
            if len(buf) < DESCRIPTOR_SIZE:
                return False
            d = parse_descriptor(bytes(buf[:DESCRIPTOR_SIZE]))
            if not descriptor_plausible(d):
                out.append(Skipped("descriptor", 2, self._offset))
                self._consume(2)
                continue
            self._consume(DESCRIPTOR_SIZE)
            self._type, self._size, self._streaming = d.answer_type, d.size, d.streaming
            if d.streaming:
                out.append(StreamStarted(d.answer_type, self._offset - DESCRIPTOR_SIZE))
            return True

    def _stream(self, out: list[Item]) -> None:
        if self._type == ANS_NODE:
            self._nodes(out)
        else:
            self._capsules(out)

    def _nodes(self, out: list[Item]) -> None:
        while True:
            buf = self._buf
            if self._resyncing:
                need = 5 * RESYNC_NODES
                if len(buf) < need:
                    return
                arr = np.frombuffer(bytes(buf), dtype=np.uint8)
                found = None
                for o in range(len(arr) - need + 1):
                    if _node_ok(arr[o : o + need].reshape(RESYNC_NODES, 5)).all():
                        found = o
                        break
                if found is None:
                    self._skip(out, "node", len(arr) - need + 1)
                    return
                if found:
                    self._skip(out, "node", found)
                self._resyncing = False
            n = len(buf) // 5
            if n == 0:
                return
            data = bytes(memoryview(buf)[: n * 5])
            good = _good_nodes(data, n)
            if good:
                out.append(_decode_node_bytes(data, good, self.quality))
                self._consume(good * 5)
                self._in_resync = False
            if good == n:
                return
            self._skip(out, "node", 1)
            self._resyncing = True

    def _capsules(self, out: list[Item]) -> None:
        size = self._size
        while len(self._buf) >= size:
            n = len(self._buf) // size
            data = bytes(self._buf[: n * size])
            rows = np.frombuffer(data, dtype=np.uint8).reshape(n, size)
            if _native is not None:
                good = _native.capsule_check(data, size)
            else:
                good = capsule_checksum_ok(rows).tobytes().find(b"\0")
                if good < 0:
                    good = n
            if good:
                self._emit_capsules(rows[:good], out)
                self._consume(good * size)
                self._in_resync = False
            if good == n:
                return
            self._resync_capsule(out)

    def _resync_capsule(self, out: list[Item]) -> None:
        """Drop bytes up to the next position where a whole capsule checks (or the buffer end)."""
        size = self._size
        arr = np.frombuffer(bytes(self._buf), dtype=np.uint8)
        cand = np.flatnonzero(((arr[1:-1] >> 4) == 0xA) & ((arr[2:] >> 4) == 0x5)) + 1
        for c in cand:
            if c + size > arr.size:
                cut = int(c)
                break
            if capsule_checksum_ok(arr[c : c + size][None, :])[0]:
                cut = int(c)
                break
        else:
            cut = max(1, arr.size - 1)
        self._skip(out, "checksum", cut)
        # the capsule after a lost one cannot finish the cached capsule: its span is unknown
        self._prev = None

    def _emit_capsules(self, rows: np.ndarray, out: list[Item]) -> None:
        if self._prev is not None:
            rows = np.concatenate([self._prev[None, :], rows])
        kind = self._type
        assert kind is not None  # capsules are decoded inside a stream, after its descriptor
        omega, new_scan = _capsule_start(rows, START_AT.get(kind, 2))
        # a capsule flagged "new scan" restarts decoding: the cached one before it is dropped
        flagged = new_scan.tobytes().find(b"\1")
        if flagged > 0 or (flagged == 0 and (self._prev is None or new_scan[1:].any())):
            first = int(np.flatnonzero(new_scan)[-1])
            rows, omega = rows[first:], omega[first:]
        self._prev = rows[-1].copy()
        if rows.shape[0] < 2:
            return
        delta = (omega[1:] - omega[:-1]) % 360.0
        # a capsule whose successor was lost spans two capsules' angles: not decodable
        ref = self._prev_delta if self._prev_delta is not None else float(delta.min())
        keep = delta <= 1.8 * ref + 1e-9
        cur, nxt = rows[:-1], rows[1:]
        if not keep.all():
            out.append(Skipped("gap", int((~keep).sum()) * self._size, self._offset))
            if not keep.any():
                return
            cur, nxt, delta, omega = cur[keep], nxt[keep], delta[keep], omega[:-1][keep]
        self._prev_delta = float(delta[-1])
        omega = omega[: cur.shape[0]]
        if _native is not None:
            n = cur.size // self._size * CAPSULE_SAMPLES[kind]
            angles, dist = np.empty(n), np.empty(n, np.int64)
            quality = np.empty(n, np.int64) if self.quality and kind == ANS_ULTRA_DENSE else None
            low, high = _OFFSETS.get(kind, (0.0, 0.0))
            found, self._last_angle = _native.capsules(
                kind, cur, nxt, omega, delta, low, high, self._last_angle, _ULTRA_OFFSET,
                angles, dist, quality,
            )  # fmt: skip
            starts = np.array(found, dtype=np.intp) if found else _NO_STARTS
            out.append(Samples(angles, dist, quality, starts))
            return
        nxt_first = nxt[:, 4:8]
        # delta is in [0, 360) already: these are the interpolated angles _decode_capsules
        # would compute, made once for it and for the turn starts
        raw = omega[:, None] + delta[:, None] * _FRACTIONS[CAPSULE_SAMPLES[kind]][None, :]
        angles, dist = _decode_capsules(kind, cur, nxt_first, omega, delta, raw)
        angles = angles.ravel()
        # a turn starts where the interpolated angle passes 0 (as the SDK's sync flag): the
        # per-sample offsets (express, ultra) would scatter the samples back and forth there
        if kind in (ANS_CAPSULE, ANS_ULTRA):
            raw = wrap_rows(raw, omega, delta, 0.0, 0.0).ravel()
        else:
            raw = angles
        starts = _wraps(raw, self._last_angle)
        self._last_angle = float(raw[-1])
        quality = None
        if self.quality and self._type == ANS_ULTRA_DENSE:  # the only capsule that has it
            quality = ultra_dense_decode(ultra_dense_words(cur[:, 10:170]))[1].ravel()
        out.append(Samples(angles, dist.ravel(), quality, starts))


def _wraps(angles: np.ndarray, last: float) -> np.ndarray:
    """Indices where the angle falls back by more than half a turn (a new revolution): one
    comparison, the few hits found on its bytes."""
    back = ((angles[1:] - angles[:-1]) < -180.0).tobytes()
    found = [0] if last - angles[0] > 180.0 else []
    at = back.find(b"\1")
    while at >= 0:
        found.append(at + 1)
        at = back.find(b"\1", at + 1)
    return np.array(found, dtype=np.intp) if found else _NO_STARTS
