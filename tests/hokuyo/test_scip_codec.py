"""Tests of the SCIP codec (devices/hokuyo/scip/): encoders, the reply parser, the command parser.

Fixed cases use byte sequences from the protocol reference (scip.md sections
2-5); property tests check round trips, chunking independence, garbage
tolerance and that a corrupted reply never turns into a wrong scan.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers.scip_messages import event_key as key
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ranger_driver.devices.hokuyo import scip
from ranger_driver.devices.hokuyo.scip import (
    BadReply,
    Command,
    CommandParser,
    InfoReply,
    Reply,
    ScanReply,
    ScipParser,
    SwitchReply,
    checksum,
    decode_values,
    encode_info_reply,
    encode_interleaved,
    encode_reply,
    encode_scan_reply,
    encode_scip1_reply,
    encode_scip1_scan_reply,
    encode_values,
    parse_ii,
    parse_pp,
    parse_v_params,
    parse_vv,
)

PROPS = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def feed_all(data: bytes, cuts: list[int] | None = None, fast: bool = True) -> list:
    parser = ScipParser(fast=fast)
    events = []
    if cuts is None:
        events += parser.feed(data)
    else:
        last = 0
        for c in sorted(set(cuts)) + [len(data)]:
            events += parser.feed(data[last:c])
            last = c
    return [key(e) for e in events]


# --- encoders against the reference's own examples -------------------------------------


@pytest.mark.parametrize(
    "status, line",
    [(b"00", b"00P"), (b"99", b"99b"), (b"02", b"02R"), (b"03", b"03S"), (b"0C", b"0Cc"),
     (b"0E", b"0Ee"), (b"0M", b"0Mm"), (b"10", b"10Q")],
)  # fmt: skip
def test_status_line_checksums_match_reference_table(status, line):
    assert scip.status_line(status) == line + b"\n"


def test_spec_encoding_examples():
    assert encode_values([1234], 2) == b"CB"
    assert encode_values([5432], 3) == b"1Dh"
    assert encode_values([16_000_000], 4) == b"m2@0"
    assert decode_values(b"CB1Dh", 1).size == 5
    assert decode_values(b"m2@0", 4).tolist() == [16_000_000]


def test_command_encoders():
    assert scip.cmd_md(44, 46, 1, 0, 1) == b"MD0044004601001\n"
    assert scip.cmd_md(0, 1080, 1, 0, 0, kind="ME", tag="a1") == b"ME0000108001000;a1\n"
    assert scip.cmd_gd(44, 725, 1) == b"GD0044072501\n"
    assert scip.cmd_gd(0, 768, 3, kind="GS") == b"GS0000076803\n"
    assert scip.cmd_simple("QT") == b"QT\n"
    assert scip.cmd_tm(1, tag="b") == b"TM1;b\n"
    assert scip.cmd_ss(115200) == b"SS115200\n"
    assert scip.cmd_cr(0) == b"CR00\n"
    assert scip.cmd_hs(0) == b"HS0\n"
    assert scip.cmd_scip2() == b"SCIP2.0\n"
    assert scip.cmd_scip1_v() == b"V\n"
    assert scip.cmd_scip1_g(0, 768, 1) == b"G00076801\n"
    with pytest.raises(ValueError):
        scip.cmd_md(0, 10, kind="GD")


def test_spec_md_exchange_decodes():
    # scip.md 2.5: a one-scan MD for 3 steps; 068 = 392 mm, 067 = 391 mm
    data = b"MD0044004601001\n00P\n\nMD0044004601000\n99b\n01_2b\n068068067I\n\n"
    ack, scan = ScipParser().feed(data)
    assert isinstance(ack, Reply) and ack.command == "MD" and ack.status == "00"
    assert isinstance(scan, ScanReply)
    assert (scan.start, scan.end, scan.cluster, scan.skip, scan.remaining) == (44, 46, 1, 0, 0)
    assert scan.status == "99" and scan.ranges.tolist() == [392, 392, 391]
    assert scan.timestamp == decode_values(b"01_2", 4)[0]
    assert scan.offset == len(b"MD0044004601001\n00P\n\n")


# --- parser: fixed cases ------------------------------------------------------------------


def test_info_checksum_excludes_semicolon_and_bad_sum_is_rejected():
    good = b"PP\n00P\nDMIN:20;4\nDMAX:5600;_\n\n"
    (ev,) = ScipParser().feed(good)
    assert isinstance(ev, InfoReply) and ev.fields == {"DMIN": "20", "DMAX": "5600"}
    (bad,) = ScipParser().feed(good.replace(b"20;4", b"21;4"))
    assert isinstance(bad, BadReply) and bad.reason == "checksum" and bad.offset == 0


def test_ii_lines_with_arrow_bug_are_accepted_only_when_lenient():
    text = b"SBPS:19200[bps]<-Default setting by user"
    line = text + b";" + bytes([checksum(text[: text.find(b"<-")])]) + b"\n"
    data = b"II\n00P\n" + line + b"\n"
    (ev,) = ScipParser().feed(data)
    assert isinstance(ev, InfoReply) and ev.fields["SBPS"].startswith("19200")
    (ev,) = ScipParser(lenient_ii=False).feed(data)
    assert isinstance(ev, BadReply) and ev.reason == "checksum"


def test_scip1_v_without_empty_line_then_switch_reply():
    # the Player capture: the host flushed the V reply's final LF (scip.md 12.2)
    v = (
        b"V\n0\nVEND:Hokuyo Automatic Co.,Ltd.\nPROD:SOKUIKI Sensor URG-04LX\n"
        b"FIRM:3.1.04,07/08/02(20-4095[mm],240[deg],44-725[step],600[rpm])\n"
        b"PROT:00003,(SCIP 1.0)\nSERI:H0706400\nSTAT:FW Normal[FinalDist with shadow  ]\n"
    )
    events = ScipParser().feed(v + b"SCIP2.0\n0\n\n")
    assert [type(e) for e in events] == [InfoReply, SwitchReply]
    info, switch = events
    assert info.scip1 and info.command == "V" and info.fields["SERI"] == "H0706400"
    assert switch.ok and switch.status == "0" and switch.offset == len(v)
    pp = parse_v_params(info.fields)
    assert (pp.dmin, pp.dmax, pp.amin, pp.amax, pp.scan_rpm) == (20, 4095, 44, 725, 600)
    assert scip.firmware_major(info.fields["FIRM"]) == 3


def test_switch_reply_from_scip2_unit_and_refusal():
    (ev,) = ScipParser().feed(b"SCIP2.0\n0Ee\n\n")
    assert isinstance(ev, SwitchReply) and ev.status == "0E" and ev.ok
    (ev,) = ScipParser().feed(b"SCIP2.0\nE\n\n")
    assert isinstance(ev, SwitchReply) and not ev.ok


def test_scip1_qt_answer_and_g_reply():
    (ev,) = ScipParser().feed(b"QT\nE\n\n")
    assert isinstance(ev, Reply) and ev.scip1 and ev.status == "E" and ev.command == "QT"
    values = list(range(100, 100 + 682 * 3, 3))
    values = [v % 4096 for v in values]
    data = encode_scip1_scan_reply(b"G04472501", values)
    (ev,) = ScipParser().feed(data)
    assert isinstance(ev, ScanReply) and ev.command == "G" and ev.timestamp is None
    assert (ev.start, ev.end, ev.cluster) == (44, 725, 1) and ev.ranges.tolist() == values
    (ev,) = ScipParser().feed(data[:-20] + b"\n\n")  # truncated
    assert isinstance(ev, BadReply) and ev.reason == "length"


def test_tm1_reply_carries_time():
    data = encode_reply(b"TM1;ab", b"00", scip.encode_timestamp_line(123456))
    (ev,) = ScipParser().feed(data)
    assert isinstance(ev, Reply) and ev.timestamp == 123456 and ev.tag == "ab"


def test_error_status_reply_and_status_line_checksum():
    (ev,) = ScipParser().feed(b"GD0044072501\n10Q\n\n")
    assert isinstance(ev, Reply) and ev.status == "10"
    # a status line with a wrong checksum is no reply at all: skipped as garbage
    (ev,) = ScipParser().feed(b"GD0044072501\n10R\n\n")
    assert isinstance(ev, BadReply) and ev.reason == "garbage"


def test_stray_nul_and_empty_lines_are_ignored():
    events = ScipParser().feed(b"\x00\n\n\x00BM\n00P\n\n\n\nQT\n00P\n\n")
    assert [(type(e), getattr(e, "command", None)) for e in events] == [
        (Reply, "BM"),
        (Reply, "QT"),
    ]
    assert events[0].offset == 4


def test_lost_terminator_keeps_next_reply():
    # a dropped LF merges two replies into one block; the second still decodes
    scan = encode_scan_reply(b"GD0000000901", b"00", 77, encode_values(range(10), 3))
    data = b"BM\n00P\n" + scan
    events = ScipParser().feed(data)
    assert isinstance(events[0], Reply) and events[0].command == "BM"
    assert isinstance(events[-1], ScanReply) and events[-1].ranges.tolist() == list(range(10))
    assert events[-1].offset == 7


def test_garbage_glued_to_echo_is_skipped_and_reported():
    scan = encode_scan_reply(b"MD0000000901000", b"99", 5, encode_values(range(10), 3))
    events = ScipParser().feed(b"\xff\xfe junk" + scan)
    assert [type(e) for e in events] == [BadReply, ScanReply]
    assert events[0].reason == "garbage" and events[0].offset == 0
    assert events[1].offset == 7


def test_overflow_bounds_memory():
    parser = ScipParser()
    noise = b"x" * 5000
    events = []
    for _ in range(40):
        events += parser.feed(noise)
        assert len(parser._buf) <= scip.MAX_BLOCK + len(noise)
    assert any(isinstance(e, BadReply) and e.reason == "overflow" for e in events)
    (ev,) = parser.feed(b"\n\nBM\n00P\n\n")[-1:]
    assert isinstance(ev, Reply) and ev.command == "BM"


def test_parse_records():
    pp = parse_pp(
        {"MODL": "UTM-30LX", "DMIN": "23", "DMAX": "60000", "ARES": "1440", "AMIN": "0",
         "AMAX": "1080", "AFRT": "540", "SCAN": "2400"}
    )  # fmt: skip
    assert (pp.model, pp.dmin, pp.dmax, pp.ares, pp.amin, pp.amax, pp.afrt, pp.scan_rpm) == (
        "UTM-30LX", 23, 60000, 1440, 0, 1080, 540, 2400,
    )  # fmt: skip
    with pytest.raises(ValueError, match="AFRT"):
        parse_pp({"DMIN": "1", "DMAX": "2", "ARES": "3", "AMIN": "4", "AMAX": "5", "SCAN": "6"})
    with pytest.raises(ValueError, match="DMAX"):
        parse_pp({"DMIN": "1", "DMAX": "x", "ARES": "3", "AMIN": "4", "AMAX": "5", "AFRT": "1",
                  "SCAN": "6"})  # fmt: skip
    vv = parse_vv({"VEND": "v", "PROD": "p", "FIRM": "f", "PROT": "SCIP 2.0", "SERI": "s"})
    assert (vv.vendor, vv.product, vv.firmware, vv.protocol, vv.serial) == (
        "v", "p", "f", "SCIP 2.0", "s",
    )  # fmt: skip
    ii = parse_ii({"LASR": "ON", "TIME": "001957", "STAT": "Sensor works well."})
    assert ii.laser_on is True and ii.time == 6487 and ii.status == "Sensor works well."
    assert parse_ii({"TIME": "<Sfk"}).time is None


# --- property tests -----------------------------------------------------------------------


@PROPS
@given(st.integers(1, 5).flatmap(lambda w: st.tuples(
    st.just(w), st.lists(st.integers(0, (1 << (6 * w)) - 1), max_size=300))))  # fmt: skip
def test_values_round_trip(case):
    width, values = case
    chars = encode_values(values, width)
    assert len(chars) == width * len(values)
    assert all(0x30 <= c <= 0x6F for c in chars)
    assert decode_values(chars, width).tolist() == values


@st.composite
def scan_cases(draw, kinds=("GD", "GS", "GE", "MD", "MS", "ME"), max_steps=1100):
    kind = draw(st.sampled_from(kinds))
    start = draw(st.integers(0, 200))
    end = start + draw(st.integers(0, max_steps - 1))
    cluster = draw(st.integers(0, 12))
    c = max(cluster, 1)
    count = draw(st.sampled_from(sorted({(end - start + 1) // c, -(-(end - start + 1) // c)})))
    if count == 0:
        end, count = start + c - 1, 1
    width = 2 if kind[1] == "S" else 3
    top = (1 << (6 * width)) - 1
    ranges = draw(st.lists(st.integers(0, top), min_size=count, max_size=count))
    tag = draw(st.none() | st.text("abcXYZ019 ._+@", min_size=1, max_size=16))
    ts = draw(st.integers(0, 0xFFFFFF))
    params = f"{start:04d}{end:04d}{cluster:02d}"
    skip = remaining = None
    if kind[0] == "M":
        skip, remaining = draw(st.integers(0, 9)), draw(st.integers(0, 99))
        params += f"{skip}{remaining:02d}"
    echo = (kind + params + ("" if tag is None else ";" + tag)).encode()
    intensities = None
    if kind[1] == "E":
        intensities = draw(st.lists(st.integers(0, top), min_size=count, max_size=count))
        chars = encode_interleaved(np.array(ranges), np.array(intensities), width)
    else:
        chars = encode_values(ranges, width)
    status = b"99" if kind[0] == "M" else b"00"
    reply = encode_scan_reply(echo, status, ts, chars)
    expect = dict(command=kind, start=start, end=end, cluster=cluster, skip=skip,
                  remaining=remaining, timestamp=ts, ranges=ranges, intensities=intensities,
                  tag=tag, status=status.decode())  # fmt: skip
    return reply, expect


def check_scan(ev, expect):
    assert isinstance(ev, ScanReply), ev
    got = dict(command=ev.command, start=ev.start, end=ev.end, cluster=ev.cluster, skip=ev.skip,
               remaining=ev.remaining, timestamp=ev.timestamp, ranges=ev.ranges.tolist(),
               intensities=None if ev.intensities is None else ev.intensities.tolist(),
               tag=ev.tag, status=ev.status)  # fmt: skip
    assert got == expect
    assert ev.ranges.dtype == np.int64


@PROPS
@given(scan_cases())
def test_scan_reply_round_trip(case):
    reply, expect = case
    for fast in (True, False):
        (ev,) = ScipParser(fast=fast).feed(reply)
        check_scan(ev, expect)
        assert ev.offset == 0


def _info(draw_fields):
    return encode_info_reply(b"VV", draw_fields)


@st.composite
def streams(draw):
    """A device->host stream: a mix of replies of every kind, with optional garbage."""
    parts = []
    for _ in range(draw(st.integers(1, 6))):
        which = draw(st.integers(0, 6))
        if which == 0:
            parts.append(draw(scan_cases(max_steps=300))[0])
        elif which == 1:
            parts.append(encode_info_reply(b"PP", [("DMIN", "20"), ("DMAX", "5600")]))
        elif which == 2:
            parts.append(encode_reply(b"BM", draw(st.sampled_from([b"00", b"02", b"10"]))))
        elif which == 3:
            parts.append(b"SCIP2.0\n0\n\n")
        elif which == 4:
            parts.append(encode_scip1_reply(b"V", b"0", [b"VEND:x", b"FIRM:3.1"]))
        elif which == 5:
            parts.append(encode_scip1_scan_reply(b"G00000901", list(range(10))))
        else:
            parts.append(draw(st.binary(max_size=40)))
    return b"".join(parts)


@PROPS
@given(streams(), st.lists(st.integers(0, 4000), max_size=30))
def test_chunking_gives_identical_events(data, cuts):
    cuts = [c % (len(data) + 1) for c in cuts]
    assert feed_all(data, cuts) == feed_all(data)


@PROPS
@given(streams(), st.binary(max_size=8))
def test_fast_path_gives_the_generic_paths_events(data, noise):
    for stream in (data, noise + data, data.replace(b"\n", b"\n\x00", 1)):
        assert feed_all(stream) == feed_all(stream, fast=False)


@PROPS
@given(streams())
def test_one_byte_at_a_time_equals_one_feed(data):
    assert feed_all(data, list(range(len(data)))) == feed_all(data)


@PROPS
@given(st.binary(max_size=3000))
def test_garbage_never_raises(data):
    events = ScipParser().feed(data)
    assert all(isinstance(e, (Reply, InfoReply, ScanReply, SwitchReply, BadReply)) for e in events)


@PROPS
@given(st.binary(max_size=300), scan_cases(max_steps=300))
def test_reply_after_garbage_is_decoded(garbage, case):
    reply, expect = case
    events = ScipParser().feed(garbage + b"\n\n" + reply)
    check_scan(events[-1], expect)
    assert events[-1].offset == len(garbage) + 2


@PROPS
@given(scan_cases(kinds=("GD", "GS", "GE", "MD", "MS", "ME"), max_steps=400), st.data())
def test_corrupted_byte_never_gives_a_wrong_scan(case, data):
    reply, expect = case
    # the adapter can only trust what the protocol protects; cluster 1 keeps step counts exact
    if expect["cluster"] > 1:
        return
    pos = data.draw(st.integers(0, len(reply) - 1))
    new = data.draw(st.integers(0, 255).filter(lambda b: b != reply[pos]))
    bad = reply[:pos] + bytes([new]) + reply[pos + 1 :]
    follow = encode_reply(b"QT", b"00")
    events = ScipParser().feed(bad + follow)
    scans = [e for e in events if isinstance(e, ScanReply)]
    for ev in scans:  # a change in the tag, skip or remaining count is not protected
        placed = (ev.command, ev.start, max(ev.cluster, 1))
        if placed != (expect["command"], expect["start"], max(expect["cluster"], 1)):
            # The echo has no checksum: a one-step scan stays self-consistent with a flipped
            # cluster digit. Then the echo differs from the request, which is what the
            # Hokuyo adapter compares it with (test_hokuyo_adapter: the echo test).
            assert pos < 12 and ev.echo[:12] != reply[:12]
        assert ev.timestamp == expect["timestamp"]
        assert ev.ranges.tolist() == expect["ranges"]
        got_i = None if ev.intensities is None else ev.intensities.tolist()
        assert got_i == expect["intensities"]
    if not scans:
        # no scan: then there was an error event, or the flip hid the reply's end (no event)
        assert any(isinstance(e, BadReply) for e in events) or bad.count(b"\n\n") < 1


@pytest.mark.parametrize("kind", ["GD", "GS", "ME", "MS"])
def test_every_single_byte_change_of_a_reply_is_caught(kind):
    n = 70  # more than one data line, values straddle line breaks
    width = 2 if kind[1] == "S" else 3
    rng = np.random.default_rng(7)
    ranges = rng.integers(0, 1 << (6 * width), n)
    chars = (
        encode_interleaved(ranges, ranges[::-1], width) if kind[1] == "E"
        else encode_values(ranges, width)
    )  # fmt: skip
    echo = (kind + "0100016901" + ("000" if kind[0] == "M" else "")).encode()
    reply = encode_scan_reply(echo, b"99" if kind[0] == "M" else b"00", 4242, chars)
    (good,) = ScipParser().feed(reply)
    assert good.ranges.tolist() == ranges.tolist()
    for pos in range(len(reply)):
        for new in {reply[pos] ^ 1, reply[pos] ^ 0x40, reply[pos] ^ 0x80, 10, 0x30, 0x6F}:
            if new == reply[pos]:
                continue
            bad = reply[:pos] + bytes([new]) + reply[pos + 1 :]
            events = ScipParser().feed(bad + b"QT\n00P\n\n")
            for ev in events:
                if isinstance(ev, ScanReply):  # only the unprotected echo fields may differ
                    assert ev.ranges.tolist() == good.ranges.tolist(), (pos, new)
                    assert ev.timestamp == good.timestamp and ev.start == good.start
            assert any(isinstance(e, BadReply) for e in events) or all(
                isinstance(e, ScanReply) for e in events[:-1]
            ), (pos, new, events)


@PROPS
@given(scan_cases(max_steps=300), st.integers(0, 7), st.data())
def test_bit_flip_in_data_is_an_error_event(case, bit, data):
    reply, expect = case
    header = reply.find(b"\n", reply.find(b"\n") + 1) + 1
    pos = data.draw(st.integers(header, len(reply) - 3))
    if reply[pos] == 10:
        return
    bad = reply[:pos] + bytes([reply[pos] ^ (1 << bit)]) + reply[pos + 1 :]
    events = ScipParser().feed(bad + b"\n\n")
    assert not any(isinstance(e, ScanReply) for e in events)
    assert any(isinstance(e, BadReply) for e in events) or bad.count(b"\n\n") == 0


# --- command parser -----------------------------------------------------------------------


def test_command_parser_terminators_and_fields():
    parser = CommandParser()
    got = parser.feed(b"VV\nPP\rII\r\nMD0044072501000;tag1\nSCIP2.0\nG00076801\n%ST\n\n")
    assert [c.text for c in got] == [
        "VV", "PP", "II", "MD0044072501000;tag1", "SCIP2.0", "G00076801", "%ST",
    ]  # fmt: skip
    md = got[3]
    assert (md.name, md.params, md.tag) == ("MD", "0044072501000", "tag1")
    assert (got[4].name, got[5].name, got[5].params, got[6].name) == (
        "SCIP2.0",
        "G",
        "00076801",
        "%ST",
    )
    assert got[0] == Command("VV", "VV", "", None)


@PROPS
@given(st.lists(st.sampled_from([b"VV", b"MD0000108001000", b"TM1;x y", b"QT", b"V", b"G00076801"]),
                max_size=10), st.sampled_from([b"\n", b"\r", b"\r\n"]),
       st.lists(st.integers(0, 200), max_size=10))  # fmt: skip
def test_command_parser_chunking(cmds, term, cuts):
    data = b"".join(c + term for c in cmds)
    whole = CommandParser().feed(data)
    assert [c.text.encode() for c in whole] == cmds
    parser = CommandParser()
    got, last = [], 0
    for c in sorted({x % (len(data) + 1) for x in cuts}) + [len(data)]:
        got += parser.feed(data[last:c])
        last = c
    assert got == whole


@PROPS
@given(st.binary(max_size=2000))
def test_command_parser_garbage(data):
    parser = CommandParser()
    for cmd in parser.feed(data):
        assert len(cmd.text) <= CommandParser.MAX_LINE
        assert "\n" not in cmd.text and "\r" not in cmd.text


def test_status_table():
    from ranger_driver.devices.hokuyo import status as ss

    assert ss.is_ok("00") and ss.is_ok("99") and not ss.is_ok("02")
    assert ss.is_soft("BM", "02") and ss.is_soft("CR", "03") and ss.is_soft("CR", "04")
    assert ss.is_soft("HS", "0C") and not ss.is_soft("GD", "02") and not ss.is_soft("BM", "01")
    assert ss.meaning("BM", "02") == "laser already on"
    assert ss.meaning("GD", "02") == "end step is not numeric"  # per-command beats generic
    assert ss.meaning("VV", "0E") == "undefined command"
    assert "hardware" in ss.meaning("MD", "55") and "verify" in ss.meaning("MD", "30")
    assert ss.meaning("QT", "zz") == "unknown status"
    assert ss.describe("CR", "03") == "CR status 03 (already at that speed)"
