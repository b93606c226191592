"""LDROBOT LD06 / LD19 / STL-19P / STL-27L / LD08 (= ROBOTIS LDS-02): codec and adapter, sans-I/O.

Wire format (little-endian): a 47-byte data packet ``54 2C``, u16 speed (degrees per
second), u16 start angle (0.01 degree), 12 x (u16 distance mm, u8 intensity), u16 end angle,
u16 timestamp (ms, wraps at 30000), u8 CRC-8 (polynomial 0x4D, MSB first, init 0) over the
46 bytes before it. Point i lies at start + i * span / 11 (span = end - start modulo 360
degrees; computed in floating point, not in the SDK's truncating 0.01-degree integers).
Distance 0 is no return. Health packets ``54 E0 code crc`` (1 motor stalled, 2 window
blocked, 3 both) become warnings; info packets ``54 0F`` (23 bytes) become DeviceInfo.

The models stream on their own once the motor is stable (the PWM wire sets the speed; a
host that leaves it unconnected gets the default). The bidirectional class (STL-19P here)
also takes 8-byte commands ``54 id 04 u32 crc``: A0 start, A1 stop; the adapter sends them
to the models that take them and nothing to the others.

The packet timestamp feeds the revolution assembler's device clock (``clock_modulus``
30000); it is taken as the time of the packet's first sample.

The LD08 (LDS-02) measures from a point beside its turning axis; its points are moved onto
the axis as ROBOTIS' driver does (``ld08_correct``): with the packet's distance d (mm),
x = d + 5.9 and y = 0.11923 d - 20.14; the range is sqrt(x^2 + y^2) and the clockwise angle
falls by atan(y / x) (-0.4 degrees at the 160 mm minimum, +5.6 at 1 m, +6.7 at 8 m).
"""

from __future__ import annotations

import struct

import numpy as np

from ranger_driver.devices import accel
from ranger_driver.devices.events import DeviceInfo, DeviceWarning
from ranger_driver.devices.spinning import (
    Decoded,
    LidarModel,
    PacketFramer,
    SpinningAdapter,
    module_functions,
)

HEADER = 0x54
DATA = 0x2C
HEALTH = 0xE0
INFO = 0x0F
SIZE = 47
POINTS = 12
INFO_SIZE = 23
CLOCK_MODULUS = 30000

MODELS: dict[str, LidarModel] = {
    m.name: m
    for m in (
        LidarModel("LD06", 230400, 4500.0, 10.0, 20, 12000),
        LidarModel("LD19", 230400, 4500.0, 10.0, 20, 12000),
        LidarModel("STL-19P", 230400, 5000.0, 10.0, 30, 12000, commands=True),
        LidarModel("STL-27L", 921600, 21600.0, 10.0, 30, 25000),
        LidarModel("LD08", 115200, 2300.0, 5.0, 160, 8000, aliases=("LDS-02", "LDS02")),
    )
}

HEALTH_CODES = {1: "motor stalled", 2: "window blocked", 3: "motor stalled and window blocked"}


def _crc_table() -> np.ndarray:
    table = np.zeros(256, dtype=np.uint8)
    for i in range(256):
        c = i
        for _ in range(8):
            c = ((c << 1) ^ 0x4D) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table[i] = c
    return table


CRC_TABLE = _crc_table()
_CRC_LIST = CRC_TABLE.tolist()


def crc8(data: bytes) -> int:
    """CRC-8 of ``data`` (polynomial 0x4D, MSB first, init 0, no final XOR)."""
    c = 0
    for b in data:
        c = _CRC_LIST[c ^ b]
    return c


def _position_tables(n: int) -> np.ndarray:
    """``T[i, v]``: the CRC of an ``n``-byte message that is ``v`` at byte ``i`` and 0
    elsewhere. With init 0 and no final XOR the CRC is linear, so the CRC of any message is
    the XOR of its bytes' entries: one table lookup for all bytes of all packets at once."""
    table = np.zeros((n, 256), dtype=np.uint8)
    for v in range(256):
        c = _CRC_LIST[v]
        table[n - 1, v] = c
        for i in range(n - 2, -1, -1):
            c = _CRC_LIST[c]  # one more zero byte after it
            table[i, v] = c
    return table


#: the position tables flattened, with the CRC byte itself as a 47th position whose entry
#: is the byte: the XOR over a whole good packet is then 0
_FLAT = np.append(_position_tables(SIZE - 1), np.arange(256, dtype=np.uint8)).reshape(-1)
_BASE = (np.arange(SIZE) * 256).astype(np.intp)


def crc8_rows(rows: np.ndarray, n: int = SIZE - 1) -> np.ndarray:
    """CRC-8 of the first ``n`` bytes of every row, all rows at once."""
    if n != SIZE - 1:
        c = np.zeros(rows.shape[0], dtype=np.uint8)
        for col in range(n):
            c = CRC_TABLE[c ^ rows[:, col]]
        return c
    return np.bitwise_xor.reduce(_FLAT[rows[:, :n] + _BASE[:n]], axis=1)


def command(cmd_id: int, value: int = 0) -> bytes:
    """An 8-byte command ``54 id 04 u32 crc`` (A0 start, A1 stop, A2 speed in deg/s)."""
    body = struct.pack("<BBBI", HEADER, cmd_id, 4, value)
    return body + bytes([crc8(body)])


START = command(0xA0)
STOP = command(0xA1)


def encode_packet(
    speed: int, start: int, end: int, distances, intensities, timestamp: int
) -> bytes:
    """One data packet: speed deg/s, start/end angle in 0.01 degree, 12 distances (mm) and
    intensities, timestamp ms (already wrapped)."""
    rows = encode_packets([speed], [start], [end], [distances], [intensities], [timestamp])
    return rows[0].tobytes()


def encode_packets(speed, start, end, distances, intensities, timestamp) -> np.ndarray:
    """Many data packets at once: per-packet arrays (k) and (k, 12) arrays -> (k, 47) bytes."""
    k = len(speed)
    rows = np.zeros((k, SIZE), dtype=np.uint8)
    rows[:, 0], rows[:, 1] = HEADER, DATA

    def put16(col: int, v) -> None:
        v = np.asarray(v, dtype=np.int64)
        rows[:, col], rows[:, col + 1] = v & 0xFF, (v >> 8) & 0xFF

    put16(2, speed)
    put16(4, start)
    d = np.asarray(distances, dtype=np.int64)
    pts = rows[:, 6:42].reshape(k, POINTS, 3)
    pts[:, :, 0], pts[:, :, 1] = d & 0xFF, (d >> 8) & 0xFF
    pts[:, :, 2] = np.asarray(intensities, dtype=np.int64) & 0xFF
    put16(42, end)
    put16(44, timestamp)
    rows[:, SIZE - 1] = crc8_rows(rows, SIZE - 1)
    return rows


def encode_health(code: int) -> bytes:
    body = bytes([HEADER, HEALTH, code])
    return body + bytes([crc8(body)])


def encode_info(speed: int, product: int, sn: int, hw: int, fw: int) -> bytes:
    body = struct.pack("<BBHHQII", HEADER, INFO, speed, product, sn, hw, fw)
    return body + bytes([crc8(body)])


#: the compiled check and decode (``devices/_lidarfast.c``), or None: the numpy paths
_native = accel.load("ranger_driver.devices._lidarfast", "ldlidar_check", "ldlidar_decode")


def check_rows(rows: np.ndarray) -> np.ndarray:
    """Whether each row (k x 47 bytes) carries its CRC: the XOR of every byte's position
    table entry, the CRC byte's own included, is 0 (the compiled kernel: the CRC itself)."""
    if _native is not None and rows.flags.c_contiguous:
        return np.frombuffer(_native.ldlidar_check(rows), np.bool_)
    return np.bitwise_xor.reduce(_FLAT[rows + _BASE], axis=1) == 0


def _other(buf: bytes, p: int) -> tuple[int, object] | None:
    """Health and info packets between the data packets."""
    kind = buf[p + 1]
    size = 4 if kind == HEALTH else INFO_SIZE if kind == INFO else 0
    if not size:
        return 0, None
    if len(buf) - p < size:
        return None
    packet = buf[p : p + size]
    if crc8(packet[:-1]) != packet[-1]:
        return 0, None
    if kind == HEALTH:
        code = packet[2]
        what = HEALTH_CODES.get(code, f"error code {code}")
        return size, DeviceWarning(f"lidar health: {what}")
    speed, product, sn, hw, fw = struct.unpack_from("<HHQII", packet, 2)
    fields = {
        "product": str(product),
        "serial": f"{sn:016X}",
        "hardware": f"{hw:08X}",
        "firmware": f"{fw:08X}",
    }
    return size, DeviceInfo(fields, kind="info")


#: a data packet as a record: the fields are views of the rows, no byte shuffling
PACKET = np.dtype(
    [
        ("head", "u1", 2),
        ("speed", "<u2"),
        ("start", "<u2"),
        ("points", [("distance", "<u2"), ("intensity", "u1")], POINTS),
        ("end", "<u2"),
        ("timestamp", "<u2"),
        ("crc", "u1"),
    ]
)
_STEPS = np.arange(POINTS, dtype=np.float64)


def decode_rows(rows: np.ndarray) -> Decoded:
    """Data packets (k x 47 bytes, checked) -> their 12 k samples in order."""
    if _native is not None and rows.flags.c_contiguous:
        return _decode_native(rows, None, None)
    return _decode_numpy(rows)


def _decode_native(rows: np.ndarray, shift: np.ndarray | None, range_mm: np.ndarray | None):
    """``decode_rows`` by the compiled kernel, in one call: the same arrays to the bit
    (``shift``/``range_mm``: the LD08's correction tables applied, or None)."""
    k = rows.shape[0]
    angles, steps = np.empty(k * POINTS), np.empty(k)
    values, quality = np.empty(k * POINTS, np.int64), np.empty(k * POINTS, np.int64)
    assert _native is not None
    speed, stamp = _native.ldlidar_decode(rows, angles, values, quality, steps, shift, range_mm)
    mean_speed = speed / k
    period = float(steps.sum()) / k / 100.0 / mean_speed if speed > 0 else 0.0
    return Decoded(angles, values, quality, None, period, mean_speed / 360.0, stamp)


def _decode_numpy(rows: np.ndarray) -> Decoded:
    """``decode_rows`` in numpy (the pure path)."""
    k = rows.shape[0]
    packets = rows.view(PACKET)[:, 0]
    start = packets["start"]
    points = packets["points"]
    step = np.remainder(np.subtract(packets["end"], start, dtype=np.float64), 36000.0)
    step /= POINTS - 1
    angles = step[:, None] * _STEPS
    angles += start[:, None]
    angles /= 100.0
    speed = sum(packets["speed"].tolist())
    mean_speed = speed / k
    period = float(step.sum()) / k / 100.0 / mean_speed if speed > 0 else 0.0
    return Decoded(
        angles.reshape(-1),
        points["distance"].astype(np.int64).reshape(-1),
        points["intensity"].astype(np.int64).reshape(-1),
        None,
        period,
        mean_speed / 360.0,
        int(packets["timestamp"][0]),
    )


def _ld08_exact(dist_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x = np.asarray(dist_mm, dtype=np.float64) + 5.9
    y = np.asarray(dist_mm, dtype=np.float64) * 0.11923 - 20.14
    return np.hypot(x, y), np.degrees(np.arctan(y / x))


_LD08_RANGE, _LD08_SHIFT = _ld08_exact(np.arange(1 << 16))  # every u16 distance
_LD08_RANGE_MM = np.rint(_LD08_RANGE).astype(np.int64)
#: what the correction applies per distance: no return (0) keeps its angle and stays 0, so
#: one lookup each, no mask
_LD08_APPLIED_SHIFT = np.where(np.arange(1 << 16) > 0, _LD08_SHIFT, 0.0)
_LD08_APPLIED_RANGE = np.where(np.arange(1 << 16) > 0, _LD08_RANGE_MM, 0)


def ld08_correct(angles_cw: np.ndarray, dist_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """LD08 points moved onto the turning axis: (clockwise degrees, mm); no return stays 0."""
    d = np.asarray(dist_mm, dtype=np.int64)
    return np.asarray(angles_cw) - _LD08_APPLIED_SHIFT.take(d), _LD08_APPLIED_RANGE.take(d)


def ld08_raw_distance(range_mm: np.ndarray) -> np.ndarray:
    """The packet distance an LD08 sends for a point ``range_mm`` from its axis (the inverse
    of ``ld08_correct``'s range, to the nearest mm; 0 stays 0)."""
    r = np.asarray(range_mm, dtype=np.float64)
    hi = np.clip(np.searchsorted(_LD08_RANGE, r), 1, _LD08_RANGE.size - 1)
    lo = hi - 1
    d = np.where(np.abs(_LD08_RANGE[lo] - r) <= np.abs(_LD08_RANGE[hi] - r), lo, hi)
    return np.where(r > 0, np.maximum(d, 1), 0)


def ld08_shift(dist_mm: np.ndarray) -> np.ndarray:
    """Degrees the LD08 correction takes off a clockwise angle, per packet distance."""
    return _LD08_SHIFT[np.asarray(dist_mm, dtype=np.int64)]


class LdLidarAdapter(SpinningAdapter):
    """LDROBOT family adapter: 47-byte packets, CRC-8, packet timestamps as device clock."""

    name = "ldlidar"
    family = "ldlidar"
    MODELS = MODELS
    start_command = START
    stop_command = STOP

    def make_framer(self) -> PacketFramer:
        return PacketFramer(SIZE, HEADER, bytes([DATA]), check_rows, other=_other)

    clock_modulus = CLOCK_MODULUS

    def decode(self, rows: np.ndarray) -> Decoded:
        ld08 = self.model.name == "LD08"
        if _native is not None and rows.flags.c_contiguous:
            tables = (_LD08_APPLIED_SHIFT, _LD08_APPLIED_RANGE) if ld08 else (None, None)
            return _decode_native(rows, *tables)
        d = decode_rows(rows)
        if ld08:
            angles, values = ld08_correct(d.angles, d.values)
            return Decoded(angles, values, *d[2:])
        return d


settings_from, create, default_baud = module_functions(LdLidarAdapter)
