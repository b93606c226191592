"""YDLIDAR wire protocol (X2, X4, G4, TG15/TG30): commands, replies, AA 55 scan packets.

Pure encoders and an incremental decoder (``PacketDecoder``); no clock, no port.

Commands are two bytes ``A5 cmd`` with no checksum. Replies to commands
start with the RPLIDAR-style descriptor (``devices.rplidar.protocol.parse_descriptor``):
device info (20 B), health (3 B); the scan reply's descriptor
``A5 5A 05 00 00 40 81`` is followed by scan packets:

    AA 55 | CT | LSN | FSA u16 | LSA u16 | CS u16 | LSN samples

CT bit 0 marks the zero packet (first of a revolution, LSN 1, CT>>1 = the
last revolution's frequency in 0.1 Hz). FSA/LSA carry a check bit (bit 0)
and the angle in 1/64 degree above it. Samples are u16 (mm = S/4 for the
triangulation models: quarter millimetres, kept as such, not floored to S >> 2,
as the X4 development manual's "Distance = Si / 4" and YDLIDAR's SDK
(``YDlidarDriver.cpp`` parsePoints: the correction from ``d / 4.0``;
``CYdLidar.cpp``: range ``distance / 4000.f`` metres) do; S for TOF) or, with
intensity, u8 + u16 whose low 2 bits are flags or intensity bits (the SDK
masks them: ``d & 0xFFFC``). CS is the XOR
of the header and every sample as 16-bit little-endian words, so any
corruption of one byte changes it. A timestamp packet ``AA 66 cs u32 ms
reserved`` (cs = XOR of the other seven bytes) may precede a scan packet.
"""

from __future__ import annotations

import copy
import struct
from dataclasses import dataclass
from itertools import accumulate
from typing import Self

import numpy as np

from ranger_driver.devices import accel
from ranger_driver.devices.angles import wrap360
from ranger_driver.devices.rplidar.protocol import (
    DESCRIPTOR_SIZE,
    Descriptor,
    encode_descriptor,
    parse_descriptor,
)

CMD_SCAN = 0x60
CMD_FORCE_SCAN = 0x61
CMD_STOP = 0x65
CMD_FORCE_STOP = 0x00
CMD_RESET = 0x80
CMD_INFO = 0x90
CMD_HEALTH = 0x92  # the SDK's opcode
CMD_HEALTH_MANUAL = 0x91  # the opcode the X4/G4 manuals give
CMD_GET_FREQUENCY = 0x0D

ANS_INFO = 0x04
ANS_HEALTH = 0x06
ANS_SCAN = 0x81

HEADER = b"\xaa\x55"
TIME_HEADER = b"\xaa\x66"
HEADER_SIZE = 10
TIME_PACKET_SIZE = 8
MAX_LSN = 80  # G4 sends up to 80 samples; X4 up to 40
SCAN_DESCRIPTOR = encode_descriptor(5, ANS_SCAN, streaming=True)

# Triangulation angle correction constants (the SDK's): offset 21.8 mm, focal 155.3 mm
_TRI_B = 21.8
_TRI_F = 155.3


class YdlidarFormatError(ValueError):
    """A reply payload that does not have the layout its answer type requires."""


def command(cmd: int) -> bytes:
    return bytes((0xA5, cmd))


@dataclass(frozen=True, slots=True)
class Info:
    model: int
    firmware: int  # u16 as sent; see firmware_text
    hardware: int
    serial: bytes

    @property
    def firmware_text(self) -> str:
        # The SDK prints the high byte as the major number (the manual says the low byte).
        return f"{self.firmware >> 8}.{self.firmware & 0xFF}"


def encode_info(info: Info) -> bytes:
    return struct.pack("<BHB", info.model, info.firmware, info.hardware) + info.serial


def decode_info(payload: bytes) -> Info:
    if len(payload) != 20:
        raise YdlidarFormatError(f"device info reply: {len(payload)} bytes, expected 20")
    model, fw, hw = struct.unpack_from("<BHB", payload)
    return Info(model, fw, hw, bytes(payload[4:20]))


def encode_health(status: int, error_code: int = 0) -> bytes:
    return struct.pack("<BH", status, error_code)


def decode_health(payload: bytes) -> tuple[int, int]:
    if len(payload) != 3:
        raise YdlidarFormatError(f"health reply: {len(payload)} bytes, expected 3")
    return struct.unpack("<BH", payload)


def _correction_exact(dist_mm: np.ndarray) -> np.ndarray:
    d = np.asarray(dist_mm, dtype=np.float64)
    safe = np.where(d > 0, d, _TRI_F)
    return np.where(d > 0, np.degrees(np.arctan(_TRI_B * (_TRI_F - safe) / (_TRI_F * safe))), 0.0)


#: the correction at every sample word S of a triangulation model (S / 4 mm)
_CORRECTION_Q2 = _correction_exact(np.arange(1 << 16) / 4.0)
_HEAD = struct.Struct("<BBHH")  # CT, LSN, FSA, LSA
_HEAD_COLUMNS = np.arange(2, HEADER_SIZE)
_HEAD_CS = struct.Struct("<BBHHH")  # CT, LSN, FSA, LSA, CS
_DEGREES = ((np.arange(1 << 16) >> 1) / 64.0).tolist()  # the angle of an FSA/LSA word
#: up to this many packets a batch's headers are read in Python (fewer calls than numpy's)
_FEW_PACKETS = 16
#: packets one look at the strided bytes checks at most (a longer run takes more looks, and
#: a look never copies more than this many packets' header bytes)
_RUN_LOOKAHEAD = 64
#: translate tables: 1 where bit 0 is clear (not a zero packet) / set (an angle check bit)
_EVEN = bytes(1 - (b & 1) for b in range(256))
_ODD = bytes(b & 1 for b in range(256))
#: the compiled decode kernels (``devices/_lidarfast.c``), or None: the numpy path (``_samples``)
_native = accel.load("ranger_driver.devices._lidarfast", "ydlidar_decode", "ydlidar_walk")
_RECORD3 = np.dtype([("intensity", "u1"), ("word", "<u2")])
_POSITIONS = np.arange(256, dtype=np.float64)  # a sample's index in its packet


def triangulation_correction(dist_mm: np.ndarray) -> np.ndarray:
    """Degrees to add to a triangulation model's raw angle (0 where the distance is 0):
    atan(21.8 (155.3 - D) / (155.3 D)) with D in mm (quarter millimetres included), as
    the SDK computes it."""
    d = np.asarray(dist_mm, dtype=np.float64)
    q = d * 4.0
    if d.size and q.min() >= 0 and q.max() < _CORRECTION_Q2.size and (q == np.rint(q)).all():
        return _CORRECTION_Q2[q.astype(np.int64)]
    return _correction_exact(d)


def _angle_word(deg: float) -> int:
    return ((round(deg * 64) % (360 * 64)) << 1) | 1


def encode_packet(
    fsa_deg: float,
    lsa_deg: float,
    samples: np.ndarray,
    *,
    zero: bool = False,
    frequency: float = 0.0,
    intensity: np.ndarray | None = None,
) -> bytes:
    """One AA 55 packet; ``samples`` raw u16 words (S, not mm); ``intensity`` u8 for 3-byte mode.

    ``frequency`` (Hz) goes in CT of a zero packet.
    """
    s = np.asarray(samples, dtype=np.int64)
    ct = ((round(frequency * 10) & 0x7F) << 1 | 1) if zero else 0
    fsa, lsa = _angle_word(fsa_deg), _angle_word(lsa_deg)
    lsn = s.size
    cs = 0x55AA ^ fsa ^ lsa ^ ((lsn << 8) | ct)
    if intensity is None:
        body = s.astype("<u2").tobytes()
        if lsn:
            cs ^= int(np.bitwise_xor.reduce(s & 0xFFFF))
    else:
        inten = np.asarray(intensity, dtype=np.int64) & 0xFF
        rec = np.empty((lsn, 3), dtype=np.uint8)
        rec[:, 0] = inten
        rec[:, 1] = s & 0xFF
        rec[:, 2] = (s >> 8) & 0xFF
        body = rec.tobytes()
        if lsn:
            cs ^= int(np.bitwise_xor.reduce(inten)) ^ int(np.bitwise_xor.reduce(s & 0xFFFF))
    return HEADER + struct.pack("<BBHHH", ct, lsn, fsa, lsa, cs) + body


def encode_time_packet(ms: int) -> bytes:
    body = struct.pack("<IB", ms & 0xFFFFFFFF, 0)
    cs = 0
    for b in TIME_HEADER + body:
        cs ^= b
    return TIME_HEADER + bytes((cs,)) + body


@dataclass(frozen=True, slots=True, eq=False)
class Packets:
    """Decoded samples of consecutive scan packets, in measurement order.

    ``angles`` degrees clockwise (corrected when the decoder was asked to), ``values``
    raw distance units (quarter mm or mm as the model sends), ``intensity`` or None;
    ``starts``: sample indices of zero packets; ``frequencies``: Hz of each zero
    packet; ``device_time``: the AA 66 time in ms that preceded the first packet, if any.
    """

    angles: np.ndarray
    values: np.ndarray
    intensity: np.ndarray | None
    starts: np.ndarray
    frequencies: tuple[float, ...]
    device_time: int | None = None
    packets: int = 0


@dataclass(frozen=True, slots=True)
class Reply:
    descriptor: Descriptor
    payload: bytes
    offset: int


@dataclass(frozen=True, slots=True)
class Skipped:
    """Bytes dropped: ``sync`` (no header, or one whose sample count or angle check bits
    are impossible), ``checksum`` (a packet that fails its check, and what was skipped to
    the next header), ``timestamp`` (AA 66 with a bad check)."""

    reason: str
    count: int
    offset: int


Item = Reply | Packets | Skipped


class PacketDecoder:
    """Bytes -> command replies, scan packets and skipped-byte reports.

    ``sample_bytes`` 2 or 3 (with intensity); ``tof``: distances in mm instead of
    quarter mm — the decoder reports raw words either way (``values`` = S, quarter
    mm for triangulation, mm for TOF; with intensity the word's 2 flag bits cleared)
    and applies ``correct`` (the triangulation angle fix, from S / 4 mm).
    ``expect_reply(sizes)`` arms it for a command reply: the next ``A5 5A``
    descriptor is taken as one, with its payload.
    """

    def __init__(self, *, sample_bytes: int = 2, tof: bool = False, correct: bool = True) -> None:
        if sample_bytes not in (2, 3):
            raise ValueError("sample_bytes: 2 or 3")
        self.sample_bytes = sample_bytes
        self.tof = tof
        self.correct = correct and not tof
        self._buf = bytearray()
        self._offset = 0
        self._want_reply = False
        self._pending_time: int | None = None
        self._reason = "sync"  # what the next skipped run is counted as
        self._times: list[tuple[int, int]] = []
        #: (start, packets, LSN) of the runs of back-to-back packets of one LSN _walk framed
        self._segments: list[list[int]] = []
        #: what ``hold`` checked of the buffer: the offset of the first packet it did not
        #: take whole, and the samples of those it took
        self._held_pos = 0
        self._held_samples = 0

    def expect_reply(self) -> None:
        self._want_reply = True

    def discard(self) -> None:
        self._offset += len(self._buf)
        self._buf.clear()
        self._held_pos = self._held_samples = 0
        self._pending_time = None

    def copy(self) -> Self:
        """An independent copy of the decoder in its present state."""
        other = copy.copy(self)
        other._buf = bytearray(self._buf)
        return other

    def hold(self, data: bytes) -> int | None:
        """Keep ``data`` undecoded when the bytes waiting, with it, are scan packets back to
        back from the buffer start (and part of one more), none a zero packet (a turn's
        start) and no time packet among them: decoding them later gives the same samples
        (their checks are left to then) and no turn starts in them. Returns how many
        samples could be decoded now, or None when ``data`` must be fed (nothing is kept)."""
        if self._want_reply or self._pending_time is not None or self._reason != "sync":
            return None
        buf = bytes(self._buf) + data if self._buf else data
        # from where earlier holds stopped checking (the buffer start after a feed)
        n, pos, samples, width = len(buf), self._held_pos, self._held_samples, self.sample_bytes
        if _native is not None:  # the whole packets; the loop below judges what stopped it
            _, pos, more = _native.ydlidar_walk(buf, pos, width, False)
            samples += more
        while pos + HEADER_SIZE <= n:
            if buf[pos] != 0xAA or buf[pos + 1] != 0x55:
                return None
            ct, lsn, fsa, lsa = _HEAD.unpack_from(buf, pos + 2)
            if ct & 1 or not 0 < lsn <= MAX_LSN or not (fsa & lsa & 1):
                return None  # a zero packet, or not a packet at all
            end = pos + HEADER_SIZE + lsn * width
            if end > n:
                break
            samples += lsn
            pos = end
        tail = buf[pos : pos + 2]
        if tail and not b"\xaa\x55".startswith(tail):
            return None  # what follows is no scan packet's start
        self._buf[:] = buf
        self._held_pos, self._held_samples = pos, samples
        return samples

    def _consume(self, n: int) -> None:
        del self._buf[:n]
        self._offset += n

    def feed(self, data: bytes) -> list[Item]:
        self._buf += data
        self._held_pos = self._held_samples = 0
        out: list[Item] = []
        while True:
            batch, pos, more = self._walk(out)
            if batch:
                bad = self._decode(batch, out)
                if bad is not None:
                    # a packet failed its check: its length may be wrong too, so look for
                    # the next header from its second byte on (resync within one packet)
                    self._consume(batch[bad] + 1)
                    self._reason = "checksum"
                    continue
            self._consume(pos)
            # a time packet after the last packet framed goes with the next one
            late = [ms for k, ms in self._times if k >= len(batch)]
            if late:
                self._pending_time = late[-1]
            if not more:
                return out

    def _walk(self, out: list[Item]) -> tuple[list, int, bool]:
        """Frame packets from the buffer start: (packets to check, bytes used, whether it
        stopped early with more to frame).

        Replies and skipped runs go to ``out``; the walk ends before a reply or a time
        packet that follows packets, so a check failure can rewind without repeating them.
        """
        batch: list[int] = []  # start offsets of framed packets
        segments: list[list[int]] = []  # [start, packets, LSN] of back-to-back runs
        self._segments = segments
        self._framed_end = self._framed_samples = 0  # where the last packet framed ends
        # (index of the packet it precedes, ms) of the time packets framed, oldest first
        self._times = [] if self._pending_time is None else [(0, self._pending_time)]
        self._pending_time = None
        buf = self._buf
        pos = 0
        width = self.sample_bytes
        n = len(buf)
        skip_from = -1
        while pos < n:
            b = buf[pos]
            if b == 0xAA and pos + 1 < n and buf[pos + 1] in (0x55, 0x66):
                if buf[pos + 1] == 0x66:
                    if pos + TIME_PACKET_SIZE > n:
                        break
                    pkt = bytes(buf[pos : pos + TIME_PACKET_SIZE])
                    cs = 0
                    for i, x in enumerate(pkt):
                        if i != 2:
                            cs ^= x
                    skip_from = self._flush_skip(out, skip_from, pos)
                    if cs == pkt[2]:
                        # the time of the next scan packet's first sample
                        self._times.append((len(batch), struct.unpack_from("<I", pkt, 3)[0]))
                        pos += TIME_PACKET_SIZE
                    else:
                        out.append(Skipped("timestamp", 1, self._offset + pos))
                        pos += 1
                    continue
                if pos + HEADER_SIZE > n:
                    break
                ct, lsn, fsa, lsa = _HEAD.unpack_from(buf, pos + 2)
                if lsn == 0 or lsn > MAX_LSN or (ct & 1 and lsn != 1) or not (fsa & lsa & 1):
                    if skip_from < 0:
                        skip_from = pos
                    pos += 1
                    continue
                end = pos + HEADER_SIZE + lsn * width
                if end > n:
                    break
                if skip_from >= 0 or self._reason != "sync":
                    skip_from = self._flush_skip(out, skip_from, pos)
                if _native is not None:  # this packet and the ones back to back after it
                    starts, pos, samples = _native.ydlidar_walk(buf, pos, width, True)
                    batch += starts
                    self._framed_end = pos
                    self._framed_samples += samples
                    continue
                size = end - pos
                count = 1 if ct & 1 else self._regular(buf, pos, size, lsn)
                last = segments[-1] if segments else None
                if last is not None and last[2] == lsn and last[0] + last[1] * size == pos:
                    last[1] += count
                else:
                    segments.append([pos, count, lsn])
                batch.extend(range(pos, pos + count * size, size))
                pos += count * size
                self._framed_end = pos
                continue
            if b == 0xA5 and pos + 1 < n and buf[pos + 1] == 0x5A:
                if batch:
                    self._flush_skip(out, skip_from, pos)
                    return batch, pos, True
                if pos + DESCRIPTOR_SIZE > n:
                    break
                head = bytes(buf[pos : pos + DESCRIPTOR_SIZE])
                d = parse_descriptor(head)
                # only the scan descriptor itself: an A5 5A inside a damaged packet's samples
                # parses as some streaming descriptor too, and taking it would eat the next
                # packet's header
                if head == SCAN_DESCRIPTOR:
                    skip_from = self._flush_skip(out, skip_from, pos)
                    out.append(Reply(d, b"", self._offset + pos))
                    pos += DESCRIPTOR_SIZE
                    continue
                if self._want_reply and d.size <= 64:
                    if pos + DESCRIPTOR_SIZE + d.size > n:
                        break
                    skip_from = self._flush_skip(out, skip_from, pos)
                    payload = bytes(buf[pos + DESCRIPTOR_SIZE : pos + DESCRIPTOR_SIZE + d.size])
                    out.append(Reply(d, payload, self._offset + pos))
                    self._want_reply = False
                    pos += DESCRIPTOR_SIZE + d.size
                    continue
            if skip_from < 0:
                skip_from = pos
            pos += 1
        if skip_from >= 0:
            # a header may begin with the very last byte: keep it
            end = n - 1 if pos >= n and buf[n - 1] in (0xAA, 0xA5) else pos
            self._flush_skip(out, skip_from, end)
            pos = max(end, skip_from)
        return batch, pos, False

    def _regular(self, buf: bytearray, pos: int, size: int, lsn: int) -> int:
        """How many back-to-back packets of ``size`` bytes and LSN ``lsn`` (not zero packets,
        check bits set) start at ``pos`` (the first is one): a replay's block holds runs of
        dozens, checked here on strided bytes instead of one packet at a time."""
        k = min((len(buf) - pos) // size, _RUN_LOOKAHEAD)
        if k < 2:
            return 1
        stop = pos + k * size
        r = k - len(buf[pos:stop:size].lstrip(b"\xaa"))
        r = min(r, k - len(buf[pos + 1 : stop : size].lstrip(b"\x55")))
        r = min(r, k - len(buf[pos + 3 : stop : size].lstrip(bytes((lsn,)))))
        for col, table in ((2, _EVEN), (4, _ODD), (6, _ODD)):
            bad = buf[pos + col : stop : size].translate(table).find(b"\0", 0, r)
            if bad >= 0:
                r = bad
        return max(r, 1)

    def _flush_skip(self, out: list[Item], skip_from: int, pos: int) -> int:
        if 0 <= skip_from < pos:
            out.append(Skipped(self._reason, pos - skip_from, self._offset + skip_from))
            self._reason = "sync"
        elif self._reason != "sync" and skip_from < 0:
            out.append(Skipped(self._reason, 1, self._offset + pos - 1))
            self._reason = "sync"
        return -1

    def _decode(self, batch: list[int], out: list[Item]) -> int | None:
        """Check a run of packets (their start offsets) at once and decode the good ones
        before the first bad one; returns the index of that bad packet or None.

        The samples come from the compiled kernel (``_lidarfast.ydlidar_decode``: one call) when it is built,
        else from :meth:`_samples` (numpy): the same arrays, bit for bit."""
        width = self.sample_bytes
        data = bytes(self._buf[: self._framed_end])
        if _native is not None:
            total = self._framed_samples
            angles, values = np.empty(total), np.empty(total, np.int64)
            inten = None if width == 2 else np.empty(total, np.int64)
            table = _CORRECTION_Q2 if self.correct else None
            good, cts, lsns = _native.ydlidar_decode(
                data, batch, width, table, angles, values, inten
            )
            # sample offset of each packet's first sample, and the total
            ends = list(accumulate(lsns, initial=0))
            zeros = _odd_at(cts)
        else:
            segments = self._segments
            ends = [0]
            for _, c, n in segments:
                base = ends[-1]
                ends += range(base + n, base + (c + 1) * n, n)
            good, cts, angles, values, inten = self._samples(data, batch, ends)
            # zero packets are LSN 1 packets, each its own segment
            lsn_one = any(s[2] == 1 for s in segments)
            zeros = [k for k in range(good) if cts[k] & 1] if lsn_one else []
        bad = None if good == len(batch) else good
        if good == 0:
            return bad
        times = dict(self._times)
        cuts = sorted({0, *(k for k in times if 0 < k < good), good})
        for a, b in zip(cuts, cuts[1:], strict=False):
            lo, hi = ends[a], ends[b]
            zero = [k for k in zeros if a <= k < b]
            out.append(
                Packets(
                    angles=angles[lo:hi],
                    values=values[lo:hi],
                    intensity=None if inten is None else inten[lo:hi],
                    starts=np.array([ends[k] - lo for k in zero], dtype=np.int64),
                    frequencies=tuple(float(cts[k] >> 1) / 10.0 for k in zero),
                    device_time=times.get(a),
                    packets=b - a,
                )
            )
        if bad is not None and bad in times:
            self._pending_time = times[bad]  # its packet was bad: the time waits for the next
        return bad

    def _samples(self, data: bytes, batch: list[int], ends: list[int]):
        """The pure path of :meth:`_decode`: (good packets, their CTs, the angles, values and
        intensities of their samples; arrays at least that long).

        Each back-to-back run of one LSN is one record view of the bytes (no copy); the
        samples' XORs are one ``reduceat``; the headers are checked and the angles laid out
        as packets x the longest packet (``_headers_many``, numpy; ``_headers_few`` in
        Python for a live read's handful of packets), the real samples picked by a mask
        when the packets differ in length: the numpy calls do not grow with the packets."""
        width = self.sample_bytes
        segments = self._segments
        if len(segments) == 1:
            start, count, lsn = segments[0]
            records = np.frombuffer(data, _packet_dtype(lsn, width), count, start)["samples"]
            records = records.reshape(-1)
        else:
            records = np.concatenate(
                [
                    np.frombuffer(data, _packet_dtype(n, width), c, p)["samples"].reshape(-1)
                    for p, c, n in segments
                ]
            )
        if width == 2:
            words, inten = records, None
            xor_items = words
        else:
            words, inten = records["word"], records["intensity"]
            xor_items = words ^ inten
        sample_xor = np.bitwise_xor.reduceat(xor_items, ends[:-1])
        longest = max(seg[2] for seg in segments)
        if len(batch) <= _FEW_PACKETS:
            good, lsns, cts, grid = _headers_few(data, batch, sample_xor.tolist(), longest)
        else:
            good, lsns, cts, grid = _headers_many(data, batch, sample_xor, longest)
        if good == 0:
            return 0, cts, None, None, None
        n = ends[good]
        if longest * good == n:
            angles = grid.reshape(-1)
        else:
            angles = grid[_POSITIONS[:longest] < lsns[:, None]]
        values = words[:n].astype(np.int64)
        if width == 3:
            values &= 0xFFFC  # the low 2 bits are flags or intensity bits, not distance
        if self.correct:
            angles += _CORRECTION_Q2.take(values)
        angles = wrap360(angles)
        inten = None if inten is None else inten[:n].astype(np.int64)
        return good, cts, angles, values, inten


def _odd_at(cts: bytes) -> list[int]:
    """The indices of the odd bytes of ``cts`` (zero packets' CTs), found on the bytes."""
    flags = cts.translate(_ODD)
    out, k = [], flags.find(1)
    while k >= 0:
        out.append(k)
        k = flags.find(1, k + 1)
    return out


def _headers_few(data: bytes, batch: list[int], sample_xor: list[int], longest: int):
    """``_headers_many`` for a handful of packets (a live read's): the headers by
    ``struct`` and the per-packet arithmetic in Python floats, which give the same bits
    as numpy's, with two array calls instead of a dozen."""
    heads = [_HEAD_CS.unpack_from(data, p + 2) for p in batch]  # CT, LSN, FSA, LSA, CS
    good = len(batch)
    for i, ((ct, lsn, fsa, lsa, cs), x) in enumerate(zip(heads, sample_xor, strict=True)):
        if 0x55AA ^ fsa ^ lsa ^ (lsn << 8 | ct) ^ x != cs:
            good = i
            break
    heads = heads[:good]
    starts = [_DEGREES[h[2]] for h in heads]
    steps = [
        (_DEGREES[h[3]] - a) % 360.0 / (h[1] - 1 or 1) for h, a in zip(heads, starts, strict=True)
    ]
    grid = np.array(steps)[:, None] * _POSITIONS[:longest]
    grid += np.array(starts)[:, None]
    lsns = np.array([h[1] for h in heads])
    return good, lsns, [h[0] for h in heads], grid


def _headers_many(data: bytes, batch: list[int], sample_xor: np.ndarray, longest: int):
    """Check the packets starting at ``batch`` (the XOR of each one's samples known) and lay
    out the angles of the good ones before the first bad one: (good, their LSNs, their CTs,
    packets x ``longest`` angles before the correction)."""
    # the headers of all packets in one gather: CT LSN | FSA | LSA | CS as words
    heads = np.frombuffer(data, np.uint8)[np.array(batch)[:, None] + _HEAD_COLUMNS]
    head, fsa, lsa, cs = heads.view("<u2").T
    good = ((head ^ fsa ^ lsa ^ sample_xor ^ 0x55AA) == cs).tobytes().find(b"\0")
    if good < 0:
        good = len(batch)
    lsns, fsa, lsa = heads[:good, 1], fsa[:good], lsa[:good]
    fsa_deg = (fsa >> 1) / 64.0
    step = np.remainder((lsa >> 1) / 64.0 - fsa_deg, 360.0)
    step /= np.maximum(lsns, 2) - 1
    grid = step[:, None] * _POSITIONS[:longest]
    grid += fsa_deg[:, None]
    return good, lsns, (head[:good] & 0xFF).tolist(), grid


_PACKET_DTYPES: dict[tuple[int, int], np.dtype] = {}


def _packet_dtype(lsn: int, width: int) -> np.dtype:
    """A scan packet of ``lsn`` samples of ``width`` bytes as a record: ``head`` is CT and
    LSN read as one little-endian word (as the check takes them)."""
    key = (lsn, width)
    dtype = _PACKET_DTYPES.get(key)
    if dtype is None:
        sample = np.dtype("<u2") if width == 2 else _RECORD3
        dtype = np.dtype(
            {
                "names": ["head", "lsn", "fsa", "lsa", "cs", "samples"],
                "formats": ["<u2", "u1", "<u2", "<u2", "<u2", (sample, (lsn,))],
                "offsets": [2, 3, 4, 6, 8, HEADER_SIZE],
                "itemsize": HEADER_SIZE + lsn * width,
            }
        )
        _PACKET_DTYPES[key] = dtype
    return dtype


def parse_commands(buf: bytearray) -> list[int]:
    """Take every ``A5 cmd`` from the front of ``buf`` (consumed); other bytes are dropped."""
    out: list[int] = []
    i = 0
    while i + 1 < len(buf):
        if buf[i] == 0xA5:
            out.append(buf[i + 1])
            i += 2
        else:
            i += 1
    if i < len(buf) and buf[i] != 0xA5:
        i += 1
    del buf[:i]
    return out
