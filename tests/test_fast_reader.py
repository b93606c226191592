"""The reader's fast path (valuedecode + logreader's byte path) against its general parser.

Oracle: ``logreader.parse_line`` on the same text. Whatever the line, the fast path
gives the same record (same values, bit for bit) or the same error message.
"""

from __future__ import annotations

import gzip
import io
from pathlib import Path
from unittest import mock

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ranger_driver import logformat as fmt
from ranger_driver import logreader
from ranger_driver.logreader import (
    LogFormatError,
    LogReader,
    iter_records,
    parse_line,
    parse_raw_line,
)
from ranger_driver.logwriter import LogWriter
from ranger_driver.model import Geometry, RangerConfig, Scan
from ranger_driver.valuedecode import decode_fixed3

PREFIX = b"1700000000.125 16777343 6665 ranger 00 001 001 "


def _outcome(fn, arg):  # type: ignore[no-untyped-def]
    try:
        return ("ok", fn(arg))
    except ValueError as exc:
        return ("error", str(exc))


def _same(a: object, b: object) -> bool:
    if isinstance(a, tuple) or isinstance(b, tuple):
        return a == b
    fields = [f for f in dir(a) if not f.startswith("_") and f not in ("type", "subtype")]
    for name in fields:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, np.ndarray):
            if not (
                x.dtype == y.dtype
                and x.shape == y.shape
                and (x.view(np.uint64) == y.view(np.uint64)).all()
            ):
                return False
            if x.flags.writeable or y.flags.writeable:
                return False
        elif x != y:
            return False
    return type(a) is type(b)


def _check(raw: bytes, lenient: bool = False) -> None:
    fast = _outcome(lambda r: parse_raw_line(r, lenient=lenient, line=7), raw)
    slow = _outcome(lambda r: parse_line(r.decode("latin-1"), lenient=lenient, line=7), raw)
    assert fast[0] == slow[0], (raw[:200], fast, slow)
    if fast[0] == "ok":
        assert _same(fast[1], slow[1]), raw[:200]
    else:
        assert fast[1] == slow[1]


values_mm = hnp.arrays(np.int64, st.integers(1, 300), elements=st.integers(0, 10**9))
configs = st.builds(RangerConfig, *[st.floats(-10, 10, allow_nan=False) for _ in range(7)])


def _lines(
    ranges: np.ndarray, intens: np.ndarray | None, records: str, config: RangerConfig | None
) -> list[bytes]:
    w = LogWriter(io.BytesIO(), index=3)  # format_scan only formats
    scan = Scan(1.7e9 + 0.001, ranges, intens)
    geometry = Geometry.single_element()
    return w.format_scan(scan, records, geometry, config).splitlines(keepends=True)


@settings(max_examples=150, deadline=None)
@given(values_mm, st.booleans(), st.sampled_from(["plain", "stamped", "both"]), st.none() | configs)
def test_writer_lines_read_the_same_on_both_paths(
    mm: np.ndarray, with_intensities: bool, records: str, config: RangerConfig | None
) -> None:
    ranges = mm / 1000.0
    intens = (mm % 70000).astype(float) if with_intensities else None
    for raw in _lines(ranges, intens, records, config):
        _check(raw)
        _check(raw, lenient=True)


@settings(max_examples=300, deadline=None)
@given(values_mm, st.data())
def test_mutated_lines_read_the_same_on_both_paths(mm: np.ndarray, data: st.DataObject) -> None:
    raw = bytearray(
        _lines(mm / 1000.0, None, data.draw(st.sampled_from(["plain", "stamped"])), None)[0]
    )
    for _ in range(data.draw(st.integers(1, 4))):
        pos = data.draw(st.integers(0, len(raw) - 1))
        op = data.draw(st.sampled_from(["set", "insert", "delete"]))
        byte = data.draw(st.sampled_from(b" .-+0123456789e\t\r\n_x\xa0\x00"))
        if op == "set":
            raw[pos] = byte
        elif op == "insert":
            raw.insert(pos, byte)
        elif len(raw) > 1:
            del raw[pos]
    _check(bytes(raw))
    _check(bytes(raw), lenient=True)


@given(st.binary(max_size=200), st.integers(0, 40))
def test_decoder_never_crashes_and_agrees_with_float(data: bytes, count: int) -> None:
    buf = PREFIX + data
    got = decode_fixed3(buf, len(PREFIX), count)
    if got is not None:
        values, stop = got
        tokens = buf[len(PREFIX) : stop].split(b" ")[:-1]
        assert len(tokens) == count == values.size
        assert values.tolist() == [float(t) for t in tokens]


def test_decoder_exact_on_wide_and_mixed_tokens() -> None:
    rng = np.random.default_rng(5)
    x = np.concatenate([rng.random(500) * 1e9, rng.random(500) * 10, [0.0, 65.535, 1e11]])
    rng.shuffle(x)
    line = PREFIX + b"".join(b"%.3f " % v for v in x.tolist()) + b"\n"
    values, stop = decode_fixed3(line, len(PREFIX), x.size)
    assert stop == len(line) - 1
    assert values.tolist() == [float(b"%.3f" % v) for v in x.tolist()]


@pytest.mark.parametrize(
    "tokens",
    [b"1.23 ", b"-1.000 ", b"1.000  2.000 ", b".000 ", b"1.0000 ", b"1e3.000 ", b"1.000\t"],
)
def test_decoder_refuses_other_shapes(tokens: bytes) -> None:
    assert decode_fixed3(PREFIX + tokens + b"\n", len(PREFIX), max(1, tokens.count(b" "))) is None


def test_files_take_the_byte_path_plain_and_gzip(tmp_path: Path) -> None:
    mm = np.arange(1081) * 37 % 60000
    for name in ("a.log", "a.log.gz"):
        path = tmp_path / name
        with LogWriter(str(path)) as w:
            w.write_config(1.0, RangerConfig(-1, 1, 0.1, 0, 60, 0.001, 40))
            for i in range(5):
                w.write_scan(Scan(2.0 + i, mm / 1000.0, mm.astype(float)), records="both")
        recs = list(iter_records(path))
        assert len(recs) == 1 + 5 * 4
        assert all(
            np.array_equal(r.ranges, mm / 1000.0)
            for r in recs
            if r.subtype in (1, 2) and r.type == 1
        )


def test_errors_from_files_name_file_and_line(tmp_path: Path) -> None:
    path = tmp_path / "bad.log.gz"
    with gzip.open(path, "wb") as f:
        f.write(fmt.HEADER + PREFIX.replace(b"001 001 ", b"001 001 0002 ") + b"1.000 2.0x0 \n")
    with pytest.raises(
        LogFormatError, match=r"bad\.log\.gz:9: 1:1 range: expected range 1 as a number"
    ):
        list(iter_records(path))


def _all(source, lenient: bool):  # type: ignore[no-untyped-def]
    reader = LogReader(source, lenient=lenient)
    out = []
    try:
        for rec in reader:
            out.append(rec)
    except LogFormatError as exc:
        out.append(str(exc).split(":", 1)[1])
    return out, reader.lines, reader.comments, dict(reader.other_interfaces)


@settings(max_examples=120, deadline=None)
@given(
    st.lists(
        st.tuples(values_mm, st.sampled_from(["plain", "stamped", "both"])), min_size=1, max_size=6
    ),
    st.lists(st.tuples(st.integers(0, 10**6), st.sampled_from(b" .-0123456789\t\nx#")), max_size=3),
    st.booleans(),
    st.sampled_from([64, 1 << 20]),
)
def test_files_read_like_text_streams(
    tmp_path_factory: pytest.TempPathFactory,
    scans: list[tuple[np.ndarray, str]],
    edits: list[tuple[int, int]],
    lenient: bool,
    block: int,
) -> None:
    """Block decoding (files) against the general parser (text streams), blocks of any size."""
    data = bytearray(fmt.HEADER + b"# a comment\n")
    for mm, records in scans:
        data += b"".join(_lines(mm / 1000.0, (mm % 9).astype(float), records, None))
        data += b"1.000 0 0 other 00 001 001 x\n"
    for pos, byte in edits:
        data[pos % len(data)] = byte
    path = tmp_path_factory.mktemp("b") / "b.log"
    path.write_bytes(bytes(data))
    with mock.patch.object(logreader, "_BLOCK_BYTES", block):
        got = _all(path, lenient)
    want = _all(io.StringIO(data.decode("latin-1"), newline="\n"), lenient)
    assert got[1:] == want[1:]
    assert len(got[0]) == len(want[0])
    for a, b in zip(got[0], want[0], strict=True):
        assert (a == b) if isinstance(a, str) else _same(a, b)


def test_lines_longer_than_a_block_and_cut_off_ends(tmp_path: Path) -> None:
    mm = np.arange(30000) % 60000
    path = tmp_path / "long.log"
    with LogWriter(str(path)) as w:
        for i in range(3):
            w.write_scan(Scan(float(i), mm / 1000.0))
    with mock.patch.object(logreader, "_BLOCK_BYTES", 4096):
        recs = list(iter_records(path))
    assert len(recs) == 3 and all(np.array_equal(r.ranges, mm / 1000.0) for r in recs)
    path.write_bytes(path.read_bytes()[:-5])
    with pytest.raises(LogFormatError, match=r"long\.log:11: last line is cut off"):
        list(iter_records(path))
