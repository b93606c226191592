"""Reads held until a turn ends (the decoders' ``hold``): a rotating lidar's adapter gives the
same samples, rejections and revolutions as when it decodes every read at once, whatever the
chunking and the damage, and every revolution comes out at the same read, stamped the same.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from helpers.passive import Link
from hypothesis import given, settings
from hypothesis import strategies as st

from ranger_driver.assembler import AssemblySettings
from ranger_driver.devices import lds01
from ranger_driver.devices.events import Rejected, SampleBatch, SensorSpec
from ranger_driver.devices.registry import create_adapter
from ranger_driver.fakes.lds01 import make_device as lds01_fake
from ranger_driver.fakes.rplidar import RplidarFake
from ranger_driver.fakes.xv11 import make_device as xv11_fake
from ranger_driver.fakes.ydlidar import YdlidarFake
from ranger_driver.revolution import RevolutionAssembler

STEP = 0.01  # s between reads: a live read's few packets, so reads are held
SECONDS = 1.0  # five to ten turns

# family, settings, the fake (a command lidar's streams after the adapter opened it)
CASES = {
    "rplidar-express": ("rplidar", {"model": "A1", "scan_mode": "Express"}, "A1"),
    "rplidar-ultra": ("rplidar", {"model": "A3"}, "A3"),
    "rplidar-dense": ("rplidar", {"model": "S2", "scan_mode": "DenseBoost"}, "S2"),
    "rplidar-ultradense": ("rplidar", {"model": "S2", "scan_mode": "UltraDense"}, "S2"),
    "ydlidar-x4": ("ydlidar", {"model": "X4"}, "X4"),
    "ydlidar-tg30": ("ydlidar", {"model": "TG30"}, "TG30"),
    "lds01": ("lds01", {}, None),
    "xv11": ("xv11", {}, None),
}


@cache
def recording(case: str) -> tuple[tuple[tuple[str, float, bytes], ...], bytes]:
    """(the chunks up to the stream's start, the streamed bytes after them), from a run in
    simulated time against the fake."""
    family, config, model = CASES[case]
    if family in ("lds01", "xv11"):
        fake = (lds01_fake if family == "lds01" else xv11_fake)({})
        fake.output(0.0)
        fake.receive(lds01.START, 0.0)  # the XV-11 streams regardless
        data = b"".join(fake.output(k * STEP) for k in range(1, int(SECONDS / STEP)))
        return (), data
    fake = RplidarFake(model) if family == "rplidar" else YdlidarFake(model)
    link = Link(create_adapter(family, config), fake, step=STEP)
    while link.adapter.state != "streaming":
        link.run(STEP)
    link.run(SECONDS)
    head = link.chunks[: len(link.chunks) - int(SECONDS / STEP) + 2]
    rest = b"".join(d for direction, _, d in link.chunks[len(head) :] if direction == "r")
    return tuple(head), rest


def run(case: str, chunks: list[bytes], hold: bool):
    """A passive adapter fed the recording's head, then ``chunks``, then stopped; and a
    revolution assembler behind it. Returns the events and, per revolution, (the read it
    came out at, its stamp, its rate, its angles, its values)."""
    family, config, _ = CASES[case]
    head, _ = recording(case)
    adapter = create_adapter(family, config, passive=True)
    if not hold:
        adapter.hold_below = 0
    asm = RevolutionAssembler(AssemblySettings(timestamps="host"))
    events, revs = [], []
    adapter.start(0.0)
    # each read arrives when its last byte would have (the stream's rate), so a damaged
    # packet is the few ms it would be and no turn seems to pass in it unseen
    t, rate = head[-1][1] if head else 0.0, len(recording(case)[1]) / SECONDS
    feed = list(head)
    for c in chunks:
        t += len(c) / rate
        feed.append(("r", t, c))
    feed.append(("stop", t + STEP, b""))
    for k, (direction, t, data) in enumerate(feed):
        if direction == "w":
            adapter.sent(data, t)
        elif direction == "r":
            adapter.receive_data(data, t)
        else:
            adapter.stop(t)
        for e in adapter.next_events():
            events.append(e)
            if isinstance(e, SensorSpec):
                asm.set_spec(e)
            elif isinstance(e, SampleBatch):
                revs += [(k, r.stamp, r.rate, r.angles, r.values) for r in asm.add(e)]
    return events, revs


def samples(events) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """All the samples' angles and values, and the indices of those that start a turn."""
    got = [e for e in events if isinstance(e, SampleBatch)]
    starts, n = [], 0
    for b in got:
        if b.revolution_start:
            starts.append(n)
        n += b.values.size
    return np.concatenate([b.angles for b in got]), np.concatenate([b.values for b in got]), starts


def assert_same(case: str, chunks: list[bytes]) -> None:
    held, held_revs = run(case, chunks, hold=True)
    plain, plain_revs = run(case, chunks, hold=False)
    # the same batches: each held read's as it would have been, only sent out later
    fields = (
        "arrival",
        "wire_delay",
        "sample_period",
        "rev_rate",
        "revolution_start",
        "contiguous",
    )
    batches = [[tuple(getattr(b, f) for f in fields) for b in events if isinstance(b, SampleBatch)]
               for events in (held, plain)]  # fmt: skip
    assert batches[0] == batches[1]
    for a, b in zip(samples(held), samples(plain), strict=True):
        np.testing.assert_array_equal(a, b)
    reasons = [r.reason for r in held if isinstance(r, Rejected)]
    assert reasons == [r.reason for r in plain if isinstance(r, Rejected)]
    assert len(held_revs) == len(plain_revs)
    for (k, stamp, rate, angles, values), (k0, stamp0, rate0, angles0, values0) in zip(
        held_revs, plain_revs, strict=True
    ):
        assert k == k0  # out at the same read: holding never delays a finished turn
        assert rate == rate0
        assert stamp == stamp0  # each read's batch, as it would have been
        np.testing.assert_array_equal(angles, angles0)
        np.testing.assert_array_equal(values, values0)


def live_reads(data: bytes, sizes: list[int]) -> list[bytes]:
    out, pos, k = [], 0, 0
    while pos < len(data):
        n = sizes[k % len(sizes)] if sizes else 200
        out.append(data[pos : pos + n])
        pos, k = pos + n, k + 1
    return out


def damaged(data: bytes, flips) -> bytes:
    buf = bytearray(data)
    for at, mask in flips:
        buf[at % len(buf)] ^= mask
    return bytes(buf)


@pytest.mark.parametrize("case", CASES)
def test_held_reads_give_what_decoding_every_read_gives(case):
    _, data = recording(case)
    # a live read's bytes, and a damaged byte in the second and in the fourth turn
    data = damaged(data, [(len(data) * 3 // 10, 0x5A), (len(data) * 7 // 10, 0x01)])
    chunks = live_reads(data, [len(data) // int(SECONDS / STEP)])
    held, revs = run(case, chunks, hold=True)
    assert len(revs) >= 2 and any(isinstance(e, Rejected) for e in held)
    assert_same(case, chunks)


@pytest.mark.parametrize("case", CASES)
@settings(max_examples=12, deadline=None)
@given(
    sizes=st.lists(st.integers(1, 3000), min_size=1, max_size=6),
    reads=st.integers(20, 300),
    flips=st.lists(st.tuples(st.integers(0, 10**6), st.integers(1, 255)), max_size=4),
    garbage=st.lists(st.tuples(st.integers(0, 10**6), st.binary(max_size=40)), max_size=2),
)
def test_held_reads_in_any_chunking_with_damage(case, sizes, reads, flips, garbage):
    _, data = recording(case)
    data = data[: max(reads * sum(sizes) // len(sizes), 4096)]  # a few hundred reads at most
    buf = bytearray(damaged(data, flips))
    for at, junk in garbage:
        at %= len(buf)
        buf[at:at] = junk
    assert_same(case, live_reads(bytes(buf), sizes))
