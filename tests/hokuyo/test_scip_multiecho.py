"""Multi-echo SCIP (HD/HE/ND/NE, devices/hokuyo/scip/multiecho.py): the codec and the fake.

A step's further echoes follow it, each after ``&`` (urg_library ``urg_sensor.c``,
``receive_data_line``); at most 3 echoes a step (``URG_MAX_ECHO``). Property tests: round
trips of the data and of whole replies, chunking, every one-byte corruption, garbage.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ranger_driver.devices.hokuyo.scip import (
    MAX_ECHOES,
    NO_ECHO,
    BadReply,
    Reply,
    ScanReply,
    ScipParser,
    SwitchReply,
    decode_echoes,
    encode_echoes,
    encode_reply,
    encode_scan_reply,
)
from ranger_driver.fakes.hokuyo.emulator import HokuyoFake
from ranger_driver.fakes.scene import scene_echoes

PROPS = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def echo_sets(draw, max_steps: int = 120):
    """(echoes, intensities or None): (MAX_ECHOES, steps), NO_ECHO after a step's last."""
    steps = draw(st.integers(1, max_steps))
    counts = np.array(draw(st.lists(st.integers(1, MAX_ECHOES), min_size=steps, max_size=steps)))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    values = rng.integers(0, 1 << 18, (MAX_ECHOES, steps))
    present = np.arange(MAX_ECHOES)[:, None] < counts[None, :]
    echoes = np.where(present, values, NO_ECHO)
    intens = None
    if draw(st.booleans()):
        intens = np.where(present, rng.integers(0, 1 << 18, (MAX_ECHOES, steps)), NO_ECHO)
    return echoes, intens


def _reply(echoes, intens, kind: str = "ND", ts: int = 777) -> bytes:
    multi = kind[0] == "N"
    steps = echoes.shape[1]
    echo = f"{kind}0010{10 + steps - 1:04d}01{'000' if multi else ''}".encode()
    return encode_scan_reply(echo, b"99" if multi else b"00", ts, encode_echoes(echoes, intens))


def test_the_urg_library_layout():
    # ND data of 3 steps, the second with two further echoes: 068 | 06>&06@&06A | 067
    data = b"06806>&06@&06A067"
    echoes, intens = decode_echoes(data, 3, False)
    assert intens is None
    assert echoes[:, 1].tolist() == [0x06 * 64 + 0x0E, 0x06 * 64 + 0x10, 0x06 * 64 + 0x11]
    assert echoes[1:, [0, 2]].tolist() == [[NO_ECHO, NO_ECHO], [NO_ECHO, NO_ECHO]]
    assert encode_echoes(echoes) == data


@PROPS
@given(echo_sets())
def test_echo_data_round_trip(case):
    echoes, intens = case
    got = decode_echoes(encode_echoes(echoes, intens), 3, intens is not None)
    assert not isinstance(got, str)
    assert got[0].tolist() == echoes.tolist()
    assert (got[1] is None) == (intens is None)
    if intens is not None:
        assert got[1].tolist() == intens.tolist()


@PROPS
@given(echo_sets(), st.sampled_from(["ND", "HD"]), st.lists(st.integers(0, 3000), max_size=12))
def test_reply_round_trip_in_any_chunks(case, kind, cuts):
    echoes, intens = case
    kind = kind[0] + ("E" if intens is not None else "D")
    reply = _reply(echoes, intens, kind)
    parser = ScipParser()
    events = []
    last = 0
    for cut in sorted(c % (len(reply) + 1) for c in cuts):
        events += parser.feed(reply[last:cut])
        last = cut
    events += parser.feed(reply[last:])
    (ev,) = events
    assert isinstance(ev, ScanReply) and ev.command == kind and ev.timestamp == 777
    assert ev.echoes.tolist() == echoes.tolist()
    assert ev.ranges.tolist() == echoes[0].tolist()
    if intens is None:
        assert ev.intensities is None and ev.echo_intensities is None
    else:
        assert ev.echo_intensities.tolist() == intens.tolist()
        assert ev.intensities.tolist() == intens[0].tolist()


@PROPS
@given(echo_sets(max_steps=60), st.data())
def test_every_one_byte_corruption_is_caught_or_harmless(case, data):
    echoes, intens = case
    reply = _reply(echoes, intens)
    pos = data.draw(st.integers(0, len(reply) - 1))
    new = data.draw(st.integers(0, 255).filter(lambda b: b != reply[pos]))
    bad = reply[:pos] + bytes([new]) + reply[pos + 1 :]
    events = ScipParser().feed(bad + encode_reply(b"QT", b"00"))
    header = reply.index(b"\n", reply.index(b"\n") + 1) + 1  # the echo line has no checksum
    for ev in events:
        if isinstance(ev, ScanReply) and pos >= header:
            # a changed byte past the echo line never gives other echoes (the 6-bit
            # checksums, and '&' <-> 'f' by 0x40 changes the character count)
            assert ev.echoes.tolist() == echoes.tolist()
    scans = [e for e in events if isinstance(e, ScanReply)]
    assert scans or any(isinstance(e, BadReply) for e in events) or bad.count(b"\n\n") < 1


@PROPS
@given(st.binary(max_size=400), st.sampled_from([b"ND0000002001000", b"NE0000002001000"]))
def test_garbage_data_never_raises(data, echo):
    body = b"99b\n00CBU\n" + data.replace(b"\n\n", b"\n")
    for ev in ScipParser().feed(echo + b"\n" + body + b"\n\n"):
        # (garbage may hold a "SCIP2.0" line and a status: a switch reply, as on the wire)
        assert isinstance(ev, ScanReply | BadReply | Reply | SwitchReply)
    assert isinstance(decode_echoes(data, 3, False), str | tuple)


@pytest.mark.parametrize(
    "data, why",
    [
        (b"&068", "'&'"),  # before the first step
        (b"068&", "'&'"),  # at the end, no echo after it
        (b"068&&069", "'&'"),
        (b"0680&69", "'&'"),  # inside a value
        (b"068&069&06:&06;", "more than 3"),
        (b"0680", "whole number"),
    ],
)
def test_bad_echo_layouts_say_what_is_wrong(data, why):
    got = decode_echoes(data, 3, False)
    assert isinstance(got, str) and why in got


def _run(fake: HokuyoFake, commands: bytes, until: float) -> list:
    fake.receive(commands, 0.0)
    out = bytearray()
    t = 0.0
    while t < until:
        t += 0.005
        out += fake.output(t)
    return ScipParser().feed(bytes(out))


def test_fake_utm30lx_ew_streams_the_scenes_echoes():
    fake = HokuyoFake(model="UTM-30LX-EW", start_time=0.0, seed=0)
    events = _run(fake, b"NE0000108001000\nHD0100020001\n", 0.2)
    ack = events[0]
    assert isinstance(ack, Reply) and ack.command == "NE" and ack.status == "00"
    scans = [e for e in events if isinstance(e, ScanReply)]
    streamed = [e for e in scans if e.command == "NE"]
    assert streamed and any(e.command == "HD" for e in scans)
    first = streamed[0]
    # revolution k of the fake's scene (its truth's scan_index; the first one is 0 here)
    want, strength = scene_echoes(fake.model, 0, 0, 3)
    assert first.echoes.tolist() == want[:, 0:1081].tolist()
    assert first.echo_intensities.tolist() == strength[:, 0:1081].tolist()
    assert (first.echoes[1] >= 0).sum() > 10 and (first.echoes[2] >= 0).sum() > 2
    single = next(e for e in scans if e.command == "HD")
    assert single.echo_intensities is None and single.echoes.shape == (3, 101)


@pytest.mark.parametrize("model", ["UST-10LX", "UST-20LX", "UTM-30LX", "URG-04LX-UG01"])
def test_single_echo_units_do_not_know_the_multi_echo_commands(model):
    fake = HokuyoFake(model=model, start_time=0.0)
    fake.scip2 = True  # (the URG-04LX-UG01 boots in SCIP 2.0 anyway)
    events = _run(fake, b"ND0044072501000\nHE0044072501\nQT\n", 0.4)
    answers = [(e.command, e.status) for e in events if isinstance(e, Reply)]
    assert answers[:2] == [("ND", "0E"), ("HE", "0E")]
    assert not any(isinstance(e, ScanReply) for e in events)


def test_scene_echo_one_is_the_single_echo_scene():
    from ranger_driver.fakes.scene import scene_scan

    fake = HokuyoFake(model="UTM-30LX-EW")
    for k in (0, 7, 40):
        echoes, strength = scene_echoes(fake.model, k, 3)
        ranges, intens = scene_scan(fake.model, k, 3)
        assert echoes[0].tolist() == ranges.tolist() and strength[0].tolist() == intens.tolist()
        further = echoes[1:] >= 0
        # a further echo lies behind the one before it
        assert (echoes[1][further[0]] > echoes[0][further[0]]).all()
        assert (echoes[2][further[1]] > echoes[1][further[1]]).all()
        assert not (further[1] & ~further[0]).any()


@PROPS
@given(echo_sets(), st.data())
def test_the_standard_layout_path_reads_what_the_line_by_line_one_reads(case, data):
    from ranger_driver.devices.hokuyo.scip.blocks import _data_chars, _standard_lines

    echoes, intens = case
    reply = _reply(echoes, intens)
    block = reply[:-1]  # the parser's block: up to the last LF before the empty line
    at = block.index(b"\n", block.index(b"\n", block.index(b"\n") + 1) + 1) + 1
    assert _standard_lines(block, at) == _data_chars(block, at) == encode_echoes(echoes, intens)
    pos = data.draw(st.integers(at, len(block) - 1))
    bad = block[:pos] + bytes([block[pos] ^ data.draw(st.integers(1, 255))]) + block[pos + 1 :]
    fast = _standard_lines(bad, at)
    assert fast is None or fast == _data_chars(bad, at)
