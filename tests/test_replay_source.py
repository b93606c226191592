"""Tests of open_replay (format detection, timing, progress) and ReplayTransport."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from helpers import real_data

from ranger_driver.capture import CHUNK_OVERHEAD, CaptureFormatError, CaptureWriter
from ranger_driver.flexiport import CURRENT, OLD
from ranger_driver.replay_source import (
    RAW_CHUNK,
    ReplayTransport,
    detect_format,
    open_replay,
    seconds_to_ns,
)

URG = "hokuyoaist-example_urg_04lx"  # real recordings (helpers.real_data)
RAW = "urg04lx-ug01-fw3.4.03-gd0044072501.raw"

CHUNKS = [
    ("w", 1_700_000_000_000_000_000, b"GD0000076801\n"),
    ("r", 1_700_000_000_050_000_000, b"GD0000076801\n00P\n"),
    ("r", 1_700_000_000_060_000_000, b"rest of it\n\n"),
    ("w", 1_700_000_000_100_000_000, b"QT\n"),
    ("r", 1_700_000_000_120_000_000, b"QT\n00P\n\n"),
]


@pytest.fixture
def capture_file(tmp_path) -> Path:
    path = tmp_path / "session.rdcap"
    meta = {"url": "/dev/ttyACM0", "adapter": "hokuyo", "start_time_ns": 1_700_000_000 * 10**9}
    with CaptureWriter(path, meta) as w:
        for d, t, data in CHUNKS:
            w.write_chunk(d, t, data)
    return path


def test_capture_source(capture_file):
    src = open_replay(capture_file)
    assert src.format == "capture"
    assert src.metadata["url"] == "/dev/ttyACM0"
    assert src.total_bytes == capture_file.stat().st_size
    got = [(c.direction, c.time_ns, c.data) for c in src]
    assert got == CHUNKS
    assert src.bytes_done == src.total_bytes and src.warnings == []
    # A second pass gives the same chunks (replays are deterministic).
    assert [(c.direction, c.time_ns, c.data) for c in src] == CHUNKS


def test_capture_ignores_start_time(capture_file):
    src = open_replay(capture_file, "capture", start_time=5.0)
    assert [c.time_ns for c in src] == [t for _, t, _ in CHUNKS]


def test_torn_capture_warns_through_the_source(capture_file):
    data = capture_file.read_bytes()
    capture_file.write_bytes(data[:-3])
    src = open_replay(capture_file)
    assert len(list(src)) == len(CHUNKS) - 1
    assert len(src.warnings) == 1 and "torn chunk at byte" in src.warnings[0]


def test_bad_capture_header_fails_at_open(tmp_path):
    path = tmp_path / "bad.rdcap"
    path.write_bytes(b"\x89RDCAP\r\n" + b"\x09\x00" + bytes(10))
    with pytest.raises(CaptureFormatError, match="byte 8: expected format version 1"):
        open_replay(path)


def test_flexiport_source_with_start_time():
    logr = real_data(f"{URG}.logr")
    base = list(open_replay(logr))
    src = open_replay(logr, start_time=1_700_000_000.25)
    assert src.format == "flexiport" and src.metadata == {}
    shifted = list(src)
    assert [c.time_ns for c in shifted] == [c.time_ns + 1_700_000_000_250_000_000 for c in base]
    assert (
        src.bytes_done
        == src.total_bytes
        == logr.stat().st_size + real_data(f"{URG}.logw").stat().st_size
    )


def test_raw_source(tmp_path):
    data = bytes(range(256)) * (RAW_CHUNK // 256 * 3 + 500)  # four chunks, the last short
    path = tmp_path / "dump.raw"
    path.write_bytes(data)
    src = open_replay(path, start_time=12.5)
    assert src.format == "raw"
    chunks = list(src)
    assert [len(c.data) for c in chunks] == [RAW_CHUNK] * 3 + [len(data) - 3 * RAW_CHUNK]
    assert b"".join(c.data for c in chunks) == data
    assert {c.direction for c in chunks} == {"r"} and {c.time_ns for c in chunks} == {
        12_500_000_000
    }
    assert [c.offset for c in chunks] == [0, RAW_CHUNK, 2 * RAW_CHUNK, 3 * RAW_CHUNK]
    assert src.bytes_done == src.total_bytes == len(data)


def test_real_raw_file():
    path = real_data(RAW)
    src = open_replay(path)
    assert src.format == "raw"
    assert b"".join(c.data for c in src) == path.read_bytes()


def test_detection(tmp_path, capture_file):
    assert detect_format(capture_file) == "capture"
    renamed = tmp_path / "session.logr"  # our magic wins over the suffix
    shutil.copy(capture_file, renamed)
    assert detect_format(renamed) == "capture"
    flex = tmp_path / "other.bin"
    flex.write_bytes(b"".join(OLD.header.pack(0, i, 2) + b"ab" for i in range(10)))
    assert detect_format(flex) == "flexiport"
    (tmp_path / "stem.logr").write_bytes(CURRENT.header.pack(0, 1, 1) + b"x")
    assert detect_format(tmp_path / "stem") == "flexiport"
    assert open_replay(tmp_path / "stem").format == "flexiport"
    raw = tmp_path / "scip.dump"
    raw.write_bytes(b"GD0044072501\n00P\n0Ab7\n\n")
    assert detect_format(raw) == "raw"


def test_raw_format_forced_on_a_capture(capture_file):
    src = open_replay(capture_file, "raw")
    assert b"".join(c.data for c in src) == capture_file.read_bytes()


def test_unknown_format_lists_choices(capture_file):
    with pytest.raises(ValueError, match="choose from auto, capture, flexiport, raw"):
        open_replay(capture_file, "pcap")


def test_missing_files(tmp_path):
    for fmt in ("auto", "capture", "raw", "flexiport"):
        with pytest.raises(FileNotFoundError):
            open_replay(tmp_path / "nothing.here", fmt)


def test_seconds_to_ns():
    assert seconds_to_ns(1_700_000_000.123) == 1_700_000_000_123_000_000
    assert seconds_to_ns(0.0) == 0 and seconds_to_ns(2) == 2_000_000_000
    assert seconds_to_ns("1.5") == 1_500_000_000
    with pytest.raises(ValueError):
        seconds_to_ns(float("nan"))
    with pytest.raises(ValueError):
        seconds_to_ns("soon")


def test_transport_reads_device_chunks_and_swallows_writes(capture_file):
    t = ReplayTransport(open_replay(capture_file))
    assert t.url == str(capture_file)
    assert t.bytes_done == 0
    done = []
    assert t.write(b"VV\n") == 1_700_000_000.0  # before any read: the capture's start
    data, when = t.read(1.0)
    assert data == CHUNKS[1][2] and when == CHUNKS[1][1] / 1e9
    assert t.last_read_ns == CHUNKS[1][1]
    done.append(t.bytes_done)
    assert t.write(b"GD0000076801\n") == when  # the current replay time
    data, when = t.read(0.0)
    assert data == CHUNKS[2][2] and when == CHUNKS[2][1] / 1e9
    done.append(t.bytes_done)
    data, when = t.read(0.0)  # skips the recorded QT write
    assert data == CHUNKS[4][2]
    done.append(t.bytes_done)
    with pytest.raises(EOFError):
        t.read(0.0)
    with pytest.raises(EOFError):
        t.read(0.0)
    assert done == sorted(done) and t.bytes_done == t.total_bytes
    assert t.bytes_written == len(b"VV\nGD0000076801\n")
    assert t.last_write_ns == CHUNKS[1][1]
    t.close()


def test_transport_progress_counts_file_bytes(capture_file):
    src = open_replay(capture_file)
    t = ReplayTransport(src)
    t.read(0)
    header = src.total_bytes - sum(CHUNK_OVERHEAD + len(d) for _, _, d in CHUNKS)
    assert t.bytes_done == header + sum(CHUNK_OVERHEAD + len(d) for _, _, d in CHUNKS[:2])


def test_transport_time_before_any_read(tmp_path):
    path = tmp_path / "x.raw"
    path.write_bytes(b"abc")
    t = ReplayTransport(open_replay(path, start_time=3.0))
    assert t.write(b"VV\n") == 3.0
    assert t.read(0) == (b"abc", 3.0)


def test_transport_after_close(capture_file):
    t = ReplayTransport(open_replay(capture_file))
    t.read(0)
    t.close()
    with pytest.raises(EOFError):
        t.read(0)


def test_transport_over_real_flexiport_log():
    logr = real_data(f"{URG}.logr")
    t = ReplayTransport(open_replay(logr))
    stream = b""
    times = []
    while True:
        try:
            data, when = t.read(0)
        except EOFError:
            break
        stream += data
        times.append(when)
    assert times == sorted(times) and times[0] >= 0.0
    assert stream.count(b"\n\n") == 10  # one reply per command
    assert t.warnings == []


def test_transport_from_a_path(tmp_path):
    path = tmp_path / "x.raw"
    path.write_bytes(b"abc")
    t = ReplayTransport(path, "raw", start_time=2.0)
    assert t.read(0) == (b"abc", 2.0)


def test_skip_corrupt_through_open_replay(capture_file):
    data = bytearray(capture_file.read_bytes())
    data[-CHUNK_OVERHEAD - len(CHUNKS[-1][2]) - 2] ^= 0x10  # the CRC of the next-to-last chunk
    capture_file.write_bytes(bytes(data))
    with pytest.raises(CaptureFormatError, match="corrupted chunk"):
        list(open_replay(capture_file))
    src = open_replay(capture_file, skip_corrupt=True)
    assert [c.data for c in src] == [d for _, _, d in CHUNKS[:3]] + [CHUNKS[4][2]]
    assert "skipped" in src.warnings[0]
