"""The compiled SCIP kernel (devices/hokuyo/scip/_scipfast.c) against the numpy path it
accelerates (``fast.data_fast`` + ``values.combine``, ``fast.fast_run``): the same verdict
and the same integers on flawless, corrupted and arbitrary bytes, every width, with and
without range/intensity pairs, short last lines of every length; bad offsets raise instead
of reading outside a buffer. Skipped where the kernel was not built (no C compiler); the
pure functions are called directly, so ``RANGER_DRIVER_PURE`` does not matter here."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
from helpers.scip_messages import event_key
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ranger_driver.devices.hokuyo.scip import ScipParser, encode_scan_reply, encode_values, fast
from ranger_driver.devices.hokuyo.scip.encode import data_lines
from ranger_driver.devices.hokuyo.scip.values import combine

try:
    kernel = importlib.import_module("ranger_driver.devices.hokuyo.scip._scipfast")
except ImportError:  # built without a C compiler: the pure path is all there is
    pytest.skip("the compiled SCIP kernel is not built", allow_module_level=True)

PROPS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def pure_values(block: bytes, at: int, end: int, width: int, pairs: bool, n: int):
    """What the numpy path makes of ``block[at:end]`` as ``n`` values (ranges then
    intensities for pairs), or None where it refuses (the kernel must refuse too)."""
    digits = fast.data_fast(block, at, end)
    if digits is None or digits.size != n * width:
        return None
    ranges, intensities = combine(digits, width, pairs)
    return ranges.tolist() + ([] if intensities is None else intensities.tolist())


def native_values(block: bytes, at: int, end: int, width: int, pairs: bool, n: int):
    out = np.full(n, -1, np.int64)
    return out.tolist() if kernel.decode(block, at, end, width, pairs, out) else None


@st.composite
def data_blocks(draw):
    """Standard data lines of ``width``-char values (pairs or not), maybe damaged, inside
    other bytes: (buffer, at, end, width, pairs, values asked for)."""
    width, pairs = draw(st.sampled_from([2, 3, 4])), draw(st.booleans())
    steps = draw(st.integers(0, 120))
    n = steps * (2 if pairs else 1)
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    top = draw(st.sampled_from([1, 64, 1 << (6 * width)]))  # small values: many '0' chars
    block = bytearray(data_lines(encode_values(rng.integers(0, top, n), width)))
    damage = st.lists(st.tuples(st.integers(0, 10**4), st.integers(0, 255)), max_size=3)
    for pos, byte in draw(damage):
        if block:
            block[pos % len(block)] = byte
    cut = draw(st.sampled_from([0, 0, 0, -1, -2, -3, 1, 66]))  # drop or add bytes at the end
    block = block[:cut] if cut < 0 else block + b"0" * cut
    pre, post = draw(st.binary(max_size=5)), draw(st.binary(max_size=5))
    asked = max(n + draw(st.sampled_from([0, 0, 0, -2, 2])), 0)
    return bytes(pre + block + post), len(pre), len(pre) + len(block), width, pairs, asked


@PROPS
@given(data_blocks())
def test_kernel_gives_the_numpy_paths_values_or_refuses_alike(case):
    assert native_values(*case) == pure_values(*case)


def test_kernel_decodes_every_short_last_line():
    for steps in range(1, 67):  # 3-char values: 3 * steps covers every remainder mod 64
        values = np.arange(steps) * 4099 % 262144
        block = data_lines(encode_values(values, 3))
        assert native_values(block, 0, len(block), 3, False, values.size) == values.tolist()


@PROPS
@given(
    st.binary(max_size=300),
    st.integers(0, 300),
    st.integers(0, 300),
    st.sampled_from([2, 3, 4]),
    st.booleans(),
    st.integers(0, 100),
)
def test_kernel_agrees_on_garbage(data, at, end, width, pairs, n):
    data = data + b"\n"  # callers hand over lines with their LF: sometimes it is the end
    at, end = min(at, len(data)), min(max(end, at), len(data))
    n -= n % 2 if pairs else 0
    case = data, at, end, width, pairs, n
    assert native_values(*case) == pure_values(*case)


def test_kernel_refuses_offsets_and_buffers_outside_the_contract():
    block = data_lines(encode_values([1, 2, 3], 3))
    out = np.zeros(3, np.int64)
    for at, end in ((-1, len(block)), (0, len(block) + 1), (5, 4)):
        with pytest.raises(ValueError):
            kernel.decode(block, at, end, 3, False, out)
    with pytest.raises(TypeError):
        kernel.decode(block, 0, len(block), 3, False, np.zeros(3, np.int32))
    with pytest.raises((ValueError, BufferError, TypeError)):
        kernel.decode(block, 0, len(block), 3, False, np.zeros(6, np.int64)[::2])
    with pytest.raises(ValueError):  # the layout's sizes must fit the buffer
        kernel.decode_run(block, 0, 0, len(block), 2, 3, 3, False, np.zeros((2, 3), np.int64))
    assert kernel.decode(bytearray(block), 0, len(block), 3, False, out)
    assert out.tolist() == [1, 2, 3]


@settings(PROPS, max_examples=80)
@given(st.sampled_from(["MD", "ME", "GS"]), st.integers(1, 40), st.data())
def test_fast_scan_is_the_same_with_and_without_the_kernel(kind, steps, data):
    """One reply, any byte of its head (status, timestamp lines) or data changed, in a
    buffer that may end early: ``fast_scan`` (its kernel half: ``scan``) agrees."""
    width = 2 if kind[1] == "S" else 3
    echo = f"{kind}0000{steps - 1:04d}01{'000' if kind[0] == 'M' else ''}".encode()
    values = data.draw(st.lists(st.integers(0, (1 << (6 * width)) - 1), min_size=steps * 2))
    values = values[: steps * (2 if kind[1] == "E" else 1)]
    status = data.draw(st.sampled_from([b"99", b"00", b"0E"]))
    reply = bytearray(encode_scan_reply(echo, status, data.draw(st.integers(0, 1 << 24)),
                                        encode_values(values, width)))  # fmt: skip
    pos = data.draw(st.integers(len(echo), len(reply) - 1))  # after the echo: it keeps its layout
    if data.draw(st.booleans()):
        reply[pos] = data.draw(st.integers(0, 255))
    buf = bytes(reply[: data.draw(st.sampled_from([len(reply), len(reply) - 1, pos]))])
    saved = fast._native
    try:
        fast._native = kernel
        native = fast.fast_scan(buf, 0, len(buf), 7)
        fast._native = None
        pure = fast.fast_scan(buf, 0, len(buf), 7)
    finally:
        fast._native = saved
    assert (native is None) == (pure is None)
    if native is not None and pure is not None:
        assert (event_key(native[0]), native[1]) == (event_key(pure[0]), pure[1])


@st.composite
def runs(draw):
    """Scan replies of one layout back to back, one maybe damaged, then maybe other bytes."""
    kind = draw(st.sampled_from(["MD", "ME", "MS", "GD", "GE"]))
    steps = draw(st.integers(1, 90))
    width = 2 if kind[1] == "S" else 3
    echo = f"{kind}0000{steps - 1:04d}01{'000' if kind[0] == 'M' else ''}".encode()
    status = b"99" if kind[0] == "M" else b"00"
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    replies = []
    for _ in range(draw(st.integers(2, 6))):
        values = rng.integers(0, 1 << (6 * width), steps * (2 if kind[1] == "E" else 1))
        ts = int(rng.integers(0, 1 << 24))
        replies.append(bytearray(encode_scan_reply(echo, status, ts, encode_values(values, width))))
    if draw(st.booleans()):
        j = draw(st.integers(0, len(replies) - 1))
        pos = draw(st.integers(0, len(replies[j]) - 1))
        replies[j][pos] = draw(st.integers(0, 255))
    return b"".join(replies) + draw(st.binary(max_size=20))


@PROPS
@given(runs())
def test_parser_events_are_the_same_with_and_without_the_kernel(stream):
    """Runs go through ``fast_run`` (its kernel half: ``decode_run``), damage sends a reply
    to ``fast_scan`` or the generic path: whatever the path, the same events."""
    saved = fast._native
    try:
        fast._native = kernel
        native = [event_key(e) for e in ScipParser().feed(stream)]
        fast._native = None
        pure = [event_key(e) for e in ScipParser().feed(stream)]
    finally:
        fast._native = saved
    assert native == pure
