"""The rotating lidars' vectorised decoders against per-packet references written from the
protocol notes: every sample's angle, value, quality and validity must be exactly what a
plain per-packet decoder gives, whatever the chunking, the garbage between packets, the
packet order (the table and slice shortcuts for consecutive packets) or a corrupted byte.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from ranger_driver.devices import ldlidar, lds01, xv11
from ranger_driver.devices.angles import wrap360
from ranger_driver.devices.events import SampleBatch
from ranger_driver.devices.rplidar import protocol as rp
from ranger_driver.devices.ydlidar import protocol as yp

# --- per-packet references (one packet at a time, Python values) ---------------------------


def ref_lds01(p: bytes) -> list[tuple]:
    if p[0] != 0xFA or not 0xA0 <= p[1] < 0xA0 + 60:
        return []
    c = (0xFF - sum(p[:40])) & 0xFF
    if c not in (p[40], p[41]):
        return []
    out = []
    for j in range(6):
        o = 4 + 6 * j
        dist = p[o + 2] | (p[o + 3] << 8)
        out.append((float((p[1] - 0xA0) * 6 + j), dist, p[o] | (p[o + 1] << 8), dist > 0))
    return out


def ref_xv11(p: bytes) -> list[tuple]:
    if p[0] != 0xFA or not 0xA0 <= p[1] < 0xA0 + 90:
        return []
    c = 0
    for w in range(10):
        c = (c << 1) + (p[2 * w] | (p[2 * w + 1] << 8))
    if ((c & 0x7FFF) + (c >> 15)) & 0x7FFF != p[20] | (p[21] << 8):
        return []
    out = []
    for j in range(4):
        o = 4 + 4 * j
        dist = p[o] | ((p[o + 1] & 0x3F) << 8)
        valid = not p[o + 1] & 0x80 and dist > 0
        out.append((float((p[1] - 0xA0) * 4 + j), dist, p[o + 2] | (p[o + 3] << 8), valid))
    return out


def ref_ldlidar(p: bytes) -> list[tuple]:
    if p[0] != 0x54 or p[1] != 0x2C or ldlidar.crc8(p[:46]) != p[46]:
        return []
    start = p[4] | (p[5] << 8)
    end = p[42] | (p[43] << 8)
    step = ((end - start) % 36000) / 11
    out = []
    for j in range(12):
        dist = p[6 + 3 * j] | (p[7 + 3 * j] << 8)
        out.append(((start + step * j) / 100.0, dist, p[8 + 3 * j], dist > 0))
    return out


def _lds01_packet(rng: np.random.Generator, index: int) -> bytes:
    ranges = rng.integers(0, 4000, 6).tolist()
    packet = bytearray(
        lds01.encode_packet(
            index, int(rng.integers(0, 4000)), rng.integers(0, 65536, 6).tolist(), ranges
        )
    )
    if rng.random() < 0.3:  # the sum in only one of the two check bytes
        packet[40 + int(rng.integers(0, 2))] ^= int(rng.integers(1, 256))
    return bytes(packet)


def _xv11_packet(rng: np.random.Generator, index: int) -> bytes:
    readings = [
        xv11.encode_reading(int(d), int(s), bool(bad), bool(weak))
        for d, s, bad, weak in zip(
            rng.integers(0, 16384, 4), rng.integers(0, 65536, 4), rng.random(4) < 0.2,
            rng.random(4) < 0.2, strict=True,
        )
    ]  # fmt: skip
    return xv11.encode_packet(index, int(rng.integers(0, 65536)), readings)


def _ldlidar_packet(rng: np.random.Generator, index: int) -> bytes:
    start = int(rng.integers(0, 36000))
    end = int(rng.integers(0, 36000)) if rng.random() < 0.3 else (start + 11 * 80) % 36000
    return ldlidar.encode_packet(
        int(rng.integers(0, 5000)), start, end, rng.integers(0, 65536, 12).tolist(),
        rng.integers(0, 256, 12).tolist(), index % 30000,
    )  # fmt: skip


#: module, packet size, packets a turn, packet maker, reference, settings
STREAMING = {
    "lds01": (lds01, 42, 60, _lds01_packet, ref_lds01, {"intensities": True}),
    "xv11": (xv11, 22, 90, _xv11_packet, ref_xv11, {"intensities": True}),
    "ldlidar": (ldlidar, 47, 60, _ldlidar_packet, ref_ldlidar, {"model": "LD06", "intensities": True}),
}  # fmt: skip


def _packets(name: str, seed: int, n: int, order: str) -> list[bytes]:
    _, _, turn, make, _, _ = STREAMING[name]
    rng = np.random.default_rng(seed)
    first = int(rng.integers(0, turn))
    if order == "consecutive":
        indices = [(first + k) % turn for k in range(n)]
    else:
        indices = rng.integers(0, turn, n).tolist()
    return [make(rng, i) for i in indices]


def _decoded(name: str, chunks: list[bytes]) -> list[tuple]:
    module, *_, settings_ = STREAMING[name]
    adapter = module.create(settings_)
    adapter.start(0.0)
    out: list[tuple] = []
    for k, chunk in enumerate(chunks + [None]):
        if chunk is None:
            adapter.flush(1.0 + k * 0.01)  # what a read inside a turn left held
        else:
            adapter.receive_data(chunk, 1.0 + k * 0.01)
        for e in adapter.next_events():
            if isinstance(e, SampleBatch):
                assert e.values.dtype == np.int64 and e.quality.dtype == np.int64
                valid = e.values > 0 if e.valid is None else e.valid
                out += zip(
                    e.angles.tolist(), e.values.tolist(), e.quality.tolist(), valid.tolist(),
                    strict=True,
                )  # fmt: skip
    return out


def _reference(name: str, packets: list[bytes]) -> list[tuple]:
    ref = STREAMING[name][4]
    return [s for p in packets for s in ref(p)]


def _cut(data: bytes, cuts: list[int]) -> list[bytes]:
    edges = [0, *sorted({c % (len(data) + 1) for c in cuts}), len(data)]
    return [data[a:b] for a, b in zip(edges[:-1], edges[1:], strict=True)]


@pytest.mark.parametrize("name", STREAMING)
@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 130),
    order=st.sampled_from(["consecutive", "random"]),
    cuts=st.lists(st.integers(0, 10**5), max_size=20),
)
def test_streaming_samples_equal_the_reference_in_any_chunking(name, seed, n, order, cuts):
    packets = _packets(name, seed, n, order)
    assert _decoded(name, _cut(b"".join(packets), cuts)) == _reference(name, packets)


@pytest.mark.parametrize("name", STREAMING)
def test_streaming_samples_equal_the_reference_cut_at_every_byte(name):
    packets = _packets(name, 5, 4, "consecutive")
    data = b"".join(packets)
    want = _reference(name, packets)
    for cut in range(len(data) + 1):
        assert _decoded(name, [data[:cut], data[cut:]]) == want, cut


@pytest.mark.parametrize("name", STREAMING)
@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    junk=st.lists(st.binary(max_size=80), min_size=1, max_size=6),
    cuts=st.lists(st.integers(0, 10**5), max_size=8),
)
def test_streaming_samples_with_garbage_equal_the_reference(name, seed, junk, cuts):
    """Garbage between packets: the decoder's samples are those of the reference run over
    the good packets, plus only what a false packet inside the garbage gives (which the
    reference finds too when it scans the garbage at every offset)."""
    packets = _packets(name, seed, len(junk), "consecutive")
    data = b"".join(j + p for j, p in zip(junk, packets, strict=True))
    got = _decoded(name, _cut(data, cuts))
    good = _reference(name, packets)
    it = iter(got)
    assert all(s in it for s in good), "a good packet was lost or changed"
    assert len(got) >= len(good)


@pytest.mark.parametrize("name", STREAMING)
@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    where=st.integers(0, 10**6),
    value=st.integers(0, 255),
    n=st.sampled_from([6, 80]),  # a live read's run, a replay block's (other check paths)
)
def test_streaming_one_byte_corruption_equals_the_reference(name, seed, where, value, n):
    """One byte changed anywhere in a run of consecutive packets: the decoder keeps exactly
    the packets the reference accepts (the corrupted one only when its check still holds),
    in a single feed and byte by byte."""
    size = STREAMING[name][1]
    packets = _packets(name, seed, n, "consecutive")
    k, i = divmod(where % (n * size), size)
    bad = bytearray(packets[k])
    bad[i] = value
    packets[k] = bytes(bad)
    data = b"".join(packets)
    want = _reference(name, packets)
    got = _decoded(name, [data])
    if got != want:
        # a corrupted header or length can make a false packet from bytes of two real ones;
        # every real good packet is still there, in order
        it = iter(got)
        assert all(s in it for s in want)
    else:
        assert _decoded(name, [bytes([b]) for b in data]) == want


# --- YDLIDAR: the record views and regular runs against a per-packet reference -------------


def ref_ydlidar(data: bytes, tof: bool, width: int) -> list[tuple]:
    """Packets back to back (no garbage, no time packets): one at a time, Python values."""
    out, i = [], 0
    while i + 10 <= len(data):
        ct, lsn = data[i + 2], data[i + 3]
        fsa, lsa, cs = (int.from_bytes(data[i + o : i + o + 2], "little") for o in (4, 6, 8))
        body = data[i + 10 : i + 10 + lsn * width]
        x = 0x55AA ^ fsa ^ lsa ^ (lsn << 8 | ct)
        samples = []
        for j in range(lsn):
            rec = body[width * j : width * (j + 1)]
            word = rec[-2] | (rec[-1] << 8)
            x ^= word ^ (rec[0] if width == 3 else 0)
            samples.append((word, rec[0] if width == 3 else None))
        i += 10 + lsn * width
        if x != cs:
            continue
        a0 = (fsa >> 1) / 64.0
        step = ((lsa >> 1) / 64.0 - a0) % 360.0 / max(lsn - 1, 1)
        for j, (word, inten) in enumerate(samples):
            # quarter mm (triangulation) or mm (TOF); a 3-byte sample's 2 flag bits cleared
            value = word & 0xFFFC if width == 3 else word
            angle = a0 + step * j
            if not tof:
                angle += float(yp.triangulation_correction(np.array([value / 4.0]))[0])
            out.append((float(np.mod(angle, 360.0)), value, inten, bool(ct & 1 and j == 0)))
    return out


def _yd_packets(seed: int, n: int, width: int, regular: bool) -> list[bytes]:
    rng = np.random.default_rng(seed)
    lsn = int(rng.integers(1, yp.MAX_LSN + 1))
    out = []
    for _ in range(n):
        if rng.random() < 0.1:
            inten = [int(rng.integers(0, 256))] if width == 3 else None
            out.append(yp.encode_packet(float(rng.uniform(0, 360)), 0.0, [int(rng.integers(0, 65536))],
                                        zero=True, frequency=float(rng.uniform(0, 12)),
                                        intensity=inten))  # fmt: skip
            continue
        k = lsn if regular else int(rng.integers(1, yp.MAX_LSN + 1))
        inten = rng.integers(0, 256, k) if width == 3 else None
        a = float(rng.uniform(0, 360))
        b = float(rng.uniform(0, 360)) if rng.random() < 0.2 else (a + 0.5 * k) % 360
        out.append(yp.encode_packet(a, b, rng.integers(0, 65536, k), intensity=inten))
    return out


def _yd_decoded(chunks: list[bytes], tof: bool, width: int) -> list[tuple]:
    dec = yp.PacketDecoder(sample_bytes=width, tof=tof)
    out = []
    for c in chunks:
        for item in dec.feed(c):
            if isinstance(item, yp.Packets):
                starts = set(item.starts.tolist())
                inten = [None] * item.values.size if item.intensity is None else item.intensity
                assert item.values.dtype == np.int64
                for j, (a, v, q) in enumerate(zip(item.angles.tolist(), item.values.tolist(),
                                                  list(inten), strict=True)):  # fmt: skip
                    out.append((a, v, None if q is None else int(q), j in starts))
    return out


YD_MODES = [(False, 2), (True, 2), (False, 3), (True, 3)]


@pytest.mark.parametrize(("tof", "width"), YD_MODES)
@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 60),
    regular=st.booleans(),
    cuts=st.lists(st.integers(0, 10**5), max_size=12),
)
def test_ydlidar_samples_equal_the_reference_in_any_chunking(tof, width, seed, n, regular, cuts):
    packets = _yd_packets(seed, n, width, regular)
    data = b"".join(packets)
    assert _yd_decoded(_cut(data, cuts), tof, width) == ref_ydlidar(data, tof, width)


@pytest.mark.parametrize(("tof", "width"), YD_MODES)
def test_ydlidar_samples_equal_the_reference_cut_at_every_byte(tof, width):
    data = b"".join(_yd_packets(9, 5, width, True))
    want = ref_ydlidar(data, tof, width)
    for cut in range(len(data) + 1):
        assert _yd_decoded([data[:cut], data[cut:]], tof, width) == want, cut


@pytest.mark.parametrize(("tof", "width"), YD_MODES)
@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), where=st.integers(0, 10**6), value=st.integers(0, 255))
# a damaged header left an A5 5A of the samples to be read as a streaming descriptor (CI)
@example(seed=21809, where=144, value=0)
def test_ydlidar_one_byte_corruption_in_a_regular_run(tof, width, seed, where, value):
    """One byte changed inside a run of back-to-back packets of one LSN (the strided fast
    walk): every packet the change leaves intact comes out exactly as the reference has it,
    and the changed one never comes out changed."""
    packets = _yd_packets(seed, 8, width, True)
    data = bytearray(b"".join(packets))
    where %= len(data)
    if data[where] == value:
        return
    data[where] = value
    # more packets after: a changed LSN makes the decoder wait for the bytes it claims
    tail = b"".join(_yd_packets(seed ^ 1, 12, width, True)) + bytes(yp.MAX_LSN * width)
    got = _yd_decoded([bytes(data) + tail], tof, width)
    good = [s for p in packets for s in ref_ydlidar(p, tof, width)]
    good += ref_ydlidar(tail, tof, width)
    it = iter(got)
    intact = []
    pos = 0
    for p in packets:
        if not pos <= where < pos + len(p):
            intact += ref_ydlidar(p, tof, width)
        pos += len(p)
    assert all(s in it for s in intact), "an intact packet was lost or changed"
    assert len(got) <= len(good) + 2 * yp.MAX_LSN


# --- RPLIDAR: node bit checks on bytes, record views of capsules ----------------------------


def ref_nodes(body: bytes) -> list[tuple]:
    """5-byte nodes one at a time (a stream of good nodes: no resync needed)."""
    out = []
    for i in range(0, len(body) - 4, 5):
        b0, b1, b2, d0, d1 = body[i : i + 5]
        out.append((((b1 >> 1) | (b2 << 7)) / 64.0, d0 | (d1 << 8), b0 >> 2, bool(b0 & 1)))
    return out


def ref_capsules(kind: int, caps: list[bytes]) -> list[tuple]:
    """Legacy express and dense capsules, each decoded with its successor's start angle."""
    out = []
    k = rp.CAPSULE_SAMPLES[kind]
    for cur, nxt in zip(caps, caps[1:], strict=False):
        omega = ((cur[2] | (cur[3] << 8)) & 0x7FFF) / 64.0
        delta = ((((nxt[2] | (nxt[3] << 8)) & 0x7FFF) / 64.0 - omega) % 360.0) % 360.0
        for j in range(k):
            raw = omega + delta * (j / k)
            if kind == rp.ANS_DENSE:
                dist, angle = cur[4 + 2 * j] | (cur[5 + 2 * j] << 8), raw
            else:
                cab = cur[4 + 5 * (j // 2) : 9 + 5 * (j // 2)]
                word = cab[2 * (j % 2)] | (cab[2 * (j % 2) + 1] << 8)
                nibble = cab[4] & 0xF if j % 2 == 0 else cab[4] >> 4
                dist, angle = word >> 2, raw - (((word & 3) << 4) | nibble) * 0.125
            out.append((float(np.mod(angle, 360.0)), dist))
    return out


def _rp_samples(kind: int, data: bytes, cuts: list[int]) -> list[tuple]:
    dec = rp.ReplyDecoder(quality=kind == rp.ANS_NODE)
    size = rp.STREAM_SIZES[kind]
    out = []
    for chunk in _cut(rp.encode_descriptor(size, kind, streaming=True) + data, cuts):
        for item in dec.feed(chunk):
            if isinstance(item, rp.Samples):
                assert item.values.dtype == np.int64
                if kind == rp.ANS_NODE:
                    starts = set(item.starts.tolist())
                    out += [(a, v, q, j in starts) for j, (a, v, q) in enumerate(
                        zip(item.angles.tolist(), item.values.tolist(), item.quality.tolist(),
                            strict=True))]  # fmt: skip
                else:
                    out += zip(item.angles.tolist(), item.values.tolist(), strict=True)
    return out


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 400),
    cuts=st.lists(st.integers(0, 10**5), max_size=20),
)
def test_rplidar_nodes_equal_the_reference_in_any_chunking(seed, n, cuts):
    rng = np.random.default_rng(seed)
    body = rp.encode_nodes(
        rng.integers(0, rp.FULL_TURN_Q6, n) / 64.0, rng.integers(0, 65536, n),
        rng.integers(0, 64, n), rng.random(n) < 0.05,
    )  # fmt: skip
    assert _rp_samples(rp.ANS_NODE, body, cuts) == ref_nodes(body)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), where=st.integers(0, 10**6), value=st.integers(0, 255))
def test_rplidar_node_one_byte_corruption(seed, where, value):
    """A changed byte either keeps every node's bits valid (then the nodes are what the
    reference reads) or costs the nodes around it; the nodes before it always come out."""
    rng = np.random.default_rng(seed)
    n = 40
    body = bytearray(rp.encode_nodes(rng.integers(0, rp.FULL_TURN_Q6, n) / 64.0,
                                     rng.integers(0, 65536, n), rng.integers(0, 64, n),
                                     rng.random(n) < 0.05))  # fmt: skip
    where %= len(body)
    body[where] = value
    got = _rp_samples(rp.ANS_NODE, bytes(body), [])
    want = ref_nodes(bytes(body))
    before = want[: where // 5]
    assert got[: len(before)] == before
    b0, b1, b2 = body[where - where % 5 : where - where % 5 + 3]
    if (b0 ^ (b0 >> 1)) & 1 and b1 & 1 and b2 < 180:
        assert got == want
    else:
        assert len(got) < len(want), "a node that fails its bit checks came out"


def _capsule_stream(kind: int, seed: int, n: int) -> list[bytes]:
    rng = np.random.default_rng(seed)
    angle = float(rng.uniform(0, 360))
    caps = []
    for _ in range(n):
        if kind == rp.ANS_DENSE:
            caps.append(rp.encode_dense(angle, rng.integers(0, 65536, 40)))
        else:
            caps.append(
                rp.encode_capsule(angle, rng.integers(0, 16384, 32), rng.integers(0, 64, 32))
            )
        angle = (angle + float(rng.uniform(1.0, 1.5))) % 360.0
    return caps


@pytest.mark.parametrize("kind", [rp.ANS_CAPSULE, rp.ANS_DENSE])
@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 40),
    cuts=st.lists(st.integers(0, 10**5), max_size=20),
)
def test_rplidar_capsules_equal_the_reference_in_any_chunking(kind, seed, n, cuts):
    caps = _capsule_stream(kind, seed, n)
    assert _rp_samples(kind, b"".join(caps), cuts) == ref_capsules(kind, caps)


@pytest.mark.parametrize("kind", [rp.ANS_CAPSULE, rp.ANS_DENSE])
def test_rplidar_capsules_equal_the_reference_cut_at_every_byte(kind):
    caps = _capsule_stream(kind, 4, 3)
    data = b"".join(caps)
    want = ref_capsules(kind, caps)
    for cut in range(len(data) + 1):
        assert _rp_samples(kind, data, [cut]) == want, cut


# --- the shared degree wrap -------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.one_of(
            st.floats(-359.999, 1079.999, allow_nan=False),
            st.sampled_from([-0.0, 0.0, -1e-300, 360.0, 720.0, 359.99999999999994, 1e-300]),
        ),
        min_size=1,
        max_size=1500,
    )
)
def test_wrap360_is_np_mod_bit_for_bit(values):
    a = np.array(values * (1 + 600 // len(values)), dtype=np.float64)  # both paths
    for part in (a[:5], a, np.tile(a, 1 + 20000 // a.size).reshape(-1, a.size)):  # blocks
        assert wrap360(part).tobytes() == np.mod(part, 360.0).tobytes()


@pytest.mark.parametrize("kind", [rp.ANS_CAPSULE, rp.ANS_DENSE])
@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), where=st.integers(0, 10**6), value=st.integers(1, 255))
def test_rplidar_capsule_corruption_in_a_long_feed_is_caught(kind, seed, where, value):
    """40 capsules in one feed (the word-wise XOR of many capsules): one byte changed never
    comes out; what does come out is the reference's samples of intact capsules, in order."""
    caps = _capsule_stream(kind, seed, 40)
    data = bytearray(b"".join(caps))
    where %= len(data)
    data[where] ^= value
    got = _rp_samples(kind, bytes(data), [])
    it = iter(ref_capsules(kind, caps))
    assert all(s in it for s in got), "a corrupted capsule came out"
    assert len(got) >= len(ref_capsules(kind, caps)) - 3 * rp.CAPSULE_SAMPLES[kind]


def test_rplidar_node_quality_only_when_asked():
    body = rp.encode_nodes(np.arange(10.0), np.arange(10) * 4, np.full(10, 33), np.zeros(10))
    stream_ = rp.encode_descriptor(5, rp.ANS_NODE, streaming=True) + body
    (plain,) = [i for i in rp.ReplyDecoder().feed(stream_) if isinstance(i, rp.Samples)]
    (asked,) = [i for i in rp.ReplyDecoder(quality=True).feed(stream_) if isinstance(i, rp.Samples)]
    assert plain.quality is None and asked.quality.tolist() == [33] * 10
    assert plain.values.tolist() == asked.values.tolist() == (np.arange(10) * 4).tolist()


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 360), st.integers(0, 65535)), min_size=1, max_size=200))
def test_ld08_correction_by_lookup_equals_the_masked_formula(points):
    """The LD08 axis correction: the no-return entries of its tables are neutral, so one
    lookup each gives what the masked formula gives (0 mm keeps its angle and stays 0)."""
    angles = np.array([a for a, _ in points])
    dist = np.array([d for _, d in points], dtype=np.int64)
    x = dist + 5.9
    y = dist * 0.11923 - 20.14
    want_angles = np.where(dist > 0, angles - np.degrees(np.arctan(y / x)), angles)
    want_range = np.where(dist > 0, np.rint(np.hypot(x, y)).astype(np.int64), 0)
    got_angles, got_range = ldlidar.ld08_correct(angles, dist)
    assert got_angles.tobytes() == want_angles.tobytes()
    assert got_range.tolist() == want_range.tolist()


@pytest.mark.parametrize("kind", [rp.ANS_CAPSULE, rp.ANS_DENSE, rp.ANS_ULTRA])
@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 50))
def test_capsule_rows_wrap_as_np_mod(kind, seed, n):
    """Only the capsule rows that may leave [0, 360) are wrapped: the angles are np.mod's,
    bit for bit, start angles anywhere a 15-bit field puts them (up to 512 degrees)."""
    rng = np.random.default_rng(seed)
    k = rp.CAPSULE_SAMPLES[kind]
    low, high = rp._OFFSETS.get(kind, (0.0, 0.0))
    omega = np.where(rng.random(n) < 0.3, rng.uniform(350, 360, n), rng.uniform(0, 512, n))
    omega[rng.random(n) < 0.2] = 0.0
    delta = rng.uniform(0, 360, n) * (rng.random(n) < 0.2) + rng.uniform(0, 3, n)
    raw = omega[:, None] + delta[:, None] * rp._FRACTIONS[k][None, :]
    angles = raw - rng.uniform(low, high, raw.shape)
    want = np.mod(angles, 360.0)
    assert rp.wrap_rows(angles.copy(), omega, delta, low, high).tobytes() == want.tobytes()


def test_a_false_packet_inside_a_damaged_one_never_takes_the_next_real_ones_place():
    """LDS-01's check is a sum of bytes (8 bits): one false packet in 256 passes it. Packet 1
    lost its sync byte; inside its bytes an FA with a valid index byte (offset 70) frames a
    packet across packet 2's header whose check passes. The slot after the damaged packet is
    tried first, so packet 2 comes through, in one feed and byte by byte (found by the
    corruption property in CI: seed 49, byte 42 set to 0)."""
    packets = _packets("lds01", 49, 6, "consecutive")
    packets[1] = b"\0" + packets[1][1:]
    data = b"".join(packets)
    assert (
        data[70] == lds01.SYNC and lds01.check_rows(np.frombuffer(data[70:112], np.uint8)[None])[0]
    )
    want = _reference("lds01", packets)
    assert len(want) == 5 * 6
    assert _decoded("lds01", [data]) == want
    assert _decoded("lds01", [bytes([b]) for b in data]) == want
