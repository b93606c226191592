"""The "bytes still needed" hint (issue 29 item 2): a scan reply's size follows from its echo
line, so the Hokuyo adapter tells the transport how much of a reply begun in a read is still
to come (``ScipParser.still_needed``, ``Adapter.bytes_needed``), and the transport reads on
for it before it returns: a reply that arrives in two reads is handed over, and fed, whole.
"""

from __future__ import annotations

import os
import threading
import time
import tty

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ranger_driver.devices.hokuyo.scip import (
    ScanReply,
    ScipParser,
    encode_reply,
    encode_scan_reply,
    encode_values,
)
from ranger_driver.devices.hokuyo.scip.framing import expected_counts
from ranger_driver.transport import SerialTransport

PROPS = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _scan_reply(rng: np.random.Generator, command: bytes, start: int, end: int, cluster: int):
    echo = command + b"%04d%04d%02d" % (start, end, cluster)
    if command[:1] == b"M":
        echo += b"000"  # skip 0, remaining 00 (endless)
    count = expected_counts(start, end, cluster)[1]
    width = 2 if command[1:] == b"S" else 3
    per_step = 2 if command[1:] == b"E" else 1
    chars = encode_values(rng.integers(0, 1 << (6 * width), count * per_step), width)
    status = b"99" if command[:1] == b"M" else b"00"
    return encode_scan_reply(echo, status, int(rng.integers(0, 1 << 24)), chars)


@st.composite
def streams(draw) -> tuple[bytes, list[tuple[int, int, bool]]]:
    """Replies back to back, and (start, end, is a scan reply) of each."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    data, spans = b"", []
    for _ in range(draw(st.integers(1, 5))):
        kind = draw(st.sampled_from(["MD", "ME", "MS", "GD", "GE", "QT", "VV"]))
        if kind in ("QT", "VV"):
            reply = encode_reply(kind.encode(), b"00")
        else:
            start = draw(st.integers(0, 1080))
            end = draw(st.integers(start, min(start + 1200, 1080)))
            reply = _scan_reply(rng, kind.encode(), start, end, draw(st.integers(1, 4)))
        spans.append((len(data), len(data) + len(reply), kind not in ("QT", "VV")))
        data += reply
    return data, spans


def _expected(spans: list[tuple[int, int, bool]], seen: int, data: bytes) -> int:
    """What is missing, after ``seen`` bytes, of the scan reply they end inside (0 if none,
    or while its echo line is not whole)."""
    for start, end, scan in spans:
        if start < seen < end:
            echo_done = data.find(b"\n", start) < seen
            return end - seen if scan and echo_done else 0
    return 0


@PROPS
@given(stream=streams(), cuts=st.lists(st.integers(0, 1 << 15), max_size=6))
def test_still_needed_is_what_the_reply_begun_lacks(stream, cuts):
    data, spans = stream
    parser = ScipParser()
    last = 0
    for cut in sorted(c % (len(data) + 1) for c in cuts) + [len(data)]:
        cut = max(cut, last)  # (a reply completed at once may have passed this cut)
        piece = data[last:cut]
        need = parser.still_needed(piece)
        assert need == _expected(spans, cut, data), (last, cut)
        if need:  # what it says is missing completes the reply: its scan comes in one feed
            events = parser.feed(piece + data[cut : cut + need])
            assert events and isinstance(events[-1], ScanReply)
            cut += need
        else:
            parser.feed(piece)
        last = cut


@PROPS
@given(pending=st.binary(max_size=300), data=st.binary(max_size=300))
def test_still_needed_never_raises_on_garbage(pending, data):
    parser = ScipParser()
    parser.feed(pending)
    assert parser.still_needed(data) >= 0


def test_a_reply_that_ends_short_of_its_scan_size_needs_nothing_more():
    echo = b"MD0000108001000"
    begun = echo + b"\n10"
    parser = ScipParser()
    assert parser.still_needed(begun) > 1000  # a scan echo: a whole scan reply's size
    parser.feed(begun)
    # a refusal (status 10) ends with its empty line instead: nothing more is waited for
    assert parser.still_needed(encode_reply(echo, b"10")[len(begun) :]) == 0


def test_a_reply_in_two_reads_comes_back_from_one_read_call():
    reply = _scan_reply(np.random.default_rng(1), b"ME", 0, 1080, 1)
    master, slave = os.openpty()
    tty.setraw(master)
    port = SerialTransport(os.ttyname(slave))
    os.close(slave)
    parser = ScipParser()
    try:
        os.write(master, reply[:1500])
        rest = threading.Timer(0.05, os.write, (master, reply[1500:]))
        rest.start()
        data, _ = port.read(2.0, parser.still_needed)
        rest.join()
        assert data == reply  # the rest was waited for, within the same call
        assert [type(ev) for ev in parser.feed(data)] == [ScanReply]
        # without the hint the same read hands over the first part only
        os.write(master, reply[:1500])
        rest = threading.Timer(0.05, os.write, (master, reply[1500:]))
        rest.start()
        assert port.read(2.0)[0] == reply[:1500]
        rest.join()
        assert port.read(2.0)[0] == reply[1500:]
        # a rest that never comes: the read ends at its timeout with what came
        os.write(master, reply[:1500])
        t0 = time.monotonic()
        assert port.read(0.2, ScipParser().still_needed)[0] == reply[:1500]
        assert 0.15 <= time.monotonic() - t0 < 1.5
    finally:
        port.close()
        os.close(master)
