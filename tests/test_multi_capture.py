"""Issue 19: captures of several devices (format version 2: a device byte per chunk).

Round trips, damage rules and garbage on the version-2 layout; version 1 stays as it was
(tests/test_capture.py; the damage property test here runs over both versions); the
rotating capture of a multi-device run.
"""

from __future__ import annotations

import io
import tempfile
import threading
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ranger_driver.capture import (
    MULTI_CHUNK_OVERHEAD,
    MULTI_VERSION,
    RUN_DEVICE,
    CaptureFormatError,
    CaptureReader,
    CaptureWriter,
    DeviceCapture,
    encode_chunk,
    encode_header,
    repair_capture,
)
from ranger_driver.rotation import RotatingCapture, find_parts

chunk_st = st.tuples(
    st.sampled_from(["r", "w", "e"]),
    st.integers(0, RUN_DEVICE),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.binary(max_size=200),
)

SAMPLE = [
    ("w", 0, 1_700_000_000_000_000_000, b"VV\n"),
    ("w", 1, 1_700_000_000_000_100_000, b"\x02\x00\x02\x00\x20\x42"),
    ("r", 0, 1_700_000_000_010_000_000, b"VV\n00P\n"),
    ("r", 1, 1_700_000_000_011_000_000, bytes(range(256))),
    ("e", RUN_DEVICE, 1_700_000_000_300_000_000, b'{"event":"release"}'),
    ("r", 0, 1_700_000_000_310_000_000, b"\n\n"),
]
META = {"devices": [{"url": "a"}, {"url": "b"}]}


def _bytes(chunks) -> bytes:
    return encode_header(META, MULTI_VERSION) + b"".join(
        encode_chunk(d, t, data, dev) for d, dev, t, data in chunks
    )


def _as_tuples(chunks) -> list:
    return [(c.direction, c.device, c.time_ns, c.data) for c in chunks]


@settings(max_examples=100)
@given(chunks=st.lists(chunk_st, max_size=20))
def test_round_trip_keeps_each_chunks_device(chunks):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "multi.rdcap"
        with CaptureWriter(path, META, version=MULTI_VERSION) as w:
            for direction, device, t, data in chunks:
                w.write_chunk(direction, t, data, device)
        reader = CaptureReader(path)
        got = list(reader)
    assert reader.version == MULTI_VERSION
    assert reader.metadata["devices"] == META["devices"]
    assert _as_tuples(got) == chunks
    offset = reader.header_size
    for c in got:
        assert c.offset == offset
        offset += MULTI_CHUNK_OVERHEAD + len(c.data)
    assert reader.end_offset == offset and reader.warnings == []


def test_a_version_1_capture_reads_device_0_and_refuses_another(tmp_path):
    path = tmp_path / "one.rdcap"
    with CaptureWriter(path, {"url": "x"}) as w:
        w.write_chunk("r", 5, b"abc")
        try:
            w.write_chunk("r", 6, b"def", 1)
        except ValueError as exc:
            assert "version-1 capture has no device 1" in str(exc)
        else:
            raise AssertionError("a device byte went into a version-1 capture")
    reader = CaptureReader(path)
    assert reader.version == 1
    assert _as_tuples(reader) == [("r", 0, 5, b"abc")]


@settings(max_examples=200)
@given(st.binary(max_size=200))
def test_garbage_after_a_version_2_header_never_crashes(data):
    try:
        list(CaptureReader(io.BytesIO(encode_header({}, MULTI_VERSION) + data)))
    except CaptureFormatError:
        pass


#: the sample of each format version: version 1 has no device byte (every chunk device 0)
SAMPLES = {
    1: [(d, 0, t, data) for d, dev, t, data in SAMPLE if dev != RUN_DEVICE],
    MULTI_VERSION: SAMPLE,
}


@pytest.mark.parametrize("version", sorted(SAMPLES))
@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_any_damage_is_reported_and_never_passes_a_bad_chunk(version, data):
    sample = SAMPLES[version]
    whole = bytearray(
        encode_header(META, version)
        + b"".join(encode_chunk(d, t, b, dev if version > 1 else None) for d, dev, t, b in sample)
    )
    pos = data.draw(st.integers(0, len(whole) - 1))
    whole[pos] ^= data.draw(st.integers(1, 255))
    got = []
    try:
        reader = CaptureReader(io.BytesIO(bytes(whole)))
        for c in reader:
            got.append((c.direction, c.device, c.time_ns, c.data))
    except CaptureFormatError:
        pass
    else:
        assert reader.warnings, "a damaged capture was read without a warning"
    assert got == sample[: len(got)]


def test_torn_tail_and_corruption_name_their_offsets():
    whole = _bytes(SAMPLE)
    reader = CaptureReader(io.BytesIO(whole[:-3]))
    assert _as_tuples(reader) == SAMPLE[:-1]
    assert reader.torn_at is not None and "torn chunk at byte" in reader.warnings[0]
    damaged = bytearray(whole)
    second = len(encode_header(META, MULTI_VERSION)) + MULTI_CHUNK_OVERHEAD + len(SAMPLE[0][3])
    damaged[second + 1] ^= 0x01  # the device byte of chunk 2
    reader = CaptureReader(io.BytesIO(bytes(damaged)))
    got = []
    try:
        for c in reader:
            got.append(c)
    except CaptureFormatError as exc:
        assert exc.offset == second
    else:
        raise AssertionError("a damaged device byte passed")
    assert _as_tuples(got) == SAMPLE[:1]
    reader = CaptureReader(io.BytesIO(bytes(damaged)), skip_corrupt=True)
    assert _as_tuples(reader) == SAMPLE[:1] + SAMPLE[2:]


def test_repair_keeps_the_device_bytes(tmp_path):
    path = tmp_path / "run.rdcap"
    path.write_bytes(_bytes(SAMPLE)[:-5])
    out = repair_capture(path)
    reader = CaptureReader(out)
    assert reader.version == MULTI_VERSION
    assert _as_tuples(reader) == SAMPLE[:-1]


def test_device_captures_from_threads_write_whole_chunks(tmp_path):
    path = tmp_path / "threads.rdcap"
    lock = threading.RLock()
    writer = CaptureWriter(path, META, version=MULTI_VERSION)
    sinks = [DeviceCapture(writer, device, lock) for device in (0, 1)]

    def work(sink: DeviceCapture) -> None:
        for k in range(300):
            sink.write_chunk("r", k, bytes([sink.device]) * (k % 50))

    threads = [threading.Thread(target=work, args=(s,)) for s in sinks]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    writer.close()
    got = list(CaptureReader(path))
    assert len(got) == 600
    for device in (0, 1):
        mine = [c for c in got if c.device == device]
        assert [c.time_ns for c in mine] == list(range(300))
        assert all(c.data == bytes([device]) * (c.time_ns % 50) for c in mine)


def test_a_rotating_capture_of_several_devices_is_version_2_in_every_part(tmp_path):
    target = str(tmp_path / "cap.rdcap")
    cap = RotatingCapture(target, META, version=MULTI_VERSION)
    cap.write_chunk("r", 1, b"a", 0)
    cap.rotate()
    cap.write_chunk("r", 2, b"b", 1)
    cap.close()
    parts = find_parts(target)
    assert len(parts) == 2
    readers = [CaptureReader(p) for p in parts]
    assert [r.version for r in readers] == [MULTI_VERSION] * 2
    assert [_as_tuples(r) for r in readers] == [[("r", 0, 1, b"a")], [("r", 1, 2, b"b")]]


def test_check_repair_keeps_the_version_and_device_bytes(tmp_path):
    from helpers import run_cli

    path = tmp_path / "run.rdcap"
    path.write_bytes(_bytes(SAMPLE)[:-5])
    proc = run_cli("check", path, "--repair")
    assert proc.returncode == 0, proc.stderr
    reader = CaptureReader(tmp_path / "run.repaired.rdcap")
    assert reader.version == MULTI_VERSION
    assert _as_tuples(reader) == SAMPLE[:-1]


def test_a_fake_refuses_to_serve_a_capture_of_several_devices(tmp_path):
    from helpers import run_cli

    path = tmp_path / "run.rdcap"
    path.write_bytes(_bytes(SAMPLE))
    proc = run_cli("fake", "hokuyo", "--from", path)
    assert proc.returncode == 2
    assert "a capture of 2 devices" in proc.stderr


def test_replay_routes_each_chunk_to_its_device_and_the_run_events_to_the_merge():
    from types import SimpleNamespace

    from ranger_driver.commands.replay import _MultiReplay

    fed: list = []
    advanced: list = []
    multi = object.__new__(_MultiReplay)
    multi.feeds = [SimpleNamespace(feed=lambda c, d=d: fed.append((d, c.data))) for d in (0, 1)]
    multi.merged = SimpleNamespace(advance=advanced.append, finish=lambda: fed.append("end"))
    multi.pipelines = [SimpleNamespace(max_scans=None)] * 2  # no --scans: every chunk is fed
    chunks = list(CaptureReader(io.BytesIO(_bytes(SAMPLE))))
    multi.run(chunks)
    assert fed == [(dev, data) for _, dev, _, data in SAMPLE if dev != RUN_DEVICE] + ["end"]
    assert advanced == [SAMPLE[4][2] / 1e9]
