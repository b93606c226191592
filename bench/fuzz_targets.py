"""The parsers under fuzz, each wrapped as a ``fuzzlib.Target`` with its own oracle.

``targets()`` lists every target by name: ``scip``, ``rangefinder:<preset>``
for every built-in preset, ``sick``, ``capture``, ``flexiport``,
``logreader`` and ``clock``. Each builds clean streams with the project's own
encoders (checked to decode exactly), turns parser output into comparable
keys, and checks emitted frames against the input bytes independently of the
parser (the ``verify`` hooks re-derive each frame from the raw bytes).
"""

from __future__ import annotations

import io
import math
import os
import random
import re
import struct
import tempfile
import zlib
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from fuzzlib import Case, Result, Target, Unit, pieces, run_case, touched

from ranger_driver import capture as cap
from ranger_driver import flexiport as fx
from ranger_driver.clock import DeviceClock
from ranger_driver.devices import scip
from ranger_driver.devices import sick_lms as sick
from ranger_driver.devices.frame_spec import FrameSpec
from ranger_driver.devices.frames import _scaled, encode_frame, make_decoder
from ranger_driver.devices.rangefinder import list_presets, load_preset
from ranger_driver.logreader import LogFormatError, iter_records
from ranger_driver.logwriter import LogWriter
from ranger_driver.model import Geometry, Pose, RangerConfig, Scan, Size

# --- SCIP ---------------------------------------------------------------------------------

_TAG_CHARS = "abcXYZ019"


def _scip_key(ev: object) -> tuple:
    if isinstance(ev, scip.ScanReply):
        return (
            ev.offset, "scan", ev.echo, ev.command, ev.start, ev.end, ev.cluster, ev.skip,
            ev.remaining, ev.status, ev.timestamp, tuple(ev.ranges.tolist()),
            None if ev.intensities is None else tuple(ev.intensities.tolist()), ev.tag,
        )  # fmt: skip
    if isinstance(ev, scip.InfoReply):
        return (
            ev.offset,
            "info",
            ev.echo,
            ev.command,
            ev.status,
            tuple(ev.fields.items()),
            ev.scip1,
        )
    if isinstance(ev, scip.Reply):
        return (
            ev.offset, "reply", ev.echo, ev.command, ev.params, ev.tag, ev.status, ev.lines,
            ev.scip1, ev.timestamp,
        )  # fmt: skip
    if isinstance(ev, scip.SwitchReply):
        return (ev.offset, "switch", ev.status)
    assert isinstance(ev, scip.BadReply)
    return (ev.offset, "bad", ev.reason)


def _sum(text: bytes) -> int:
    return (sum(text) & 0x3F) + 0x30


def _dec6(chars: bytes, width: int) -> list[int] | None:
    if len(chars) % width or any(not 0x30 <= c <= 0x6F for c in chars):
        return None
    out = []
    for i in range(0, len(chars), width):
        v = 0
        for c in chars[i : i + width]:
            v = (v << 6) | (c - 0x30)
        out.append(v)
    return out


class ScipTarget(Target):
    """``ScipParser``: SCIP 2.0 scan/info/plain replies and SCIP 1.1 G/switch replies."""

    name = "scip"
    allowed = ()
    strong_single = True

    def alphabet(self) -> bytes:
        return b"0123456789:;GDMESPVQT\n\x00" + bytes(range(0x30, 0x70))

    def clean(self, rng: random.Random) -> tuple[bytes, list[Unit]]:
        out = bytearray()
        units = []
        for _ in range(rng.randint(1, 5)):
            at = len(out)
            data, key = self._reply(rng, at)
            out += data
            units.append(Unit(at, len(out), key))
        return bytes(out), units

    def _reply(self, rng: random.Random, at: int) -> tuple[bytes, tuple]:
        kind = rng.choices(
            ("scan", "info", "plain", "tm", "ack", "g1", "switch"), (8, 2, 1, 1, 1, 2, 1)
        )[0]
        if kind == "scan":
            cmd = rng.choice(("GD", "GS", "GE", "MD", "MS", "ME"))
            n = rng.choice((1, 2, 3, rng.randint(1, 100), rng.randint(1, 1081)))
            start = rng.randint(0, 1200)
            end = start + n - 1
            cluster = rng.choice((1, 1, 1, 2, 3, rng.randint(1, 99)))
            count = -(-n // cluster)
            if n // cluster and rng.random() < 0.2:
                count = n // cluster  # devices differ: floor and ceil are both accepted
            width = 2 if cmd[1] == "S" else 3
            top = (1 << (6 * width)) - 1
            gen = np.random.default_rng(rng.getrandbits(64))
            ranges = gen.integers(0, top + 1, count)
            inten = gen.integers(0, top + 1, count) if cmd[1] == "E" else None
            echo = f"{cmd}{start:04d}{end:04d}{cluster:02d}"
            skip = remaining = None
            if cmd[0] == "M":
                skip, remaining = rng.randint(0, 9), rng.randint(0, 99)
                echo += f"{skip:01d}{remaining:02d}"
            tag = None
            if rng.random() < 0.2:
                tag = "".join(rng.choice(_TAG_CHARS) for _ in range(rng.randint(0, 8)))
                echo += ";" + tag
            status = rng.choice(("00", "99"))
            ts = rng.getrandbits(24)
            chars = (
                scip.encode_values(ranges, width)
                if inten is None
                else scip.encode_interleaved(ranges, inten, width)
            )
            data = scip.encode_scan_reply(echo.encode(), status.encode(), ts, chars)
            key = (
                at, "scan", echo.encode(), cmd, start, end, cluster, skip, remaining, status, ts,
                tuple(ranges.tolist()), None if inten is None else tuple(inten.tolist()), tag,
            )  # fmt: skip
            return data, key
        if kind == "info":
            cmd = rng.choice(("VV", "PP", "II"))
            fields = {}
            for _ in range(rng.randint(0, 6)):
                k = "".join(rng.choice("ABCDEFGHIJKLMNOPQRSTUVWXYZ") for _ in range(4))
                v = "".join(rng.choice("abcXYZ0123 .,()[]-_") for _ in range(rng.randint(0, 30)))
                fields[k] = v
            data = scip.encode_info_reply(cmd.encode(), list(fields.items()))
            return data, (at, "info", cmd.encode(), cmd, "00", tuple(fields.items()), False)
        if kind == "plain":
            cmd = rng.choice(("QT", "BM", "RS", "HS0", "CR00"))
            status = rng.choice(("00", "01", "0E"))
            data = scip.encode_reply(cmd.encode(), status.encode())
            name, params = cmd[:2], cmd[2:]
            return data, (at, "reply", cmd.encode(), name, params, None, status, (), False, None)
        if kind == "tm":
            ts = rng.getrandbits(24)
            line = scip.encode_timestamp_line(ts)
            data = scip.encode_reply(b"TM1", b"00", line)
            return data, (at, "reply", b"TM1", "TM", "1", None, "00", (line[:4],), False, ts)
        if kind == "ack":
            echo = f"MD{rng.randint(0, 99):04d}{rng.randint(100, 768):04d}01000".encode()
            data = scip.encode_reply(echo, b"00")
            return data, (at, "reply", echo, "MD", echo[2:].decode(), None, "00", (), False, None)
        if kind == "g1":
            n = rng.randint(1, 769)
            start = rng.randint(0, 768 - min(n, 768))
            end = min(start + n - 1, 999)
            cluster = rng.choice((1, 1, 2, 3))
            count = -(-(end - start + 1) // cluster)
            values = np.random.default_rng(rng.getrandbits(64)).integers(0, 4096, count)
            echo = f"G{start:03d}{end:03d}{cluster:02d}".encode()
            data = scip.encode_scip1_scan_reply(echo, values)
            key = (
                at, "scan", echo, "G", start, end, cluster, None, None, "0", None,
                tuple(values.tolist()), None, None,
            )  # fmt: skip
            return data, key
        return b"SCIP2.0\n0\n\n", (at, "switch", "0")

    def decode(self, data: bytes, cuts: Sequence[int]) -> list[tuple]:
        parser = scip.ScipParser()
        out = []
        for piece in pieces(data, cuts) if cuts else [data]:
            out += parser.feed(piece)
        return [_scip_key(e) for e in out]

    def frames(self, items: list[tuple]) -> list[tuple]:
        return [k for k in items if k[1] != "bad"]

    def content(self, key: tuple) -> tuple:
        # What a corruption must never change unnoticed. The echo (start/end/cluster,
        # skip/remaining, tag, even the command) carries no checksum in SCIP, so a
        # changed echo with right data is not counted as a wrong value here.
        kind = key[1]
        if kind == "scan":
            return ("scan", key[9], key[10], key[11], key[12])
        if kind == "info":
            return ("info", key[4], key[5])
        if kind == "reply":
            return ("reply", key[6], key[7])
        return key[1:]

    def blind_spot(self, op: tuple, case: Case, key: tuple) -> str | None:
        # The checksum is the byte sum modulo 64: a change by a multiple of 64 (a flip
        # of bit 6 or 7) is invisible to it. Encoded values (scan data, the TM1 clock)
        # then leave 0x30..0x6F, which a parser can see; free text (info values) only
        # shows it when the new byte is not printable ASCII.
        if key[1] != "info":
            return None
        p = op[1] % case.clean_len
        before, after = case.clean[p], case.stream[p]
        if (after - before) % 64 == 0 and 0x20 <= after < 0x7F:
            return "checksum_mod64"
        return None

    def strong_item(self, key: tuple) -> bool:
        # SCIP 1.1 replies carry no checksums at all, so only SCIP 2.0 data is covered.
        scip2_scan = key[1] == "scan" and key[3] != "G"
        clock = key[1] == "reply" and key[3] == "TM" and key[9] is not None
        return scip2_scan or clock or (key[1] == "info" and not key[6])

    def span(self, key: tuple) -> int:
        return 64

    def describe(self, key: tuple) -> str:
        return f"{key[1]} {key[3]}" if key[1] in ("scan", "info", "reply") else key[1]

    def verify(self, data: bytes, key: tuple) -> str | None:
        kind = key[1]
        if kind not in ("scan", "info"):
            return None
        o = key[0]
        end = data.find(b"\n\n", o)
        if end < 0:
            return f"no empty line after the reply at {o}"
        lines = data[o : end + 1].split(b"\n")[:-1]
        if kind == "info":
            return self._verify_info(lines, key)
        echo, cmd = key[2], key[3]
        if lines[0] != echo:
            return f"echo at {o} is {lines[0][:40]!r}, event says {echo!r}"
        if len(lines) < 2:
            return f"no status line at {o}"
        status = key[9]
        if cmd == "G":
            if lines[1] != b"0":
                return f"SCIP 1.1 status at {o} is {lines[1]!r}"
            values = _dec6(b"".join(lines[2:]), 2)
            if values != list(key[11]):
                return f"G data at {o} does not decode to the event's ranges"
            return None
        if lines[1] != status.encode() + bytes([_sum(status.encode())]):
            return f"status line at {o} is {lines[1]!r}, event says {status}"
        ts = lines[2] if len(lines) > 2 else b""
        if len(ts) != 5 or ts[4] != _sum(ts[:4]) or _dec6(ts[:4], 4) != [key[10]]:
            return f"timestamp line at {o} is {ts!r}, event says {key[10]}"
        body = bytearray()
        for line in lines[3:]:
            if len(line) < 2 or line[-1] != _sum(line[:-1]):
                return f"data line {line[:24]!r} of the reply at {o} fails its checksum"
            body += line[:-1]
        width = 2 if cmd[1] == "S" else 3
        values = _dec6(bytes(body), width)
        if values is None:
            return f"data of the reply at {o} is not {width}-char SCIP values"
        if key[12] is None:
            ranges, inten = values, None
        else:
            ranges, inten = values[0::2], values[1::2]
        if ranges != list(key[11]) or (inten is not None and inten != list(key[12])):
            return f"data of the reply at {o} does not decode to the event's values"
        p = echo.split(b";")[0][2:]
        start, stop, cluster = int(p[0:4]), int(p[4:8]), int(p[8:10])
        n = stop - start + 1
        if (start, stop, cluster) != key[4:7] or not n // max(cluster, 1) <= len(ranges) <= -(
            -n // max(cluster, 1)
        ):
            return f"reply at {o}: {len(ranges)} values do not fit echo {echo!r}"
        return None

    def _verify_info(self, lines: list[bytes], key: tuple) -> str | None:
        if lines[0] != key[2]:
            return f"info echo is {lines[0]!r}, event says {key[2]!r}"
        # The parser ends an info reply at the first line that is not a checked
        # KEY:VALUE line, so the event's fields must be those of a prefix of the lines.
        fields: dict[str, str] = {}
        if key[5] == ():
            return None
        for line in lines[2:]:
            text, sep, c = line[:-2], line[-2:-1], line[-1:]
            if sep != b";" or not c or c[0] != _sum(text):
                if not (b"<-" in text and c and c[0] == _sum(text[: text.find(b"<-")])):
                    break  # the lenient II rule aside, the reply ends here
            k, colon, v = text.partition(b":")
            if not colon:
                break
            fields[k.decode("latin-1")] = v.decode("latin-1")
            if tuple(fields.items()) == key[5]:
                return None
        return f"info fields {key[5][:3]} are not the checked lines of the reply"


# --- rangefinder frames ---------------------------------------------------------------------


def _crc_bitwise(kind: str, poly: int, init: int, data: bytes) -> int:
    bits = 16 if kind == "crc16" else 8
    top, mask = 1 << (bits - 1), (1 << bits) - 1
    c = init
    for b in data:
        c ^= b << (bits - 8)
        for _ in range(8):
            c = ((c << 1) ^ poly) & mask if c & top else (c << 1) & mask
    return c


def _check_value(spec: FrameSpec, frame: bytes) -> bool:
    cs = spec.binary.checksum  # type: ignore[union-attr]
    if cs is None:
        return True
    body = frame[cs.start : cs.end]
    if cs.kind == "sum8":
        got = sum(body) & 0xFF
    elif cs.kind == "xor8":
        got = 0
        for b in body:
            got ^= b
    else:
        got = _crc_bitwise(cs.kind, cs.poly, cs.init, body)
    return got == int.from_bytes(frame[cs.offset : cs.offset + cs.width], cs.endian)


class RangefinderTarget(Target):
    """The frame engine (``make_decoder(spec).feed``) for one preset."""

    def __init__(self, preset: str) -> None:
        self.preset = preset
        self.spec = load_preset(preset)
        self.name = f"rangefinder:{preset}"
        b = self.spec.binary
        self.strong_single = b is not None and b.checksum is not None
        if self.spec.ascii is not None:
            a = self.spec.ascii
            widths = re.findall(r"\\d\{(\d+)\}", a.pattern)
            self._top = 10 ** int(widths[0]) - 1 if widths else 12000
            self._negative = "-?" in a.pattern
            self._span = a.max_line + len(a.terminator)
        else:
            self._span = 2 if b is None else b.length

    def alphabet(self) -> bytes:
        if self.spec.ascii is not None:
            a = self.spec.ascii
            return b"0123456789.-R " + a.terminator + a.strip + b"\r\n"
        return self.spec.binary.header if self.spec.binary else b"\x80\x7f"  # type: ignore[union-attr]

    def clean(self, rng: random.Random) -> tuple[bytes, list[Unit]]:
        out = bytearray()
        units = []
        spec = self.spec
        for _ in range(rng.randint(1, 40)):
            strength = None
            if spec.ascii is not None:
                value = rng.randint(0, self._top)
                if self._negative and rng.random() < 0.1:
                    value = -rng.randint(1, 999)
                frame = encode_frame(spec, value)
            elif spec.binary is None:
                value = rng.randrange(1 << 14)
                frame = encode_frame(spec, value)
            else:
                b = spec.binary
                value = rng.randrange(1 << (8 * b.value.width))
                if b.strength is not None:
                    strength = rng.randrange(1 << (8 * b.strength.width))
                frame = encode_frame(spec, value, strength, filler=rng.randbytes(b.length))
            units.append(
                Unit(len(out), len(out) + len(frame), (len(out), "frame", value, strength))
            )
            out += frame
        return bytes(out), units

    def _run(self, data: bytes, cuts: Sequence[int], threshold: int) -> list[tuple]:
        dec = make_decoder(self.spec, vector_threshold=threshold)
        items: list[tuple] = []
        for piece in pieces(data, cuts) if cuts else [data]:
            got = dec.feed(piece)
            strengths = got.strengths.tolist() if got.strengths is not None else None
            frames = [
                (o, "frame", v, None if strengths is None else strengths[i])
                for i, (o, v) in enumerate(
                    zip(got.offsets.tolist(), got.values.tolist(), strict=True)
                )
            ]
            rejects = [(r.offset, "rej", r.reason) for r in got.rejects]
            items += sorted(frames + rejects, key=lambda k: (k[0], k[1] == "frame"))
        return items

    def decode(self, data: bytes, cuts: Sequence[int]) -> list[tuple]:
        # In pieces, buffers of 64 bytes and more take the numpy path: the chunking
        # check then also compares the two paths across feed boundaries.
        return self._run(data, cuts, 64 if cuts else 1 << 40)

    def cross_check(self, data: bytes) -> str | None:
        if self.spec.ascii is not None:
            return None
        plain = self._run(data, [], 1 << 40)
        vector = self._run(data, [], 0)
        if plain != vector:
            diff = next(
                (i for i, (a, b) in enumerate(zip(plain, vector, strict=False)) if a != b),
                min(len(plain), len(vector)),
            )
            return (
                f"numpy path and plain path disagree at item {diff}: "
                f"{plain[diff : diff + 2]} vs {vector[diff : diff + 2]} ({len(data)} bytes)"
            )
        return None

    def frames(self, items: list[tuple]) -> list[tuple]:
        return [k for k in items if k[1] == "frame"]

    def span(self, key: tuple) -> int:
        return self._span

    def verify(self, data: bytes, key: tuple) -> str | None:
        o, _, value, strength = key
        spec = self.spec
        if spec.ascii is not None:
            return self._verify_ascii(data, key)
        if spec.binary is None:
            w = data[o : o + 2]
            if len(w) < 2 or w[0] < 0x80 or w[1] >= 0x80:
                return f"bytes {w.hex()} at {o} are not a split7 frame"
            got = ((w[0] & 0x7F) << 7) | (w[1] & 0x7F)
            return None if got == value else f"split7 frame at {o} is {got}, event says {value}"
        b = spec.binary
        w = data[o : o + b.length]
        if len(w) < b.length or not w.startswith(b.header):
            return f"no whole frame with header at {o}: {w.hex()}"
        if not _check_value(spec, w):
            return f"frame at {o} fails its checksum: {w.hex()}"
        if b.value.decode(w) != value or (b.strength and b.strength.decode(w) != strength):
            return f"frame at {o} ({w.hex()}) does not hold value {value} strength {strength}"
        return None

    def _verify_ascii(self, data: bytes, key: tuple) -> str | None:
        a = self.spec.ascii
        assert a is not None
        o, _, value, _ = key
        end = data.find(a.terminator, o)
        if end < 0:
            return f"no terminator after the line at {o}"
        raw = data[o:end]
        keep = [i for i, c in enumerate(raw) if c not in a.strip]
        text = bytes(raw[i] for i in keep)
        m = a.regex.search(text)
        if m is None:
            return f"line {raw!r} at {o} does not match the pattern"
        scale = self.spec.unit / self.spec.resolution
        if _scaled(m.group("value"), scale) != value:
            return f"line {raw!r} at {o} holds {m.group('value')!r}, event says {value}"
        lo, hi = keep[m.start("value")], keep[m.end("value") - 1]
        if b"\r" in raw[lo:hi] or b"\n" in raw[lo:hi]:
            return (
                f"value {m.group('value')!r} = {value} was read across a line break: the line "
                f"at {o} is {raw!r} (two readings merged)"
            )
        return None


# --- SICK LMS telegrams ------------------------------------------------------------------------


def _sick_key(item: object, parse: bool = True) -> tuple:
    if isinstance(item, sick.Telegram) and not parse:
        return (item.offset, "tel", item.address, item.code, item.data, item.status, None)
    if isinstance(item, sick.Telegram):
        try:
            reply = sick.parse_reply(item)
        except sick.SickFormatError:
            parsed: tuple = ("format-error",)
        else:
            if isinstance(reply, sick.ScanReply):
                parsed = ("B0", tuple(reply.words.tolist()), reply.units, reply.realtime_index)
            else:
                parsed = (type(reply).__name__,)
        return (item.offset, "tel", item.address, item.code, item.data, item.status, parsed)
    if isinstance(item, sick.ControlByte):
        return (item.offset, "ctl", item.value)
    assert isinstance(item, sick.Skipped)
    return (item.offset, "skip", item.length, item.reason)


class SickTarget(Target):
    """``TelegramDecoder`` + ``parse_reply`` for the SICK LMS 2xx protocol: LMS replies, or
    (``requests=True``) the host's requests as the fake LMS decodes them."""

    strong_single = True

    def __init__(self, requests: bool = False) -> None:
        self.requests = requests
        self.name = "sick-requests" if requests else "sick"

    def alphabet(self) -> bytes:
        return b"\x02\x06\x15\x80\x00\xb0\x10"

    def _request(self, rng: random.Random) -> bytes:
        return rng.choice(
            (
                sick.request_scan(),
                sick.request_status(),
                sick.request_start_stream(),
                sick.request_stop_stream(),
                sick.request_variant(rng.choice((100, 180)), rng.choice((25, 50, 100))),
                sick.request_installation_mode("SICK_LMS"),
                sick.request_write_config(rng.randbytes(34)),
                sick.encode_request(rng.randrange(256), rng.randbytes(rng.randint(0, 40))),
            )
        )

    def clean(self, rng: random.Random) -> tuple[bytes, list[Unit]]:
        out = bytearray()
        units = []
        for _ in range(rng.randint(1, 6)):
            at = len(out)
            if self.requests:
                tel = self._request(rng)
                out += tel
                key = (at, "tel", tel[1], tel[4], tel[5:-2], None, None)
                units.append(Unit(at, len(out), key))
                continue
            kind = rng.choices(("scan", "mode", "type", "status", "ack"), (6, 1, 1, 1, 1))[0]
            if kind == "ack":
                value = rng.choice((sick.ACK, sick.NAK))
                out.append(value)
                units.append(Unit(at, at + 1, (at, "ctl", value)))
                continue
            status = rng.choice((0x10, 0x00, 0x12))
            if kind == "scan":
                n = rng.choice((0, 1, rng.randint(1, 401)))
                words = np.random.default_rng(rng.getrandbits(64)).integers(0, 1 << 16, n)
                units_name = rng.choice(("mm", "cm"))
                rt = rng.randrange(1 << 16) if rng.random() < 0.3 else None
                tel = sick.reply_scan(words, units_name, status=status, realtime_index=rt)
                parsed: tuple = ("B0", tuple(words.tolist()), units_name, rt)
            elif kind == "mode":
                tel = sick.reply_mode(rng.randint(0, 2), status=status)
                parsed = ("ModeReply",)
            elif kind == "type":
                tel = sick.reply_type("LMS200;30106", status=status)
                parsed = ("TypeReply",)
            else:
                tel = sick.encode_reply(
                    sick.REPLY_STATUS, rng.randbytes(rng.randint(0, 160)), status=status
                )
                parsed = ("StatusReply",)
            out += tel
            key = (at, "tel", tel[1], tel[4], tel[5:-3], tel[-3], parsed)
            units.append(Unit(at, len(out), key))
        return bytes(out), units

    def decode(self, data: bytes, cuts: Sequence[int]) -> list[tuple]:
        dec = sick.TelegramDecoder(replies=not self.requests)
        items = []
        for piece in pieces(data, cuts) if cuts else [data]:
            items += dec.feed(piece)
        items += dec.expire()
        keys = [_sick_key(i, parse=not self.requests) for i in items]
        return keys

    def frames(self, items: list[tuple]) -> list[tuple]:
        return [k for k in items if k[1] != "skip"]

    def strong_item(self, key: tuple) -> bool:
        return key[1] == "tel"  # a lone ACK/NAK byte has no protection at all

    def span(self, key: tuple) -> int:
        return 7 + len(key[4]) if key[1] == "tel" else 1

    def verify(self, data: bytes, key: tuple) -> str | None:
        o = key[0]
        if key[1] == "ctl":
            return None if data[o : o + 1] == bytes([key[2]]) else f"no ACK/NAK at {o}"
        head = data[o : o + 4]
        if len(head) < 4 or head[0] != 0x02 or head[1] != key[2]:
            return f"no telegram header at {o}: {head.hex()}"
        n = head[2] | head[3] << 8
        body = data[o : o + 4 + n]
        crc = data[o + 4 + n : o + 6 + n]
        if len(crc) < 2 or sick.crc16_reference(body) != int.from_bytes(crc, "little"):
            return f"telegram at {o} fails its CRC"
        payload, status = (body[5:], None) if self.requests else (body[5:-1], body[-1])
        if body[4] != key[3] or payload != key[4] or status != key[5]:
            return f"telegram at {o} does not hold the event's code/data/status"
        return None


# --- our capture files -----------------------------------------------------------------------


class _ShortReads(io.BytesIO):
    """A file whose reads return at most ``step`` bytes, like a pipe or a slow disk."""

    def __init__(self, data: bytes, step: int) -> None:
        super().__init__(data)
        self.step = step

    def read(self, n: int | None = -1) -> bytes:  # type: ignore[override]
        if n is None or n < 0:
            return super().read()
        return super().read(min(n, self.step))


class CaptureTarget(Target):
    """``CaptureReader`` (strict and ``skip_corrupt``) on files built by the module's encoders."""

    name = "capture"
    survivor_rule = "none"

    def alphabet(self) -> bytes:
        return b"rwe\x00\xff"

    def clean(self, rng: random.Random) -> tuple[bytes, list[Unit]]:
        meta = {"format": "ranger-driver capture", "device": rng.choice(["urg", "sick", "x" * 40])}
        out = bytearray(cap.encode_header(meta))
        units = []
        t = rng.getrandbits(60)
        for _ in range(rng.randint(0, 12)):
            d = rng.choice("rrrrwwe")
            payload = rng.randbytes(rng.choice((0, 1, 5, rng.randint(0, 300))))
            if d == "e":
                payload = b'{"event":"stop"}'
            t += rng.randint(0, 10**8)
            at = len(out)
            out += cap.encode_chunk(d, t, payload)
            units.append(Unit(at, len(out), (at, "chunk", d, t, payload)))
        return bytes(out), units

    def _read(self, data: bytes, step: int, skip: bool) -> list[tuple]:
        items: list[tuple] = []
        try:
            reader = cap.CaptureReader(_ShortReads(data, step), skip_corrupt=skip)
            for c in reader:
                items.append((c.offset, "chunk", c.direction, c.time_ns, c.data))
        except cap.CaptureFormatError as exc:
            items.append((exc.offset, "error"))
            return items
        if reader.torn_at is not None:
            items.append((reader.torn_at, "torn"))
        items += [(o, "corrupt") for o in reader.corrupt_at]
        return items

    def decode(self, data: bytes, cuts: Sequence[int]) -> list[tuple]:
        step = 1 << 30 if not cuts else 1 + len(cuts) % 7
        return self._read(data, step, False) + [(-1, "skip-mode")] + self._read(data, step, True)

    def frames(self, items: list[tuple]) -> list[tuple]:
        split = items.index((-1, "skip-mode"))
        return [k for k in items[:split] if k[1] == "chunk"]

    def rejections(self, items: list[tuple]) -> list[tuple]:
        return [k for k in items if k[1] not in ("chunk", "skip-mode")]

    def verify(self, data: bytes, key: tuple) -> str | None:
        o, _, d, t, payload = key
        rec = struct.pack("<cqI", d.encode(), t, len(payload)) + payload
        rec += struct.pack("<I", zlib.crc32(rec))
        if data[o : o + len(rec)] != rec:
            return f"chunk at {o} ({d}, {len(payload)} bytes) is not in the file"
        return None

    def extra_checks(self, case: Case, items: list[tuple], res: Result) -> None:
        split = items.index((-1, "skip-mode"))
        strict, skipping = items[:split], items[split + 1 :]
        s_chunks = [k for k in strict if k[1] == "chunk"]
        k_chunks = [k for k in skipping if k[1] == "chunk"]
        if k_chunks[: len(s_chunks)] != s_chunks:
            res.fail("capture: strict and skip_corrupt readers disagree on the first chunks")
        if strict and strict[-1][1] == "error":
            res.stats["format_error"] += 1
        if len(case.ops) != 1 or case.ops[0][0] == "splice":
            return
        lo, _, _ = touched(case.ops[0], case.clean_len)
        header_end = case.units[0].start if case.units else case.clean_len
        if lo < header_end + 1:
            return  # a damaged header is an error, checked above
        got = set(k_chunks)
        keep = [u.key for u in case.units if u.end < lo]
        for k in keep:
            if k not in got or k not in set(s_chunks):
                res.fail(
                    f"capture: intact chunk before the damage lost after {case.ops[0]}: {k[:4]}"
                )
        if case.ops[0][0] != "truncate":
            _, hi, delta = touched(case.ops[0], case.clean_len)
            after = [(u.key[0] + delta,) + u.key[1:] for u in case.units if u.start > hi]
            lost = [k for k in after if k not in got]
            if lost:
                res.fail(
                    f"capture: skip_corrupt lost intact chunks after the damage {case.ops[0]}: "
                    f"{[k[:4] for k in lost]}"
                )


# --- flexiport logs ---------------------------------------------------------------------------

_SHM = "/dev/shm" if os.path.isdir("/dev/shm") else None


class FlexiportTarget(Target):
    """``FlexiportFile`` (layout detection and both layouts) on random record files."""

    name = "flexiport"
    allowed = (cap.CaptureFormatError,)
    survivor_rule = "none"

    def __init__(self) -> None:
        self._dir = tempfile.TemporaryDirectory(prefix="fuzzflex", dir=_SHM)

    def clean(self, rng: random.Random) -> tuple[bytes, list[Unit]]:
        layout = rng.choice((fx.CURRENT, fx.OLD))
        out = bytearray()
        units = []
        t = rng.randint(0, 10**7)
        for _ in range(rng.randint(0, 12)):
            t += rng.randint(0, 2 * 10**6)
            payload = rng.randbytes(rng.choice((0, 1, 7, rng.randint(0, 200))))
            at = len(out)
            out += layout.header.pack(t // 10**6, t % 10**6, len(payload)) + payload
            units.append(Unit(at, len(out), (at, "rec", t * 1000, payload, layout.name)))
        return bytes(out), units

    def decode(self, data: bytes, cuts: Sequence[int]) -> list[tuple]:
        path = Path(self._dir.name) / "case.logr"
        path.write_bytes(data)
        f = fx.FlexiportFile(path, "r")
        items = [(c.offset, "rec", c.time_ns, c.data, f.layout.name) for c in f]
        return items + [(-1, "warn", len(f.warnings))]

    def frames(self, items: list[tuple]) -> list[tuple]:
        return [k for k in items if k[1] == "rec"]

    def rejections(self, items: list[tuple]) -> list[tuple]:
        return [k for k in items if k[1] == "warn" and k[2]]

    def verify(self, data: bytes, key: tuple) -> str | None:
        o, _, t, payload, layout = key
        h = fx.LAYOUTS[layout].header
        sec, usec, n = h.unpack(data[o : o + h.size])
        if n != len(payload) or data[o + h.size : o + h.size + n] != payload:
            return f"record at {o} is not in the file"
        if sec * 10**9 + usec * 1000 != t:
            return f"record at {o} has time {sec}.{usec:06d}, chunk says {t} ns"
        return None

    def extra_checks(self, case: Case, items: list[tuple], res: Result) -> None:
        recs = self.frames(items)
        if len(case.ops) != 1 or not case.units:
            return
        true_layout = case.units[0].key[4]
        if recs and recs[0][4] != true_layout:
            res.stats["layout_changed"] += 1
            return
        op = case.ops[0]
        lo = op[1] % (case.clean_len + 1) if op[0] == "splice" else touched(op, case.clean_len)[0]
        got = set(recs)
        # No checksums: records after the damage may be misframed, but the ones before it
        # are whole whenever the layout is still recognised.
        lost = [u.key for u in case.units if u.end < lo and u.key not in got]
        if lost and recs:
            res.fail(f"flexiport: intact records before the damage lost after {op}: {lost[:2]}")
        elif lost:
            res.stats["no_records"] += 1


# --- Player log reader --------------------------------------------------------------------------


def _mm(rng: random.Random, lo: int, hi: int) -> float:
    return rng.randint(lo, hi) / 1000


def _geometry(rng: random.Random) -> Geometry:
    n = rng.randint(0, 3)
    return Geometry(
        pose=Pose(*[_mm(rng, -5000, 5000) for _ in range(6)]),
        size=Size(*[_mm(rng, 0, 900) for _ in range(3)]),
        element_poses=tuple(Pose(*[_mm(rng, -999, 999) for _ in range(6)]) for _ in range(n)),
        element_sizes=tuple(Size(*[_mm(rng, 0, 99) for _ in range(3)]) for _ in range(n)),
    )


def _config(rng: random.Random) -> RangerConfig:
    return RangerConfig(*[rng.randint(-40000, 40000) / 10000 for _ in range(7)])


def _record_key(r: object) -> tuple:
    values = getattr(r, "ranges", None)
    if values is None:
        values = getattr(r, "intensities", None)
    return (
        r.line, "rec", r.type, r.subtype, r.timestamp, r.host, r.robot, r.index,  # type: ignore[attr-defined]
        None if values is None else tuple(values.tolist()),
        getattr(r, "geometry", None), getattr(r, "config", None),
    )  # fmt: skip


class LogReaderTarget(Target):
    """``iter_records`` (strict and lenient) on logs written by ``LogWriter``."""

    name = "logreader"
    allowed = ()
    survivor_rule = "none"

    def __init__(self) -> None:
        self._dir = tempfile.TemporaryDirectory(prefix="fuzzlog", dir=_SHM)

    def alphabet(self) -> bytes:
        return b"0123456789.-+ \n#erang\t"

    def clean(self, rng: random.Random) -> tuple[bytes, list[Unit]]:
        buf = io.BytesIO()
        w = LogWriter(buf, host=rng.randrange(1 << 32), robot=rng.randrange(6000, 7000))
        units = []
        line = 8  # the writer's ## header block
        geom = _geometry(rng)
        cfg = _config(rng)
        t0 = float(f"{rng.randint(10**9, 2 * 10**9) + rng.random():.3f}")
        for i in range(rng.randint(0, 8)):
            t = float(f"{t0 + i * 0.1:.3f}")
            kind = rng.choice(("geom", "config", "scan", "scan", "stamped", "comment"))
            at = buf.tell()
            if kind == "geom":
                w.write_geometry(t, geom)
                exp = [(fmtkey(line + 1, 4, 1, t, w), None, geom, None)]
            elif kind == "config":
                w.write_config(t, cfg)
                exp = [(fmtkey(line + 1, 4, 5, t, w), None, None, cfg)]
            elif kind == "comment":
                w.write_comment("fuzz " + "x" * rng.randint(0, 20))
                exp = [None]
            else:
                n = rng.randint(0, 50)
                ranges = np.array([rng.randint(0, 65535) / 1000 for _ in range(n)])
                inten = (
                    np.array([float(rng.randint(0, 9999)) for _ in range(n)])
                    if rng.random() < 0.5
                    else None
                )
                records = "plain" if kind == "scan" else rng.choice(("stamped", "both"))
                g = geom if rng.random() < 0.5 else None
                c = cfg if rng.random() < 0.5 else None
                w.write_scan(Scan(t, ranges, inten), records, g, c)
                exp = []
                ln = line
                r, iv = tuple(ranges.tolist()), None if inten is None else tuple(inten.tolist())
                if records in ("plain", "both"):
                    ln += 1
                    exp.append((fmtkey(ln, 1, 1, t, w), r, None, None))
                    if iv is not None:
                        ln += 1
                        exp.append((fmtkey(ln, 1, 3, t, w), iv, None, None))
                if records in ("stamped", "both"):
                    ln += 1
                    exp.append((fmtkey(ln, 1, 2, t, w), r, g, c))
                    if iv is not None:
                        ln += 1
                        exp.append((fmtkey(ln, 1, 4, t, w), iv, g, c))
            end = buf.tell()
            for e in exp:
                line += 1
                if e is None:
                    continue
                head, values, g, c = e
                units.append(Unit(at, end, head[:8] + (values, g, c)))
        return buf.getvalue(), units

    def _read(self, data: bytes, via_file: bool, lenient: bool) -> list[tuple]:
        if via_file:
            path = Path(self._dir.name) / "case.log"
            path.write_bytes(data)
            source: object = path
        else:
            source = io.StringIO(data.decode("latin-1"), newline="\n")
        out = []
        try:
            for r in iter_records(source, lenient=lenient):  # type: ignore[arg-type]
                out.append(_record_key(r))
        except LogFormatError as exc:
            out.append((exc.line, "error"))
        return out

    def decode(self, data: bytes, cuts: Sequence[int]) -> list[tuple]:
        via_file = bool(cuts)
        return (
            self._read(data, via_file, False) + [(-1, "lenient")] + self._read(data, via_file, True)
        )

    def frames(self, items: list[tuple]) -> list[tuple]:
        split = items.index((-1, "lenient"))
        return [k for k in items[:split] if k[1] == "rec"]

    def rejections(self, items: list[tuple]) -> list[tuple]:
        split = items.index((-1, "lenient"))
        strict, lenient = items[:split], items[split + 1 :]
        bad = [k for k in items if k[1] == "error"]
        return bad + ([("lenient differs",)] if lenient != strict else [])

    def extra_checks(self, case: Case, items: list[tuple], res: Result) -> None:
        split = items.index((-1, "lenient"))
        strict, lenient = items[:split], items[split + 1 :]
        if strict and strict[-1][1] == "error":
            res.stats["format_error"] += 1
        lines = case.stream.split(b"\n")
        for k in strict:
            if k[1] == "rec":
                why = _readlog_disagrees(lines[k[0] - 1].decode("latin-1"))
                if why:
                    res.fail(f"logreader (strict) accepted line {k[0]}, {why}")
        if len(case.ops) != 1:
            return
        op = case.ops[0]
        lo = op[1] % (case.clean_len + 1) if op[0] == "splice" else touched(op, case.clean_len)[0]
        # The line that holds the damage ends at the next newline; lines wholly before it
        # must come out exactly as written, in both modes.
        keep = [u.key for u in case.units if u.end < lo]
        for mode, got in (("strict", strict), ("lenient", lenient)):
            have = set(k for k in got if k[1] == "rec")
            lost = [k for k in keep if k not in have]
            if lost:
                res.fail(
                    f"logreader ({mode}): records before the damage lost after {op}: {lost[0][:4]}"
                )

    def verify(self, data: bytes, key: tuple) -> str | None:
        return None


_C_SPACE = re.compile(r"[ \t\n\v\f\r]+")
_C_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")


def _readlog_disagrees(line: str) -> str | None:
    """Why Player's readlog (C isspace tokens, atof/atoi) would read ``line`` otherwise."""
    c_tokens = [t for t in _C_SPACE.split(line) if t]
    if c_tokens != line.split():
        return f"but readlog splits it into other tokens (non-C whitespace in {line[:60]!r})"
    for i, token in enumerate(c_tokens):
        if i != 3 and not _C_NUMBER.fullmatch(token):
            return f"but token {i} {token!r} is not a number atof/atoi read whole"
    return None


def fmtkey(line: int, mtype: int, subtype: int, t: float, w: LogWriter) -> tuple:
    return (line, "rec", mtype, subtype, t, w.host, w.robot, w.index)


# --- device clock ---------------------------------------------------------------------------


_GARBAGE = [
    None, "12", b"\x00", 1.5, float("nan"), float("inf"), -float("inf"), -1, 1 << 24, 1 << 80,
    -(1 << 70), [], {}, object(), True, 3 + 0j, np.int64(5), np.float64("nan"), 1e308, -1e308,
    np.uint8(7),
]  # fmt: skip


class ClockTarget(Target):
    """``DeviceClock.update``: garbage pairs raise ValueError only; plausible but wild
    sequences (resets, wraps, host clock steps, bursts) never raise and stay finite."""

    name = "clock"

    def run(self, seed: int, mode: str) -> Result:
        res = Result()
        rng = random.Random(seed)
        clock = DeviceClock(wrap_bits=rng.choice((24, 24, 32)))
        modulus = 1 << clock.wrap_bits
        raw = rng.randrange(modulus)
        host = 1.7e9 + rng.random() * 1e8
        for _ in range(rng.randint(1, 300)):
            r = rng.random()
            if mode == "garbage" or r < 0.1:
                args = (
                    rng.choice(_GARBAGE + [raw]),
                    rng.choice(_GARBAGE + [host, 1e12, -1.0, "1.7e9"]),
                )
            else:
                step = rng.choice(
                    (25, 100, 100, 99, 1, 0, -1, -5000, 10**6, modulus // 2, rng.randrange(modulus))
                )
                raw = (raw + step) % modulus
                host += (
                    rng.choice((0.1, 0.1, 0.099, 0.0, 0.07, -0.5, 2.0, 1e-6, 30.0))
                    + rng.random() * 0.01
                )
                args = (raw, host)
            try:
                out = clock.update(*args)
            except ValueError:
                res.exceptions["ValueError"] += 1
                continue
            except Exception as exc:  # noqa: BLE001
                res.exceptions[type(exc).__name__] += 1
                res.fail(f"clock: update{args!r} raised {type(exc).__name__}: {exc}")
                continue
            res.stats["frames"] += 1
            if not isinstance(out, float) or not math.isfinite(out):
                res.fail(f"clock: update{args!r} returned {out!r}")
        return res


def targets() -> dict[str, Target]:
    """Every fuzz target by name."""
    out: dict[str, Target] = {"scip": ScipTarget()}
    for preset in list_presets():
        out[f"rangefinder:{preset}"] = RangefinderTarget(preset)
    out["sick"] = SickTarget()
    out["sick-requests"] = SickTarget(requests=True)
    out["capture"] = CaptureTarget()
    out["flexiport"] = FlexiportTarget()
    out["logreader"] = LogReaderTarget()
    out["clock"] = ClockTarget()
    return out


__all__ = ["targets", "run_case"]
