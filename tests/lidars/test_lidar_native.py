"""The rotating lidars' compiled decode kernels against the numpy paths they accelerate:
the same items, every array the same to the bit, on whatever byte stream and chunking
(packets good and damaged, time packets, garbage between them); bad offsets and short
outputs raise instead of reading or writing outside a buffer. Skipped per kernel where it
was not built (no C compiler); the pure path is selected by setting the decoder module's
``_native`` to None, so ``RANGER_DRIVER_PURE`` does not matter here."""

from __future__ import annotations

import dataclasses
import importlib
import math
from contextlib import contextmanager

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ranger_driver import revolution
from ranger_driver.devices import ldlidar, lds01, xv11
from ranger_driver.devices.rplidar import protocol as rp
from ranger_driver.devices.ydlidar import protocol as yp

PROPS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def kernel(name: str):
    try:
        return importlib.import_module(name)
    except ImportError:  # built without a C compiler: the pure path is all there is
        pytest.skip(f"{name} is not built")


@contextmanager
def path_of(module, native):
    """``module`` decodes with ``native`` (None: its numpy path) inside the block."""
    saved = module._native
    module._native = native
    try:
        yield
    finally:
        module._native = saved


def item_key(item) -> tuple:
    """An item as plain values, arrays as (dtype, bytes): equal only when bit for bit."""
    out = [type(item).__name__]
    for f in dataclasses.fields(item):
        value = getattr(item, f.name)
        if isinstance(value, np.ndarray):
            value = (value.dtype.str, value.shape, value.tobytes())
        out.append(value)
    return tuple(out)


def damaged(draw, buf: bytearray) -> bytes:
    """``buf`` with a few bytes changed and a little garbage put in (drawn)."""
    for pos, value in draw(st.lists(st.tuples(st.integers(0, 10**5), st.integers(0, 255)),
                                    max_size=4)):  # fmt: skip
        buf[pos % len(buf)] = value
    for pos, junk in draw(st.lists(st.tuples(st.integers(0, 10**5), st.binary(max_size=30)),
                                   max_size=2)):  # fmt: skip
        pos %= len(buf)
        buf[pos:pos] = junk
    return bytes(buf)


# --- YDLIDAR ----------------------------------------------------------------------------------


@st.composite
def ydlidar_streams(draw):
    """((sample width, tof), bytes): packets of random LSNs and angles (zero packets, time
    packets among them), some bytes changed, garbage put in."""
    width, tof = draw(st.sampled_from([2, 3])), draw(st.booleans())
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    regular = int(rng.integers(1, yp.MAX_LSN + 1))
    buf = bytearray()
    for _ in range(draw(st.integers(1, 40))):
        roll = rng.random()
        if roll < 0.08:
            buf += yp.encode_time_packet(int(rng.integers(0, 1 << 32)))
            continue
        zero = roll < 0.18
        k = 1 if zero else regular if rng.random() < 0.7 else int(rng.integers(1, yp.MAX_LSN + 1))
        a = float(rng.uniform(0, 360))
        b = float(rng.uniform(0, 360)) if rng.random() < 0.3 else (a + 0.5 * k) % 360
        inten = rng.integers(0, 256, k) if width == 3 else None
        buf += yp.encode_packet(a, b, rng.integers(0, 65536, k), zero=zero,
                                frequency=float(rng.uniform(0, 12)), intensity=inten)  # fmt: skip
    return (width, tof), damaged(draw, buf)


def held_items(dec, chunks: list[bytes]) -> list[tuple]:
    """The items of decoder ``dec`` fed ``chunks`` (each held when ``hold`` takes it, as a
    live read is, and what ``hold`` answered), and of the flush at the end."""
    out: list[tuple] = []
    for c in [*chunks, b""]:
        held = dec.hold(c) if c else None
        out.append(("held", held))
        if held is None:
            out += [item_key(item) for item in dec.feed(c)]
    return out


def ydlidar_items(chunks: list[bytes], mode: tuple[int, bool], native) -> list[tuple]:
    width, tof = mode
    with path_of(yp, native):
        return held_items(yp.PacketDecoder(sample_bytes=width, tof=tof), chunks)


def cut(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    return [data[a:b] for a, b in zip([0, *points], [*points, len(data)], strict=True)]


@PROPS
@given(data=st.binary(max_size=600), width=st.sampled_from([2, 3]), tof=st.booleans())
def test_ydlidar_kernel_on_garbage_gives_the_numpy_path_items(data, width, tof):
    native = kernel("ranger_driver.devices._lidarfast")
    stream = yp.HEADER + data  # at least one header to frame from
    assert ydlidar_items([stream], (width, tof), native) == ydlidar_items(
        [stream], (width, tof), None
    )


def test_ydlidar_kernel_refuses_offsets_outside_its_buffers():
    native = kernel("ranger_driver.devices._lidarfast")
    packet = yp.encode_packet(10.0, 20.0, np.arange(5))
    out = np.empty(5), np.empty(5, np.int64)
    assert native.ydlidar_decode(packet, [0], 2, None, *out, None)[0] == 1
    for starts in ([-1], [len(packet) - 9], [len(packet)]):
        with pytest.raises(ValueError):
            native.ydlidar_decode(packet, starts, 2, None, *out, None)
    with pytest.raises(ValueError):  # its samples run past the end
        native.ydlidar_decode(packet[:-1], [0], 2, None, *out, None)
    with pytest.raises(ValueError):  # outputs shorter than the samples
        native.ydlidar_decode(packet, [0], 2, None, np.empty(4), np.empty(4, np.int64), None)
    with pytest.raises(TypeError):  # angles must be float64, values int64
        native.ydlidar_decode(packet, [0], 2, None, np.empty(5, np.float32), out[1], None)
    with pytest.raises(TypeError):
        native.ydlidar_decode(packet, [0], 2, None, out[0], np.empty(5), None)
    with pytest.raises(TypeError):  # a correction table of the wrong size
        native.ydlidar_decode(packet, [0], 2, np.zeros(10), *out, None)
    assert native.ydlidar_walk(packet, 0, 2, True) == ([0], len(packet), 5)
    assert native.ydlidar_walk(packet, len(packet) + 5, 2, True) == ([], len(packet) + 5, 0)
    assert native.ydlidar_walk(packet[:-1], 0, 2, True) == ([], 0, 0)  # not whole
    with pytest.raises(ValueError):
        native.ydlidar_walk(packet, -1, 2, True)


# --- RPLIDAR capsules -------------------------------------------------------------------------

CAPSULE_KINDS = [rp.ANS_CAPSULE, rp.ANS_ULTRA, rp.ANS_DENSE, rp.ANS_ULTRA_DENSE]


@st.composite
def capsule_streams(draw):
    """((kind, whether qualities are asked for), bytes): the descriptor, then capsules of random cabin bytes (every distance
    code and prediction, the reserved ones too) whose start angles go round by a degree or
    so (past 360, now and then a jump or a new-scan flag), some bytes changed, garbage put
    in."""
    kind = draw(st.sampled_from(CAPSULE_KINDS))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    size = rp.STREAM_SIZES[kind]
    prefix = 6 if kind == rp.ANS_ULTRA_DENSE else 0  # the timestamp and status before it
    buf = bytearray(rp.encode_descriptor(size, kind, streaming=True))
    angle = float(rng.uniform(0, 360))
    for _ in range(draw(st.integers(1, 40))):
        body = rng.integers(0, 256, size - 4 - prefix, dtype=np.uint8).tobytes()
        if rng.random() < 0.5:  # few distinct codes: the varbit scale's edges, predictions
            body = bytes(b & 0x0F if i % 4 == 1 else b for i, b in enumerate(body))
        flag = rng.random() < 0.05
        head = rng.integers(0, 256, prefix, dtype=np.uint8).tobytes()
        buf += rp._capsule_header(body, round(angle * 64), flag, head)
        angle = (
            angle + float(rng.uniform(0.5, 2.0) if rng.random() < 0.95 else rng.uniform(0, 360))
        ) % 360.0
    return (kind, draw(st.booleans())), damaged(draw, buf)


@st.composite
def node_streams(draw):
    """((ANS_NODE, whether qualities are asked for), bytes): the descriptor, then standard
    nodes (a turn's start flagged now and then), some bytes changed, garbage put in."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n = draw(st.integers(1, 300))
    body = rp.encode_nodes(rng.uniform(0, 360, n), rng.integers(0, 65536, n),
                           rng.integers(0, 64, n), rng.random(n) < 0.05)  # fmt: skip
    head = rp.encode_descriptor(rp.STREAM_SIZES[rp.ANS_NODE], rp.ANS_NODE, streaming=True)
    return (rp.ANS_NODE, draw(st.booleans())), damaged(draw, bytearray(head + body))


def rplidar_items(chunks: list[bytes], mode: tuple[int, bool], native) -> list[tuple]:
    """(The kind is in the stream's descriptor already.)"""
    with path_of(rp, native):
        return held_items(rp.ReplyDecoder(quality=mode[1]), chunks)


@PROPS
@given(data=st.binary(max_size=600), kind=st.sampled_from(CAPSULE_KINDS))
def test_rplidar_kernel_on_garbage_gives_the_numpy_path_items(data, kind):
    native = kernel("ranger_driver.devices._lidarfast")
    stream = rp.encode_descriptor(rp.STREAM_SIZES[kind], kind, streaming=True) + data
    assert rplidar_items([stream], (kind, True), native) == rplidar_items(
        [stream], (kind, True), None
    )


@pytest.mark.parametrize("kind", CAPSULE_KINDS)
def test_rplidar_kernel_on_a_clean_run_with_qualities(kind):
    """A run of good capsules (random cabins), qualities asked for: every sample is decoded
    (the property's damage leaves few such runs of the ultra-dense kind)."""
    native = kernel("ranger_driver.devices._lidarfast")
    rng = np.random.default_rng(kind)
    size = rp.STREAM_SIZES[kind]
    prefix = 6 if kind == rp.ANS_ULTRA_DENSE else 0
    buf = bytearray(rp.encode_descriptor(size, kind, streaming=True))
    for j in range(30):
        body = rng.integers(0, 256, size - 4 - prefix, dtype=np.uint8).tobytes()
        buf += rp._capsule_header(body, round((350.0 + 1.3 * j) % 360 * 64), False, bytes(prefix))
    got = rplidar_items([bytes(buf)], (kind, True), native)
    assert sum(item[0] == "Samples" for item in got) == 1
    assert got == rplidar_items([bytes(buf)], (kind, True), None)


def test_rplidar_kernel_refuses_buffers_that_disagree():
    native = kernel("ranger_driver.devices._lidarfast")
    rows = np.zeros((2, 132), np.uint8)
    omega, delta = np.zeros(2), np.ones(2)
    table = rp._ULTRA_OFFSET
    angles, dist = np.empty(192), np.empty(192, np.int64)
    ultra = rp.ANS_ULTRA
    assert native.capsules(ultra, rows, rows, omega, delta, 0.0, 0.0, 0.0, table, angles, dist)
    with pytest.raises(ValueError):  # fewer rows than start angles
        native.capsules(ultra, rows[:1], rows[:1], omega, delta, 0.0, 0.0, 0.0, table, angles,
                        dist)  # fmt: skip
    with pytest.raises(ValueError):  # outputs too short
        native.capsules(ultra, rows, rows, omega, delta, 0.0, 0.0, 0.0, table, angles[:100],
                        dist)  # fmt: skip
    with pytest.raises(ValueError):  # not a kind it decodes
        native.capsules(rp.ANS_NODE, rows, rows, omega, delta, 0.0, 0.0, 0.0, table, angles,
                        dist)  # fmt: skip
    with pytest.raises(TypeError):
        native.capsules(ultra, rows, rows, omega, delta, 0.0, 0.0, 0.0, table, dist, angles)
    with pytest.raises(ValueError):  # qualities are the ultra-dense capsules' only
        native.capsules(ultra, rows, rows, omega, delta, 0.0, 0.0, 0.0, table, angles, dist,
                        np.empty(192, np.int64))  # fmt: skip
    assert native.capsule_check(b"", 84) == 0
    with pytest.raises(ValueError):
        native.capsule_check(b"abc", 0)


# --- LDROBOT ----------------------------------------------------------------------------------


@st.composite
def ldlidar_streams(draw):
    """(model, bytes): data packets whose angles go round (now and then any angles), a
    health packet among them, some bytes changed, garbage put in."""
    model = draw(st.sampled_from(["LD06", "LD08", "STL-27L"]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    buf = bytearray()
    start = int(rng.integers(0, 36000))
    for _ in range(draw(st.integers(1, 60))):
        if rng.random() < 0.03:
            buf += ldlidar.encode_health(int(rng.integers(0, 4)))
        end = (start + 880) % 36000 if rng.random() < 0.9 else int(rng.integers(0, 36000))
        buf += ldlidar.encode_packet(
            int(rng.integers(0, 5000)), start, end, rng.integers(0, 65536, 12).tolist(),
            rng.integers(0, 256, 12).tolist(), int(rng.integers(0, 30000)),
        )  # fmt: skip
        start = (end + 80) % 36000
    return model, damaged(draw, buf)


def adapter_events(module, chunks: list[bytes], settings: dict, native) -> list[tuple]:
    """The events of a passive streaming adapter fed ``chunks`` 10 ms apart, then flushed."""
    with path_of(module, native):
        adapter = module.create({**settings, "intensities": True}, passive=True)
        adapter.start(0.0)
        for k, c in enumerate(chunks):
            adapter.receive_data(c, 0.01 * (k + 1))
        adapter.flush(0.01 * (len(chunks) + 1))
        return [item_key(e) for e in adapter.next_events()]


def ldlidar_events(chunks: list[bytes], model: str, native) -> list[tuple]:
    return adapter_events(ldlidar, chunks, {"model": model}, native)


@st.composite
def fa_streams(draw):
    """(module, bytes): LDS-01 or XV-11 packets of a turn in order (now and then one
    missing), each LDS-01 packet checked by either rule (now and then in one check byte
    only), some bytes changed, garbage put in."""
    module = draw(st.sampled_from([lds01, xv11]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    buf = bytearray()
    index = int(rng.integers(0, module.PACKETS))
    for _ in range(draw(st.integers(1, 80))):
        index = (index + (1 if rng.random() < 0.95 else 2)) % module.PACKETS
        if module is lds01:
            rule = "sum-8" if rng.random() < 0.6 else "fold"
            packet = bytearray(lds01.encode_packet(index, int(rng.integers(0, 4000)),
                                                   rng.integers(0, 65536, 6).tolist(),
                                                   rng.integers(0, 4000, 6).tolist(), rule))  # fmt: skip
            if rule == "sum-8" and rng.random() < 0.2:
                packet[40 + int(rng.integers(0, 2))] ^= int(rng.integers(1, 256))
        else:
            readings = [xv11.encode_reading(int(rng.integers(0, 1 << 14)),
                                            int(rng.integers(0, 65536)), bool(rng.random() < 0.1))
                        for _ in range(4)]  # fmt: skip
            packet = bytearray(xv11.encode_packet(index, int(rng.integers(0, 1 << 16)), readings))
        buf += packet
    return module, damaged(draw, buf)


def fa_events(chunks: list[bytes], module, native) -> list[tuple]:
    return adapter_events(module, chunks, {}, native)


def test_ldlidar_kernel_refuses_buffers_that_disagree():
    native = kernel("ranger_driver.devices._lidarfast")
    rows = np.frombuffer(ldlidar.encode_packet(100, 0, 880, [5] * 12, [1] * 12, 7), np.uint8)
    assert native.ldlidar_check(rows) == b"\1" and native.ldlidar_check(rows[:46]) == b""
    out = np.empty(12), np.empty(12, np.int64), np.empty(12, np.int64), np.empty(1)
    assert native.ldlidar_decode(rows, *out, None, None) == (100, 7)
    with pytest.raises(ValueError):  # not whole packets
        native.ldlidar_decode(rows[:46], *out, None, None)
    with pytest.raises(ValueError):  # outputs too short
        native.ldlidar_decode(rows, np.empty(11), *out[1:], None, None)
    with pytest.raises(TypeError):  # one table without the other
        native.ldlidar_decode(rows, *out, None, np.zeros(65536, np.int64))
    with pytest.raises(ValueError):  # tables of the wrong size
        native.ldlidar_decode(rows, *out, np.zeros(10), np.zeros(10, np.int64))


# --- the revolution assembler's wrap scan ----------------------------------------------------

#: an angle as the assembler holds it (modulo 360; NaN from a non-finite one)
ANGLES = st.one_of(
    st.floats(0.0, 360.0, exclude_max=True), st.sampled_from([0.0, 359.999999, math.nan])
)


def wrap_scan(batches: list[list[float]], native) -> list[tuple]:
    """Each batch's revolution starts and the furthest lead after it, bit for bit, from one
    assembler fed the batches in turn (``native`` None: the numpy path)."""
    assembler, out = revolution.RevolutionAssembler(), []
    with path_of(revolution, native):
        for batch in batches:
            angles = np.array(batch, dtype=np.float64)
            starts = assembler._wraps(angles)
            assembler._last_angle = float(angles[-1])  # as ``add`` keeps it
            out.append((starts, np.float64(assembler._lead).tobytes()))
    return out


@PROPS
@given(batches=st.lists(st.lists(ANGLES, min_size=1, max_size=40), min_size=1, max_size=8))
def test_wrap_kernel_gives_the_numpy_path_starts_and_lead(batches):
    native = kernel("ranger_driver.devices._lidarfast")
    assert wrap_scan(batches, native) == wrap_scan(batches, None)


@PROPS
@given(start=st.floats(0.0, 360.0, exclude_max=True), step=st.floats(0.05, 40.0),
       jitter=st.lists(st.floats(-9.0, 9.0), min_size=1, max_size=300))  # fmt: skip
def test_wrap_kernel_on_a_turning_head(start, step, jitter):
    """A head turning forward with angle noise (several turns), cut into reads."""
    native = kernel("ranger_driver.devices._lidarfast")
    angles = np.mod(start + step * np.arange(len(jitter)) + np.array(jitter), 360.0).tolist()
    batches = [angles[i : i + 37] for i in range(0, len(angles), 37)]
    assert wrap_scan(batches, native) == wrap_scan(batches, None)


@PROPS
@given(
    data=st.data(), bins=st.integers(2, 720), quality=st.booleans(), invert=st.booleans(),
    zero_offset=st.floats(-7.0, 7.0), size=st.integers(0, 300),
)  # fmt: skip
def test_binning_kernel_gives_the_numpy_path_bins(data, bins, quality, invert, zero_offset, size):
    """A turn's bins: the nearest kept value per bin (ties to the first), its quality."""
    native = kernel("ranger_driver.devices._lidarfast")
    angles = np.array(data.draw(st.lists(ANGLES.filter(math.isfinite), min_size=size,
                                         max_size=size)), dtype=np.float64)  # fmt: skip
    values = np.array(data.draw(st.lists(st.integers(0, 40), min_size=size, max_size=size)),
                      dtype=np.int64)  # fmt: skip
    valid = values % 7 != 3
    rev = revolution.Revolution(
        angles, values, values * 3 + 1 if quality else None, valid, 0.0, 0.0, None, 10.0
    )
    assembler = revolution.RevolutionAssembler(
        revolution.AssemblySettings(invert=invert, zero_offset=zero_offset)
    )
    assembler.bins = bins
    keep = np.flatnonzero(valid)
    with path_of(revolution, native):
        fast = assembler._nearest_native(rev, keep)
    with path_of(revolution, None):
        plain = assembler._nearest(rev, keep)
    assert [None if a is None else (a.dtype.str, a.tobytes()) for a in fast] == [
        None if a is None else (a.dtype.str, a.tobytes()) for a in plain
    ]


# --- every family --------------------------------------------------------------------------------

#: family -> (its streams: (setting, bytes), what its decoder or adapter makes of chunks;
#: the kernel is the same module for all)
FAMILIES = {
    "ydlidar": (ydlidar_streams, ydlidar_items),
    "rplidar": (capsule_streams, rplidar_items),
    "rplidar nodes": (node_streams, rplidar_items),
    "ldlidar": (ldlidar_streams, ldlidar_events),
    "lds01 and xv11": (fa_streams, fa_events),
}


@pytest.mark.parametrize("family", FAMILIES)
@PROPS
@given(data=st.data(), cuts=st.lists(st.integers(0, 10**5), max_size=8))
def test_kernel_gives_what_the_numpy_path_gives(family, data, cuts):
    native = kernel("ranger_driver.devices._lidarfast")
    streams, run = FAMILIES[family]  # (each family's module holds its own ``_native``)
    setting, stream = data.draw(streams())
    chunks = cut(stream, cuts)
    assert run(chunks, setting, native) == run(chunks, setting, None)
