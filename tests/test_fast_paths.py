"""The replay speed-ups give the same results as the plain paths (issue 8).

Covered: the SCIP parser's run decoding (many same-layout replies per numpy call) against
reply-by-reply and generic parsing; the writer's narrow millimetre table and piecewise
writes against '%.3f' and ``format_scan``; ``Scan._from_owned`` against the constructor;
lazy scans (``Scan._from_exact``: floats made when read) against the float path;
the assembler leaving the adapter's arrays alone; raw-replay chunk joining; the local-port
read path of ``SerialTransport`` on a real pty.
"""

from __future__ import annotations

import os
import tty

import numpy as np
import pytest
from helpers import fed_in_pieces
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ranger_driver import logformat as fmt
from ranger_driver.assembler import INVALID_POLICIES, AssemblySettings, ScanAssembler, fill_invalid
from ranger_driver.devices.events import DeviceFrame, SensorSpec
from ranger_driver.devices.hokuyo.scip import (
    BadReply,
    ScanReply,
    ScipParser,
    encode_interleaved,
    encode_scan_reply,
    encode_values,
)
from ranger_driver.logwriter import LogWriter
from ranger_driver.model import Geometry, RangerConfig, Scan
from ranger_driver.transport import SerialTransport, TransportError

PROPS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _reference(values: np.ndarray) -> bytes:
    return "".join("%.3f " % v for v in np.asarray(values, float).tolist()).encode()  # noqa: UP031


def key(ev):
    if isinstance(ev, ScanReply):
        return (
            "scan", ev.echo, ev.command, ev.start, ev.end, ev.cluster, ev.skip, ev.remaining,
            ev.status, ev.timestamp, ev.ranges.dtype, ev.ranges.tolist(),
            None if ev.intensities is None else ev.intensities.tolist(), ev.offset, ev.tag,
        )  # fmt: skip
    return ev


def _stream(rng: np.random.Generator, n: int, kind: str, steps: int, vary_count: bool) -> bytes:
    parts = []
    for k in range(n):
        ranges = rng.integers(0, 1 << 18, steps)
        echo = b"%s0000%04d01%d%02d" % (
            kind.encode(),
            steps - 1,
            0,
            (n - k) % 100 if vary_count else 0,
        )
        if kind == "ME":
            chars = encode_interleaved(ranges, rng.integers(0, 1 << 18, steps))
        else:
            chars = encode_values(ranges, 3)
        parts.append(encode_scan_reply(echo, b"99", int(rng.integers(0, 1 << 24)), chars))
    return b"".join(parts)


def _events(data: bytes, cuts: list[int] | None = None, fast: bool = True) -> list:
    parser = ScipParser(fast=fast)
    if cuts is None:
        return [key(e) for e in parser.feed(data)]
    return [key(e) for e in fed_in_pieces(parser.feed, data, set(cuts))]


@PROPS
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(2, 12),
    kind=st.sampled_from(["ME", "MD"]),
    steps=st.sampled_from([1, 21, 22, 64, 181, 1081]),
    vary_count=st.booleans(),
    damage=st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), max_size=3),
)
def test_run_decoding_gives_the_reply_by_reply_events(seed, n, kind, steps, vary_count, damage):
    data = bytearray(_stream(np.random.default_rng(seed), n, kind, steps, vary_count))
    for pos, byte in damage:
        data[pos % len(data)] = byte
    data = bytes(data)
    whole = _events(data)
    size = len(data) // n
    assert whole == _events(data, list(range(0, len(data), size)))  # one reply per feed
    assert whole == _events(data, fast=False)  # the generic, line-by-line path


def test_a_clean_run_is_decoded_whole_and_a_damaged_reply_ends_it():
    rng = np.random.default_rng(3)
    data = bytearray(_stream(rng, 40, "ME", 1081, False))
    size = len(data) // 40
    data[17 * size + 300] ^= 0x01  # a data character: that reply's line checksum fails
    events = ScipParser().feed(bytes(data))
    scans = [e for e in events if isinstance(e, ScanReply)]
    bad = [e for e in events if isinstance(e, BadReply)]
    assert len(scans) == 39 and [b.offset for b in bad] == [17 * size]
    assert [s.offset for s in scans] == [k * size for k in range(40) if k != 17]
    assert all(s.ranges.flags.c_contiguous and s.ranges.dtype == np.int64 for s in scans)
    assert _events(bytes(data)) == _events(bytes(data), fast=False)


def test_every_millimetre_and_integer_intensity_matches_percent_format():
    i = np.arange(fmt.TABLE_MAX + 1)
    assert fmt.format_ranges(i / 1000.0) == _reference(i / 1000.0)
    assert fmt.format_intensities(i.astype(float)) == _reference(i.astype(float))
    indoor = np.arange(10000) / 1000.0  # all below 10 m: the padding-free table
    assert fmt.format_ranges(indoor) == _reference(indoor)
    for j in range(10000):
        assert fmt._MM6_TABLE[j].tobytes() == fmt.table_entry(fmt.MM_TABLE, j)


@PROPS
@given(
    st.lists(
        st.one_of(
            st.integers(0, 9999).map(lambda k: k / 1000.0),
            st.integers(0, 70000).map(lambda k: k / 1000.0),
            st.floats(-1e300, 1e300, allow_nan=False),
            st.sampled_from([-0.0, 9.9995, 10.0, 65.535, 65.536, 1e-300, -1e308, 1e308]),
        ),
        max_size=60,
    )
)
def test_ranges_and_intensities_match_percent_format(values):
    v = np.array(values, dtype=float)
    assert fmt.format_ranges(v) == _reference(v)
    assert fmt.format_intensities(v) == _reference(v)


def _scan(seed: int, intens: bool) -> Scan:
    rng = np.random.default_rng(seed)
    r = rng.integers(0, 60000, 50) / 1000.0
    return Scan(12.5, r, rng.integers(0, 5000, 50).astype(float) if intens else None, 7, 3)


@pytest.mark.parametrize("records", ["plain", "stamped", "both"])
@pytest.mark.parametrize("intens", [False, True])
@pytest.mark.parametrize("flush_lines", [False, True])
def test_write_scan_writes_format_scan_and_counts_its_lines(tmp_path, records, intens, flush_lines):
    geometry, config = (
        Geometry.single_element(),
        RangerConfig(-1.0, 1.0, 0.01, 0.02, 30.0, 0.001, 40.0),
    )
    path = tmp_path / "out.log"
    w = LogWriter(str(path), flush_lines=flush_lines)
    expected = b""
    for seed in range(5):
        scan = _scan(seed, intens)
        text = w.format_scan(scan, records, geometry, config)
        assert w.write_scan(scan, records, geometry, config) == text.count(b"\n")
        expected += text
    w.close()
    assert path.read_bytes() == fmt.HEADER + expected
    assert w.lines_written == expected.count(b"\n")


def test_from_owned_is_the_constructors_scan_without_the_copies():
    r, i = np.arange(5) / 1000.0, np.arange(5, dtype=float)
    a = Scan(1.5, r.copy(), i.copy(), 9, 2)
    b = Scan._from_owned(1.5, r, i, 9, 2)
    assert b.ranges is not None and np.shares_memory(b.ranges, r)  # frozen in place
    for s in (a, b):
        assert not s.ranges.flags.writeable and not s.intensities.flags.writeable
        assert s.ranges.dtype == s.intensities.dtype == np.float64
    assert (a.timestamp, a.device_timestamp, a.seq) == (b.timestamp, b.device_timestamp, b.seq)
    assert (
        a.ranges.tolist() == b.ranges.tolist() and a.intensities.tolist() == b.intensities.tolist()
    )
    with pytest.raises(ValueError, match="intensities has 4 values but ranges has 5"):
        Scan._from_owned(0.0, np.zeros(5), np.zeros(4), None, 0)
    c = Scan._from_owned(0.0, [1, 2], np.array([3, 4]), None, 0)  # not float64: copied
    assert c.ranges.dtype == c.intensities.dtype == np.float64 and not c.intensities.flags.writeable


def _unmade(scan: Scan) -> set[str]:
    """The float arrays of a lazy scan not made yet (their slots still empty)."""
    unmade = set()
    for name in ("ranges", "intensities"):
        try:
            Scan.__dict__[name].__get__(scan, Scan)
        except AttributeError:
            unmade.add(name)
    return unmade


def _float_path(raw: np.ndarray, valid: np.ndarray, policy: str, top: float) -> np.ndarray:
    """The plain path's ranges: metres first, then the invalid policy on the floats."""
    metres = raw / 1000.0
    if policy == "zero":
        return np.where(valid, metres, 0.0)
    if policy == "max":
        return np.where(valid, metres, top)
    return fill_invalid(metres, valid) if policy == "last-valid" else metres


@PROPS
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(2, 1100),
    policy=st.sampled_from(INVALID_POLICIES),
    invert=st.booleans(),
    intens=st.sampled_from(["none", "int64", "int32", "float"]),
    max_value=st.sampled_from([60000, 65535]),
)
def test_lazy_scans_equal_the_float_path(seed, n, policy, invert, intens, max_value):
    """A millimetre device's scans keep integers and make their floats only when read
    (``Scan._from_exact``): what is read then, and the log lines, are the float path's."""
    rng = np.random.default_rng(seed)
    spec = SensorSpec(model="UTM-30LX", min_value=23, max_value=max_value, steps_per_rev=1440,
                      front_step=540, first_step=0, last_step=1080, scan_rate=40.0)  # fmt: skip
    asm = ScanAssembler(AssemblySettings(invert=invert, invalid=policy, timestamps="host"))
    asm.set_spec(spec)
    raw = rng.integers(0, 70000, n)
    raw[rng.random(n) < 0.2] = rng.integers(0, 23)  # error codes
    inten = None
    if intens != "none":
        inten = rng.integers(0, 9000, n).astype(intens.replace("float", "float64"))
    scan = asm.assemble(DeviceFrame(values=raw, intensities=inten, arrival=5.0, first_step=0))
    assert scan.exact is not None and scan.size == n and scan.has_intensities == (inten is not None)
    formatted = LogWriter(os.devnull).format_scan(scan, "both")
    order = slice(None, None, -1) if invert else slice(None)
    want = _float_path(raw, raw >= 23, policy, max_value / 1000.0)[order]
    assert scan.ranges.tolist() == want.tolist() and not scan.ranges.flags.writeable
    if inten is None:
        assert scan.intensities is None
    else:
        assert scan.intensities.tolist() == inten[order].astype(float).tolist()
        assert scan.intensities.dtype == np.float64 and not scan.intensities.flags.writeable
    plain = Scan(
        scan.timestamp, want, None if inten is None else inten[order], scan.device_timestamp
    )
    assert formatted == LogWriter(os.devnull).format_scan(plain, "both")


@pytest.mark.parametrize("invert", [False, True])
def test_assembler_leaves_the_frames_arrays_alone(invert):
    spec = SensorSpec(model="UTM-30LX", min_value=23, max_value=60000, steps_per_rev=1440,
                      front_step=540, first_step=0, last_step=1080, scan_rate=40.0)  # fmt: skip
    asm = ScanAssembler(AssemblySettings(invert=invert, timestamps="host"))
    asm.set_spec(spec)
    values, intens = np.array([100, 2000, 30000]), np.array([1, 2, 3])
    frame = DeviceFrame(values=values, intensities=intens, arrival=5.0, first_step=0)
    scan = asm.assemble(frame)
    assert values.flags.writeable and intens.flags.writeable
    assert not scan.ranges.flags.writeable and not scan.intensities.flags.writeable
    order = slice(None, None, -1) if invert else slice(None)
    assert scan.ranges.tolist() == (values / 1000.0)[order].tolist()
    assert scan.intensities.tolist() == intens[order].astype(float).tolist()
    assert scan.ranges.flags.c_contiguous and scan.intensities.flags.c_contiguous


def test_local_port_reads_come_straight_from_the_descriptor():
    master, slave = os.openpty()
    tty.setraw(master)
    port = SerialTransport(os.ttyname(slave))
    os.close(slave)
    try:
        assert port._fd is not None
        assert port.read(0.01)[0] == b""
        os.write(master, b"QT\n00P\n\n")
        got = b""
        for _ in range(50):  # bounded: each read waits at most 0.1 s for data
            got += port.read(0.1)[0]
            if len(got) >= 8:
                break
        assert got == b"QT\n00P\n\n"
        os.close(master)
        master = -1
        with pytest.raises(TransportError, match="read failed"):
            for _ in range(50):
                port.read(0.1)
    finally:
        port.close()
        if master >= 0:
            os.close(master)


def test_url_ports_keep_pyserials_reads():
    port = SerialTransport("loop://")
    try:
        assert port._fd is None
        port.write(b"abc")
        assert port.read(0.1)[0] == b"abc"
    finally:
        port.close()


def test_latency_probe_sees_each_written_frames_arrival(tmp_path):
    from ranger_driver.session import ScanPipeline

    spec = SensorSpec(model="UTM-30LX", min_value=23, max_value=60000, steps_per_rev=1440,
                      front_step=540, last_step=1080, scan_rate=40.0)  # fmt: skip
    writer = LogWriter(str(tmp_path / "p.log"))
    pipeline = ScanPipeline(ScanAssembler(AssemblySettings(timestamps="host")), writer, max_scans=2)
    seen: list[float] = []
    pipeline.latency_probe = seen.append
    frames = [DeviceFrame(np.array([100, 200]), None, arrival=t) for t in (1.0, 1.025, 1.05)]
    pipeline.handle([spec, *frames])
    writer.close()
    assert seen == [1.0, 1.025]  # the third is past max_scans: not written, not probed


def _data_lines(seed: int, chars: int) -> bytes:
    """The data lines of a SCIP 2.0 reply carrying ``chars`` encoded characters."""
    rng = np.random.default_rng(seed)
    values = encode_values(rng.integers(0, 1 << 18, -(-chars // 3)), 3)[:chars]
    lines = encode_scan_reply(b"MD0000000001000", b"99", 1234, values).split(b"\n")
    return b"".join(line + b"\n" for line in lines[3:-2])  # after echo, status, timestamp


@PROPS
@given(
    seed=st.integers(0, 2**32 - 1),
    chars=st.sampled_from([1, 2, 3, 63, 64, 65, 128, 129, 500, 3243, 6486]),
    damage=st.lists(st.tuples(st.integers(0, 10**5), st.integers(0, 255)), max_size=3),
)
def test_data_fast_gives_the_line_by_line_digits_or_refuses(seed, chars, damage):
    from ranger_driver.devices.hokuyo.scip.blocks import _data_slow
    from ranger_driver.devices.hokuyo.scip.fast import data_fast

    block = bytearray(_data_lines(seed, chars))
    for pos, byte in damage:
        block[pos % (len(block) - 1)] = byte  # the last LF stays: callers check it
    block = bytes(block)
    fast, slow = data_fast(block, 0), _data_slow(block, 0)
    if fast is not None:  # accepted: the digits the careful path reads
        assert isinstance(slow, np.ndarray) and fast.dtype == slow.dtype == np.float32
        assert fast.tolist() == slow.tolist()
    elif not damage:
        pytest.fail("a flawless standard block was refused")
    if not isinstance(slow, np.ndarray):  # the careful path finds a fault: never accepted
        assert fast is None


@PROPS
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.sampled_from([1, 3, 8, 9, 50, 1081]),
    records=st.sampled_from(["plain", "stamped", "both"]),
    intens=st.booleans(),
    big=st.booleans(),
    tails=st.booleans(),
)
def test_exact_integer_scans_format_as_their_floats_do(seed, n, records, intens, big, tails):
    """The live path's scans (``Scan.exact``: whole mm and integer intensities straight
    from the tables, time and count formatted once) against the same scan formatted from
    its floats, and every line against a plain per-value '%.3f' reference."""
    rng = np.random.default_rng(seed)
    mm = rng.integers(0, 70000 if big else 9999, n)  # past 65535: not in the table
    counts = rng.integers(0, 70000 if big else 5000, n) if intens else None
    t = float(rng.uniform(0, 2e9))
    geometry = Geometry.single_element() if tails else None
    config = RangerConfig(-1.0, 1.0, 0.01, 0.02, 30.0, 0.001, 40.0) if tails else None
    fl = None if counts is None else counts.astype(float)
    exact = Scan._from_owned(t, mm / 1000.0, fl, 7, 3, (mm, counts))
    plain = Scan(t, mm / 1000.0, None if fl is None else fl.copy(), 7, 3)
    lazy = Scan._from_exact(t, mm, counts, None, 7, 3)
    w = LogWriter(os.devnull)
    got = w.format_scan(exact, records, geometry, config)
    assert got == w.format_scan(plain, records, geometry, config)
    assert w.format_scan(lazy, records, geometry, config) == got
    if n > fmt.SMALL_LINE and not big:  # all in the tables: the lazy scan made no floats
        assert _unmade(lazy) == ({"ranges", "intensities"} if intens else {"ranges"})
    assert lazy.ranges.tolist() == plain.ranges.tolist() and lazy.size == n
    assert lazy.has_intensities == intens
    assert (lazy.intensities is None) if fl is None else lazy.intensities.tolist() == fl.tolist()
    tail = fmt.format_stamped_tail(geometry, config)
    subtypes = [(1, mm / 1000.0), (3, fl)] if records != "stamped" else []
    subtypes += [(2, mm / 1000.0), (4, fl)] if records != "plain" else []
    want = b"".join(
        fmt.line_header(t, w.host, w.robot, w.index, 1, sub)
        + fmt.format_count(n)
        + _reference(values)
        + (tail if sub in (2, 4) else b"")
        + b"\n"
        for sub, values in subtypes
        if values is not None
    )
    assert got == want
    w.close()
