"""Codecs and adapters of the streaming rotating lidars: LDROBOT (ldlidar), LDS-01, XV-11.

The worked byte examples of the protocol notes, then properties shared by the three
families: random packets encode -> decode, any chunking, garbage between packets, every
one-byte corruption caught where the checksum can see it, resync within one packet.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ranger_driver.devices import ldlidar, lds01, xv11
from ranger_driver.devices.events import (
    DeviceFailure,
    DeviceInfo,
    DeviceWarning,
    Rejected,
    SampleBatch,
    SensorSpec,
)

# A real LD19 packet (CRC valid), from a public firmware test of a stream framer.
LD19_REAL = bytes.fromhex(
    "542c6808ab7ee000e4dc00e2d900e5d500e3d300e4d000e9cd00e4ca00e2c700e9c500e5c200e5c000e5be823a1a50"
)
XV11_EXAMPLE = bytes.fromhex("FA A0 00 4B E8 03 F4 01 35 80 00 00 C4 49 28 00 FF 3F 01 00 A3 3D")


def batches(adapter, chunks, t0: float = 1.0) -> list:
    """The events of ``chunks`` fed one read apart, and of the flush after the last (a read
    inside a turn may be held until the turn ends: ``SpinningAdapter.flush``)."""
    events = []
    for k, chunk in enumerate(chunks):
        adapter.receive_data(chunk, t0 + k * 0.001)
        events += adapter.next_events()
    adapter.flush(t0 + len(chunks) * 0.001)
    return events + adapter.next_events()


def samples(events) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    got = [e for e in events if isinstance(e, SampleBatch)]
    if not got:
        return np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool)
    angles = np.concatenate([b.angles for b in got])
    values = np.concatenate([b.values for b in got])
    valid = np.concatenate([b.values > 0 if b.valid is None else b.valid for b in got])
    return angles, values, valid


def rejects(events) -> dict[str, int]:
    out: dict[str, int] = {}
    for e in events:
        if isinstance(e, Rejected):
            out[e.reason] = out.get(e.reason, 0) + 1
    return out


# --- worked examples ---------------------------------------------------------------------------


def test_crc8_check_values():
    assert ldlidar.crc8(b"123456789") == 0xC3
    assert ldlidar.CRC_TABLE[1] == 0x4D and ldlidar.CRC_TABLE[255] == 0xA8


def test_real_ld19_packet():
    assert len(LD19_REAL) == 47 and ldlidar.crc8(LD19_REAL[:46]) == 0x50
    d = ldlidar.decode_rows(np.frombuffer(LD19_REAL, np.uint8).reshape(1, 47))
    assert d.angles[0] == pytest.approx(324.27) and d.angles[-1] == pytest.approx(334.70)
    # the doc gives the step as 1043/11 = 0.948 deg (the SDK's integer division: 0.94)
    assert d.angles[1] - d.angles[0] == pytest.approx(10.43 / 11)
    assert d.values[0] == 224 and d.quality[0] == 0xE4
    assert d.device_time == 6714
    assert d.rate == pytest.approx(2152 / 360)


def test_synthetic_ld06_example():
    distances = [0 if i == 5 else 1000 + 10 * i for i in range(12)]
    intensities = [0 if i == 5 else 200 for i in range(12)]
    packet = ldlidar.encode_packet(3600, 1000, 1330, distances, intensities, 12345)
    assert packet.hex(" ").upper().startswith("54 2C 10 0E E8 03 E8 03 C8 F2 03 C8")
    assert packet.hex(" ").upper().endswith("32 05 39 30 EA")
    d = ldlidar.decode_rows(np.frombuffer(packet, np.uint8).reshape(1, 47))
    np.testing.assert_allclose(d.angles, 10.0 + 0.3 * np.arange(12))
    assert d.values.tolist() == distances


def test_ldlidar_commands():
    assert ldlidar.START.hex(" ").upper() == "54 A0 04 00 00 00 00 5E"
    assert ldlidar.STOP.hex(" ").upper() == "54 A1 04 00 00 00 00 4A"
    assert ldlidar.command(0xA2, 2160).hex(" ").upper() == "54 A2 04 70 08 00 00 A1"


def test_lds01_example_header_and_reading():
    packet = lds01.encode_packet(0, 3000, [1500] * 6, [800] * 6)
    assert packet[:4] == bytes.fromhex("FA A0 B8 0B")
    assert packet[4:10] == bytes.fromhex("DC 05 20 03 00 00")
    d = lds01.decode_rows(np.frombuffer(packet, np.uint8).reshape(1, 42))
    assert d.values.tolist() == [800] * 6 and d.quality.tolist() == [1500] * 6
    assert d.rate == pytest.approx(5.0) and d.angles.tolist() == [0, 1, 2, 3, 4, 5]


def test_lds01_checksum_rule_is_a_community_one():
    # The protocol notes found no LDS-01 checksum (ROBOTIS' driver skips it); an Arduino
    # HLS-LFCD2 library (NirC1/HLS-LFCD2_lidar) checks 0xFF - sum(bytes 0..39) against byte
    # 40 or 41. This adapter checks that rule (and the folds, test above) and falls back
    # to no check (with a warning) when a unit's packets never satisfy one.
    packet = lds01.encode_packet(3, 3000, [1] * 6, [2] * 6)
    assert packet[40] == packet[41] == (0xFF - sum(packet[:40])) & 0xFF
    adapter = lds01.create({})
    adapter.start(0.0)
    assert adapter.data_to_send() == b"b"
    unknown_rule = [bytearray(lds01.encode_packet(j, 3000, [1] * 6, [900] * 6)) for j in range(60)]
    for p in unknown_rule:
        p[40] ^= 0x55
        p[41] ^= 0x55
    events = batches(adapter, [bytes(p) for p in unknown_rule] * 2)
    assert any(isinstance(e, DeviceWarning) and "sum-8" in e.message for e in events)
    assert samples(events)[1].size >= 6 * 59  # the second turn is accepted unverified


def _lds01_turn(rule: str, seed: int = 0) -> list[bytes]:
    rng = np.random.default_rng(seed)
    return [
        lds01.encode_packet(j, 3000, rng.integers(0, 4000, 6).tolist(),
                            rng.integers(120, 3500, 6).tolist(), rule)
        for j in range(60)
    ]  # fmt: skip


@pytest.mark.parametrize("rule", list(lds01.RULES))
def test_lds01_accepts_a_packet_passing_any_known_rule_and_counts_which(rule):
    """No source decides the LDS-01's check bytes (devices/lds01.py): the sum-8 rule
    (NirC1/HLS-LFCD2_lidar) and the XV-11 fold (kaiaai/LDS LDS_HLS_LFCD2.cpp, lds2d) are
    both accepted, each counted and named once as device info."""
    packets = _lds01_turn(rule)
    other = "fold" if rule == "sum-8" else "sum-8"
    masks = lds01.rule_masks(np.frombuffer(b"".join(packets), np.uint8).reshape(60, 42))
    assert masks[rule].all() and masks[other].sum() <= 2  # the other rule: a chance pass
    adapter = lds01.create({})
    adapter.start(0.0)
    events = batches(adapter, packets * 2)
    assert samples(events)[0].size == 2 * 360 and not rejects(events)
    assert adapter.checked and adapter.rules[rule] == 120
    assert sum(adapter.rules.values()) - adapter.rules[rule] <= 2  # a chance pass, at most
    named = [e.fields["check bytes"] for e in events
             if isinstance(e, DeviceInfo) and "check bytes" in e.fields]  # fmt: skip
    assert named[0] == lds01.RULES[rule] and len(named) == len(set(named))


def test_lds01_a_changed_data_byte_is_caught_under_every_rule():
    """Any one-byte change of bytes 0..39 fails the sum-8 rule; the fold over 20 words
    misses a few (a high bit of an early word weighs 2**34 and more, beyond what the fold
    keeps): each rule catches what it can, and accepting both costs little."""
    rng = np.random.default_rng(7)
    for rule in lds01.RULES:
        caught = total = 0
        for packet in _lds01_turn(rule, 3)[:20]:
            for pos in range(2, 40):
                for flip in (0x01, 0x80, int(rng.integers(1, 256))):
                    bad = bytearray(packet)
                    bad[pos] ^= flip
                    total += 1
                    row = np.frombuffer(bytes(bad), np.uint8)[None]
                    caught += not lds01.check_rows(row)[0]
        assert caught / total >= (0.999 if rule == "sum-8" else 0.95), (rule, caught, total)


def test_xv11_example():
    assert xv11.checksum(XV11_EXAMPLE) == 0x3DA3
    d = xv11.decode_rows(np.frombuffer(XV11_EXAMPLE, np.uint8).reshape(1, 22))
    assert d.rate == pytest.approx(5.0)  # 0x4B00 / 64 = 300 rpm
    assert d.values.tolist() == [1000, 53, 2500, 16383]
    assert d.quality[0] == 500
    # reading 1 is flagged invalid: its 53 mm is an error code, never a range; reading 2 has
    # the strength warning and stays a range
    assert d.valid.tolist() == [True, False, True, True]


def test_xv11_banner_is_info_not_garbage():
    adapter = xv11.create({"model": "LDS02RR"})
    adapter.start(0.0)
    banner = b"Piccolo Laser Distance Scanner\r\nCopyright\r\n"
    events = batches(adapter, [banner[:10], banner[10:], XV11_EXAMPLE])
    lines = [e.fields for e in events if isinstance(e, DeviceInfo) and e.kind == "banner"]
    assert lines == [{"line 1": "Piccolo Laser Distance Scanner"}, {"line 2": "Copyright"}]
    assert rejects(events) == {}
    assert samples(events)[1].size == 4


def test_xv11_old_firmware_frames_are_named_not_decoded():
    # the notes: old firmware sends 5A A5 00 C0, u16 speed, 360 x 4 bytes per turn; without
    # the readings' layout or a check it is not decoded, but the user is told what it is
    rng = np.random.default_rng(5)
    frame = xv11.OLD_FIRMWARE_HEADER + bytes([0x00, 0x4B]) + rng.bytes(1440).replace(b"\xfa", b"")
    data = frame * 3
    for cut in (0, 1, 2, 3, 5):  # the header split between two reads
        adapter = _adapter(FAMILIES["xv11"])
        events = batches(adapter, [data[:cut], data[cut:]])
        warnings = [e.message for e in events if isinstance(e, DeviceWarning)]
        assert len(warnings) == 1 and "old firmware" in warnings[0], warnings
        assert not any(isinstance(e, SampleBatch) for e in events)
    plain = _adapter(FAMILIES["xv11"])
    packets, _, _ = _stream(FAMILIES["xv11"], 1, 4)
    events = batches(plain, [b"".join(packets)])
    assert not any(isinstance(e, DeviceWarning) for e in events)


def test_ldlidar_health_and_info_packets():
    adapter = ldlidar.create({"model": "LD06"})
    adapter.start(0.0)
    info = ldlidar.encode_info(3600, 6, 0x1122334455667788, 0x01020304, 0x0A0B0C0D)
    events = batches(adapter, [LD19_REAL + ldlidar.encode_health(2) + info + LD19_REAL])
    assert any(isinstance(e, DeviceWarning) and "window blocked" in e.message for e in events)
    fields = [e.fields for e in events if isinstance(e, DeviceInfo) and e.kind == "info"]
    assert fields == [
        {
            "product": "6",
            "serial": "1122334455667788",
            "hardware": "01020304",
            "firmware": "0A0B0C0D",
        }
    ]
    assert samples(events)[1].size == 24 and rejects(events) == {}


def test_spec_says_bins_rate_and_clock():
    adapter = ldlidar.create({"model": "stl-27l"})
    adapter.start(0.0)
    spec = next(e for e in adapter.next_events() if isinstance(e, SensorSpec))
    assert spec.samples_per_rev == 2160 and spec.clock_modulus == 30000
    assert (spec.min_value, spec.max_value) == (30, 25000)
    assert ldlidar.default_baud("STL-27L") == 921600


@pytest.mark.parametrize("module", [ldlidar, lds01, xv11])
def test_unknown_model_lists_the_models(module):
    with pytest.raises(ValueError, match="known: "):
        module.create({"model": "nope"})


def test_start_and_stop_commands_only_for_models_that_take_them():
    for model, expected in (("LD06", b""), ("STL-19P", ldlidar.START)):
        adapter = ldlidar.create({"model": model})
        adapter.start(0.0)
        assert adapter.data_to_send() == expected
    adapter = lds01.create({})
    adapter.start(0.0)
    adapter.data_to_send()
    adapter.stop(1.0)
    assert adapter.data_to_send() == b"e" and adapter.state == "stopped"


def test_no_data_names_the_bit_rate():
    adapter = ldlidar.create({"model": "STL-27L"})
    adapter.start(10.0)
    adapter.receive_data(bytes(range(200)) * 3, 11.0)
    adapter.tick(12.9)
    assert not [e for e in adapter.next_events() if isinstance(e, DeviceFailure)]
    adapter.tick(13.1)
    (failure,) = [e for e in adapter.next_events() if isinstance(e, DeviceFailure)]
    assert "921600 bit/s" in failure.message and "600 bytes" in failure.message
    assert adapter.state == "failed"


def test_wire_delay_counts_the_last_packet_and_the_samples_before():
    adapter = ldlidar.create({"model": "LD19"})
    adapter.start(0.0)
    (batch,) = [
        e for e in batches(adapter, [LD19_REAL * 2 + b"\x00" * 3]) if isinstance(e, SampleBatch)
    ]
    period = (10.43 / 11) / 2152
    assert batch.sample_period == pytest.approx(period)
    assert batch.wire_delay == pytest.approx((47 + 3) * 10 / 230400 + 23 * period)
    assert batch.device_time == 6714


# --- properties shared by the three families ----------------------------------------------------


@dataclass
class Family:
    module: object
    size: int
    make: Callable[[np.random.Generator, int], tuple[bytes, list[int], list[bool]]]
    settings: dict


def _ld(rng: np.random.Generator, k: int):
    d = rng.integers(0, 12000, 12)
    start = int(rng.integers(0, 36000))
    packet = ldlidar.encode_packet(
        3600, start, (start + 11 * 80) % 36000, d.tolist(), rng.integers(0, 256, 12).tolist(), k
    )
    return packet, d.tolist(), (d > 0).tolist()


def _ld08(rng: np.random.Generator, k: int):
    d = rng.integers(0, 9000, 12)
    start = int(rng.integers(0, 36000))
    packet = ldlidar.encode_packet(
        2300 * 360 // 460, start, (start + 11 * 78) % 36000, d.tolist(), [200] * 12, k
    )
    return packet, ldlidar.ld08_correct(np.zeros(12), d)[1].tolist(), (d > 0).tolist()


def _lds(rng: np.random.Generator, k: int):
    d = rng.integers(0, 3500, 6)
    return (
        lds01.encode_packet(k % 60, 3000, rng.integers(0, 4000, 6).tolist(), d.tolist()),
        d.tolist(),
        (d > 0).tolist(),
    )


def _xv(rng: np.random.Generator, k: int):
    d = rng.integers(0, 16384, 4)
    bad = rng.random(4) < 0.2
    readings = [
        xv11.encode_reading(int(v), int(rng.integers(0, 65536)), bool(b))
        for v, b in zip(d, bad, strict=True)
    ]
    return xv11.encode_packet(k % 90, 300 * 64, readings), d.tolist(), ((~bad) & (d > 0)).tolist()


FAMILIES = {
    "ldlidar": Family(ldlidar, 47, _ld, {"model": "LD06"}),
    "ld08": Family(ldlidar, 47, _ld08, {"model": "LD08"}),  # the axis correction on top
    "lds01": Family(lds01, 42, _lds, {}),
    "xv11": Family(xv11, 22, _xv, {}),
}


def _adapter(fam: Family):
    adapter = fam.module.create(fam.settings)
    adapter.start(0.0)
    adapter.next_events()
    return adapter


def _stream(fam: Family, seed: int, n: int):
    rng = np.random.default_rng(seed)
    packets, values, valid = [], [], []
    for k in range(n):
        p, v, ok = fam.make(rng, k)
        packets.append(p)
        values += v
        valid += ok
    return packets, values, valid


@pytest.mark.parametrize("name", FAMILIES)
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), cuts=st.lists(st.integers(0, 2000), max_size=12))
def test_round_trip_in_any_chunking(name, seed, cuts):
    fam = FAMILIES[name]
    packets, values, valid = _stream(fam, seed, 8)
    data = b"".join(packets)
    edges = [0, *sorted({c % (len(data) + 1) for c in cuts}), len(data)]
    chunks = [data[a:b] for a, b in zip(edges[:-1], edges[1:], strict=True)]
    events = batches(_adapter(fam), chunks)
    _, got, ok = samples(events)
    assert got.tolist() == values and ok.tolist() == valid
    assert rejects(events) == {}


@pytest.mark.parametrize("name", FAMILIES)
def test_chunking_at_every_byte(name):
    fam = FAMILIES[name]
    packets, values, _ = _stream(fam, 7, 3)
    data = b"".join(packets)
    for cut in range(len(data) + 1):
        _, got, _ = samples(batches(_adapter(fam), [data[:cut], data[cut:]]))
        assert got.tolist() == values, cut
    _, got, _ = samples(batches(_adapter(fam), [bytes([b]) for b in data]))
    assert got.tolist() == values


@pytest.mark.parametrize("name", FAMILIES)
@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    junk=st.lists(st.binary(min_size=1, max_size=60), min_size=1, max_size=5),
)
def test_garbage_between_packets_never_loses_a_good_one(name, seed, junk):
    fam = FAMILIES[name]
    packets, values, _ = _stream(fam, seed, len(junk) + 1)
    data = packets[0] + b"".join(j + p for j, p in zip(junk, packets[1:], strict=True))
    events = batches(_adapter(fam), [data])
    _, got, _ = samples(events)
    # garbage may hold a false packet that passes the check by chance; a real one is never lost
    n = len(values)
    assert got.size >= n
    pos = 0
    for v in np.array(values).reshape(len(packets), -1):
        while pos < got.size and got[pos : pos + v.size].tolist() != v.tolist():
            pos += 1
        assert pos < got.size, "a good packet was lost"
        pos += v.size


@pytest.mark.parametrize("name", FAMILIES)
def test_every_one_byte_corruption_is_caught(name):
    """Change each byte of a packet to every other value: the packet is rejected (or its
    samples are unchanged: the LDS-01 carries its check twice, one copy still matches), and
    the next packet always comes through: resync within one packet."""
    fam = FAMILIES[name]
    packets, values, _ = _stream(fam, 3, 2)
    first = len(values) // 2
    for i in range(fam.size):
        for v in range(0, 256, 1 if i < 4 or i >= fam.size - 2 else 37):
            if v == packets[0][i]:
                continue
            bad = bytearray(packets[0])
            bad[i] = v
            events = batches(_adapter(fam), [bytes(bad) + packets[1]])
            _, got, _ = samples(events)
            assert got[-first:].tolist() == values[first:], (i, v)
            if got.size > first:
                assert got.tolist() == values, (i, v)  # accepted: nothing changed
                assert name == "lds01" and i in (40, 41)
            else:
                assert rejects(events), (i, v)


@pytest.mark.parametrize("name", FAMILIES)
@settings(max_examples=30, deadline=None)
@given(data=st.binary(max_size=400))
def test_arbitrary_bytes_never_crash(name, data):
    fam = FAMILIES[name]
    events = batches(_adapter(fam), [data[:150], data[150:]])
    for e in events:
        if isinstance(e, SampleBatch):
            assert e.values.dtype == np.int64 and e.angles.size == e.values.size


@pytest.mark.parametrize("name", FAMILIES)
def test_a_lost_byte_costs_one_packet_and_one_reject(name):
    fam = FAMILIES[name]
    packets, values, _ = _stream(fam, 11, 4)
    per = len(values) // 4
    data = packets[0] + packets[1][:10] + packets[1][11:] + packets[2] + packets[3]
    events = batches(_adapter(fam), [data])
    _, got, _ = samples(events)
    assert got.tolist() == values[:per] + values[2 * per :]
    assert sum(rejects(events).values()) == 1


# --- where the protocol notes and other sources disagree -------------------------------------


def test_ld08_axis_correction_follows_the_notes():
    # the notes: x = d + 5.9, y = 0.11923 d - 20.14 (mm); range sqrt(x^2 + y^2); the
    # counter-clockwise angle (360 - theta) + atan(y / x), i.e. clockwise theta - atan(y / x)
    d = np.array([160, 1000, 8000, 0])
    theta = np.array([10.0, 20.0, 359.0, 40.0])
    angles, mm = ldlidar.ld08_correct(theta, d)
    for k in range(3):
        x, y = d[k] + 5.9, 0.11923 * d[k] - 20.14
        assert mm[k] == round(math.hypot(x, y))
        assert angles[k] == pytest.approx(theta[k] - math.degrees(math.atan(y / x)), abs=1e-9)
    assert mm.tolist()[:3] == [166, 1011, 8060] and mm[3] == 0 and angles[3] == 40.0
    assert angles[1] == pytest.approx(20.0 - 5.626, abs=1e-3)


def test_ld08_correction_uses_exact_pi_where_robotis_driver_uses_3_14159():
    # Notes vs vendor source: they agree on the transform (ROBOTIS ld08_driver
    # src/transform.cpp: offsets 5.9 / -20.14 mm, slope 0.11923, to_right_hand), but the
    # driver converts radians to degrees with 180 / 3.14159; this adapter uses pi. The two
    # differ by under 1e-5 degrees over the LD08's range (0.16 - 8 m), far below its
    # 0.01 degree angle resolution.
    d = np.arange(160, 8001)
    ours = ldlidar.ld08_shift(d)
    theirs = np.arctan((0.11923 * d - 20.14) / (d + 5.9)) * 180.0 / 3.14159
    assert np.abs(ours - theirs).max() < 1e-5
    assert not np.array_equal(ours, theirs)


@settings(max_examples=50, deadline=None)
@given(st.floats(21.0, 65000.0))
def test_ld08_raw_distance_inverts_the_range(r):
    d = ldlidar.ld08_raw_distance(np.array([r]))
    assert abs(ldlidar._LD08_RANGE[d[0]] - r) <= 0.51


def test_only_the_ld08_is_corrected():
    packet = ldlidar.encode_packet(3600, 1000, 1330, [1000] * 12, [200] * 12, 0)
    for model, want in (("LD06", 1000), ("LD19", 1000), ("LD08", 1011)):
        adapter = _adapter(Family(ldlidar, 47, _ld, {"model": model}))
        angles, values, _ = samples(batches(adapter, [packet]))
        assert values.tolist() == [want] * 12, model
        assert (angles[0] < 10.0) == (model == "LD08")


def test_lds01_reading_i_lies_at_player_minus_i_degrees():
    """ROBOTIS' LDS-01 driver writes reading i at ranges[359 - i] of a 0..359 degree scan,
    i.e. at (359 - i) degrees counter-clockwise: one degree from the plain clockwise i
    degrees the protocol notes describe. This adapter follows the notes (reading i at device
    i degrees clockwise, Player -i); a unit found to be off by that degree is corrected
    with --zero-offset."""
    from ranger_driver.revolution import RevolutionAssembler

    adapter = lds01.create({})
    adapter.start(0.0)
    spec = next(e for e in adapter.next_events() if isinstance(e, SensorSpec))
    asm = RevolutionAssembler()
    asm.set_spec(spec)
    ranges = [[1000] * 6 for _ in range(60)]
    ranges[15][0] = 1234  # reading 90 (packet 15, first reading): the device's right
    packets = [lds01.encode_packet(j, 3000, [1] * 6, ranges[j]) for j in range(60)]
    events = batches(adapter, [b"".join(packets)] * 4)  # the first turn is partial
    scans = [asm.assemble(r) for e in events if isinstance(e, SampleBatch) for r in asm.add(e)]
    assert len(scans) == 2
    assert (-180 + np.flatnonzero(scans[0].ranges == 1.234)).tolist() == [-90]


def test_xv11_direction_and_zero_follow_the_notes():
    """Two other sources differ from the protocol notes here: rohbotics' xv_11_laser_driver
    publishes reading i at +i degrees (counter-clockwise), and the XV-11 hacking wiki
    suspects the first reading looks about 10 degrees off the unit's axis. This adapter
    takes reading i at i degrees clockwise from the unit's zero, as the notes say (and as
    every other family here measures); the mounting yaw goes in --zero-offset."""
    d = xv11.decode_rows(np.frombuffer(XV11_EXAMPLE, np.uint8).reshape(1, 22))
    assert d.angles.tolist() == [0.0, 1.0, 2.0, 3.0]
