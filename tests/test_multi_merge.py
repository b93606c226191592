"""Issue 19: the merged writer of a multi-device run, sans I/O, with simulated times.

Scans are fed to each device's view with made-up arrival times; the log is written to a
byte buffer (or a rotating log in tmp_path) and read back with the project's reader.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from ranger_driver.logreader import ConfigRecord, GeometryRecord, LogReader, RangesRecord
from ranger_driver.logwriter import LogWriter
from ranger_driver.merge import START_HOLD, MergedLog
from ranger_driver.model import Geometry, Pose, RangerConfig, Scan, Size
from ranger_driver.rotation import RotatingLog, RotationPolicy, join_parts

CONFIG = RangerConfig(-1.0, 1.0, 0.5, 0.02, 30.0, 0.001, 40.0)


def _geometry(index: int) -> Geometry:
    return Geometry.single_element(Pose(x=float(index)), Size(0.1, 0.1, 0.1))


def _scan(stamp: float, value: float = 1.0) -> Scan:
    return Scan(timestamp=stamp, ranges=np.full(5, value))


class _Feed:
    """Feeds (device, arrival, stamp) triples to a MergedLog as the runner does."""

    def __init__(
        self, writer, devices: int = 2, hold: float = 0.2, start_hold: float = 0.0
    ) -> None:
        # start_hold 0 unless a test is about the start: the others are about the hold rule
        self.late: list[str] = []
        self.merged = MergedLog(writer, hold=hold, start_hold=start_hold, on_late=self.late.append)
        self.views = [self.merged.view(i) for i in range(devices)]
        self.started = [False] * devices

    def feed(self, device: int, arrival: float, stamp: float, value: float = 1.0) -> None:
        view = self.views[device]
        view.arrived(arrival)
        if not self.started[device]:
            view.write_geometry(stamp, _geometry(device))
            view.write_config(stamp, CONFIG)
            self.started[device] = True
        view.write_scan(_scan(stamp, value), "plain", _geometry(device), CONFIG)


def _records(data: bytes, tmp_path: Path) -> list:
    path = tmp_path / "merged.log"
    path.write_bytes(data)
    return list(LogReader(path))


def _merged_bytes(
    triples, hold: float = 0.2, devices: int = 2, start_hold: float = 0.0
) -> tuple[bytes, _Feed]:
    buf = io.BytesIO()
    writer = LogWriter(buf)
    feed = _Feed(writer, devices, hold, start_hold)
    for device, arrival, stamp in triples:
        feed.feed(device, arrival, stamp)
    feed.merged.finish()
    writer.flush()
    return buf.getvalue(), feed


def test_scans_of_two_devices_come_out_in_stamp_order(tmp_path: Path) -> None:
    # device 1 lags device 0 by 0.1 s: its scans are fed late but written in stamp order
    triples = []
    for k in range(20):
        triples.append((0, 100.0 + k * 0.025, 100.0 + k * 0.025))
        triples.append((1, 100.1 + k * 0.025, 100.0125 + k * 0.025))
    triples.sort(key=lambda t: t[1])
    data, feed = _merged_bytes(triples)
    ranges = [r for r in _records(data, tmp_path) if isinstance(r, RangesRecord)]
    stamps = [r.timestamp for r in ranges]
    assert len(ranges) == 40
    assert stamps == sorted(stamps)
    assert [r.index for r in ranges[:4]] == [0, 1, 0, 1]
    assert feed.merged.late == 0 and not feed.late


def test_a_scan_is_held_until_the_merge_clock_passes_its_arrival_plus_the_hold() -> None:
    buf = io.BytesIO()
    writer = LogWriter(buf)
    feed = _Feed(writer)
    feed.feed(0, 10.0, 10.0)
    assert feed.merged.held == 1
    feed.feed(1, 10.15, 10.1)  # the clock is at 10.15: nothing due yet
    assert feed.merged.held == 2 and feed.merged.written == 0
    assert not feed.merged.due(10.19)
    assert feed.merged.due(10.2)
    feed.views[1].arrived(10.2)  # the first scan is due; the second is not
    assert feed.merged.written == 1 and feed.merged.held == 1
    feed.merged.advance(10.35)  # a live tick (every device silent)
    assert feed.merged.written == 2 and feed.merged.held == 0


def test_each_devices_4_1_and_4_5_come_before_its_own_records(tmp_path: Path) -> None:
    data, _ = _merged_bytes([(0, 1.0, 1.0), (1, 1.01, 1.005), (0, 1.5, 1.5), (1, 1.51, 1.505)])
    seen: dict[int, list[str]] = {0: [], 1: []}
    for rec in _records(data, tmp_path):
        kind = (
            "geometry"
            if isinstance(rec, GeometryRecord)
            else "config"
            if isinstance(rec, ConfigRecord)
            else "ranges"
        )
        seen[rec.index].append(kind)
    assert seen == {i: ["geometry", "config", "ranges", "ranges"] for i in (0, 1)}


def test_every_held_devices_header_records_come_first(tmp_path: Path) -> None:
    # device 1's first scan is older than device 0's, but device 0 is written first
    data, _ = _merged_bytes([(0, 1.0, 1.0), (1, 1.05, 1.04), (0, 1.3, 1.3)])
    recs = _records(data, tmp_path)
    kinds = [(type(r).__name__, r.index) for r in recs]
    assert kinds[:4] == [
        ("GeometryRecord", 0),
        ("ConfigRecord", 0),
        ("GeometryRecord", 1),
        ("ConfigRecord", 1),
    ]
    assert [r.timestamp for r in recs[:4]] == [1.0] * 4
    assert [type(r).__name__ for r in recs[4:]] == ["RangesRecord"] * 3


def test_a_devices_own_scans_are_never_reordered(tmp_path: Path) -> None:
    # device 0's stamps step back (a clock correction): its lines keep their order
    triples = [(0, 1.0, 1.0), (0, 1.02, 0.95), (1, 1.03, 0.97), (0, 1.04, 1.04)]
    buf = io.BytesIO()
    writer = LogWriter(buf)
    feed = _Feed(writer)
    for n, (device, arrival, stamp) in enumerate(triples):
        feed.feed(device, arrival, stamp, value=1.0 + n)
    feed.merged.finish()
    writer.flush()
    ranges = [r for r in _records(buf.getvalue(), tmp_path) if isinstance(r, RangesRecord)]
    values = [float(r.ranges[0]) for r in ranges]
    device0 = [v for v, r in zip(values, ranges, strict=True) if r.index == 0]
    assert device0 == [1.0, 2.0, 4.0]
    # device 1's stamp 0.97 sorts before device 0's (monotonic) key 1.0
    assert values == [3.0, 1.0, 2.0, 4.0]


def test_a_device_later_than_the_hold_is_counted_not_dropped(tmp_path: Path) -> None:
    triples = [(0, 5.0 + k * 0.1, 5.0 + k * 0.1) for k in range(10)]
    triples.append((1, 6.0, 5.2))  # 0.8 s of latency: device 0's lines up to 5.7 are out
    triples.sort(key=lambda t: t[1])
    data, feed = _merged_bytes(triples)
    ranges = [r for r in _records(data, tmp_path) if isinstance(r, RangesRecord)]
    assert len(ranges) == 11
    assert feed.merged.late == 1
    assert len(feed.late) == 1 and "device 1" in feed.late[0]


def test_the_same_input_gives_the_same_bytes() -> None:
    triples = [(k % 3, 1.0 + k * 0.013, 1.0 + k * 0.013 - (k % 3) * 0.05) for k in range(60)]
    first, _ = _merged_bytes(triples, devices=3)
    second, _ = _merged_bytes(triples, devices=3)
    assert first == second


@given(
    st.lists(
        st.tuples(
            st.integers(0, 2),
            st.floats(0.0, 0.05),  # time from the previous input
            st.floats(0.0, 0.199),  # the scan's latency: below the hold
        ),
        max_size=60,
    )
)
def test_latency_below_the_hold_gives_stamp_order(inputs) -> None:
    triples, t = [], 100.0
    last = [0.0] * 3  # a device's own stamps never go back
    for device, step, latency in inputs:
        t += step
        last[device] = max(last[device], t - latency)
        triples.append((device, t, last[device]))
    buf = io.BytesIO()
    writer = LogWriter(buf)
    feed = _Feed(writer, devices=3)
    for device, arrival, stamp in triples:
        feed.feed(device, arrival, stamp)
    feed.merged.finish()
    assert feed.merged.written == len(triples)
    assert feed.merged.late == 0
    lines = [ln for ln in buf.getvalue().splitlines() if b" 001 001 " in ln]
    stamps = [float(ln.split()[0]) for ln in lines]
    assert len(stamps) == len(triples)
    assert stamps == sorted(stamps)


@given(
    st.lists(
        st.tuples(st.integers(0, 1), st.floats(0.0, 0.3), st.floats(-0.5, 0.5)),
        max_size=40,
    )
)
def test_any_input_keeps_every_scan_and_each_devices_order(inputs) -> None:
    buf = io.BytesIO()
    writer = LogWriter(buf)
    feed = _Feed(writer)
    t = 0.0
    sent: dict[int, list[float]] = {0: [], 1: []}
    for n, (device, step, offset) in enumerate(inputs):
        t += step
        feed.feed(device, t, 50.0 + t + offset, value=float(n))
        sent[device].append(float(n))
    feed.merged.finish()
    got: dict[int, list[float]] = {0: [], 1: []}
    for line in buf.getvalue().splitlines():
        fields = line.split()
        if len(fields) > 8 and fields[5:7] == [b"001", b"001"]:
            got[int(fields[4])].append(float(fields[8]))
    assert got == sent


def test_rotated_parts_repeat_every_devices_header_records(tmp_path: Path) -> None:
    log = RotatingLog(
        str(tmp_path / "two.log"),
        RotationPolicy(size=600),
        lambda path, name: LogWriter(path, name=name),
    )
    feed = _Feed(log)
    for k in range(12):
        feed.feed(k % 2, 1.0 + k * 0.05, 1.0 + k * 0.05)
    feed.merged.close()
    parts = log.part_names
    assert len(parts) > 2
    for part in parts[1:]:
        recs = list(LogReader(part))
        heads = [(type(r), r.index) for r in recs[:4]]
        assert heads == [
            (GeometryRecord, 0),
            (ConfigRecord, 0),
            (GeometryRecord, 1),
            (ConfigRecord, 1),
        ]
    joined = tmp_path / "joined.log"
    joined.write_bytes(join_parts(parts))
    ranges = [r for r in LogReader(joined) if isinstance(r, RangesRecord)]
    assert [r.index for r in ranges] == [k % 2 for k in range(12)]


def test_the_status_line_sums_the_devices(monkeypatch) -> None:
    import sys

    from ranger_driver.commands.log import StatusLine
    from ranger_driver.session import RunReport

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty = Tty()
    monkeypatch.setattr(sys, "stderr", tty)
    front = RunReport(scans=41, first_time=0.0, last_time=1.0, reconnects=1)
    rear = RunReport(scans=11, first_time=0.0, last_time=1.0)
    rear.rejected["garbage"] = 2
    line = StatusLine(True, scans=100, duration=None)
    line.update([front, rear])
    assert "scans 52/200, 50.0 Hz, rejects 2, reconnects 1" in tty.getvalue()


def _reference_order(inputs, hold: float) -> list[int]:
    """The release rule written plainly: the numbers of the scans in write order."""
    held: list[tuple[float, int, int, float]] = []  # key, device, number, arrival
    keys: dict[int, float] = {}
    clock, out = -1e300, []
    for n, (device, arrival, stamp, tick) in enumerate(inputs):
        clock = max(clock, arrival)
        while any(a + hold <= clock for *_, a in held):
            first = min(held)
            held.remove(first)
            out.append(first[2])
        keys[device] = max(keys.get(device, -1e300), stamp)
        held.append((keys[device], device, n, arrival))
        if tick is not None:
            clock = max(clock, arrival + tick)
            while any(a + hold <= clock for *_, a in held):
                first = min(held)
                held.remove(first)
                out.append(first[2])
    return out + [h[2] for h in sorted(held)]


@given(
    st.lists(
        st.tuples(
            st.integers(0, 2),
            st.floats(-0.05, 0.3),  # time from the previous input (reads of several threads)
            st.floats(-0.4, 0.4),  # stamp minus arrival
            st.none() | st.floats(0.0, 0.5),  # a live tick that long after the input
        ),
        max_size=50,
    )
)
def test_the_release_rule_is_the_plain_one(inputs) -> None:
    rows, t = [], 10.0
    for device, step, offset, tick in inputs:
        t += step
        rows.append((device, t, t + offset, tick))
    buf = io.BytesIO()
    writer = LogWriter(buf)
    feed = _Feed(writer, devices=3)
    for n, (device, arrival, stamp, tick) in enumerate(rows):
        feed.feed(device, arrival, stamp, value=float(n))
        if tick is not None:
            feed.merged.advance(arrival + tick)
    feed.merged.finish()
    got = [
        int(float(line.split()[8]))
        for line in buf.getvalue().splitlines()
        if line.split()[5:7] == [b"001", b"001"]
    ]
    assert got == _reference_order(rows, 0.2)


def test_every_devices_header_comes_first_when_one_starts_late(tmp_path: Path) -> None:
    # device 1 (an RPLIDAR spinning up) gives its first scan 1.2 s after device 0's first:
    # the start of the log waits for it, so both 4:1/4:5 pairs lead the log
    triples = [(0, 100.0 + k * 0.025, 100.0 + k * 0.025) for k in range(80)]
    triples += [(1, 101.2 + k * 0.1, 101.15 + k * 0.1) for k in range(8)]
    triples.sort(key=lambda t: t[1])
    data, feed = _merged_bytes(triples, start_hold=START_HOLD)
    records = _records(data, tmp_path)
    heads = [type(r) for r in records[:4]]
    assert heads.count(GeometryRecord) == 2 and heads.count(ConfigRecord) == 2
    stamps = [r.timestamp for r in records if isinstance(r, RangesRecord)]
    assert len(stamps) == 88 and stamps == sorted(stamps) and feed.merged.late == 0


def test_the_start_hold_is_bounded(tmp_path: Path) -> None:
    # device 1 never gives a scan: device 0's scans go out once the start hold is over,
    # and then within the ordinary hold
    buf = io.BytesIO()
    writer = LogWriter(buf)
    feed = _Feed(writer, devices=2, start_hold=START_HOLD)
    for k in range(200):
        feed.feed(0, 100.0 + k * 0.025, 100.0 + k * 0.025)
        t = 100.0 + k * 0.025
        if t < 100.0 + feed.merged.start_hold:
            assert feed.merged.written == 0
    assert feed.merged.written > 0
    assert feed.merged.held <= 0.2 / 0.025 + 1
