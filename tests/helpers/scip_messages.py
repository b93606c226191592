"""Test helpers for the fake Hokuyo: drive it on a virtual clock, split and check SCIP replies.

The checking here is deliberately independent of the project's decoder: it
splits at empty lines, verifies every checksum with ``devices.scip.checksum``
and decodes values the slow, obvious way (``fuzzing.scip.decode_6bit``), so the
fake is tested against the protocol rules themselves.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ranger_driver.devices.hokuyo.scip import ReplyEvent, ScanReply, checksum
from ranger_driver.fuzzing.scip import decode_6bit


@dataclass
class Msg:
    raw: bytes
    echo: bytes
    status: bytes  # 2 chars (SCIP 2.0) or 1 char (SCIP 1.1)
    lines: list[bytes] = field(default_factory=list)  # lines after the status, no checksums
    checks_ok: bool = True
    t: float = 0.0  # arrival time when collected from a driven device


def split_messages(stream: bytes) -> tuple[list[bytes], bytes]:
    """Complete messages (each ends with an empty line) and the unfinished rest."""
    parts = stream.split(b"\n\n")
    return [p + b"\n\n" for p in parts[:-1]], parts[-1]


def parse(raw: bytes, scip1: bool = False) -> Msg:
    lines = raw[:-2].split(b"\n")
    echo, status_text, body = lines[0], lines[1] if len(lines) > 1 else b"", lines[2:]
    if scip1:
        return Msg(raw, echo, status_text, body, True)
    ok = len(status_text) == 3 and status_text[2] == checksum(status_text[:2])
    status = status_text[:2]
    out = []
    is_info = echo[:2] in (b"VV", b"PP", b"II")
    for line in body:
        if not line:
            ok = False
            continue
        text, summ = line[:-1], line[-1]
        if is_info:  # an info line's sum excludes the ';' before it
            if not text.endswith(b";"):
                ok = False
            text = text[:-1]
        ok = ok and summ == checksum(text)
        out.append(text)
    return Msg(raw, echo, status, out, ok)


def decode(chars: bytes, width: int) -> list[int]:
    """``width``-character SCIP values (AssertionError on characters outside the encoding)."""
    values = decode_6bit(chars, width)
    assert values is not None, f"not {width}-character SCIP values: {chars[:40]!r}"
    return values


def scan_of(msg: Msg, width: int = 3) -> tuple[int, list[int]]:
    """(timestamp, values) of a G*/M* data message (data lines concatenated first)."""
    ts = decode(msg.lines[0], 4)[0]
    return ts, decode(b"".join(msg.lines[1:]), width)


def info(msg: Msg) -> dict[str, str]:
    return dict(line.decode("latin-1").split(":", 1) for line in msg.lines)


def drive(device, until: float, now: float = 0.0) -> list[tuple[float, bytes]]:
    """Run a sans-I/O device on a virtual clock from ``now`` to ``until``; (time, chunk) list."""
    out = []
    t = now
    while True:
        deadline = device.next_deadline()
        if deadline is None or deadline > until:
            break
        t = max(t, deadline)
        chunk = device.output(t)
        if chunk:
            out.append((t, chunk))
    return out


def messages(chunks: list[tuple[float, bytes]], scip1: bool = False) -> list[Msg]:
    """Parse driven output into messages, each stamped with the time its last byte came."""
    result = []
    buf = b""
    for t, chunk in chunks:
        buf += chunk
        done, buf = split_messages(buf)
        for raw in done:
            m = parse(raw, scip1=scip1)
            m.t = t
            result.append(m)
    return result


def event_key(ev: ReplyEvent) -> object:
    """A comparable rendering of a parser event (arrays as lists; ScanReply has no ``==``)."""
    if isinstance(ev, ScanReply):
        return (
            "scan", ev.echo, ev.command, ev.start, ev.end, ev.cluster, ev.skip, ev.remaining,
            ev.status, ev.timestamp, ev.ranges.tolist(),
            None if ev.intensities is None else ev.intensities.tolist(), ev.offset, ev.tag,
        )  # fmt: skip
    return ev
