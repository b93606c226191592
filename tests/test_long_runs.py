"""Issue 19: what a days-long run keeps in memory is bounded (the soak is bench/soak.py).

A device that warns, or prints banner text into the line, for days must not grow the
run's report; the log writer keeps no history of what it wrote.
"""

from __future__ import annotations

import io

import numpy as np

from ranger_driver.assembler import ScanAssembler
from ranger_driver.devices.events import DeviceInfo, DeviceWarning
from ranger_driver.logwriter import LogWriter
from ranger_driver.model import Scan
from ranger_driver.session import MAX_INFO, MAX_WARNINGS, ScanPipeline


def _pipeline(printed: list[str]) -> ScanPipeline:
    return ScanPipeline(ScanAssembler(), LogWriter(io.BytesIO()), warn=printed.append)


def test_a_repeated_warning_is_kept_and_printed_once() -> None:
    printed: list[str] = []
    pipe = _pipeline(printed)
    pipe.handle([DeviceWarning("soft status 99")] * 5000)
    assert pipe.report.warnings == ["soft status 99"]
    assert printed == ["warning: soft status 99"]


def test_distinct_warnings_are_bounded() -> None:
    printed: list[str] = []
    pipe = _pipeline(printed)
    pipe.handle([DeviceWarning(f"status {i}") for i in range(10 * MAX_WARNINGS)])
    assert len(pipe.report.warnings) == MAX_WARNINGS == len(printed)


def test_device_info_fields_are_bounded_and_kept_fields_update() -> None:
    pipe = _pipeline([])
    pipe.handle([DeviceInfo({f"line {i}": "text"}, kind="banner") for i in range(5 * MAX_INFO)])
    pipe.handle([DeviceInfo({"line 0": "again"})])
    assert len(pipe.report.info) == MAX_INFO and pipe.report.info["line 0"] == "again"


def test_the_writer_keeps_no_history_of_lines() -> None:
    sink = io.BytesIO()
    writer = LogWriter(sink)
    scan = Scan(timestamp=1.0, ranges=np.ones(1081))
    for i in range(2000):
        writer.write_scan(Scan(timestamp=1.0 + i, ranges=scan.ranges))
    assert len(writer._header_rest) <= 4  # formatted once per record type
    assert writer._held is None and writer.lines_written == 2000
