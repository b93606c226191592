"""Clients written from the protocol notes (rotating-lidars.md), not from this project's
decoders, against the fakes on a pty: what a user's own script would do with a unit.

Each client speaks the bytes the notes describe (requests, descriptors, packet layouts,
checks) with plain Python per byte, so a fake that only agreed with this project's own
decoders would fail here:

- RPLIDAR A1: STOP, flush, GET_INFO, GET_HEALTH, SCAN (5-byte nodes, the S / not-S and C
  bits, q6 angle, q2 distance), then legacy EXPRESS_SCAN (84-byte capsules, split XOR
  checksum, start angle with the S bit);
- YDLIDAR X4: SCAN, the ``A5 5A 05 00 00 40 81`` descriptor, ``AA 55`` packets with the
  16-bit XOR check, zero packets;
- LDROBOT LD06: 47-byte ``54 2C`` packets with a bitwise CRC-8 (0x4D);
- Neato XV-11: 22-byte ``FA`` packets with the fold checksum, indices in turn.
"""

from __future__ import annotations

import time

import serial

WAIT = 20.0  # s: generous, the machine may be loaded; every wait ends on its condition


def read_exact(port: serial.Serial, n: int) -> bytes:
    out = b""
    deadline = time.monotonic() + WAIT
    while len(out) < n and time.monotonic() < deadline:
        out += port.read(n - len(out))
    assert len(out) == n, f"wanted {n} bytes, got {len(out)}"
    return out


def read_until(port: serial.Serial, enough) -> bytes:
    """Bytes until ``enough(data)`` says so (or the generous deadline: an assertion)."""
    data = b""
    deadline = time.monotonic() + WAIT
    while not enough(data):
        assert time.monotonic() < deadline, f"condition not met after {len(data)} bytes"
        data += port.read(4096)
    return data


def xor(data: bytes) -> int:
    x = 0
    for b in data:
        x ^= b
    return x


# --- RPLIDAR --------------------------------------------------------------------------------


def rp_descriptor(port: serial.Serial) -> tuple[int, int, int]:
    """Skip to ``A5 5A`` as the SDK does (stream bytes still in flight after a STOP), then
    the descriptor: (size, mode, answer type)."""
    window = b""
    deadline = time.monotonic() + WAIT
    while window != b"\xa5\x5a":
        assert time.monotonic() < deadline, "no descriptor"
        window = (window + port.read(1))[-2:]
    d = read_exact(port, 5)
    word = int.from_bytes(d[:4], "little")
    return word & 0x3FFFFFFF, word >> 30, d[4]


def test_rplidar_client_from_the_notes(fakes):
    fake = fakes.start("rplidar", "--model", "A1", "--running", "Standard")
    with serial.Serial(fake.path, 115200, timeout=0.2) as port:
        read_until(port, lambda d: len(d) > 0)  # a stream an earlier program left running
        port.write(b"\xa5\x25")  # STOP: it must end
        deadline = time.monotonic() + WAIT
        while port.read(4096):  # quiet once the STOP took effect
            assert time.monotonic() < deadline
        port.reset_input_buffer()
        port.write(b"\xa5\x50")  # GET_INFO
        assert rp_descriptor(port) == (20, 0, 0x04)
        info = read_exact(port, 20)
        assert info[0] == 0x18 and (info[2], info[1]) == (1, 29)  # A1M8, firmware 1.29
        port.write(b"\xa5\x52")  # GET_HEALTH
        assert rp_descriptor(port) == (3, 0, 0x06)
        assert read_exact(port, 3) == b"\0\0\0"

        port.write(b"\xa5\x20")  # SCAN
        assert rp_descriptor(port) == (5, 1, 0x81)
        nodes = read_exact(port, 5 * 1000)
        revs: list[list[tuple[float, float]]] = []
        for i in range(0, len(nodes), 5):
            b0, b1, b2, b3, b4 = nodes[i : i + 5]
            s, not_s = b0 & 1, (b0 >> 1) & 1
            assert s != not_s and b1 & 1, nodes[i : i + 5].hex(" ")
            if s:
                revs.append([])
            if revs:
                revs[-1].append((((b1 >> 1) | (b2 << 7)) / 64.0, (b3 | (b4 << 8)) / 4.0))
        full = revs[1:-1]
        assert full, "two start flags in 1000 nodes"
        for rev in full:  # 1970 samples/s at 5.5 Hz, angles rising through the turn
            assert 300 < len(rev) < 420
            angles = [a for a, _ in rev]
            assert angles == sorted(angles) and angles[0] < 2 and angles[-1] > 358
            assert sum(1 for _, d in rev if 150 <= d <= 12000) > 0.8 * len(rev)

        port.write(b"\xa5\x25")
        time.sleep(0.01)  # the notes: at least 1 ms after STOP before the next request
        port.write(bytes.fromhex("A5 82 05 00 00 00 00 00 22"))  # legacy EXPRESS_SCAN
        assert rp_descriptor(port) == (84, 1, 0x82)  # nodes in flight before it are skipped
        data = read_exact(port, 84 * 30)
        caps = [data[i : i + 84] for i in range(0, 84 * 30, 84)]
        starts = []
        for cap in caps:
            assert cap[0] >> 4 == 0xA and cap[1] >> 4 == 0x5
            assert xor(cap[2:]) == (cap[0] & 0xF) | ((cap[1] & 0xF) << 4)
            starts.append(((cap[2] | (cap[3] << 8)) & 0x7FFF) / 64.0)
        steps = [(b - a) % 360 for a, b in zip(starts, starts[1:], strict=False)]
        # 32 samples a capsule at 254 us and 5.5 Hz: about 16 degrees between starts
        assert all(10 < s < 22 for s in steps), steps
        dist = [
            (int.from_bytes(c[4 + 5 * k : 6 + 5 * k], "little") >> 2)
            for c in caps
            for k in range(16)
        ]
        assert sum(1 for d in dist if 150 <= d <= 12000) > 0.8 * len(dist)
        port.write(b"\xa5\x25")


# --- YDLIDAR --------------------------------------------------------------------------------


def test_ydlidar_client_from_the_notes(fakes):
    fake = fakes.start("ydlidar", "--model", "X4")
    with serial.Serial(fake.path, 128000, timeout=0.2) as port:
        port.write(b"\xa5\x65")  # STOP
        port.reset_input_buffer()
        port.write(b"\xa5\x60")  # SCAN
        data = read_until(port, lambda d: len(d) > 8000)
        i = data.find(bytes.fromhex("A5 5A 05 00 00 40 81"))
        assert i >= 0
        pos, zero, packets = i + 7, 0, 0
        while pos + 10 <= len(data):
            assert data[pos : pos + 2] == b"\xaa\x55", data[pos : pos + 12].hex(" ")
            ct, lsn = data[pos + 2], data[pos + 3]
            fsa, lsa, cs = (
                int.from_bytes(data[pos + k : pos + k + 2], "little") for k in (4, 6, 8)
            )
            end = pos + 10 + 2 * lsn
            if end > len(data):
                break
            x = 0x55AA ^ fsa ^ lsa ^ (lsn << 8 | ct)
            for k in range(lsn):
                x ^= int.from_bytes(data[pos + 10 + 2 * k : pos + 12 + 2 * k], "little")
            assert x == cs and fsa & 1 and lsa & 1
            zero += ct & 1
            packets += 1
            pos = end
        assert packets > 50 and zero >= 1


# --- LDROBOT, XV-11 ---------------------------------------------------------------------------


def crc8_bitwise(data: bytes) -> int:
    c = 0
    for b in data:
        c ^= b
        for _ in range(8):
            c = ((c << 1) ^ 0x4D) & 0xFF if c & 0x80 else (c << 1) & 0xFF
    return c


def test_ld06_client_from_the_notes(fakes):
    fake = fakes.start("ldlidar", "--model", "LD06")
    with serial.Serial(fake.path, 230400, timeout=0.2) as port:
        data = read_until(port, lambda d: len(d) > 47 * 120)
    i = data.find(b"\x54\x2c")
    packets = [data[k : k + 47] for k in range(i, len(data) - 46, 47)]
    ends = []
    for p in packets:
        assert p[:2] == b"\x54\x2c" and crc8_bitwise(p[:46]) == p[46]
        speed = int.from_bytes(p[2:4], "little")
        assert 3000 < speed < 4200  # about 3600 deg/s: 10 Hz
        start, end = int.from_bytes(p[4:6], "little"), int.from_bytes(p[42:44], "little")
        span = (end - start) % 36000
        assert 600 < span < 1200  # 11 steps of 0.8 degree (4500/s at 10 Hz), in 0.01 deg
        ends.append((start, end))
    for (_, e), (s, _) in zip(ends, ends[1:], strict=False):
        assert 0 < (s - e) % 36000 < 200  # the next packet goes on where this one ended


def xv11_fold(packet: bytes) -> int:
    c = 0
    for k in range(10):
        c = (c << 1) + (packet[2 * k] | (packet[2 * k + 1] << 8))
    return ((c & 0x7FFF) + (c >> 15)) & 0x7FFF


def test_xv11_client_from_the_notes(fakes):
    fake = fakes.start("xv11")
    with serial.Serial(fake.path, 115200, timeout=0.2) as port:
        data = read_until(port, lambda d: len(d) > 22 * 200)
    i = data.find(b"\xfa")
    while not (
        0xA0 <= data[i + 1] <= 0xF9
        and xv11_fold(data[i : i + 22]) == int.from_bytes(data[i + 20 : i + 22], "little")
    ):
        i = data.find(b"\xfa", i + 1)
    index = None
    for k in range(i, len(data) - 21, 22):
        p = data[k : k + 22]
        assert p[0] == 0xFA and xv11_fold(p) == int.from_bytes(p[20:22], "little")
        if index is not None:
            assert p[1] == 0xA0 + (index - 0xA0 + 1) % 90  # the next 4 degrees
        index = p[1]
        rpm = int.from_bytes(p[2:4], "little") / 64.0
        assert 250 < rpm < 350
