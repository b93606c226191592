"""A live terminal view while logging (`log --view`): rate, rejects, reconnects, latest scan.

Redraws a few lines on stderr a few times a second with ANSI cursor moves.
The scan is shown as a coarse bar chart over angle: each column is the
nearest range in its sector, as a block of height 0..8. Off when stderr is
not a terminal, so logs piped to files never get escape codes.
"""

from __future__ import annotations

import shutil
import sys
import time
from typing import TextIO

import numpy as np

from ranger_driver.model import Scan

BLOCKS = " ▁▂▃▄▅▆▇█"


def sector_bars(ranges: np.ndarray, columns: int, max_range: float) -> str:
    """One block character per sector: taller = nearer (the nearest valid range wins)."""
    if ranges.size == 0 or columns <= 0:
        return ""
    columns = min(columns, ranges.size)
    edges = np.linspace(0, ranges.size, columns + 1).astype(int)
    valid = np.where((ranges > 0) & np.isfinite(ranges), ranges, np.inf)
    nearest = np.minimum.reduceat(valid, edges[:-1])
    scale = max(max_range, 1e-9)
    level = np.where(np.isfinite(nearest), 8 - np.clip(nearest / scale, 0, 1) * 8, 0)
    return "".join(BLOCKS[int(round(v))] for v in level)


class LiveView:
    """Call ``update(scan, report)`` per scan; it redraws at most ``fps`` times a second."""

    def __init__(self, stream: TextIO | None = None, fps: float = 4.0, max_range: float = 10.0):
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty()
        self.period = 1.0 / fps
        self.max_range = max_range
        self._last_draw = 0.0
        self._drawn_lines = 0
        self._times: list[float] = []

    def update(self, scan: Scan, report) -> None:
        now = time.monotonic()
        self._times.append(now)
        if len(self._times) > 50:
            del self._times[:-50]
        if not self.enabled or now - self._last_draw < self.period:
            return
        self._last_draw = now
        span = self._times[-1] - self._times[0]
        rate = (len(self._times) - 1) / span if span > 0 else 0.0
        width = max(shutil.get_terminal_size((80, 24)).columns - 2, 10)
        lines = [
            f"scans {report.scans}  rate {rate:5.1f} Hz  rejected {sum(report.rejected.values())}"
            f"  reconnects {report.reconnects}",
            "[" + sector_bars(np.asarray(scan.ranges), width - 2, self.max_range) + "]",
        ]
        out = ""
        if self._drawn_lines:
            out += f"\x1b[{self._drawn_lines}F"
        out += "".join(f"\x1b[2K{line}\n" for line in lines)
        self.stream.write(out)
        self.stream.flush()
        self._drawn_lines = len(lines)
